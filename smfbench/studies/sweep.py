"""`smfbench sweep`: one study per point of a grid of config overrides."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import yaml

from smfbench.config import load_navigation
from smfbench.errors import ConfigError
from smfbench.names import unsafe_reason
from smfbench.store.results import file_checksums, write_json


@dataclass(frozen=True)
class SweepPoint:
    """One grid point: its folder name and the overrides that define it."""

    name: str
    values: dict[str, object]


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
            f"{k.split('.')[-1]}={_dump(v).replace(' ', '')}"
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


def _check_folder(name: str, key: str, flag: str) -> None:
    """A grid point's folder name must be one safe path component (smfbench.names)."""
    reason = unsafe_reason(name)
    if reason is not None:
        raise ConfigError(f"{flag} {key}: the folder name of a grid point: {reason}")


def run_sweep(
    config: Path,
    items: list[str],
    out_dir: Path | None,
    jobs: int | None,
    trials: int | None,
    resume: bool,
    backend: str,
    show_progress: bool,
    extra: list[str] | None = None,
) -> tuple[Path, list[tuple[SweepPoint, object]]]:
    """Run every point (each validated before any runs) and write sweep.json; return summaries."""
    from smfbench.store.lock import folder_lock
    from smfbench.store.results import check_writable
    from smfbench.studies.preflight import check_navigation
    from smfbench.studies.runner import run_study

    grid = parse_grid(items)
    points = grid_points(grid)
    base = list(extra or []) + ([f"trials={trials}"] if trials else [])
    point_overrides = [base + [f"{k}={_dump(v)}" for k, v in p.values.items()] for p in points]
    cfgs = [load_navigation(config, ov) for ov in point_overrides]
    for cfg in cfgs:
        check_navigation(cfg, str(config))
    out_dir = Path(out_dir) if out_dir else Path("results") / cfgs[0].name
    results = []
    with folder_lock(out_dir):
        check_writable(out_dir)
        write_json(
            {
                "config_path": str(config),
                "keys": list(grid),
                "points": [{"name": p.name, "values": p.values, "dir": p.name} for p in points],
            },
            out_dir / "sweep.json",
        )
        for point, cfg, ov in zip(points, cfgs, point_overrides, strict=True):
            summary = run_study(
                cfg,
                out_dir / point.name,
                jobs,
                0,
                None,
                resume,
                False,
                backend,
                show_progress,
                str(config),
                overrides=ov,
            )
            results.append((point, summary))
        write_json(
            {"study": "sweep", "files": file_checksums(out_dir, ["sweep.json"])},
            out_dir / "meta.json",
        )
    return out_dir, results


def _dump(value: object) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def sweep_table(sweep_dir: Path):
    """Success rate (Wilson 95%) per grid point (rows) and controller (columns)."""
    from rich.table import Table

    from smfbench.report.render import success_cell
    from smfbench.store.results import read_json, read_parquet

    meta = read_json(Path(sweep_dir) / "sweep.json")
    rows, names = [], []
    for point in meta["points"]:
        summary = read_parquet(Path(sweep_dir) / point["dir"] / "summary.parquet")
        cells = {}
        for _, r in summary.iterrows():
            if r["controller"] not in names:
                names.append(r["controller"])
            cells[r["controller"]] = success_cell(
                int(r["successes"]), int(r["n"]), r["ci_lo"], r["ci_hi"]
            )
        rows.append((point["name"], cells))
    table = Table(title=f"{Path(sweep_dir).name}: success rate against {', '.join(meta['keys'])}")
    table.add_column("point")
    for n in names:
        table.add_column(n, justify="right")
    for name, cells in rows:
        table.add_row(name, *(cells.get(n, "-") for n in names))
    return table
