"""The navigation, filter-study and sweep tables, each built from analysis/'s frames."""

from __future__ import annotations

import math

import pandas as pd

from smfbench.analysis import study_frames
from smfbench.analysis.filter_frames import improvement_records, summaries_in_order
from smfbench.analysis.filters import state_rmse
from smfbench.analysis.frontier import scale_text
from smfbench.analysis.rates import ALPHA, all_pairs, with_verdicts
from smfbench.analysis.summaries import (
    column_means,
    outcome_counts,
)
from smfbench.report.table import (
    Cell,
    Section,
    fmt,
    fmt_p,
    num,
    of,
    success_cell,
    table,
    wide,
)
from smfbench.store.loading import STATE_COLUMNS, FilterStudy, NavStudy, Sweep

UNITS = ("px [m]", "py [m]", "theta [rad]", "v [m/s]", "pos [m]")
STATE_LABELS = dict(zip(STATE_COLUMNS, UNITS, strict=True))  # rmse column -> its header
PAPER_R_UKF = -0.998  # the paper's Pearson r of UKF-MPC success rate vs KL
NA_PEARSON = "n/a (needs >= 3 scenarios with varying rates)"

OUTCOME_WORDS = {  # outcome -> (one, many): the outcomes' table headers and their words
    "reached": ("reached", "reached"),
    "collision": ("collision", "collisions"),
    "timeout": ("timeout", "timeouts"),
    "out_of_bounds": ("out of bounds", "out of bounds"),
    "error": ("error", "errors"),
}
PATH_METRICS = {  # column -> (header, scale, digits)
    "max_deviation_m": ("max dev. [m]", 1.0, 3),
    "mean_deviation_m": ("mean dev. [m]", 1.0, 3),
    "time_to_goal_s": ("time to goal [s]", 1.0, 2),
    "steer_saturation": ("steer sat. [%]", 100.0, 1),
    "cruise_speed_std": ("cruise v std [m/s]", 1.0, 3),
    "brake_distance_m": ("brake dist. [m]", 1.0, 2),
    "min_clearance_m": ("min clearance [m]", 1.0, 3),
}
FILTER_ERRORS = {  # column -> (header, scale, digits)
    "median_pos_err_m": ("p50 pos [m]", 1.0, 4),
    "p95_pos_err_m": ("p95 pos [m]", 1.0, 4),
    "containment_rate": ("contained [%]", 100.0, 1),
    "halfwidth_px_m": ("half-width px [m]", 1.0, 4),
    "halfwidth_py_m": ("half-width py [m]", 1.0, 4),
    "outliers_rejected": ("outliers rejected", 1.0, 1),
    "filter_resets": ("resets", 1.0, 2),
    "step_us_mean": ("step [us]", 1.0, 0),
}
IMPROVEMENT_METRICS = {c: c[5:] for c in STATE_COLUMNS}  # column -> its short name
IMPROVEMENT_METRICS |= {"median_pos_err_m": "p50 pos", "p95_pos_err_m": "p95 pos"}
_IMPROVEMENT_COLUMNS = [f"improvement_{c}_pct" for c in IMPROVEMENT_METRICS]


def _fmt_ci(m: float, lo: float, hi: float, digits: int = 4) -> str:
    return "-" if m != m else f"{m:.{digits}f} ± {(hi - lo) / 2:.{digits}f}"


RATE_CELL = of(success_cell, "successes", "n", "ci_lo", "ci_hi", "errors")


def success_section(studies: list[NavStudy]) -> Section:
    """Controllers x scenarios: success rate with its Wilson 95% interval."""
    ctrls = study_frames.all_controllers(studies)
    data = study_frames.success_rates(studies)
    labels = [s.label for s in studies]
    return Section(
        "success",
        "Success rate per controller and scenario (Wilson 95% interval)",
        ["controller", *labels],
        wide(data, "controller", [(c, [c]) for c in ctrls], "scenario", labels, RATE_CELL),
        data.reset_index(drop=True),
    )


def outcome_section(studies: list[NavStudy]) -> Section:
    """Outcome counts per scenario and controller."""
    return table(
        "outcomes",
        "Trial outcomes per scenario and controller (counts)",
        study_frames.per_study(studies, lambda t, c: outcome_counts(t, c, list(OUTCOME_WORDS))),
        [("scenario", "scenario"), ("controller", "controller"), ("n", "n")]
        + [(one, k) for k, (one, _) in OUTCOME_WORDS.items()],
        left=2,
    )


