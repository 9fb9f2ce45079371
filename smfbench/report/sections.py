"""The report's sections: display cells and tidy data per table, built from loaded studies."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from smfbench.analysis.rates import (
    ALPHA,
    PAIR_COLUMNS,
    Rate,
    all_pairs,
    rate_correlation,
    verdict,
    with_holm,
)
from smfbench.analysis.summaries import (
    RATE_COLUMNS,
    column_means,
    column_means_ci,
    controller_rate,
    controller_rates,
    errored,
    outcome_counts,
)
from smfbench.config.schema import DEFAULT_FILTERS
from smfbench.store.loading import FilterStudy, Loaded, NavStudy, Sweep
from smfbench.store.pairing import setting_key
from smfbench.store.results import PACKAGES

STATE_LABELS = {
    "rmse_px": "px [m]",
    "rmse_py": "py [m]",
    "rmse_theta": "theta [rad]",
    "rmse_v": "v [m/s]",
    "rmse_pos": "pos [m]",
}
FILTERS = DEFAULT_FILTERS  # the filter study's SMF and UKF the report compares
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
IMPROVEMENT_METRICS = {
    "rmse_px": "px",
    "rmse_py": "py",
    "rmse_theta": "theta",
    "rmse_v": "v",
    "rmse_pos": "pos",
    "median_pos_err_m": "p50 pos",
    "p95_pos_err_m": "p95 pos",
}
_IMPROVEMENT_COLUMNS = [f"improvement_{c}_pct" for c in IMPROVEMENT_METRICS]
_CI = {"mean": "", "ci_lo": "_lo", "ci_hi": "_hi"}  # a filter study's mean and t-interval
ERROR_MARK = "ERR"  # marks a cell whose study has errored trials
# text columns after the leading label columns
TEXT_COLUMNS = frozenset({"verdict", "set's guarantee", "best set-based keeping its guarantee"})


# ---------------------------------------------------------------------------------------------
# cell formatters (shared with the rendering in smfbench.report.render)


def _fmt(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return "-"
    return f"{value:.{digits}f}"


def success_cell(successes: int, n: int, lo: float, hi: float, errors: int = 0) -> str:
    """`93.0% [86.3, 96.6]`: success rate with its Wilson 95% interval (`ERR` marks errors)."""
    rate = 100.0 * successes / n if n else 0.0
    cell = f"{rate:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"
    return f"{cell} {ERROR_MARK}{errors}" if errors else cell


def errored_line(loaded: Loaded) -> str | None:
    """One line naming every study with errored trials, or None when there are none."""
    studies = [(s.label, s) for s in loaded.navigation] + [
        (f"{sw.label}/{p.name}", p.study) for sw in loaded.sweeps for p in sw.points
    ]
    found = []
    for label, s in studies:
        errs = errored(s.trials)
        if errs:
            n = len(s.trials)
            found.append(f"{label} ({sum(errs.values())} of {n} trials)")
    if not found:
        return None
    return (
        f"{ERROR_MARK} studies with errored trials (outcome `error`, counted as failures; "
        f"marked {ERROR_MARK}N in the tables): " + ", ".join(found)
    )


# ---------------------------------------------------------------------------------------------
# tables


@dataclass
class Section:
    """One table of the report: display cells for table/markdown and tidy data for csv/json."""

    name: str
    title: str
    columns: list[str]
    rows: list[list[str]]
    data: pd.DataFrame
    left: int = 1  # how many leading columns are labels (left-aligned)

    def is_left(self, i: int) -> bool:
        """Whether column i holds text (left-aligned) rather than numbers."""
        return i < self.left or self.columns[i] in TEXT_COLUMNS

    def markdown(self) -> list[str]:
        """The table as GitHub markdown lines (a row of dashes when it has no rows)."""
        rows = self.rows or [["-" for _ in self.columns]]
        return [
            _md_row(self.columns),
            "|"
            + "|".join(":---" if self.is_left(i) else "---:" for i in range(len(self.columns)))
            + "|",
            *(_md_row(r) for r in rows),
        ]


def _md_row(cells: list[str]) -> str:
    return "| " + " | ".join(v.replace("|", "\\|").replace("\n", " ") for v in cells) + " |"


Cell = str | Callable[[Any], str]  # a column's name (its value as text), or row -> text


def table(
    name: str,
    title: str,
    data: pd.DataFrame,
    cells: list[tuple[str, Cell]],
    left: int = 1,
    shown: pd.DataFrame | None = None,
    nulls: bool = False,
) -> Section:
    """A Section of `data` whose display row for each row of `shown` (default: data) is one cell
    per (header, cell) pair; with `nulls`, a missing value reaches the cells as None."""
    frame = data if shown is None else shown
    if nulls:
        frame = frame.astype(object).where(frame.notna(), None)
    rows = [
        [c(r) if callable(c) else str(getattr(r, c)) for _, c in cells] for r in frame.itertuples()
    ]
    return Section(name, title, [h for h, _ in cells], rows, data, left)


# the cells every paired test prints: its p and Holm-adjusted p; a verdict of best against
# runner-up on held-out arrivals adds both, their discordant trials first
P_CELLS: list[tuple[str, Cell]] = [
    ("p", lambda r: fmt_p(r.p_value)),
    ("Holm p", lambda r: fmt_p(r.p_holm)),
]
BEST_CELLS: list[tuple[str, Cell]] = [
    ("best", "best"),
    ("runner-up", "runner_up"),
    ("discordant", lambda r: f"{r.best_only}:{r.runner_up_only}"),
    *P_CELLS,
]


def _nan_to_none(v):
    if v is None:
        return None
    try:
        return None if (isinstance(v, float | np.floating) and math.isnan(v)) else v
    except TypeError:
        return v


def fmt_p(p: float) -> str:
    """A p-value as every table and sentence prints it: `0.0123`, `1.0000`, `4.8e-07`."""
    return f"{p:.4f}" if p >= 1e-3 else f"{p:.1e}"


def _fmt_r(r: float | None) -> str:
    return NA_PEARSON if r is None else f"{r:+.3f}"


def _fmt_ci(m: float, lo: float, hi: float, digits: int = 4) -> str:
    if m != m:
        return "-"
    return f"{m:.{digits}f} ± {(hi - lo) / 2:.{digits}f}"


def success_rates(study: NavStudy) -> dict[str, Rate]:
    """Per controller: (successes, n, Wilson lo, Wilson hi)."""
    return {name: controller_rate(study.trials, name) for name in study.controllers}


def _rates(study: NavStudy) -> pd.DataFrame:
    """analysis.summaries.controller_rates of the study, indexed by controller."""
    return controller_rates(study.trials, study.controllers).set_index("controller", drop=False)


def _rate_cell(r) -> str:
    """The success cell of one controller_rates row, with its error marker."""
    return success_cell(r.successes, r.n, r.ci_lo, r.ci_hi, r.errors)


def all_controllers(studies: list[NavStudy]) -> list[str]:
    names: list[str] = []
    for s in studies:
        names += [c for c in s.controllers if c not in names]
    return names


def success_section(studies: list[NavStudy]) -> Section:
    """Controllers x scenarios: success rate with its Wilson 95% interval."""
    ctrls = all_controllers(studies)
    rates = {s.label: _rates(s) for s in studies}
    rows = [
        [c, *(_rate_cell(rates[s.label].loc[c]) if c in s.controllers else "-" for s in studies)]
        for c in ctrls
    ]
    data = [
        rates[s.label].loc[[c]].assign(scenario=s.label)
        for c in ctrls
        for s in studies
        if c in s.controllers
    ]
    return Section(
        "success",
        "Success rate per controller and scenario (Wilson 95% interval)",
        ["controller", *(s.label for s in studies)],
        rows,
        _concat(data, ["scenario", *RATE_COLUMNS]),
    )


def _concat(frames: list[pd.DataFrame], columns: list[str]) -> pd.DataFrame:
    """The frames one below the other in `columns`' order (an empty frame when there are none)."""
    return pd.concat(frames, ignore_index=True)[columns] if frames else pd.DataFrame()


