"""Tables of the studies' results (rich on a terminal, also markdown/csv/json)."""

from __future__ import annotations

import pandas as pd
from rich.table import Table

STATE_LABELS = {"rmse_px": "px [m]", "rmse_py": "py [m]", "rmse_theta": "theta [rad]",
                "rmse_v": "v [m/s]", "rmse_pos": "pos [m]"}


def _fmt(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return "-"
    return f"{value:.{digits}f}"


def filter_summary_table(summary: pd.DataFrame) -> Table:
    """SMF vs UKF per noise: RMSE per state, position-error percentiles, containment."""
    table = Table(title="Filter study: RMSE (mean over trials) and position-error percentiles")
    cols = ["noise", "filter", *STATE_LABELS.values(), "p50 pos [m]", "p95 pos [m]",
            "contained", "outliers", "resets", "step [us]"]
    for c in cols:
        table.add_column(c, justify="right" if c not in ("noise", "filter") else "left")
    for _, r in summary.sort_values(["noise", "filter"]).iterrows():
        contained = r.get("containment_rate")
        table.add_row(
            r["noise"],
            r["filter"].upper(),
            *(_fmt(r[k]) for k in STATE_LABELS),
            _fmt(r["median_pos_err_m"]),
            _fmt(r["p95_pos_err_m"]),
            "-" if contained is None or contained != contained else f"{100 * contained:.2f}%",
            _fmt(r["outliers_rejected"], 1),
            _fmt(r["filter_resets"], 2),
            _fmt(r["step_us_mean"], 0),
        )
    return table


def success_cell(successes: int, n: int, lo: float, hi: float) -> str:
    """`93.0% [86.3, 96.6]`: success rate with its Wilson 95% interval."""
    rate = 100.0 * successes / n if n else 0.0
    return f"{rate:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"


def success_table(summary: pd.DataFrame, title: str = "success rate") -> Table:
    """Success rate per controller with its interval and outcome counts."""
    table = Table(title=title)
    for c in ("controller", "success [Wilson 95%]", "reached", "collision", "timeout",
              "out of bounds", "error", "min clearance [m]", "RMSE pos [m]", "step [ms]"):
        table.add_column(c, justify="left" if c == "controller" else "right")
    for _, r in summary.iterrows():
        table.add_row(
            r["controller"],
            success_cell(int(r["successes"]), int(r["n"]), r["ci_lo"], r["ci_hi"]),
            str(int(r["reached"])), str(int(r["collision"])), str(int(r["timeout"])),
            str(int(r["out_of_bounds"])), str(int(r["error"])),
            _fmt(r["min_clearance_m"], 3), _fmt(r["rmse_pos"], 3),
            _fmt((r["estimator_ms_mean"] or 0) + (r["solve_ms_mean"] or 0), 2),
        )
    return table
