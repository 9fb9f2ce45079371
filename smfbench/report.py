"""Tables of the studies' results (rich on a terminal, also markdown/csv/json)."""

from __future__ import annotations

import io
import json
import math
import sys
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path

import numpy as np
import pandas as pd
from rich.console import Console
from rich.table import Table
from rich.text import Text

from smfbench.errors import ResultsError
from smfbench.results import PACKAGES, read_json, read_parquet
from smfbench.stats import mean_ci, paired_mcnemar, pearson_or_none, wilson_interval

FORMATS = ("table", "markdown", "csv", "json")
RESULTS_ROOT = Path("results")
ALPHA = 0.05  # significance level of the paired comparisons
PAPER_R_UKF = -0.998  # the paper's Pearson r of UKF-MPC success rate vs KL
NA_PEARSON = "n/a (needs >= 3 scenarios with varying rates)"

STATE_LABELS = {
    "rmse_px": "px [m]",
    "rmse_py": "py [m]",
    "rmse_theta": "theta [rad]",
    "rmse_v": "v [m/s]",
    "rmse_pos": "pos [m]",
}
OUTCOMES = {
    "reached": "reached",
    "collision": "collision",
    "timeout": "timeout",
    "out_of_bounds": "out of bounds",
    "error": "error",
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
TEXT_COLUMNS = frozenset({"verdict"})  # text columns after the leading label columns
NAV_REQUIRED = ("controller", "trial", "success", "outcome")
FILTER_REQUIRED = ("filter", "noise", "n", *STATE_LABELS)


def _fmt(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return "-"
    return f"{value:.{digits}f}"


def _header_text(label: str) -> Text:
    """A literal cell for rich (no markup: `px [m]` must not be read as a style tag)."""
    return Text(label)


def filter_summary_table(summary: pd.DataFrame) -> Table:
    """SMF vs UKF per noise: RMSE per state, position-error percentiles, containment."""
    table = Table(title="Filter study: RMSE (mean over trials) and position-error percentiles")
    cols = [
        "noise",
        "filter",
        *STATE_LABELS.values(),
        "p50 pos [m]",
        "p95 pos [m]",
        "contained",
        "outliers",
        "resets",
        "step [us]",
    ]
    for c in cols:
        table.add_column(
            _header_text(c), justify="right" if c not in ("noise", "filter") else "left"
        )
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
    for c in (
        "controller",
        "success [Wilson 95%]",
        "reached",
        "collision",
        "timeout",
        "out of bounds",
        "error",
        "min clearance [m]",
        "RMSE pos [m]",
        "step [ms]",
    ):
        table.add_column(_header_text(c), justify="left" if c == "controller" else "right")
    for _, r in summary.iterrows():
        step_ms = _nan_to_none(r["estimator_ms_mean"]), _nan_to_none(r["solve_ms_mean"])
        table.add_row(
            r["controller"],
            Text(success_cell(int(r["successes"]), int(r["n"]), r["ci_lo"], r["ci_hi"])),
            str(int(r["reached"])),
            str(int(r["collision"])),
            str(int(r["timeout"])),
            str(int(r["out_of_bounds"])),
            str(int(r["error"])),
            _fmt(r["min_clearance_m"], 3),
            _fmt(r["rmse_pos"], 3),
            _fmt(None if step_ms == (None, None) else sum(v or 0.0 for v in step_ms), 2),
        )
    return table


# ---------------------------------------------------------------------------------------------
# loading


@dataclass
class NavStudy:
    """A navigation study folder: its meta and trials."""

    path: Path
    meta: dict
    trials: pd.DataFrame
    label: str = ""
    controllers: list[str] = field(default_factory=list)

    @property
    def kl(self) -> float | None:
        v = self.meta.get("kl_measurement")
        return None if v is None else float(v)

    @property
    def noise(self) -> dict:
        return self.meta.get("config", {}).get("noise", {}).get("measurement", {})


@dataclass
class FilterStudy:
    """A filter study folder: its meta and per-(filter, noise) summary."""

    path: Path
    meta: dict
    summary: pd.DataFrame
    label: str = ""


@dataclass
class SweepPoint:
    """One point of a sweep: its name, swept values and navigation study."""

    name: str
    values: dict
    study: NavStudy


@dataclass
class Sweep:
    """A sweep folder: the swept keys and one navigation study per point."""

    path: Path
    keys: list[str]
    points: list[SweepPoint]
    label: str = ""


def _read_meta(folder: Path) -> dict:
    meta = read_json(folder / "meta.json")
    if not isinstance(meta, dict):
        raise ResultsError(f"{folder / 'meta.json'}: expected a JSON object")
    return meta


def _require_columns(df: pd.DataFrame, columns, path: Path) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ResultsError(f"{path}: missing column(s) {', '.join(missing)}")


def _controller_order(meta: dict, present) -> list[str]:
    """Controllers in the config's order, then any others found in the data (sorted)."""
    names: list[str] = []
    for c in meta.get("controllers") or meta.get("config", {}).get("controllers") or []:
        name = c.get("name") if isinstance(c, dict) else c
        if isinstance(name, str) and name not in names:
            names.append(name)
    present = [str(p) for p in present]
    ordered = [n for n in names if n in present]
    return ordered + sorted(set(present) - set(ordered))


def load_navigation(folder: Path, meta: dict | None = None) -> NavStudy:
    """Read a navigation study folder (meta.json, trials.parquet)."""
    folder = Path(folder)
    meta = meta if meta is not None else _read_meta(folder)
    path = folder / "trials.parquet"
    trials = read_parquet(path)
    _require_columns(trials, NAV_REQUIRED, path)
    trials = trials.assign(
        success=trials["success"].astype(bool), controller=trials["controller"].astype(str)
    )
    label = str(meta.get("scenario") or meta.get("config", {}).get("name") or folder.name)
    return NavStudy(
        folder, meta, trials, label, _controller_order(meta, trials["controller"].unique())
    )


def load_filter(folder: Path, meta: dict | None = None) -> FilterStudy:
    """Read a filter study folder (meta.json, filter_summary.parquet)."""
    folder = Path(folder)
    meta = meta if meta is not None else _read_meta(folder)
    path = folder / "filter_summary.parquet"
    summary = read_parquet(path)
    _require_columns(summary, FILTER_REQUIRED, path)
    label = str(meta.get("config", {}).get("name") or folder.name)
    return FilterStudy(folder, meta, summary, label)


def load_sweep(folder: Path) -> Sweep:
    """Read a sweep folder: sweep.json and the navigation study of each point."""
    folder = Path(folder)
    path = folder / "sweep.json"
    spec = read_json(path)
    try:
        keys = [str(k) for k in spec["keys"]]
        raw_points = list(spec["points"])
        points = []
        for p in raw_points:
            name, values, sub = str(p["name"]), dict(p["values"]), str(p["dir"])
            points.append((name, values, sub))
    except (KeyError, TypeError, ValueError) as exc:
        raise ResultsError(
            f"{path}: expected keys and points [{{name, values, dir}}] "
            f"({type(exc).__name__}: {exc})"
        ) from None
    if not points:
        raise ResultsError(f"{path}: the sweep has no points")
    out = []
    for name, values, sub in points:
        study_dir = folder / sub
        if not (study_dir / "meta.json").exists():
            raise ResultsError(f"{study_dir}: sweep point {name!r} has no meta.json")
        out.append(SweepPoint(name, values, load_navigation(study_dir)))
    return Sweep(folder, keys, out, folder.name)


def discover(root: Path) -> tuple[list[Path], list[Path]]:
    """Study folders (with meta.json) and sweep folders (with sweep.json) under root, sorted."""
    studies: list[Path] = []
    sweeps: list[Path] = []

    def walk(d: Path) -> None:
        if (d / "sweep.json").is_file():
            sweeps.append(d)
        elif (d / "meta.json").is_file():
            studies.append(d)
        else:
            for sub in sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")):
                walk(sub)

    walk(Path(root))
    return studies, sweeps


@dataclass
class Loaded:
    """Everything one report covers."""

    navigation: list[NavStudy]
    filters: list[FilterStudy]
    sweeps: list[Sweep]


def _unique_labels(items) -> None:
    """Make labels unique by adding the folder name (then an index) where two collide."""
    seen: dict[str, int] = {}
    for it in items:
        seen[it.label] = seen.get(it.label, 0) + 1
    for it in items:
        if seen[it.label] > 1 and it.path.name != it.label:
            it.label = f"{it.label} ({it.path.name})"
    counts: dict[str, int] = {}
    for it in items:
        counts[it.label] = counts.get(it.label, 0) + 1
        if counts[it.label] > 1:
            it.label = f"{it.label} #{counts[it.label]}"


def load(dirs: list[Path]) -> Loaded:
    """Load the given folders (studies, sweeps, or folders holding them); default `results/`."""
    study_dirs: list[Path] = []
    sweep_dirs: list[Path] = []
    if not dirs:
        if RESULTS_ROOT.is_dir():
            study_dirs, sweep_dirs = discover(RESULTS_ROOT)
        if not study_dirs and not sweep_dirs:
            raise ResultsError(
                f"{RESULTS_ROOT}: no stored studies (run `smfbench run CONFIG` or "
                "`smfbench filter CONFIG` first, or name study folders)"
            )
    for d in dirs:
        d = Path(d)
        if not d.is_dir():
            raise ResultsError(f"{d}: no such folder")
        found = discover(d)
        if not found[0] and not found[1]:
            raise ResultsError(f"{d}: no study found (no meta.json or sweep.json)")
        study_dirs += found[0]
        sweep_dirs += found[1]
    loaded = Loaded([], [], [])
    for d in dict.fromkeys(study_dirs):  # keep the order, drop repeats
        meta = _read_meta(d)
        kind = meta.get("study")
        if kind == "navigation":
            loaded.navigation.append(load_navigation(d, meta))
        elif kind == "filter":
            loaded.filters.append(load_filter(d, meta))
        else:
            raise ResultsError(
                f"{d / 'meta.json'}: unknown study kind {kind!r} (navigation or filter)"
            )
    loaded.sweeps = [load_sweep(d) for d in dict.fromkeys(sweep_dirs)]
    if not dirs:  # discovered: order scenarios from the Gaussian to the heaviest tails
        loaded.navigation.sort(key=lambda s: (s.kl if s.kl is not None else math.inf, s.label))
    _unique_labels(loaded.navigation)
    _unique_labels(loaded.filters)
    _unique_labels(loaded.sweeps)
    return loaded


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


def _nan_to_none(v):
    if v is None:
        return None
    try:
        return None if (isinstance(v, float | np.floating) and math.isnan(v)) else v
    except TypeError:
        return v


def _pct(v, digits: int = 1) -> str:
    v = _nan_to_none(v)
    return "-" if v is None else f"{100 * v:.{digits}f}%"


def _fmt_p(p: float) -> str:
    return f"{p:.4f}" if p >= 1e-3 else f"{p:.1e}"


def _fmt_r(r: float | None) -> str:
    return NA_PEARSON if r is None else f"{r:+.3f}"


def _mean_ci(values) -> tuple[float, float, float, int]:
    """(mean, lo, hi, n) of the non-NaN values; NaNs if there are none."""
    v = pd.to_numeric(pd.Series(values), errors="coerce").to_numpy(dtype=float)
    n = int(np.count_nonzero(~np.isnan(v)))
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    m, lo, hi = mean_ci(v)
    return m, lo, hi, n


def _fmt_ci(m: float, lo: float, hi: float, digits: int = 4) -> str:
    if m != m:
        return "-"
    return f"{m:.{digits}f} ± {(hi - lo) / 2:.{digits}f}"


def _rates(study: NavStudy) -> dict[str, tuple[int, int, float, float]]:
    """Per controller: (successes, n, Wilson lo, Wilson hi)."""
    out = {}
    for name in study.controllers:
        grp = study.trials[study.trials["controller"] == name]
        k, n = int(grp["success"].sum()), len(grp)
        out[name] = (k, n, *wilson_interval(k, n))
    return out


def _all_controllers(studies: list[NavStudy]) -> list[str]:
    names: list[str] = []
    for s in studies:
        names += [c for c in s.controllers if c not in names]
    return names


def success_section(studies: list[NavStudy]) -> Section:
    """Controllers x scenarios: success rate with its Wilson 95% interval."""
    ctrls = _all_controllers(studies)
    rates = {s.label: _rates(s) for s in studies}
    rows, data = [], []
    for c in ctrls:
        row = [c]
        for s in studies:
            if c in rates[s.label]:
                k, n, lo, hi = rates[s.label][c]
                row.append(success_cell(k, n, lo, hi))
                data.append(
                    {
                        "scenario": s.label,
                        "controller": c,
                        "n": n,
                        "successes": k,
                        "success_rate": k / n if n else math.nan,
                        "ci_lo": lo,
                        "ci_hi": hi,
                    }
                )
            else:
                row.append("-")
        rows.append(row)
    return Section(
        "success",
        "Success rate per controller and scenario (Wilson 95% interval)",
        ["controller", *(s.label for s in studies)],
        rows,
        pd.DataFrame(data),
    )


def outcome_section(studies: list[NavStudy]) -> Section:
    """Outcome counts per scenario and controller."""
    rows, data = [], []
    for s in studies:
        for c in s.controllers:
            grp = s.trials[s.trials["controller"] == c]
            counts = {k: int((grp["outcome"] == k).sum()) for k in OUTCOMES}
            rows.append([s.label, c, str(len(grp)), *(str(counts[k]) for k in OUTCOMES)])
            data.append({"scenario": s.label, "controller": c, "n": len(grp), **counts})
    return Section(
        "outcomes",
        "Trial outcomes per scenario and controller (counts)",
        ["scenario", "controller", "n", *OUTCOMES.values()],
        rows,
        pd.DataFrame(data),
        left=2,
    )


def paired_section(studies: list[NavStudy]) -> Section:
    """Exact McNemar test for every pair of controllers, trials paired by index."""
    rows, data = [], []
    for s in studies:
        by_trial = s.trials.pivot_table(
            index="trial", columns="controller", values="success", aggfunc="first"
        )
        for a, b in combinations(s.controllers, 2):
            both = by_trial[[a, b]].dropna()
            a_only, b_only, p = paired_mcnemar(
                both[a].astype(bool).to_numpy(), both[b].astype(bool).to_numpy()
            )
            if p < ALPHA:
                verdict = f"{a} better" if a_only > b_only else f"{b} better"
            else:
                verdict = "no significant difference"
            rows.append(
                [s.label, a, b, str(len(both)), str(a_only), str(b_only), _fmt_p(p), verdict]
            )
            data.append(
                {
                    "scenario": s.label,
                    "controller_a": a,
                    "controller_b": b,
                    "pairs": len(both),
                    "a_only": a_only,
                    "b_only": b_only,
                    "p_value": p,
                    "verdict": verdict,
                }
            )
    return Section(
        "paired",
        f"Paired comparisons per scenario: exact McNemar test on trials "
        f"paired by index (significance {ALPHA})",
        ["scenario", "A", "B", "pairs", "A only", "B only", "p", "verdict"],
        rows,
        pd.DataFrame(data),
        left=3,
    )


def rmse_section(studies: list[NavStudy]) -> Section:
    """Estimation RMSE per state, mean over trials with a 95% t-interval."""
    rows, data = [], []
    for s in studies:
        for c in s.controllers:
            grp = s.trials[s.trials["controller"] == c]
            row = [s.label, c]
            for col in STATE_LABELS:
                m, lo, hi, n = _mean_ci(grp[col]) if col in grp else (math.nan,) * 3 + (0,)
                row.append(_fmt_ci(m, lo, hi))
                data.append(
                    {
                        "scenario": s.label,
                        "controller": c,
                        "state": col[5:],
                        "mean": m,
                        "ci_lo": lo,
                        "ci_hi": hi,
                        "n": n,
                    }
                )
            rows.append(row)
    return Section(
        "rmse",
        "Estimation RMSE per state (mean over trials ± 95% t-interval)",
        ["scenario", "controller", *STATE_LABELS.values()],
        rows,
        pd.DataFrame(data),
        left=2,
    )


def path_section(studies: list[NavStudy]) -> Section:
    """Path quality: deviation from the reference, time to goal, inputs, clearance."""
    rows, data = [], []
    for s in studies:
        for c in s.controllers:
            grp = s.trials[s.trials["controller"] == c]
            row, rec = [s.label, c], {"scenario": s.label, "controller": c}
            for col, (_, scale, digits) in PATH_METRICS.items():
                if col not in grp:
                    v = math.nan
                else:
                    vals = grp.loc[grp["success"], col] if col == "time_to_goal_s" else grp[col]
                    v = pd.to_numeric(vals, errors="coerce").mean()
                rec[col] = _nan_to_none(float(v))
                row.append(_fmt(rec[col] * scale if rec[col] is not None else None, digits))
            rows.append(row)
            data.append(rec)
    return Section(
        "path",
        "Path quality per scenario and controller (means over trials; "
        "time to goal over successful trials)",
        ["scenario", "controller", *(h for h, _, _ in PATH_METRICS.values())],
        rows,
        pd.DataFrame(data),
        left=2,
    )


def kl_section(studies: list[NavStudy]) -> Section:
    """Each scenario's measurement-noise KL divergence from the equal-variance Gaussian."""
    rows, data = [], []
    for s in studies:
        noise = s.noise
        kind = str(noise.get("type", s.trials["noise"].iloc[0] if "noise" in s.trials else "?"))
        p = noise.get("outlier_prob") if kind == "mixed" else None
        kl_p = _nan_to_none(s.meta.get("kl_process"))
        rows.append([s.label, kind, "-" if p is None else f"{p:g}", _fmt(s.kl, 3), _fmt(kl_p, 3)])
        data.append(
            {
                "scenario": s.label,
                "noise": kind,
                "outlier_prob": p,
                "kl_measurement": s.kl,
                "kl_process": kl_p,
            }
        )
    return Section(
        "kl",
        "Noise KL divergence from the equal-variance Gaussian per scenario "
        "(nats, summed over the 4 components)",
        ["scenario", "measurement noise", "outlier prob", "KL measurement", "KL process"],
        rows,
        pd.DataFrame(data),
        left=2,
    )


def _setting_key(study: NavStudy) -> str:
    """Scene, noise and seed of a study: two studies sharing them give the same trials."""
    cfg = study.meta.get("config") or {}
    if not cfg.get("noise"):  # no stored config to compare: the study stands alone
        return f"study:{study.label}"
    return json.dumps(
        [
            cfg.get("scene"),
            cfg.get("noise"),
            cfg.get("seed"),
            cfg.get("model"),
            cfg.get("mpc"),
            study.kl,
        ],
        sort_keys=True,
    )


def _kl_correlation(studies: list[NavStudy], name: str, title: str, what: str) -> Section:
    """Pearson r of each controller's success rate with the KL over the given studies."""
    rows, data = [], []
    for c in _all_controllers(studies):
        pts, seen = [], set()
        for s in studies:  # a study repeating another's scene, noise and seed is one point
            key = _setting_key(s)
            if c in s.controllers and s.kl is not None and key not in seen:
                seen.add(key)
                pts.append((s.kl, _rates(s)[c]))
        kl = np.array([k for k, _ in pts], dtype=float)
        rate = np.array([r[0] / r[1] if r[1] else math.nan for _, r in pts], dtype=float)
        ok = ~np.isnan(rate)
        r = pearson_or_none(kl[ok], rate[ok])
        rows.append([c, _fmt_r(r), str(int(ok.sum()))])
        data.append({"controller": c, "pearson_r": r, what: int(ok.sum())})
    return Section(name, title, ["controller", "Pearson r", what], rows, pd.DataFrame(data))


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
    df["_f"] = df["filter"].map(lambda f: {"smf": 0, "ukf": 1}.get(f, 2))
    return df.sort_values(["_o", "noise", "_f", "filter"]).drop(columns=["_o", "_f"])


def _title_suffix(study: FilterStudy, many: bool) -> str:
    return f" [{study.label}]" if many else ""


def filter_sections(studies: list[FilterStudy]) -> list[Section]:
    """SMF vs UKF per noise: RMSE per state, error percentiles and counts, improvement."""
    many = len(studies) > 1
    rmse_rows, rmse_data, err_rows, err_data, imp_rows, imp_data = [], [], [], [], [], []
    for st in studies:
        df = _filter_rows(st)
        given = st.meta.get("noise_given", {})
        for _, r in df.iterrows():
            lead = ([st.label] if many else []) + [str(r["noise"]), str(r["filter"]).upper()]
            cells = []
            for col in STATE_LABELS:
                m = _nan_to_none(r[col])
                lo, hi = r.get(f"{col}_lo", math.nan), r.get(f"{col}_hi", math.nan)
                cells.append(
                    _fmt_ci(m if m is not None else math.nan, lo, hi)
                    if lo == lo and hi == hi
                    else _fmt(m)
                )
                rmse_data.append(
                    {
                        "study": st.label,
                        "noise": r["noise"],
                        "filter": r["filter"],
                        "state": col[5:],
                        "mean": m,
                        "ci_lo": _nan_to_none(lo),
                        "ci_hi": _nan_to_none(hi),
                        "n": int(r["n"]),
                    }
                )
            rmse_rows.append(lead + cells)
            rec = {"study": st.label, "noise": r["noise"], "filter": r["filter"]}
            cells = []
            for col, (_, scale, digits) in FILTER_ERRORS.items():
                v = _nan_to_none(r.get(col))
                rec[col] = v
                cells.append(_fmt(None if v is None else v * scale, digits))
            err_rows.append(lead + cells)
            err_data.append(rec)
        smf = df[df["filter"] == "smf"]
        for _, r in smf.iterrows():
            kl = _nan_to_none(given.get(r["noise"], {}).get("kl_measurement"))
            rec = {"study": st.label, "noise": r["noise"], "kl_measurement": kl}
            cells = []
            for col in IMPROVEMENT_METRICS:
                v = _nan_to_none(r.get(f"improvement_{col}_pct"))
                rec[f"improvement_{col}_pct"] = v
                cells.append("-" if v is None else f"{v:+.1f}%")
            imp_rows.append(([st.label] if many else []) + [str(r["noise"]), _fmt(kl, 3)] + cells)
            imp_data.append(rec)
    lead = (["study"] if many else []) + ["noise", "filter"]
    k = len(lead)
    return [
        Section(
            "filter_rmse",
            "Filter study: SMF vs UKF estimation RMSE per state "
            "(mean over trials ± 95% t-interval)",
            lead + list(STATE_LABELS.values()),
            rmse_rows,
            pd.DataFrame(rmse_data),
            left=k,
        ),
        Section(
            "filter_errors",
            "Filter study: position-error percentiles, containment of the "
            "true state, outliers rejected, resets and time per step (means over trials)",
            lead + [h for h, _, _ in FILTER_ERRORS.values()],
            err_rows,
            pd.DataFrame(err_data),
            left=k,
        ),
        Section(
            "filter_improvement",
            "Filter study: SMF improvement over UKF per noise "
            "(100 (UKF - SMF) / UKF; positive = SMF lower error)",
            lead[:-1] + ["KL measurement"] + list(IMPROVEMENT_METRICS.values()),
            imp_rows,
            pd.DataFrame(imp_data),
            left=k - 1,
        ),
    ]


def sweep_sections(sweep: Sweep) -> list[Section]:
    """Success rate against the swept value per controller, and its KL correlation."""
    studies = [p.study for p in sweep.points]
    ctrls = _all_controllers(studies)
    keys = sweep.keys
    short = [k.rsplit(".", 1)[-1] for k in keys]
    rows, data = [], []
    for p in sweep.points:
        rates = _rates(p.study)
        row = [p.name, *(_cell_value(p.values.get(k)) for k in keys), _fmt(p.study.kl, 3)]
        for c in ctrls:
            if c in rates:
                k_, n, lo, hi = rates[c]
                row.append(success_cell(k_, n, lo, hi))
                data.append(
                    {
                        "sweep": sweep.label,
                        "point": p.name,
                        **{k: p.values.get(k) for k in keys},
                        "kl_measurement": p.study.kl,
                        "controller": c,
                        "n": n,
                        "successes": k_,
                        "success_rate": k_ / n if n else math.nan,
                        "ci_lo": lo,
                        "ci_hi": hi,
                    }
                )
            else:
                row.append("-")
        rows.append(row)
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
    return [success, corr]


def _cell_value(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_cell_value(x) for x in v) + "]"
    return str(v)


def studies_section(loaded: Loaded) -> Section:
    """Where the numbers come from: one row per study folder."""
    rows, data = [], []
    items = (
        [("navigation", s.label, s.meta, s.path) for s in loaded.navigation]
        + [("filter", s.label, s.meta, s.path) for s in loaded.filters]
        + [
            ("sweep point", f"{sw.label}/{p.name}", p.study.meta, p.study.path)
            for sw in loaded.sweeps
            for p in sw.points
        ]
    )
    for kind, label, meta, path in items:
        cfg = meta.get("config", {})
        noise = (
            cfg.get("noise", {}).get("measurement", {}).get("type", "-")
            if kind != "filter"
            else ", ".join(cfg.get("noise_types") or [])
        )
        wall = _nan_to_none(meta.get("wall_time_s"))
        rows.append(
            [
                label,
                kind,
                path.name,
                noise,
                str(meta.get("config_hash", "-")),
                str(meta.get("trials", "-")),
                _fmt(wall, 1),
            ]
        )
        data.append(
            {
                "study": label,
                "kind": kind,
                "folder": path.name,
                "noise": noise,
                "trials": meta.get("trials"),
                "config_hash": meta.get("config_hash"),
                "git_commit": meta.get("git_commit"),
                "wall_time_s": wall,
                "versions": _versions_text([meta]),
            }
        )
    return Section(
        "studies",
        "Studies in this report",
        ["study", "kind", "folder", "noise", "config hash", "trials", "wall time [s]"],
        rows,
        pd.DataFrame(data),
        left=5,
    )


def _versions_text(metas: list[dict]) -> str:
    found: dict[str, set[str]] = {}
    for m in metas:
        for k, v in (m.get("versions") or {}).items():
            found.setdefault(str(k), set()).add(str(v))
    order = ["smfbench", "python", *(p for p in PACKAGES if p != "smfbench")]
    names = [n for n in order if n in found] + sorted(set(found) - set(order))
    return ", ".join(f"{n} {' / '.join(sorted(found[n]))}" for n in names) or "versions unknown"


def header_line(loaded: Loaded) -> str:
    """Versions and git commit(s) of the studies, on one line."""
    metas = (
        [s.meta for s in loaded.navigation]
        + [s.meta for s in loaded.filters]
        + [p.study.meta for sw in loaded.sweeps for p in sw.points]
    )
    commits = sorted({str(m.get("git_commit"))[:12] for m in metas if m.get("git_commit")})
    return f"{_versions_text(metas)}; git commit {', '.join(commits) or 'unknown'}"


def build(loaded: Loaded) -> list[tuple[str, list[Section]]]:
    """The report's sections, grouped under headings."""
    groups: list[tuple[str, list[Section]]] = [("Provenance", [studies_section(loaded)])]
    nav = loaded.navigation
    if nav:
        groups.append(
            (
                "Navigation studies",
                [
                    success_section(nav),
                    outcome_section(nav),
                    paired_section(nav),
                    rmse_section(nav),
                    kl_section(nav),
                    kl_correlation_section(nav),
                    path_section(nav),
                ],
            )
        )
    if loaded.filters:
        groups.append(("Filter study", filter_sections(loaded.filters)))
    for sw in loaded.sweeps:
        groups.append((f"Sweep {sw.label}", sweep_sections(sw)))
    return groups


# ---------------------------------------------------------------------------------------------
# rendering


def _rich_table(sec: Section) -> Table:
    table = Table()
    for i, c in enumerate(sec.columns):
        table.add_column(_header_text(c), justify="left" if sec.is_left(i) else "right")
    for row in sec.rows:
        table.add_row(*(Text(v) for v in row))
    return table


def _md_cell(v: str) -> str:
    return v.replace("|", "\\|").replace("\n", " ")


def to_markdown(header: str, groups: list[tuple[str, list[Section]]]) -> str:
    """GitHub markdown: a title, the provenance line, a heading and title per table."""
    out = ["# smfbench results", "", header, ""]
    for heading, sections in groups:
        out += [f"## {heading}", ""]
        for sec in sections:
            out += [f"### {sec.title}", ""]
            out.append("| " + " | ".join(_md_cell(c) for c in sec.columns) + " |")
            out.append(
                "|"
                + "|".join(":---" if sec.is_left(i) else "---:" for i in range(len(sec.columns)))
                + "|"
            )
            out += ["| " + " | ".join(_md_cell(v) for v in row) + " |" for row in sec.rows]
            if not sec.rows:
                out.append("| " + " | ".join("-" for _ in sec.columns) + " |")
            out.append("")
    return "\n".join(out)


def _tidy(groups: list[tuple[str, list[Section]]]) -> list[tuple[str, pd.DataFrame]]:
    return [(sec.name, sec.data) for _, secs in groups for sec in secs]


def _json_value(v):
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if v is pd.NA or v is None:
        return None
    return v


def to_json(header: str, groups) -> str:
    """A JSON object keyed by table name, each a list of records (NaN as null)."""
    obj = {
        name: [{k: _json_value(v) for k, v in rec.items()} for rec in df.to_dict(orient="records")]
        for name, df in _tidy(groups)
    }
    return json.dumps(obj, indent=2, allow_nan=False) + "\n"


def to_csv(header: str, groups) -> str:
    """One long table: a `table` column naming the table, then the union of the columns."""
    frames = [df.assign(table=name) for name, df in _tidy(groups) if len(df)]
    if not frames:
        return "table\n"
    long = pd.concat(frames, ignore_index=True, sort=False)
    long = long[["table", *(c for c in long.columns if c != "table")]]
    buf = io.StringIO()
    long.to_csv(buf, index=False, lineterminator="\n")
    return buf.getvalue()


def report(dirs: list[Path], fmt: str = "table", console: Console | None = None) -> str | None:
    """Print the tables of the given study folders (default: all under results/).

    `fmt` is table (rich), markdown, csv or json; the text of the last three is also returned.
    """
    if fmt not in FORMATS:
        raise ResultsError(f"--format: unknown format {fmt!r} (one of {', '.join(FORMATS)})")
    loaded = load(list(dirs or []))
    header = header_line(loaded)
    groups = build(loaded)
    if fmt == "table":
        console = console or Console()
        console.print(Text(header))
        for heading, sections in groups:
            console.rule(Text(heading))
            for sec in sections:  # the title on its own line: a narrow table would wrap it
                console.print(Text(sec.title, style="bold"), soft_wrap=True)
                console.print(_rich_table(sec))
        return None
    text = {"markdown": to_markdown, "csv": to_csv, "json": to_json}[fmt](header, groups)
    if console is None:
        sys.stdout.write(text)
    else:
        console.print(text, markup=False, highlight=False, emoji=False, soft_wrap=True, end="")
    return text
