"""A grid's axes from the command line: `--set`/`--x`/`--y` KEY=V1,V2,..., the points and cells
they span (each a safe folder name), and a frontier's `--scale` and `--budget` numbers."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import yaml

from smfbench.errors import ConfigError
from smfbench.names import unsafe_reason


@dataclass(frozen=True)
class SweepPoint:
    """One grid point: its folder name and the overrides that define it."""

    name: str
    values: dict[str, object]


@dataclass(frozen=True)
class Cell:
    """One map cell: its folder name, grid position (ix, iy) and the overrides that define it."""

    name: str
    ix: int
    iy: int
    x: object
    y: object


def dump_value(value: object) -> str:
    """A value as it goes back into a `KEY=VALUE` override (YAML flow style, one line)."""
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def parse_grid(items: list[str]) -> dict[str, list[object]]:
    """`key=v1,v2,...` strings -> {key: [values]} (values read as YAML scalars)."""
    grid: dict[str, list[object]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip() or not raw.strip():
            raise ConfigError(f"--set {item!r}: expected KEY=V1,V2,... e.g. mpc.horizon=10,20")
        try:
            values = [yaml.safe_load(v) for v in _split_top_level(raw)]
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {item!r}: a value is not valid YAML ({exc})") from None
        grid[key.strip()] = values
    if not grid:
        raise ConfigError("sweep: give at least one --set KEY=V1,V2,...")
    return grid


def _split_top_level(raw: str) -> list[str]:
    """Split on commas outside brackets: `0.1,[1, 2],3` -> ['0.1', '[1, 2]', '3']."""
    parts, depth, cur = [], 0, []
    for ch in raw:
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts]


def grid_points(
    grid: dict[str, list[object]], flags: dict[str, str] | None = None
) -> list[SweepPoint]:
    """The grid product in the order given; folder names like `outlier_prob=0.05`, each one safe
    path component (else ConfigError naming the flag and key: `flags` maps key -> `--x`, ...)."""
    keys = list(grid)
    points = []
    for combo in itertools.product(*(grid[k] for k in keys)):
        parts = [
            f"{k.split('.')[-1]}={dump_value(v).replace(' ', '')}"
            for k, v in zip(keys, combo, strict=True)
        ]
        for k, part in zip(keys, parts, strict=True):
            _check_folder(part, k, (flags or {}).get(k, "--set"))
        name = ",".join(parts)
        _check_folder(name, ",".join(keys), "--set" if flags is None else "/".join(flags.values()))
        points.append(SweepPoint(name, dict(zip(keys, combo, strict=True))))
    if len({p.name for p in points}) != len(points):
        raise ConfigError("sweep: two grid points share a folder name; use distinct values")
    return points


def point_overrides(point: SweepPoint) -> list[str]:
    """The `KEY=VALUE` overrides that make a point's (or a cell's) config."""
    return [f"{k}={dump_value(v)}" for k, v in point.values.items()]


def _check_folder(name: str, key: str, flag: str) -> None:
    """A grid point's folder name must be one safe path component (smfbench.names)."""
    reason = unsafe_reason(name)
    if reason is not None:
        raise ConfigError(f"{flag} {key}: the folder name of a grid point: {reason}")


def parse_axis(item: str, flag: str) -> tuple[str, list[object]]:
    """`KEY=v1,v2,...` -> (key, values), with errors naming the flag."""
    try:
        ((key, values),) = parse_grid([item]).items()
    except ConfigError as exc:
        raise ConfigError(str(exc).replace("--set", flag, 1)) from None
    return key, values


def map_cells(x: tuple[str, list], y: tuple[str, list]) -> list[Cell]:
    """The cells of the grid, x outer, y inner; folder names as in `sweep` (`key=v,key=w`)."""
    if x[0] == y[0]:
        raise ConfigError(f"map: --x and --y name the same key {x[0]!r}")
    points = grid_points({x[0]: x[1], y[0]: y[1]}, {x[0]: "--x", y[0]: "--y"})
    cells = []
    for k, p in enumerate(points):
        ix, iy = divmod(k, len(y[1]))
        cells.append(Cell(p.name, ix, iy, p.values[x[0]], p.values[y[0]]))
    return cells


def _numbers(text: str, flag: str) -> list[float]:
    """`a,b,c` -> floats, each finite, with errors naming the flag."""
    out = []
    for item in (s.strip() for s in str(text).split(",")):
        try:
            v = yaml.safe_load(item) if item else None
        except yaml.YAMLError:
            v = None
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"{flag}: {item!r} is not a number (expected e.g. {flag} 0.5,1,2)")
        out.append(float(v))
    if len(set(out)) != len(out):
        raise ConfigError(f"{flag}: a value appears twice ({text})")
    return out


def parse_scales(text: str) -> list[float]:
    """The margin scales of `--scale`: positive numbers, each once."""
    scales = _numbers(text, "--scale")
    bad = [s for s in scales if s <= 0]
    if bad:
        raise ConfigError(f"--scale: every scale must be positive (got {bad[0]:g})")
    return scales


def parse_budgets(text: str) -> list[float]:
    """The collision budgets of `--budget`: shares in [0, 1), each once."""
    budgets = _numbers(text, "--budget")
    bad = [b for b in budgets if not 0 <= b < 1]
    if bad:
        raise ConfigError(f"--budget: a budget is a collision rate in [0, 1) (got {bad[0]:g})")
    return budgets
