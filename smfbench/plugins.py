"""Estimators and controller presets from other packages, through entry points (docs/plugins.md).

Two groups: `smfbench.estimators` (each entry point an `EstimatorPlugin`) and
`smfbench.controllers` (each a preset: a mapping like the built-in ones of config/presets.py).
Every process (the main one, loky and Dask workers) discovers them itself from the installed
distributions and loads each once; nothing about a plugin is pickled but its name.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from importlib.metadata import EntryPoint, entry_points

from smfbench.errors import ConfigError

ESTIMATORS = "smfbench.estimators"
CONTROLLERS = "smfbench.controllers"


@dataclass(frozen=True)
class Installed:
    """One entry point as `smfbench validate` lists it and meta.json records it."""

    group: str
    name: str
    value: str  # "module:attribute"
    distribution: str | None
    version: str | None

    def describe(self) -> dict:
        """The provenance written to meta.json."""
        return {
            "entry_point": self.value,
            "distribution": self.distribution,
            "version": self.version,
        }


def _entry_points(group: str) -> tuple[EntryPoint, ...]:
    """The installed entry points of `group`, sorted by name (first of a duplicated name wins)."""
    seen: dict[str, EntryPoint] = {}
    for ep in sorted(entry_points(group=group), key=lambda e: e.name):
        seen.setdefault(ep.name, ep)
    return tuple(seen.values())


def installed(group: str) -> list[Installed]:
    """What is installed in `group` (nothing is imported)."""
    out = []
    for ep in _entry_points(group):
        dist = ep.dist
        out.append(
            Installed(
                group,
                ep.name,
                ep.value,
                dist.metadata["Name"] if dist is not None else None,
                dist.version if dist is not None else None,
            )
        )
    return out


def names(group: str) -> list[str]:
    """The names installed in `group`."""
    return [ep.name for ep in _entry_points(group)]


def find(group: str, name: str) -> Installed | None:
    """The entry point `name` of `group`, or None."""
    return next((i for i in installed(group) if i.name == name), None)


@cache
def load(group: str, name: str) -> object:
    """The object entry point `name` of `group` refers to, imported once per process.

    Raises KeyError if no such entry point is installed and ConfigError if it does not import.
    """
    ep = next((e for e in _entry_points(group) if e.name == name), None)
    if ep is None:
        raise KeyError(name)
    try:
        return ep.load()
    except Exception as exc:  # noqa: BLE001 - any failure of a third-party import is the plugin's
        raise ConfigError(
            f"entry point {group}:{name} = {ep.value!r} does not load ({type(exc).__name__}: {exc})"
        ) from None


def clear_cache() -> None:
    """Forget loaded plugins (for tests that install or remove entry points)."""
    load.cache_clear()
