"""Rates with Wilson intervals and the paired exact McNemar test on trials paired by index,
Holm-adjusted over a family: DataFrame in, DataFrame (or numbers) out, one implementation each."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from itertools import combinations
from typing import NamedTuple

import numpy as np
import pandas as pd

from smfbench.store.stats import holm, paired_mcnemar, pearson_or_none, wilson_interval

ALPHA = 0.05  # significance level of every paired comparison

# what a trial is counted for: a column that holds booleans, or a rule on the trials
Flag = str | Callable[[pd.DataFrame], pd.Series]


def flag_of(trials: pd.DataFrame, flag: Flag) -> pd.Series:
    """The boolean per trial that `flag` names: `success`, `collision`, `reached`, ... (an
    outcome), another boolean column, or a rule on the trials."""
    if callable(flag):
        return flag(trials).astype(bool)
    if flag == "success":
        return trials["success"].astype(bool)
    if flag in trials.columns:
        return trials[flag].astype(bool)
    return trials["outcome"] == flag


class Rate(NamedTuple):
    """k of n, the rate and its Wilson 95% interval."""

    k: int
    n: int
    lo: float
    hi: float

    @property
    def rate(self) -> float:
        return self.k / self.n if self.n else math.nan


def count_rate(k: int, n: int) -> Rate:
    """k of n with its Wilson 95% interval."""
    k, n = int(k), int(n)
    return Rate(k, n, *wilson_interval(k, n))


def rate(mask: pd.Series | np.ndarray) -> Rate:
    """The rate of True in mask, with its Wilson 95% interval."""
    m = np.asarray(mask, dtype=bool)
    return count_rate(int(m.sum()), int(m.size))


def rates(trials: pd.DataFrame, flag: Flag = "success", by: tuple[str, ...] = ()) -> pd.DataFrame:
    """Per controller (and the `by` columns, in their first appearance): n, count, rate,
    Wilson ci_lo and ci_hi of the trials `flag` holds for."""
    keys = [*by, "controller"]
    t = trials.assign(_flag=flag_of(trials, flag))
    rows = []
    for key, g in t.groupby(keys, sort=False):
        r = rate(g["_flag"])
        rows.append({**dict(zip(keys, key, strict=True)), "n": r.n, "count": r.k})
        rows[-1].update(rate=r.rate, ci_lo=r.lo, ci_hi=r.hi)
    return pd.DataFrame(rows, columns=[*keys, "n", "count", "rate", "ci_lo", "ci_hi"])


class Paired(NamedTuple):
    """Two controllers on the trials both ran: pairs, A-only and B-only counts, exact p."""

    pairs: int
    a_only: int
    b_only: int
    p_value: float
    count_a: int
    count_b: int


def paired(trials: pd.DataFrame, a: str, b: str, flag: Flag = "success") -> Paired:
    """The exact McNemar test of controllers a and b on `flag`, trials paired by index (the
    trials both ran; the same scene and noise)."""
    t = trials[trials["controller"].isin([a, b])]
    wide = (
        t.assign(_flag=flag_of(t, flag))
        .pivot_table(index="trial", columns="controller", values="_flag", aggfunc="first")
        .reindex(columns=[a, b])
        .dropna()
    )
    fa, fb = wide[a].astype(bool).to_numpy(), wide[b].astype(bool).to_numpy()
    a_only, b_only, p = paired_mcnemar(fa, fb)
    return Paired(len(wide), a_only, b_only, p, int(fa.sum()), int(fb.sum()))


PAIR_COLUMNS = ["controller_a", "controller_b", "pairs", "a_only", "b_only", "p_value"]


def all_pairs(trials: pd.DataFrame, controllers: list[str]) -> pd.DataFrame:
    """The exact McNemar test of every pair of the controllers (in their order) on success,
    trials paired by index, and its p Holm-adjusted over the pairs (p_holm)."""
    rows = []
    for a, b in combinations(controllers, 2):
        t = paired(trials, a, b)
        rows.append([a, b, t.pairs, t.a_only, t.b_only, t.p_value])
    return with_holm(pd.DataFrame(rows, columns=PAIR_COLUMNS))


def rate_correlation(
    points: Iterable[tuple[str, float | None, int, int]],
) -> tuple[float | None, int]:
    """Pearson r of a rate with a measure over distinct settings, and the settings it used:
    points are (setting key, measure, k, n); a repeated key counts once, a missing or infinite
    measure and an empty rate are left out; r is None with fewer than 3 or a constant side."""
    xs, ys, seen = [], [], set()
    for key, x, k, n in points:
        if x is None or not math.isfinite(x) or key in seen:
            continue
        seen.add(key)
        xs.append(x)
        ys.append(k / n if n else math.nan)
    x, y = np.array(xs, dtype=float), np.array(ys, dtype=float)
    ok = ~np.isnan(y)
    return pearson_or_none(x[ok], y[ok]), int(ok.sum())


def with_holm(df: pd.DataFrame, p: str = "p_value", out: str = "p_holm") -> pd.DataFrame:
    """df with `out`: column `p` Holm-adjusted over all rows (one family)."""
    return df.assign(**{out: holm(df[p].to_numpy(dtype=float)) if len(df) else []})


def verdict(a: str, b: str, a_only: int, b_only: int, p_holm: float) -> str:
    """`a better`, `b better` (Holm p < ALPHA) or `no significant difference`."""
    if p_holm < ALPHA:
        return f"{a} better" if a_only > b_only else f"{b} better"
    return "no significant difference"


def with_verdicts(pairs: pd.DataFrame, over_all: bool = False) -> pd.DataFrame:
    """all_pairs rows (of any number of studies) with each pair's verdict on its p_holm; with
    `over_all`, p_holm is first Holm-adjusted over every row (one family)."""
    if not len(pairs):
        return pairs
    df = with_holm(pairs) if over_all else pairs
    said = df[["controller_a", "controller_b", "a_only", "b_only", "p_holm"]]
    return df.assign(verdict=[verdict(*r) for r in said.itertuples(index=False)])
