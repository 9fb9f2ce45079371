"""Per-controller summary of a navigation study's trials (Wilson intervals, means)."""

from __future__ import annotations

import pandas as pd

from smfbench.store.stats import wilson_interval

OUTCOME_COLUMNS = ("collision", "out_of_bounds", "reached", "timeout", "error")
UNSAFE_OUTCOMES = ("collision", "out_of_bounds")  # the episode left the free space
MEAN_COLUMNS = (
    "rmse_px",
    "rmse_py",
    "rmse_theta",
    "rmse_v",
    "rmse_pos",
    "min_clearance_m",
    "time_to_goal_s",
    "path_length_m",
    "max_deviation_m",
    "mean_deviation_m",
    "solve_ms_mean",
    "solve_ms_p95",
    "estimator_ms_mean",
    "build_ms_mean",
    "qp_ms_mean",
    "containment_rate",
    "steer_saturation",
    "cruise_speed_std",
    "brake_distance_m",
    "outliers_rejected",
    "filter_resets",
)


def summarise_trials(trials: pd.DataFrame, controllers: list[str] | None = None) -> pd.DataFrame:
    """A row per controller: n, successes, success rate with its Wilson 95% CI, outcome counts."""
    names = controllers or sorted(trials["controller"].unique())
    rows = []
    for name in names:
        grp = trials[trials["controller"] == name]
        n = len(grp)
        k = int(grp["success"].astype(bool).sum())
        lo, hi = wilson_interval(k, n)
        row = {
            "scenario": grp["scenario"].iloc[0] if n else None,
            "noise": grp["noise"].iloc[0] if n else None,
            "controller": name,
            "n": n,
            "successes": k,
            "success_rate": k / n if n else 0.0,
            "ci_lo": lo,
            "ci_hi": hi,
        }
        for outcome in OUTCOME_COLUMNS:
            row[outcome] = int((grp["outcome"] == outcome).sum())
        for col in MEAN_COLUMNS:
            vals = grp[col].dropna() if col in grp else pd.Series(dtype=float)
            row[col] = float(vals.mean()) if len(vals) else None
        row["qp_failures"] = int(grp["qp_failures"].fillna(0).sum()) if "qp_failures" in grp else 0
        rows.append(row)
    return pd.DataFrame(rows)
