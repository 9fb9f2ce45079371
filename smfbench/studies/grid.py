"""`smfbench sweep`, `map` and `frontier`: a grid of studies over config keys, one study folder
per point or cell. Every config is built and checked before anything is written; the grid's
own file (sweep.json, map.json) goes first, its checksums in meta.json last.

A sweep runs its points one after the other, each an ordinary `run`; a map runs every cell's
tasks in one fan-out (studies/protocol.py), navigation or filter cells alike (studies/kinds.py).
A frontier is a map whose rows (y) are `mpc.margin_scale` and whose columns (x) are the settings
(any other key, by default the config's own measurement-noise type); its map.json carries a
`frontier` entry: the collision budgets and how trials split into tuning and held-out ones.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from smfbench.config import load_navigation
from smfbench.errors import ConfigError, StudyInterrupted
from smfbench.names import unsafe_reason
from smfbench.store.invocations import earlier_wall_time, timed_invocation
from smfbench.store.lock import folder_lock
from smfbench.store.results import check_writable, file_checksums, read_json, write_json
from smfbench.studies.axes import (
    Cell,
    SweepPoint,
    dump_value,
    grid_points,
    map_cells,
    parse_axis,
    parse_grid,
    point_overrides,
)
from smfbench.studies.kinds import NAVIGATION, StudyKind, study_kind
from smfbench.studies.options import RunOptions
from smfbench.studies.parallel import resolve_jobs
from smfbench.studies.preflight import check_memory, check_navigation
from smfbench.studies.protocol import run_studies
from smfbench.studies.runner import run_study

SWEEP_FILE = "sweep.json"
MAP_FILE = "map.json"
SCALE_KEY = "mpc.margin_scale"
DEFAULT_SCALES = (0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
DEFAULT_BUDGETS = (0.01, 0.05)
SPLIT = "parity"  # even trial indices tune, odd ones are held out (report/frontier.py)


def run_sweep(
    config: Path, items: list[str], out_dir: Path | None, opts: RunOptions | None = None
) -> tuple[Path, list[tuple[SweepPoint, object]]]:
    """Run every point (each validated before any runs) and write sweep.json; return summaries."""
    opts = opts or RunOptions()
    grid = parse_grid(items)
    points = grid_points(grid)
    base = opts.config_overrides()
    cfgs = [load_navigation(config, base + point_overrides(p)) for p in points]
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
            out_dir / SWEEP_FILE,
        )
        for point, cfg in zip(points, cfgs, strict=True):
            # a point is a `run` with its values as further --set overrides (its meta.json's)
            point_opts = replace(opts, overrides=(*opts.overrides, *point_overrides(point)))
            summary = run_study(cfg, out_dir / point.name, point_opts, str(config))
            results.append((point, summary))
        _write_meta(out_dir, "sweep", SWEEP_FILE)
    return out_dir, results


def run_map(
    config: Path,
    x_item: str,
    y_item: str,
    out_dir: Path | None = None,
    opts: RunOptions | None = None,
    spec_extra: dict | None = None,
    resume_hint: str | None = None,
) -> Path:
    """Validate every cell, then run them all under one progress bar; return the map folder.

    `spec_extra` goes into map.json beside the axes (a frontier's budgets); `resume_hint` is the
    command an interrupted run names (default: this `smfbench map`)."""
    opts = opts or RunOptions()
    x, y = parse_axis(x_item, "--x"), parse_axis(y_item, "--y")
    cells = map_cells(x, y)
    kind = study_kind(config)
    base = opts.config_overrides()
    overrides = [base + [f"{x[0]}={dump_value(c.x)}", f"{y[0]}={dump_value(c.y)}"] for c in cells]
    cfgs = [kind.load(config, ov) for ov in overrides]
    if out_dir is None:
        folder = f"map_{cfgs[0].name}"
        reason = unsafe_reason(folder)
        if reason is not None:  # `name` itself is checked when the config is read
            raise ConfigError(f"{config}: field 'name': the map's folder {reason}")
        out_dir = Path("results") / folder
    out_dir = Path(out_dir)
    check_memory(  # every cell's tasks share one fan-out
        sum(kind.task_bytes(cfg) for cfg in cfgs),
        str(config),
        f"the {len(cells)} cells of {cfgs[0].trials} trials",
    )
    for cfg in cfgs:  # everything knowable before the first trial, before anything is written
        kind.check(cfg, str(config))
    hint = resume_hint or f"smfbench map {config} --x ... --y ... --out {out_dir} --resume"
    with folder_lock(out_dir):
        check_writable(out_dir)
        spec = {
            **(spec_extra or {}),
            "study": kind.name,
            "config_path": str(config),
            "overrides": list(opts.overrides),
            "x": {"key": x[0], "values": x[1]},
            "y": {"key": y[0], "values": y[1]},
            "cells": [
                {"name": c.name, "dir": c.name, "ix": c.ix, "iy": c.iy, "x": c.x, "y": c.y}
                for c in cells
            ],
        }
        earlier = _earlier_map_time(out_dir, spec, opts.resume)
        planned = list(zip(cells, cfgs, overrides, strict=True))
        with timed_invocation(spec, earlier, out_dir / MAP_FILE) as run:
            run_cells(config, kind, planned, out_dir, opts, hint, run.start)
        spec.update({**run.times(), "jobs": resolve_jobs(opts.jobs)})
        spec["backend"] = opts.backend
        write_json(spec, out_dir / MAP_FILE)
        _write_meta(out_dir, "map", MAP_FILE)  # its cells are ordinary study folders
    return out_dir


def _earlier_map_time(out_dir: Path, spec: dict, resume: bool) -> float:
    """A resumed map's earlier invocations, their time summed (earlier_wall_time); 0 for a new
    run, or a folder whose map.json is another map's (other axes, config or overrides)."""
    path = out_dir / MAP_FILE
    if not (resume and path.exists()):
        return 0.0
    before = read_json(path)
    same = ("study", "config_path", "overrides", "x", "y", "cells")
    return earlier_wall_time(before) if all(before.get(k) == spec[k] for k in same) else 0.0


def run_cells(
    config: Path,
    kind: StudyKind,
    cells: list[tuple[Cell, object, list[str]]],
    out_dir: Path,
    opts: RunOptions,
    hint: str,
    t0: float | None = None,
) -> None:
    """Every cell's missing work in one fan-out under out_dir/<cell>/; cells: (cell, its config,
    the overrides it was loaded with). The caller checked the configs and holds out_dir's lock;
    an interrupt names what is stored and `hint`."""
    t0 = time.perf_counter() if t0 is None else t0
    studies, kept = [], 0
    for c, cfg, ov in cells:
        study = kind.open(cfg, out_dir / c.name, opts, str(config), ov)
        if study is None:  # finished before, kept as it is
            kept += 1
        else:
            studies.append(study)
    try:
        run_studies(studies, f"map {out_dir.name}", opts, t0)
    except KeyboardInterrupt:
        done = kept + sum(s.progress()[0] for s in studies)
        total = kept + sum(s.progress()[1] for s in studies)
        raise StudyInterrupted(
            f"interrupted: {done} of {total} {kind.unit} of the map are stored under {out_dir}; "
            f"continue with `{hint}`"
        ) from None


def frontier_spec(budgets: list[float]) -> dict:
    """The `frontier` entry of map.json."""
    return {"budgets": list(budgets), "split": SPLIT, "scale_key": SCALE_KEY}


def scale_axis(scales: list[float]) -> str:
    """The frontier's rows as a `--y` item: mpc.margin_scale=S1,S2,..."""
    return f"{SCALE_KEY}=" + ",".join(f"{s:g}" for s in scales)


def run_frontier(
    config: Path,
    scales: list[float],
    x_item: str | None = None,
    budgets: list[float] | None = None,
    out_dir: Path | None = None,
    opts: RunOptions | None = None,
) -> Path:
    """Run the frontier grid (settings x scales) as one map; return its folder."""
    opts = opts or RunOptions()
    if study_kind(config) is not NAVIGATION:
        raise ConfigError(f"{config}: a frontier needs a navigation config (this one has phases)")
    cfg = load_navigation(config, list(opts.overrides))
    if x_item is None:
        x_item = f"noise.measurement.type={cfg.noise.measurement.type}"
    if x_item.partition("=")[0].strip() == SCALE_KEY:
        raise ConfigError(f"--x: {SCALE_KEY} is the frontier's own axis (--scale)")
    out_dir = Path(out_dir) if out_dir else Path("results") / f"frontier_{cfg.name}"
    return run_map(
        config,
        x_item,
        scale_axis(scales),
        out_dir,
        opts,
        spec_extra={"frontier": frontier_spec(list(budgets or DEFAULT_BUDGETS))},
        resume_hint=f"smfbench frontier {config} --scale ... --out {out_dir} --resume",
    )


def _write_meta(out_dir: Path, study: str, spec_file: str) -> None:
    """A grid's meta.json: what it is and the checksum of its own file."""
    write_json(
        {"study": study, "files": file_checksums(out_dir, [spec_file])}, out_dir / "meta.json"
    )


def cell_folders(map_dir: Path) -> list[Path]:
    """The study folder of every cell of a stored map, in map.json's order."""
    spec = read_json(Path(map_dir) / MAP_FILE)
    return [Path(map_dir) / c["dir"] for c in spec.get("cells", [])]