def _per_study(studies: list[NavStudy], frame_of) -> pd.DataFrame:
    """frame_of(trials, controllers) of every study, its label as the first column."""
    frames = [frame_of(s.trials, s.controllers).assign(scenario=s.label) for s in studies]
    return _concat(frames, ["scenario", *frames[0].columns[:-1]]) if frames else pd.DataFrame()


def outcome_section(studies: list[NavStudy]) -> Section:
    """Outcome counts per scenario and controller."""
    return table(
        "outcomes",
        "Trial outcomes per scenario and controller (counts)",
        _per_study(studies, lambda t, c: outcome_counts(t, c, list(OUTCOME_WORDS))),
        [("scenario", "scenario"), ("controller", "controller"), ("n", "n")]
        + [(one, k) for k, (one, _) in OUTCOME_WORDS.items()],
        left=2,
    )


def paired_section(
    studies: list[NavStudy], name: str = "paired", family: str = "scenario"
) -> Section:
    """Exact McNemar tests, Holm-adjusted within each family (one scenario, or all studies)."""
    frames = [all_pairs(s.trials, s.controllers) for s in studies]
    frames = [f.assign(scenario=s.label) for f, s in zip(frames, studies, strict=True) if len(f)]
    df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    if len(df):
        df = df[["scenario", *PAIR_COLUMNS, "p_holm"]]
        df = with_holm(df) if family != "scenario" else df
        said = [
            verdict(r.controller_a, r.controller_b, r.a_only, r.b_only, r.p_holm)
            for r in df.itertuples()
        ]
        df = df.assign(verdict=said)
    what = "per scenario" if family == "scenario" else "over the sweep points"
    within = "within each scenario" if family == "scenario" else "over all points of the sweep"
    return table(
        name,
        f"Paired comparisons {what}: exact McNemar test on trials paired by index, p "
        f"Holm-adjusted {within} (significance {ALPHA} on the adjusted p)",
        df,
        [
            ("scenario", "scenario"),
            ("A", "controller_a"),
            ("B", "controller_b"),
            ("pairs", "pairs"),
            ("A only", "a_only"),
            ("B only", "b_only"),
            ("p", lambda r: fmt_p(r.p_value)),
            ("p Holm", lambda r: fmt_p(r.p_holm)),
            ("verdict", "verdict"),
        ],
        left=3,
    )