def paired_section(
    studies: list[NavStudy], name: str = "paired", family: str = "scenario"
) -> Section:
    """Exact McNemar tests, Holm-adjusted within each family (one scenario, or all studies)."""
    df = with_verdicts(study_frames.per_study(studies, all_pairs), over_all=family != "scenario")
    what = "per scenario" if family == "scenario" else "over the sweep points"
    within = "within each scenario" if family == "scenario" else "over all points of the sweep"
    return table(
        name,
        f"Paired comparisons {what}: exact McNemar test on trials paired by index, p "
        f"Holm-adjusted {within} (significance {ALPHA} on the adjusted p)",
        df,
        [("scenario", "scenario"), ("A", "controller_a"), ("B", "controller_b")]
        + [("pairs", "pairs"), ("A only", "a_only"), ("B only", "b_only")]
        + [("p", of(fmt_p, "p_value")), ("p Holm", of(fmt_p, "p_holm")), ("verdict", "verdict")],
        left=3,
    )


def rmse_section(studies: list[NavStudy]) -> Section:
    """Estimation RMSE per state, mean over trials with a 95% t-interval."""
    data = study_frames.state_means(studies, list(STATE_LABELS))
    rows = [
        [s, c, *(_fmt_ci(r.mean, r.ci_lo, r.ci_hi) for r in g.itertuples())]
        for (s, c), g in data.groupby(["scenario", "controller"], sort=False)
    ]
    return Section(
        "rmse",
        "Estimation RMSE per state (mean over trials ± 95% t-interval)",
        ["scenario", "controller", *STATE_LABELS.values()],
        rows,
        data,
        left=2,
    )


def path_section(studies: list[NavStudy]) -> Section:
    """Path quality: deviation from the reference, time to goal, inputs, clearance."""
    return table(
        "path",
        "Path quality per scenario and controller (means over trials; "
        "time to goal over successful trials)",
        study_frames.per_study(
            studies, lambda t, c: column_means(t, c, PATH_METRICS, ("time_to_goal_s",))
        ),
        [("scenario", "scenario"), ("controller", "controller")]
        + [(h, of(num(d, x), col)) for col, (h, x, d) in PATH_METRICS.items()],
        left=2,
        nulls=True,
    )


def kl_section(studies: list[NavStudy]) -> Section:
    """Each scenario's measurement-noise KL divergence from the equal-variance Gaussian."""
    return table(
        "kl",
        "Noise KL divergence from the equal-variance Gaussian per scenario "
        "(nats, summed over the 4 components)",
        study_frames.noise_records(studies),
        [
            ("scenario", "scenario"),
            ("measurement noise", "noise"),
            ("outlier prob", of(lambda p: "-" if p is None else f"{p:g}", "outlier_prob")),
            ("KL measurement", of(num(3), "kl_measurement")),
            ("KL process", of(num(3), "kl_process")),
        ],
        left=2,
        nulls=True,
    )


def _kl_correlation(studies: list[NavStudy], name: str, title: str, what: str) -> Section:
    """Per controller: kl_r over the studies, and how many points (`what`) it used."""
    data = study_frames.kl_correlations(studies, what)
    r_cell = of(lambda r: NA_PEARSON if r is None else f"{r:+.3f}", "pearson_r")
    cells = [("controller", "controller"), ("Pearson r", r_cell), (what, what)]
    return table(name, title, data, cells, nulls=True)


def kl_correlation_section(studies: list[NavStudy]) -> Section:
    """Across scenarios: Pearson r of success rate vs measurement-noise KL per controller."""
    return _kl_correlation(
        studies,
        "kl_correlation",
        f"Pearson r of success rate vs measurement-noise KL across distinct scenarios "
        f"(the paper reports r ≈ {PAPER_R_UKF} for UKF-MPC)",
        "scenarios",
    )


def _ci_cell(col: str) -> Cell:
    """`0.0300 ± 0.0012`: a filter study's mean with its t-interval (the mean alone without)."""

    def cell(r) -> str:
        m, lo, hi = (getattr(r, c, math.nan) for c in (col, f"{col}_lo", f"{col}_hi"))
        return _fmt_ci(m, lo, hi) if lo == lo and hi == hi else fmt(m)

    return cell


def _signed(v) -> str:
    return "-" if v is None else f"{v:+.1f}%"


