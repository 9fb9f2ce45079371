"""A map's statistics per cell: the paired exact McNemar of two controllers' success, and the
SMF/UKF RMSE ratios with a Wilcoxon signed-rank test, each Holm-adjusted over the cells.
DataFrames in (one per cell, with the columns naming the cell), DataFrame out."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import pandas as pd

from smfbench.analysis.rates import ALPHA, paired, verdict, with_holm

STATES = ("px", "py", "theta", "v", "pos")


def paired_cells(cells: Iterable[tuple[dict, pd.DataFrame]], a: str, b: str) -> pd.DataFrame:
    """Per (cell keys, trials): A-only, B-only, success-rate difference A - B, exact McNemar p,
    Holm-adjusted p over the cells and the verdict."""
    rows = []
    for keys, trials in cells:
        test = paired(trials, a, b)
        n = test.pairs
        rows.append({**keys, "controller_a": a, "controller_b": b, "pairs": n})
        rows[-1].update(
            a_only=test.a_only,
            b_only=test.b_only,
            difference=test.count_a / n - test.count_b / n if n else math.nan,
            p_value=test.p_value,
        )
    df = with_holm(pd.DataFrame(rows))
    df["verdict"] = [verdict(a, b, r.a_only, r.b_only, r.p_holm) for r in df.itertuples()]
    return df


def filter_ratios(
    cells: Iterable[tuple[dict, pd.DataFrame, pd.DataFrame]], smf: str, ukf: str
) -> pd.DataFrame:
    """Per (cell keys, filter summary, filter trials) and noise: mean RMSE of the filters named
    smf and ukf per state, their ratio, and a paired test.

    The test is the Wilcoxon signed-rank test on the per-trial position RMSE (trials paired by
    index: the same noise), Holm-adjusted over every (cell, noise).
    """
    rows = []
    for keys, s, trials in cells:
        for noise in sorted(s["noise"].unique()):
            rs, ru = (s[(s["filter"] == f) & (s["noise"] == noise)] for f in (smf, ukf))
            if rs.empty or ru.empty:
                continue
            row = {**keys, "noise": noise}
            for st in STATES:
                vs, vu = float(rs[f"rmse_{st}"].iloc[0]), float(ru[f"rmse_{st}"].iloc[0])
                row[f"smf_rmse_{st}"], row[f"ukf_rmse_{st}"] = vs, vu
                row[f"ratio_{st}"] = vs / vu if vu > 0 else math.nan
            sel = trials[trials["noise"] == noise]
            wide = sel.pivot_table(index="trial", columns="filter", values="rmse_pos").dropna()
            d = (wide[smf] - wide[ukf]).to_numpy()
            row["pairs"] = len(d)
            row["p_value"] = wilcoxon_p(d)
            rows.append(row)
    df = pd.DataFrame(rows)
    return with_holm(df) if len(df) else df


def wilcoxon_p(d: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p-value of the paired differences d; 1 if all are zero
    (scipy.stats imported here, only for a filter map)."""
    if not np.any(d != 0):
        return 1.0
    from scipy import stats

    return float(stats.wilcoxon(d).pvalue)


def better_cells(df: pd.DataFrame, a: str, b: str) -> tuple[list[str], list[str]]:
    """The cells of paired_cells where a succeeds significantly more (its verdict), and b."""
    cells = df.groupby("verdict")["cell"].agg(list)
    return cells.get(f"{a} better", []), cells.get(f"{b} better", [])


def ratio_verdict(ratio: float, p_holm: float) -> str:
    """`SMF lower`, `UKF lower` (Holm p < ALPHA; a ratio of 1 counts as UKF lower) or `no
    significant difference`: a filter_ratios row's verdict on position RMSE."""
    if p_holm < ALPHA:
        return "SMF lower" if ratio < 1 else "UKF lower"
    return "no significant difference"


def lower_rmse_cells(df: pd.DataFrame) -> tuple[list[str], list[str]]:
    """The cells of filter_ratios where the SMF's position RMSE is significantly lower (Holm
    p < ALPHA), and those where the UKF's is."""
    sig = df["p_holm"] < ALPHA
    lower, higher = sig & (df["ratio_pos"] < 1), sig & (df["ratio_pos"] > 1)
    return df.loc[lower, "cell"].tolist(), df.loc[higher, "cell"].tolist()