def rmse_section(studies: list[NavStudy]) -> Section:
    """Estimation RMSE per state, mean over trials with a 95% t-interval."""
    data = _per_study(studies, lambda t, c: column_means_ci(t, c, list(STATE_LABELS)))
    rows = [
        [s, c, *(_fmt_ci(r.mean, r.ci_lo, r.ci_hi) for r in g.itertuples())]
        for (s, c), g in data.groupby(["scenario", "controller"], sort=False)
    ]
    if len(data):
        data = data.assign(state=data.pop("column").str[5:])
        data = data[["scenario", "controller", "state", "mean", "ci_lo", "ci_hi", "n"]]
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

    def metric(col: str, scale: float, digits: int) -> Cell:
        return lambda r: _fmt(None if getattr(r, col) is None else getattr(r, col) * scale, digits)

    return table(
        "path",
        "Path quality per scenario and controller (means over trials; "
        "time to goal over successful trials)",
        _per_study(studies, lambda t, c: column_means(t, c, PATH_METRICS, ("time_to_goal_s",))),
        [("scenario", "scenario"), ("controller", "controller")]
        + [(h, metric(col, scale, d)) for col, (h, scale, d) in PATH_METRICS.items()],
        left=2,
        nulls=True,
    )


def kl_section(studies: list[NavStudy]) -> Section:
    """Each scenario's measurement-noise KL divergence from the equal-variance Gaussian."""
    data = []
    for s in studies:
        noise = s.noise
        kind = str(noise.get("type", s.trials["noise"].iloc[0] if "noise" in s.trials else "?"))
        data.append(
            {
                "scenario": s.label,
                "noise": kind,
                "outlier_prob": noise.get("outlier_prob") if kind == "mixed" else None,
                "kl_measurement": s.kl,
                "kl_process": _nan_to_none(s.meta.get("kl_process")),
            }
        )
    return table(
        "kl",
        "Noise KL divergence from the equal-variance Gaussian per scenario "
        "(nats, summed over the 4 components)",
        pd.DataFrame(data),
        [
            ("scenario", "scenario"),
            ("measurement noise", "noise"),
            ("outlier prob", lambda r: "-" if r.outlier_prob is None else f"{r.outlier_prob:g}"),
            ("KL measurement", lambda r: _fmt(r.kl_measurement, 3)),
            ("KL process", lambda r: _fmt(r.kl_process, 3)),
        ],
        left=2,
        nulls=True,
    )


