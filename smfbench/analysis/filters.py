"""A filter study's summary (filter_summary.parquet) side by side: its rows in order, the RMSE
per state with its interval, each SMF-type filter's improvement, the rows of chosen filters per
noise, the (state, noise) pairs where the SMF's centre beats the UKF's mean, and where the SMF's
set held the true state."""

from __future__ import annotations

import math

import pandas as pd

from smfbench.analysis.summaries import nan_to_none

STATES = ("rmse_px", "rmse_py", "rmse_theta", "rmse_v")  # the four states (not rmse_pos)
CI_SUFFIXES = {"mean": "", "ci_lo": "_lo", "ci_hi": "_hi"}  # a summary's mean and t-interval


def in_order(summary: pd.DataFrame, noises: list[str], filters: tuple[str, ...]) -> pd.DataFrame:
    """The summary's rows by noise in the given order, then by filter in the given order (the
    others after each, by name)."""
    order = {n: i for i, n in enumerate(noises)}
    df = summary.copy()
    df["_o"] = df["noise"].map(lambda n: order.get(n, len(order)))
    df["_f"] = df["filter"].map(lambda f: filters.index(f) if f in filters else len(filters))
    return df.sort_values(["_o", "noise", "_f", "filter"]).drop(columns=["_o", "_f"])


def state_rmse(summary: pd.DataFrame, states) -> pd.DataFrame:
    """Long: per summary row (study, noise, filter) and state, the RMSE's mean, ci_lo and ci_hi
    (None where missing) and n."""
    return pd.DataFrame(
        [
            {"study": r.study, "noise": r.noise, "filter": r.filter, "state": c[5:]}
            | {k: nan_to_none(getattr(r, f"{c}{x}", math.nan)) for k, x in CI_SUFFIXES.items()}
            | {"n": int(r.n)}
            for r in summary.itertuples()
            for c in states
        ]
    )


def improvements(
    summary: pd.DataFrame, columns: list[str], given: dict, smf: str, study: str
) -> list[dict]:
    """Per SMF-type filter (the rows with an improvement; without the column, filter `smf`)
    and noise: the noise's measurement KL (`given`: the study's noise_given) and the
    improvement `columns` over the study's first UKF entry; its filter where not `smf`."""
    imp = "improvement_rmse_pos_pct"
    with_imp = summary[summary[imp].notna()] if imp in summary else None
    out = []
    for _, r in (summary[summary["filter"] == smf] if with_imp is None else with_imp).iterrows():
        kl = nan_to_none(given.get(r["noise"], {}).get("kl_measurement"))
        out.append({"study": study, "noise": r["noise"], "kl_measurement": kl})
        if r["filter"] != smf:
            out[-1]["filter"] = r["filter"]
        out[-1].update({c: nan_to_none(r.get(c)) for c in columns})
    return out


def filter_rows(summary: pd.DataFrame, filters: tuple[str, ...], noises: list[str]) -> list[tuple]:
    """(noise, one summary row per filter as a dict) for every noise with all the filters, in
    the given noise order."""
    out = []
    for noise in noises:
        rows = [summary[(summary["filter"] == f) & (summary["noise"] == noise)] for f in filters]
        if all(len(r) for r in rows):
            out.append((noise, *(r.iloc[0].to_dict() for r in rows)))
    return out


def centre_wins(rows: list[tuple[str, dict, dict]]) -> tuple[int, int]:
    """(pairs where the SMF's centre has the lower RMSE than the UKF's mean, (state, noise)
    pairs) over filter_rows of (SMF, UKF)."""
    wins = sum(float(s[c]) < float(u[c]) for _, s, u in rows for c in STATES)
    return wins, len(rows) * len(STATES)


def contained(rows: list[tuple[str, dict, dict]]) -> list[tuple[str, float]]:
    """(noise, share of steps with the true state in the SMF's set) over filter_rows of (SMF,
    UKF), for the noises where it was measured."""
    return [
        (noise, float(s["containment_rate"]))
        for noise, s, _ in rows
        if s.get("containment_rate") == s.get("containment_rate")
    ]


def held_or_missed(got: list[tuple[str, float]]) -> tuple[list[str], list[str]]:
    """Of contained's (noise, share): the noises where the set held the truth at every step,
    and those where it did not."""
    return [noise for noise, r in got if r == 1.0], [noise for noise, r in got if r < 1.0]
