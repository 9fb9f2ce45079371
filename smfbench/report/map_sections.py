"""Map tables: per cell success and collision rates, the paired difference, RMSE ratios."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import yaml

from smfbench.errors import ResultsError
from smfbench.report.data import MapCell, MapData
from smfbench.report.sections import ALPHA, Section, _fmt_p, success_cell
from smfbench.store.results import read_parquet
from smfbench.store.stats import holm, paired_mcnemar, wilson_interval

DEFAULT_PAIR = ("smf_mpc", "ukf_mpc")
STATES = ("px", "py", "theta", "v", "pos")


def value_label(v: object) -> str:
    """An axis value as a short string (`[0.1,0.1,0.05,0.1]`, `uniform`, `0.05`)."""
    text = yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()
    return text.replace(" ", "")


def _short(key: str) -> str:
    return key.split(".")[-1]


def _labels(m: MapData, c: MapCell) -> list[str]:
    return [value_label(c.x), value_label(c.y)]


def _controllers(m: MapData) -> list[str]:
    names: list[str] = []
    for c in m.cells:
        names += [n for n in c.study.controllers if n not in names]
    return names


def _rate_section(m: MapData, name: str, what: str, mask) -> Section:
    """A per-cell, per-controller rate (Wilson 95%) of trials where mask(trials) holds."""
    ctrls = _controllers(m)
    rows, data = [], []
    for c in m.cells:
        row = _labels(m, c)
        for ctrl in ctrls:
            grp = c.study.trials[c.study.trials["controller"] == ctrl]
            if grp.empty:
                row.append("-")
                continue
            k, n = int(mask(grp).sum()), len(grp)
            lo, hi = wilson_interval(k, n)
            row.append(success_cell(k, n, lo, hi))
            data.append(
                {
                    "x": c.x,
                    "y": c.y,
                    "cell": c.name,
                    "controller": ctrl,
                    "n": n,
                    "count": k,
                    "rate": k / n,
                    "ci_lo": lo,
                    "ci_hi": hi,
                }
            )
        rows.append(row)
    return Section(
        f"map_{name}",
        f"Map {m.label}: {what} per cell and controller (Wilson 95% interval)",
        [_short(m.x_key), _short(m.y_key), *ctrls],
        rows,
        pd.DataFrame(data),
        left=2,
    )


def paired_cells(m: MapData, pair: tuple[str, str]) -> pd.DataFrame:
    """Per cell: A-only, B-only, success-rate difference A - B, McNemar p and Holm-adjusted p."""
    a, b = pair
    rows = []
    for c in m.cells:
        t = c.study.trials
        if not {a, b} <= set(t["controller"]):
            raise ResultsError(
                f"{c.study.path}: --pair {a},{b}: the cell has controllers "
                f"{sorted(set(t['controller']))}"
            )
        wide = t.pivot_table(
            index="trial", columns="controller", values="success", aggfunc="first"
        )[[a, b]].dropna()
        sa, sb = wide[a].astype(bool).to_numpy(), wide[b].astype(bool).to_numpy()
        a_only, b_only, p = paired_mcnemar(sa, sb)
        n = len(wide)
        rows.append(
            {
                "x": c.x,
                "y": c.y,
                "cell": c.name,
                "ix": c.ix,
                "iy": c.iy,
                "controller_a": a,
                "controller_b": b,
                "pairs": n,
                "a_only": a_only,
                "b_only": b_only,
                "difference": (sa.mean() - sb.mean()) if n else math.nan,
                "p_value": p,
            }
        )
    df = pd.DataFrame(rows)
    df["p_holm"] = holm(df["p_value"].to_numpy()) if len(df) else []
    df["verdict"] = [
        (f"{a} better" if r.a_only > r.b_only else f"{b} better")
        if r.p_holm < ALPHA
        else "no significant difference"
        for r in df.itertuples()
    ]
    return df


def _paired_section(m: MapData, pair: tuple[str, str]) -> Section:
    df = paired_cells(m, pair)
    rows = [
        [
            value_label(r.x),
            value_label(r.y),
            str(r.pairs),
            str(r.a_only),
            str(r.b_only),
            f"{100 * r.difference:+.1f}",
            _fmt_p(r.p_value),
            _fmt_p(r.p_holm),
            r.verdict,
        ]
        for r in df.itertuples()
    ]
    a, b = pair
    return Section(
        "map_paired",
        f"Map {m.label}: success rate {a} - {b} per cell, exact McNemar test on trials paired "
        f"by index, Holm-adjusted over the {len(df)} cells (significance {ALPHA})",
        [
            _short(m.x_key),
            _short(m.y_key),
            "pairs",
            f"{a} only",
            f"{b} only",
            "diff [pp]",
            "p",
            "Holm p",
            "verdict",
        ],
        rows,
        df.drop(columns=["ix", "iy"]),
        left=2,
    )


def filter_ratios(m: MapData) -> pd.DataFrame:
    """Per (cell, noise): mean RMSE of SMF and UKF per state, their ratio, and a paired test.

    The test is the Wilcoxon signed-rank test on the per-trial position RMSE (trials paired by
    index: the same noise), Holm-adjusted over every (cell, noise).
    """
    rows = []
    for c in m.cells:
        s = c.study.summary
        trials = read_parquet(c.study.path / "filter_trials.parquet")
        for noise in sorted(s["noise"].unique()):
            smf = s[(s["filter"] == "smf") & (s["noise"] == noise)]
            ukf = s[(s["filter"] == "ukf") & (s["noise"] == noise)]
            if smf.empty or ukf.empty:
                continue
            row = {"x": c.x, "y": c.y, "cell": c.name, "ix": c.ix, "iy": c.iy, "noise": noise}
            for st in STATES:
                vs, vu = float(smf[f"rmse_{st}"].iloc[0]), float(ukf[f"rmse_{st}"].iloc[0])
                row[f"smf_rmse_{st}"], row[f"ukf_rmse_{st}"] = vs, vu
                row[f"ratio_{st}"] = vs / vu if vu > 0 else math.nan
            sel = trials[trials["noise"] == noise]
            wide = sel.pivot_table(index="trial", columns="filter", values="rmse_pos").dropna()
            d = (wide["smf"] - wide["ukf"]).to_numpy()
            row["pairs"] = len(d)
            row["p_value"] = _wilcoxon_p(d)
            rows.append(row)
    df = pd.DataFrame(rows)
    if len(df):
        df["p_holm"] = holm(df["p_value"].to_numpy())
    return df


def _filter_section(m: MapData) -> Section:
    df = filter_ratios(m)
    rows = []
    for r in df.itertuples():
        better = "SMF lower" if r.ratio_pos < 1 else "UKF lower"
        verdict = better if r.p_holm < ALPHA else "no significant difference"
        rows.append(
            [
                value_label(r.x),
                value_label(r.y),
                r.noise,
                f"{r.smf_rmse_pos:.4f}",
                f"{r.ukf_rmse_pos:.4f}",
                *(f"{getattr(r, f'ratio_{st}'):.3f}" for st in STATES),
                _fmt_p(r.p_holm),
                verdict,
            ]
        )
    return Section(
        "map_rmse_ratio",
        f"Map {m.label}: SMF/UKF estimation RMSE ratio per cell (< 1: SMF better); Wilcoxon "
        f"signed-rank test on per-trial position RMSE, Holm-adjusted (significance {ALPHA})",
        [
            _short(m.x_key),
            _short(m.y_key),
            "noise",
            "SMF pos [m]",
            "UKF pos [m]",
            *(f"ratio {st}" for st in STATES),
            "Holm p",
            "verdict",
        ],
        rows,
        df.drop(columns=["ix", "iy"]) if len(df) else df,
        left=3,
    )


def map_sections(m: MapData, pair: tuple[str, str] | None = None) -> list[Section]:
    """The tables of one map: rates and the paired difference, or the filter RMSE ratios."""
    if m.kind == "filter":
        return [_filter_section(m)]
    pair = pair or DEFAULT_PAIR
    return [
        _rate_section(m, "success", "success rate", lambda g: g["success"].astype(bool)),
        _rate_section(m, "collision", "collision rate", lambda g: g["outcome"] == "collision"),
        _paired_section(m, pair),
    ]


def _wilcoxon_p(d: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p-value of the paired differences d; 1 if all are zero
    (scipy.stats imported here, only for a filter map's report)."""
    if not np.any(d != 0):
        return 1.0
    from scipy import stats

    return float(stats.wilcoxon(d).pvalue)
