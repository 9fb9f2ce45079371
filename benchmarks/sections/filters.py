"""Section filter: wall time of the filter study and its time per SMF / UKF step."""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from .common import CONFIGS, FILTER_RATIO_TARGET, FILTER_STUDY_TARGET_S, target


def run(jobs: int) -> dict:
    """`smfbench filter configs/filter.yaml` on `jobs` workers, into a temporary folder; where
    its core-seconds go, and the wall time at the ratio target."""
    from smfbench.config import load_filter
    from smfbench.studies.filter_study import run_filter_study
    from smfbench.studies.options import RunOptions

    cfg = load_filter(CONFIGS / "filter.yaml")
    out = Path(tempfile.mkdtemp())
    t0 = time.perf_counter()
    summary = run_filter_study(cfg, out, RunOptions(jobs=jobs, progress=False))
    wall = time.perf_counter() - t0
    shutil.rmtree(out)
    per = summary.groupby("filter")["step_us_mean"].mean()
    ratio = float(per["smf"] / per["ukf"])
    n_steps = cfg.trials * len(cfg.noise_types) * cfg.steps  # per filter
    smf_s, ukf_s = (1e-6 * n_steps * float(per[f]) for f in ("smf", "ukf"))
    other = max(jobs * wall - smf_s - ukf_s, 0.0)
    targets = [target("filter study: SMF step / UKF step", ratio, FILTER_RATIO_TARGET)]
    if jobs == 2:
        targets.append(
            target("filter study wall on 2 jobs [s]", wall, FILTER_STUDY_TARGET_S, "{:.1f}")
        )
    return {
        "trials": cfg.trials,
        "noises": len(cfg.noise_types),
        "steps": cfg.steps,
        "jobs": jobs,
        "wall_s": wall,
        "smf_step_us": float(per["smf"]),
        "ukf_step_us": float(per["ukf"]),
        "ratio": ratio,
        "smf_core_s": smf_s,
        "ukf_core_s": ukf_s,
        "other_core_s": other,
        "wall_at_target_s": (ukf_s * (1.0 + FILTER_RATIO_TARGET) + other) / jobs,
        "ratio_target": FILTER_RATIO_TARGET,
        "target_s": FILTER_STUDY_TARGET_S,
        "targets": targets,
    }
