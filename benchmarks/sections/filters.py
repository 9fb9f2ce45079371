"""Section filter: wall time of the filter study and its time per SMF / UKF step, then the same
trials with the zonotopic SMF beside them (its step against the UKF's in the same run), and each
filter's step under the motion model's process noise (the filter-motion study, fewer trials)."""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from .common import (
    CONFIGS,
    FILTER_RATIO_TARGET,
    FILTER_STUDY_TARGET_S,
    ZONO_FILTER_RATIO_TARGET,
    target,
)

ZONOTOPE_FILTER = "smf_zonotope"  # the zonotopic SMF's entry in configs/filter_families.yaml


def _study(cfg, jobs: int) -> tuple[float, dict[str, float]]:
    """Wall seconds of the filter study of cfg on `jobs` workers (into a temporary folder) and
    each filter's mean step time [us] (predict + update)."""
    from smfbench.studies.filter_study import run_filter_study
    from smfbench.studies.options import RunOptions

    out = Path(tempfile.mkdtemp())
    t0 = time.perf_counter()
    summary = run_filter_study(cfg, out, RunOptions(jobs=jobs, progress=False))
    wall = time.perf_counter() - t0
    shutil.rmtree(out)
    per = summary.groupby("filter")["step_us_mean"].mean()
    return wall, {str(k): float(v) for k, v in per.items()}


def with_zonotope(cfg):
    """cfg's filters with the zonotopic SMF of configs/filter_families.yaml added after the SMF."""
    from smfbench.config import load_filter

    families = load_filter(CONFIGS / "filter_families.yaml")
    entry = next(f for f in families.filters if getattr(f, "name", None) == ZONOTOPE_FILTER)
    filters = list(cfg.filters)
    filters.insert(filters.index("smf") + 1, entry)
    return type(cfg).model_validate({**cfg.model_dump(), "filters": filters})


# the filter-motion study of the Makefile (configs/filter_families.yaml under the motion model's
# process noise), at a tenth of its trials: each filter's step where the noise scales with motion
MOTION_OVERRIDES = ["noise.process.model=motion", "process_type=null", "trials=10"]


def motion_steps(jobs: int) -> dict:
    """The filter-motion study's wall seconds and mean step time [us] of each of its filters."""
    from smfbench.config import load_filter

    cfg = load_filter(CONFIGS / "filter_families.yaml", MOTION_OVERRIDES)
    wall, per = _study(cfg, jobs)
    return {"trials": cfg.trials, "noises": len(cfg.noise_types), "wall_s": wall, "step_us": per}


def run(jobs: int) -> dict:
    """`smfbench filter configs/filter.yaml` on `jobs` workers: where its core-seconds go, and
    the wall time at the ratio target; then the same study with the zonotopic SMF added, whose
    three step times give both ratios of one run."""
    from smfbench.config import load_filter

    cfg = load_filter(CONFIGS / "filter.yaml")
    wall, per = _study(cfg, jobs)
    ratio = per["smf"] / per["ukf"]
    n_steps = cfg.trials * len(cfg.noise_types) * cfg.steps  # per filter
    smf_s, ukf_s = (1e-6 * n_steps * per[f] for f in ("smf", "ukf"))
    other = max(jobs * wall - smf_s - ukf_s, 0.0)
    zwall, zper = _study(with_zonotope(cfg), jobs)
    zsmf_ratio = zper["smf"] / zper["ukf"]
    zono_ratio = zper[ZONOTOPE_FILTER] / zper["ukf"]
    targets = [
        target("filter study: SMF step / UKF step", ratio, FILTER_RATIO_TARGET),
        target(
            "filter study with the zonotopic SMF: SMF step / UKF step",
            zsmf_ratio,
            FILTER_RATIO_TARGET,
        ),
        target(
            "filter study with the zonotopic SMF: zonotopic SMF step / UKF step",
            zono_ratio,
            ZONO_FILTER_RATIO_TARGET,
        ),
    ]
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
        "smf_step_us": per["smf"],
        "ukf_step_us": per["ukf"],
        "ratio": ratio,
        "smf_core_s": smf_s,
        "ukf_core_s": ukf_s,
        "other_core_s": other,
        "wall_at_target_s": (ukf_s * (1.0 + FILTER_RATIO_TARGET) + other) / jobs,
        "ratio_target": FILTER_RATIO_TARGET,
        "target_s": FILTER_STUDY_TARGET_S,
        "zono": {
            "wall_s": zwall,
            "smf_step_us": zper["smf"],
            "zono_step_us": zper[ZONOTOPE_FILTER],
            "ukf_step_us": zper["ukf"],
            "smf_ratio": zsmf_ratio,
            "zono_ratio": zono_ratio,
            "zono_ratio_target": ZONO_FILTER_RATIO_TARGET,
        },
        "motion": motion_steps(jobs),
        "targets": targets,
    }