def _kl_correlation(studies: list[NavStudy], name: str, title: str, what: str) -> Section:
    """Pearson r of each controller's success rate with the KL over the given studies (a study
    repeating another's scene, noise and seed is one point; adversarial: KL infinite, left out)."""
    data = []
    for c in all_controllers(studies):
        ran = [s for s in studies if c in s.controllers]
        r, used = rate_correlation(
            (setting_key(s.meta, s.label, s.kl), s.kl, *success_rates(s)[c][:2]) for s in ran
        )
        data.append({"controller": c, "pearson_r": r, what: used})
    cells = [("controller", "controller"), ("Pearson r", lambda r: _fmt_r(r.pearson_r))]
    return table(name, title, pd.DataFrame(data), [*cells, (what, what)], nulls=True)


def kl_correlation_section(studies: list[NavStudy]) -> Section:
    """Across scenarios: Pearson r of success rate vs measurement-noise KL per controller."""
    return _kl_correlation(
        studies,
        "kl_correlation",
        f"Pearson r of success rate vs measurement-noise KL across distinct scenarios "
        f"(the paper reports r ≈ {PAPER_R_UKF} for UKF-MPC)",
        "scenarios",
    )


def _filter_rows(study: FilterStudy) -> pd.DataFrame:
    noises = study.meta.get("config", {}).get("noise_types") or []
    order = {n: i for i, n in enumerate(noises)}
    df = study.summary.copy()
    df["_o"] = df["noise"].map(lambda n: order.get(n, len(order)))
    df["_f"] = df["filter"].map(lambda f: FILTERS.index(f) if f in FILTERS else 2)
    return df.sort_values(["_o", "noise", "_f", "filter"]).drop(columns=["_o", "_f"])


def _ci_cell(r, col: str) -> str:
    """`0.0300 ± 0.0012`: a filter study's mean with its t-interval (the mean alone without)."""
    m, lo, hi = (getattr(r, c, math.nan) for c in (col, f"{col}_lo", f"{col}_hi"))
    return _fmt_ci(m, lo, hi) if lo == lo and hi == hi else _fmt(m)


def _improvements(st: FilterStudy, df: pd.DataFrame) -> list[dict]:
    """Every SMF-type filter's improvement over the study's first UKF entry, per noise."""
    imp_col = "improvement_rmse_pos_pct"
    given = st.meta.get("noise_given", {})
    smf = df[df["filter"] == FILTERS[0]] if imp_col not in df else df[df[imp_col].notna()]
    out = []
    for _, r in smf.iterrows():
        kl = _nan_to_none(given.get(r["noise"], {}).get("kl_measurement"))
        out.append({"study": st.label, "noise": r["noise"], "kl_measurement": kl})
        if r["filter"] != FILTERS[0]:
            out[-1]["filter"] = r["filter"]
        out[-1].update({c: _nan_to_none(r.get(c)) for c in _IMPROVEMENT_COLUMNS})
    return out


