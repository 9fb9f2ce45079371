"""Per-controller summaries of a navigation study's trials: success rates with their Wilson
intervals and errored trials, outcome counts, means with t-intervals, and the causes of the
failed trials. DataFrame in, DataFrame out; one row per controller (and column) in the given
order."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from smfbench.analysis.causes import by_count
from smfbench.analysis.rates import Rate, count_rate
from smfbench.store.stats import mean_ci

RATE_COLUMNS = ["controller", "n", "successes", "success_rate", "ci_lo", "ci_hi", "errors"]


def nan_to_none(v):
    """None for a missing or NaN value, else the value."""
    return None if v is None or (isinstance(v, float | np.floating) and math.isnan(v)) else v


def controller_rate(trials: pd.DataFrame, name: str) -> Rate:
    """One controller's successes of its trials, with the Wilson 95% interval."""
    ran = trials["controller"] == name
    return count_rate(trials.loc[ran, "success"].sum(), ran.sum())


def errored(trials: pd.DataFrame) -> dict[str, int]:
    """Per controller with any: how many of its trials ended with outcome `error`."""
    counts = trials.loc[trials["outcome"] == "error", "controller"].value_counts()
    return {str(c): int(k) for c, k in counts.items()}


def controller_rates(trials: pd.DataFrame, controllers: list[str]) -> pd.DataFrame:
    """Per controller: n, successes, success rate (NaN without trials), Wilson ci_lo and
    ci_hi, and its errored trials."""
    errs = errored(trials)
    rows = []
    for c in controllers:
        k, n, lo, hi = controller_rate(trials, c)
        rows.append([c, n, k, k / n if n else math.nan, lo, hi, errs.get(c, 0)])
    return pd.DataFrame(rows, columns=RATE_COLUMNS)


def outcome_counts(trials: pd.DataFrame, controllers: list[str], outcomes) -> pd.DataFrame:
    """Per controller: its trials (n) and how many ended with each of `outcomes`."""
    rows = []
    for c in controllers:
        grp = trials[trials["controller"] == c]
        rows.append({"controller": c, "n": len(grp)})
        rows[-1].update({k: int((grp["outcome"] == k).sum()) for k in outcomes})
    return pd.DataFrame(rows, columns=["controller", "n", *outcomes])


def failure_tally(trials: pd.DataFrame, name: str) -> pd.Series:
    """A controller's trials per outcome other than `reached`, most frequent first."""
    outcome = trials.loc[trials["controller"] == name, "outcome"]
    return outcome.value_counts().drop("reached", errors="ignore")


def top_failure(trials: pd.DataFrame, name: str) -> tuple[int, str] | None:
    """(count, outcome) of a controller's most frequent outcome other than `reached` (ties: by
    outcome), None without a failed trial."""
    outcome = trials.loc[trials["controller"] == name, "outcome"]
    fails = by_count(outcome[outcome != "reached"])
    return (fails[0][1], str(fails[0][0])) if fails else None


def mean_with_ci(values) -> tuple[float, float, float, int]:
    """(mean, lo, hi, n) of the non-NaN values, with the 95% t-interval; NaNs if none."""
    v = pd.to_numeric(pd.Series(values), errors="coerce").to_numpy(dtype=float)
    n = int(np.count_nonzero(~np.isnan(v)))
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    m, lo, hi = mean_ci(v)
    return m, lo, hi, n


def column_means_ci(trials: pd.DataFrame, controllers: list[str], columns) -> pd.DataFrame:
    """Per controller and column (long): mean, ci_lo, ci_hi and n of the non-NaN values (a
    missing column: NaN, n 0)."""
    rows = []
    for c in controllers:
        grp = trials[trials["controller"] == c]
        for col in columns:
            m, lo, hi, n = mean_with_ci(grp[col]) if col in grp else (math.nan,) * 3 + (0,)
            rows.append([c, col, m, lo, hi, n])
    return pd.DataFrame(rows, columns=["controller", "column", "mean", "ci_lo", "ci_hi", "n"])


def column_means(
    trials: pd.DataFrame, controllers: list[str], columns, of_successes=()
) -> pd.DataFrame:
    """Per controller (wide): the mean of each column over its trials, over its successful
    trials for the columns in `of_successes`; None where it is missing."""
    rows = []
    for c in controllers:
        grp = trials[trials["controller"] == c]
        row: dict = {"controller": c}
        for col in columns:
            if col not in grp:
                row[col] = None
                continue
            vals = grp.loc[grp["success"], col] if col in of_successes else grp[col]
            v = float(pd.to_numeric(vals, errors="coerce").mean())
            row[col] = None if math.isnan(v) else v
        rows.append(row)
    return pd.DataFrame(rows, columns=["controller", *columns])


def cause_shares(causes: pd.DataFrame, every: list[str]) -> pd.DataFrame:
    """Per controller of a causes table (in its order) and cause of `every`: the failed trials,
    the count and share of the cause."""
    rows = []
    for ctrl in dict.fromkeys(causes["controller"]):
        grp = causes[causes["controller"] == ctrl]
        failed, vc = len(grp), grp["cause"].value_counts()
        for x in every:
            k = int(vc.get(x, 0))
            rows.append([ctrl, failed, x, k, k / failed])
    return pd.DataFrame(rows, columns=["controller", "failed", "cause", "count", "share"])


def labelled_cause_shares(
    labelled: list[tuple[list[str], pd.DataFrame | None]],
) -> tuple[list[str], list[tuple[list[str], pd.DataFrame]]]:
    """Of (label, causes table) pairs (a label: e.g. a map cell's x and y): every cause, sorted,
    and per label with a non-empty table its cause_shares over all of them."""
    parts = [(lab, c) for lab, c in labelled if c is not None and len(c)]
    causes = sorted({str(v) for _, c in parts for v in c["cause"]})
    return causes, [(lab, cause_shares(c, causes)) for lab, c in parts]
