"""`--set a.b=value` overrides: parsed (the value read as YAML, never evaluated) and applied to
a raw config mapping."""

from __future__ import annotations

import copy
from typing import Any

import yaml

from smfbench.errors import ConfigError


def parse_overrides(items: list[str]) -> list[tuple[list[str], Any]]:
    """Parse `a.b=value` strings (value read as YAML, never evaluated)."""
    out = []
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. mpc.horizon=15")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {item!r}: value is not valid YAML ({exc})") from None
        out.append((key.strip().split("."), value))
    return out


def apply_overrides(raw: dict, overrides: list[tuple[list[str], Any]]) -> dict:
    """Return a copy of the raw mapping with each dotted key set to its value."""
    data = copy.deepcopy(raw)
    for path, value in overrides:
        node = data
        for part in path[:-1]:
            if not isinstance(node.get(part), dict):
                node[part] = {} if part not in node or node[part] is None else node[part]
                if not isinstance(node[part], dict):
                    raise ConfigError(f"--set {'.'.join(path)}: {part!r} is not a mapping")
            node = node[part]
        node[path[-1]] = value
    return data