def filter_sections(studies: list[FilterStudy]) -> list[Section]:
    """SMF vs UKF per noise: RMSE per state, error percentiles and counts, improvement."""
    many = len(studies) > 1
    df = pd.concat([_filter_rows(st).assign(study=st.label) for st in studies], ignore_index=True)
    lead: list[tuple[str, Cell]] = [("study", "study")] if many else []
    lead += [("noise", "noise"), ("filter", lambda r: str(r.filter).upper())]
    rmse = [
        {"study": r.study, "noise": r.noise, "filter": r.filter, "state": c[5:]}
        | {k: _nan_to_none(getattr(r, f"{c}{x}", math.nan)) for k, x in _CI.items()}
        | {"n": int(r.n)}
        for r in df.itertuples()
        for c in STATE_LABELS
    ]
    imp = [rec for st in studies for rec in _improvements(st, _filter_rows(st))]
    named = any("filter" in rec for rec in imp)  # more than the one SMF: say which row is which
    for rec in imp if named else []:
        rec.setdefault("filter", FILTERS[0])
    imp_lead = lead if named else lead[:-1]
    title = "Filter study: SMF improvement over UKF per noise (100 (UKF - SMF) / UKF; positive = "
    return [
        table(
            "filter_rmse",
            "Filter study: SMF vs UKF estimation RMSE per state "
            "(mean over trials ± 95% t-interval)",
            pd.DataFrame(rmse),
            lead + [(h, lambda r, c=c: _ci_cell(r, c)) for c, h in STATE_LABELS.items()],
            left=len(lead),
            shown=df,
        ),
        table(
            "filter_errors",
            "Filter study: position-error percentiles, containment of the true state, outliers "
            "rejected, resets and time per step (means over trials)",
            df.reindex(columns=["study", "noise", "filter", *FILTER_ERRORS]),
            lead
            + [
                (h, lambda r, c=c, x=x, d=d: _fmt(getattr(r, c, math.nan) * x, d))
                for c, (h, x, d) in FILTER_ERRORS.items()
            ],
            left=len(lead),
            shown=df,
        ),
        table(
            "filter_improvement",
            title
            + "SMF lower error"
            + ("; each SMF-type filter over the first UKF entry)" if named else ")"),
            pd.DataFrame(imp),
            imp_lead
            + [("KL measurement", lambda r: _fmt(r.kl_measurement, 3))]
            + [
                (h, lambda r, c=c: "-" if getattr(r, c) is None else f"{getattr(r, c):+.1f}%")
                for c, h in zip(_IMPROVEMENT_COLUMNS, IMPROVEMENT_METRICS.values(), strict=True)
            ],
            left=len(imp_lead),
            nulls=True,
        ),
    ]


def sweep_sections(sweep: Sweep) -> list[Section]:
    """Success rate against the swept value per controller, and its KL correlation."""
    studies = [p.study for p in sweep.points]
    ctrls = all_controllers(studies)
    keys = sweep.keys
    short = [k.rsplit(".", 1)[-1] for k in keys]
    rows, data = [], []
    for p in sweep.points:
        rates = _rates(p.study)
        row = [p.name, *(_cell_value(p.values.get(k)) for k in keys), _fmt(p.study.kl, 3)]
        rows.append(row + [_rate_cell(rates.loc[c]) if c in rates.index else "-" for c in ctrls])
        lead = {"sweep": sweep.label, "point": p.name, **{k: p.values.get(k) for k in keys}}
        lead["kl_measurement"] = p.study.kl
        ran = rates.loc[[c for c in ctrls if c in rates.index]]
        data += [{**lead, **r} for r in ran.to_dict("records")]
    success = Section(
        f"sweep_success[{sweep.label}]",
        f"Sweep {sweep.label}: success rate (Wilson 95% interval) against {', '.join(keys)}",
        ["point", *short, "KL measurement", *ctrls],
        rows,
        pd.DataFrame(data),
        left=1,
    )
    corr = _kl_correlation(
        studies,
        f"sweep_kl_correlation[{sweep.label}]",
        f"Sweep {sweep.label}: Pearson r of success rate vs measurement-noise "
        f"KL over the sweep points",
        "points",
    )
    corr.data.insert(0, "sweep", sweep.label)
    paired = paired_section(
        [_as_point(p) for p in sweep.points], f"sweep_paired[{sweep.label}]", family="sweep"
    )
    paired.title = f"Sweep {sweep.label}: " + paired.title
    scales = margin_scale_section(
        [_as_point(p) for p in sweep.points],
        f"sweep_margin_scale[{sweep.label}]",
        f"Sweep {sweep.label}",
    )
    return [success, corr, paired, *([scales] if scales else [])]


