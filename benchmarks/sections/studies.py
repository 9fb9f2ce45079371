"""Section studies: wall time of the full paper study (3 configs x 3 controllers x trials),
OSQP's and, when daqp is installed, daqp's after it (the per-step means and the budget: OSQP's)."""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from .common import (
    CONFIGS,
    FULL_STUDY_TARGET_S,
    RATIO_TARGET,
    installed_direct_backends,
    target,
)

CONFIG_NAMES = ("gaussian", "uniform", "mixed")


def run(jobs: int, trials: int | None) -> dict:
    """Each direct backend's full study on `jobs` workers (`trials` per config, None: as
    configured), into temporary folders."""
    studies, targets = [], []
    for backend in installed_direct_backends():
        study, tg = _run_backend(jobs, trials, backend)
        studies.append(study)
        targets += tg
    return {"jobs": jobs, "studies": studies, "targets": targets}


def _run_backend(jobs: int, trials: int | None, backend: str) -> tuple[dict, list[dict]]:
    import pandas as pd

    from smfbench.config import load_navigation
    from smfbench.studies.options import RunOptions
    from smfbench.studies.runner import run_study

    configs, tables, mixed = [], [], None
    total = 0.0
    for name in CONFIG_NAMES:
        sets = [f"mpc.qp_solver={backend}", *([f"trials={trials}"] if trials else [])]
        cfg = load_navigation(CONFIGS / f"{name}.yaml", sets)
        out = Path(tempfile.mkdtemp())
        t0 = time.perf_counter()
        run_study(cfg, out, RunOptions(jobs=jobs, progress=False))
        wall = time.perf_counter() - t0
        tables.append(pd.read_parquet(out / "trials.parquet"))
        if name == "mixed":
            mixed = tables[-1]
        shutil.rmtree(out)
        total += wall
        configs.append({"config": name, "trials": cfg.trials, "wall_s": wall})
    study = {"backend": backend, "configs": configs, "total_s": total}
    targets: list[dict] = []
    if backend != "osqp":
        return study, targets
    study["budget"] = study_budget(pd.concat(tables, ignore_index=True), total, jobs)
    if mixed is not None:
        per_step = []
        for ctrl, g in mixed.groupby("controller", sort=True):
            e, b, s = (g[c].median() for c in ("estimator_ms_mean", "build_ms_mean", "qp_ms_mean"))
            r = float(
                (
                    (g["estimator_ms_mean"] + g["build_ms_mean"] + g["qp_ms_mean"])
                    / g["qp_ms_mean"]
                ).median()
            )
            per_step.append(
                {
                    "controller": ctrl,
                    "estimator_ms": float(e),
                    "build_ms": float(b),
                    "solve_ms": float(s),
                    "ratio": r,
                }
            )
            name = f"{ctrl}: (estimator + build + solve) / solve (mixed study)"
            targets.append(target(name, r, RATIO_TARGET))
        study["mixed_per_step"] = per_step
    if jobs == 2 and not trials:
        targets.append(
            target("full study wall on 2 jobs [s]", total, FULL_STUDY_TARGET_S, "{:.1f}")
        )
    return study, targets


def study_budget(trials, wall: float, jobs: int) -> dict:
    """Where the full study's core-seconds go, and the wall time the ratio target would allow.

    Each trial row holds per-step means and its step count: their products are the seconds
    spent in OSQP (update + solve) and in the estimator + QP build; the rest of jobs x wall
    (simulation, planner, logging, worker start) is "other". At the ratio target r the estimator
    + build cost (r - 1) x the solve, so the study cannot take less than
    (r x solve + other) / jobs unless OSQP's own time or "other" shrinks.
    """
    n = trials["steps"].fillna(0)
    solve = float((trials["qp_ms_mean"] * n).sum()) / 1e3
    around = float(((trials["estimator_ms_mean"] + trials["build_ms_mean"]) * n).sum()) / 1e3
    other = max(jobs * wall - solve - around, 0.0)
    return {
        "wall_s": wall,
        "solve_core_s": solve,
        "around_core_s": around,
        "other_core_s": other,
        "wall_at_target_s": (RATIO_TARGET * solve + other) / jobs,
        "wall_if_free_s": (solve + other) / jobs,
        "ratio_target": RATIO_TARGET,
        "target_s": FULL_STUDY_TARGET_S,
    }