def filter_sections(studies: list[FilterStudy]) -> list[Section]:
    """SMF vs UKF per noise: RMSE per state, error percentiles and counts, improvement."""
    df = summaries_in_order(studies)
    lead: list[tuple[str, Cell]] = [("study", "study")] if len(studies) > 1 else []
    lead += [("noise", "noise"), ("filter", lambda r: str(r.filter).upper())]
    imp, named = improvement_records(studies, _IMPROVEMENT_COLUMNS)
    imp_lead = lead if named else lead[:-1]
    errors = [
        (h, lambda r, c=c, x=x, d=d: fmt(getattr(r, c, math.nan) * x, d))
        for c, (h, x, d) in FILTER_ERRORS.items()
    ]
    return [
        table(
            "filter_rmse",
            "Filter study: SMF vs UKF estimation RMSE per state "
            "(mean over trials ± 95% t-interval)",
            state_rmse(df, STATE_LABELS),
            lead + [(h, _ci_cell(c)) for c, h in STATE_LABELS.items()],
            left=len(lead),
            shown=df,
        ),
        table(
            "filter_errors",
            "Filter study: position-error percentiles, containment of the true state, outliers "
            "rejected, resets and time per step (means over trials)",
            df.reindex(columns=["study", "noise", "filter", *FILTER_ERRORS]),
            lead + errors,
            left=len(lead),
            shown=df,
        ),
        table(
            "filter_improvement",
            "Filter study: SMF improvement over UKF per noise (100 (UKF - SMF) / UKF; positive = "
            "SMF lower error"
            + ("; each SMF-type filter over the first UKF entry)" if named else ")"),
            pd.DataFrame(imp),
            imp_lead
            + [("KL measurement", of(num(3), "kl_measurement"))]
            + [
                (h, of(_signed, c))
                for c, h in zip(_IMPROVEMENT_COLUMNS, IMPROVEMENT_METRICS.values(), strict=True)
            ],
            left=len(imp_lead),
            nulls=True,
        ),
    ]


def sweep_sections(sweep: Sweep) -> list[Section]:
    """Success rate against the swept value per controller, and its KL correlation."""
    studies = [p.study for p in sweep.points]
    ctrls, keys = study_frames.all_controllers(studies), sweep.keys
    data = study_frames.sweep_rates(sweep)
    points = [
        (p.name, [p.name, *(_cell_value(p.values.get(k)) for k in keys), fmt(p.study.kl, 3)])
        for p in sweep.points
    ]

    success = Section(
        f"sweep_success[{sweep.label}]",
        f"Sweep {sweep.label}: success rate (Wilson 95% interval) against {', '.join(keys)}",
        ["point", *(k.rsplit(".", 1)[-1] for k in keys), "KL measurement", *ctrls],
        wide(data, "point", points, "controller", ctrls, RATE_CELL),
        data,
    )
    corr = _kl_correlation(
        studies,
        f"sweep_kl_correlation[{sweep.label}]",
        f"Sweep {sweep.label}: Pearson r of success rate vs measurement-noise "
        f"KL over the sweep points",
        "points",
    )
    corr.data.insert(0, "sweep", sweep.label)
    named = study_frames.point_studies(sweep)
    paired = paired_section(named, f"sweep_paired[{sweep.label}]", family="sweep")
    where = f"Sweep {sweep.label}"
    paired.title = f"{where}: {paired.title}"
    scales = margin_scale_section(named, f"sweep_margin_scale[{sweep.label}]", where)
    return [success, corr, paired, *([scales] if scales else [])]


def margin_scale_section(studies: list[NavStudy], name: str, title: str) -> Section | None:
    """The controllers at a margin scale other than 1 († where it gives up the set's guarantee);
    None when every one runs at 1."""
    data = study_frames.margin_scales(studies)
    if data.empty:
        return None
    return table(
        name,
        f"{title}: controllers at a margin scale other than 1 (the scale multiplies the "
        f"controller's own margin; † below 1 a set-based margin is smaller than the set's support "
        f"value and gives up the set's guarantee)",
        data,
        [("study", "study"), ("controller", "controller"), ("margin", "margin")]
        + [("scale", of(scale_text, "margin_scale", "guarantee_given_up"))]
        + [("set's guarantee", of(lambda g: "given up" if g else "", "guarantee_given_up"))],
        left=3,
    )


def _cell_value(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_cell_value(x) for x in v) + "]"
    return str(v)