def scale_text(scale: float, rests_on_margin: bool) -> str:
    """A margin scale as the report prints it: `0.5†` where a scale below 1 gives up the set's
    guarantee (rests_on_margin: ControllerFacts.rests_on_margin of the controller)."""
    return f"{scale:g}" + ("†" if scale < 1 and rests_on_margin else "")


def margin_scale_section(studies: list[NavStudy], name: str, title: str) -> Section | None:
    """The controllers run at a margin scale other than 1, with † where a scale below 1 gives
    up the set's guarantee; None when every controller runs at 1 (the default)."""
    data = []
    for s in studies:
        for f in (f for f in s.facts.values() if f.margin_scale != 1.0):
            data.append({"study": s.label, "controller": f.name, "margin": f.margin})
            data[-1].update(margin_scale=f.margin_scale)
            data[-1]["guarantee_given_up"] = f.margin_scale < 1 and f.rests_on_margin
    if not data:
        return None
    return table(
        name,
        f"{title}: controllers at a margin scale other than 1 (the scale multiplies the "
        f"controller's own margin; † below 1 a set-based margin is smaller than the set's support "
        f"value and gives up the set's guarantee)",
        pd.DataFrame(data),
        [
            ("study", "study"),
            ("controller", "controller"),
            ("margin", "margin"),
            ("scale", lambda r: scale_text(r.margin_scale, r.guarantee_given_up)),
            ("set's guarantee", lambda r: "given up" if r.guarantee_given_up else ""),
        ],
        left=3,
    )


def _as_point(point) -> NavStudy:
    """A sweep point's study labelled by the point's name (the scenario column of a table)."""
    s = point.study
    return NavStudy(s.path, s.meta, s.trials, point.name, s.controllers)


def _cell_value(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_cell_value(x) for x in v) + "]"
    return str(v)


def studies_section(loaded: Loaded) -> Section:
    """Where the numbers come from: one row per study folder."""
    items = (
        [("navigation", s.label, s.meta, s.path, s) for s in loaded.navigation]
        + [("filter", s.label, s.meta, s.path, None) for s in loaded.filters]
        + [
            ("sweep point", f"{sw.label}/{p.name}", p.study.meta, p.study.path, p.study)
            for sw in loaded.sweeps
            for p in sw.points
        ]
    )
    data = []
    for kind, label, meta, path, nav in items:
        cfg = meta.get("config", {})
        noise = (
            cfg.get("noise", {}).get("measurement", {}).get("type", "-")
            if kind != "filter"
            else ", ".join(cfg.get("noise_types") or [])
        )
        data.append({"study": label, "kind": kind, "folder": path.name, "noise": noise})
        data[-1].update({k: meta.get(k) for k in ("trials", "config_hash", "git_commit")})
        data[-1]["wall_time_s"] = _nan_to_none(meta.get("wall_time_s"))
        data[-1]["errored_trials"] = sum(errored(nav.trials).values()) if nav is not None else 0
        data[-1]["versions"] = _versions_text([meta])
    return table(
        "studies",
        "Studies in this report",
        pd.DataFrame(data),
        [("study", "study"), ("kind", "kind"), ("folder", "folder"), ("noise", "noise")]
        + [
            ("config hash", lambda r: "-" if r.config_hash is None else str(r.config_hash)),
            ("trials", lambda r: "-" if r.trials is None else str(r.trials)),
            ("wall time [s]", lambda r: _fmt(r.wall_time_s, 1)),
            (
                "errored trials",
                lambda r: f"{ERROR_MARK}{r.errored_trials}" if r.errored_trials else "0",
            ),
        ],
        left=5,
        nulls=True,
    )


def _versions_text(metas: list[dict]) -> str:
    found: dict[str, set[str]] = {}
    for m in metas:
        for k, v in (m.get("versions") or {}).items():
            found.setdefault(str(k), set()).add(str(v))
    order = ["smfbench", "python", *(p for p in PACKAGES if p != "smfbench")]
    names = [n for n in order if n in found] + sorted(set(found) - set(order))
    return ", ".join(f"{n} {' / '.join(sorted(found[n]))}" for n in names) or "versions unknown"
