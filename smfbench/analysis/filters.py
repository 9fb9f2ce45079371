"""A filter study's summary (filter_summary.parquet) side by side: the rows of chosen filters
per noise, the (state, noise) pairs where the SMF's centre beats the UKF's mean, and where the
SMF's set held the true state."""

from __future__ import annotations

import pandas as pd

STATES = ("rmse_px", "rmse_py", "rmse_theta", "rmse_v")  # the four states (not rmse_pos)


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
