"""`smfbench map`: a two-key grid of studies (navigation or filter), one folder per cell."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from smfbench.config import config_hash, load_filter, load_navigation, read_yaml
from smfbench.errors import ConfigError, StudyInterrupted
from smfbench.store.lock import folder_lock
from smfbench.store.results import check_writable, file_checksums, read_json, write_json
from smfbench.studies.parallel import resolve_jobs, run_with_progress
from smfbench.studies.preflight import check_filter
from smfbench.studies.sweep import _dump, grid_points, parse_grid

MAP_FILE = "map.json"


@dataclass(frozen=True)
class Cell:
    """One map cell: its folder name, grid position (ix, iy) and the overrides that define it."""

    name: str
    ix: int
    iy: int
    x: object
    y: object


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
    points = grid_points({x[0]: x[1], y[0]: y[1]})
    cells = []
    for k, p in enumerate(points):
        ix, iy = divmod(k, len(y[1]))
        cells.append(Cell(p.name, ix, iy, p.values[x[0]], p.values[y[0]]))
    return cells


def study_kind(config: Path) -> str:
    """`filter` for a filter-study config (it has phases), else `navigation`."""
    return "filter" if "phases" in read_yaml(config) else "navigation"


def run_map(
    config: Path,
    x_item: str,
    y_item: str,
    out_dir: Path | None = None,
    jobs: int | None = None,
    trials: int | None = None,
    resume: bool = False,
    backend: str = "loky",
    show_progress: bool = True,
    extra: list[str] | None = None,
    spec_extra: dict | None = None,
    resume_hint: str | None = None,
) -> Path:
    """Validate every cell, then run them all under one progress bar; return the map folder.

    `spec_extra` goes into map.json beside the axes (a frontier's budgets); `resume_hint` is the
    command an interrupted run names (default: this `smfbench map`)."""
    x, y = parse_axis(x_item, "--x"), parse_axis(y_item, "--y")
    cells = map_cells(x, y)
    kind = study_kind(config)
    load = load_filter if kind == "filter" else load_navigation
    base = list(extra or []) + ([f"trials={trials}"] if trials else [])
    overrides = [base + [f"{x[0]}={_dump(c.x)}", f"{y[0]}={_dump(c.y)}"] for c in cells]
    cfgs = [load(config, ov) for ov in overrides]
    out_dir = Path(out_dir) if out_dir else Path("results") / f"map_{cfgs[0].name}"
    from smfbench.studies.runner import check_study

    for cfg in cfgs:  # everything knowable before the first trial, before anything is written
        if kind == "filter":
            check_filter(cfg, str(config))
        else:
            check_study(cfg, None, str(config))
    with folder_lock(out_dir):
        check_writable(out_dir)
        return _run_locked(
            config,
            kind,
            x,
            y,
            cells,
            cfgs,
            overrides,
            extra,
            out_dir,
            jobs,
            resume,
            backend,
            show_progress,
            spec_extra or {},
            resume_hint or f"smfbench map {config} --x ... --y ... --out {out_dir} --resume",
        )


def _run_locked(
    config,
    kind,
    x,
    y,
    cells,
    cfgs,
    overrides,
    extra,
    out_dir,
    jobs,
    resume,
    backend,
    show_progress,
    spec_extra,
    resume_hint,
) -> Path:
    """The map's run once its folder is locked: map.json, the cells, the map's checksums."""
    spec = {
        **spec_extra,
        "study": kind,
        "config_path": str(config),
        "overrides": list(extra or []),
        "x": {"key": x[0], "values": x[1]},
        "y": {"key": y[0], "values": y[1]},
        "cells": [
            {"name": c.name, "dir": c.name, "ix": c.ix, "iy": c.iy, "x": c.x, "y": c.y}
            for c in cells
        ],
    }
    write_json(spec, out_dir / MAP_FILE)
    t0 = time.perf_counter()
    run = _run_filter_cells if kind == "filter" else _run_navigation_cells
    run(
        config,
        cells,
        cfgs,
        overrides,
        out_dir,
        jobs,
        resume,
        backend,
        show_progress,
        t0,
        resume_hint,
    )
    spec.update({"wall_time_s": time.perf_counter() - t0, "jobs": resolve_jobs(jobs)})
    spec["backend"] = backend
    write_json(spec, out_dir / MAP_FILE)
    # the map's own files get checksums like a sweep's (its cells are ordinary study folders)
    write_json(
        {"study": "map", "files": file_checksums(out_dir, [MAP_FILE])}, out_dir / "meta.json"
    )
    return out_dir


def _cell_trial(cell: int, cfg, ctrls, trial: int, keep_steps: bool, inject=None):
    """One trial of one navigation cell (all its controllers), tagged with the cell index."""
    from smfbench.studies.runner import run_trial

    return cell, run_trial(cfg, ctrls, trial, keep_steps, inject)


def _interrupted(out_dir: Path, done: int, total: int, what: str, hint: str):
    return StudyInterrupted(
        f"interrupted: {done} of {total} {what} of the map are stored under {out_dir}; continue "
        f"with `{hint}`"
    )


def _run_navigation_cells(
    config, cells, cfgs, overrides, out_dir, jobs, resume, backend, show, t0, hint, inject=None
) -> None:
    """Every cell's missing trials in one fan-out; each cell's parts merged when all are in."""
    from smfbench.studies.runner import finalise, prepare_study, study_info

    preps = [
        prepare_study(cfg, out_dir / c.name, None, resume, False, str(config))
        for c, cfg in zip(cells, cfgs, strict=True)
    ]
    tasks = [
        (k, cfg, prep.ctrls, i, False, inject)
        for k, (cfg, prep) in enumerate(zip(cfgs, preps, strict=True))
        for i in prep.todo
    ]

    def store(result) -> None:
        k, res = result
        preps[k].store.write(res)

    try:
        run_with_progress(
            _cell_trial, tasks, f"map {out_dir.name}", jobs, backend, show, on_result=store
        )
    except KeyboardInterrupt:
        done = sum(len(p.store.done()) for p in preps)
        raise _interrupted(out_dir, done, sum(c.trials for c in cfgs), "trials", hint) from None
    wall = time.perf_counter() - t0
    for cfg, prep, ov in zip(cfgs, preps, overrides, strict=True):
        info = study_info(str(config), ov, wall, prep, jobs, backend)
        finalise(cfg, prep.ctrls, prep.out_dir, prep.store, prep.cfg_hash, info)


def _filter_cell_done(folder: Path, cfg) -> bool:
    """Whether a filter cell is already complete for this config (its meta matches)."""
    meta_path = folder / "meta.json"
    if not (meta_path.exists() and (folder / "filter_summary.parquet").exists()):
        return False
    meta = read_json(meta_path)
    return meta.get("config_hash") == config_hash(cfg) and meta.get("trials") == cfg.trials


def _filter_cell_trial(cell: int, cfg, noise: str, trial: int, save: bool):
    from smfbench.studies.filter_study import run_filter_trial

    return cell, run_filter_trial(cfg, noise, trial, save)


def _run_filter_cells(
    config, cells, cfgs, overrides, out_dir, jobs, resume, backend, show, t0, hint
) -> None:
    """Filter-study cells in one fan-out; a cell is written as soon as its last trial is in.

    Resume works per cell: a finished cell whose meta matches its config is kept.
    """
    from smfbench.studies.filter_study import filter_tasks, write_filter_study

    todo = [
        k
        for k, (c, cfg) in enumerate(zip(cells, cfgs, strict=True))
        if not (resume and _filter_cell_done(out_dir / c.name, cfg))
    ]
    for k in todo:
        check_writable(out_dir / cells[k].name)
    tasks = [(k, *args) for k in todo for args in filter_tasks(cfgs[k])]
    need = {k: len(cfgs[k].noise_types) * cfgs[k].trials for k in todo}
    got: dict[int, list] = {k: [] for k in todo}
    written = len(cells) - len(todo)

    def store(result) -> None:
        nonlocal written
        k, ft = result
        got[k].append(ft)
        if len(got[k]) == need[k]:
            info = {"wall_time_s": time.perf_counter() - t0, "jobs": resolve_jobs(jobs)}
            info["backend"] = backend
            folder = out_dir / cells[k].name
            write_filter_study(cfgs[k], folder, got[k], 0, info, str(config), overrides[k])
            got[k] = []
            written += 1

    try:
        run_with_progress(
            _filter_cell_trial, tasks, f"map {out_dir.name}", jobs, backend, show, on_result=store
        )
    except KeyboardInterrupt:
        raise _interrupted(out_dir, written, len(cells), "cells", hint) from None


def cell_folders(map_dir: Path) -> list[Path]:
    """The study folder of every cell of a stored map, in map.json's order."""
    spec = read_json(Path(map_dir) / MAP_FILE)
    return [Path(map_dir) / c["dir"] for c in spec.get("cells", [])]
