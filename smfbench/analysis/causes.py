"""The causes of failed trials (causes.parquet, `smfbench causes`, docs/causes.md) as frames."""

from __future__ import annotations

import pandas as pd


def by_count(values: pd.Series) -> list[tuple[object, int]]:
    """(value, count) most frequent first, ties by value."""
    return sorted(
        ((v, int(k)) for v, k in values.value_counts().items()), key=lambda kv: (-kv[1], str(kv[0]))
    )


def failures(
    trials: pd.DataFrame, causes: pd.DataFrame | None, controllers: list[str]
) -> pd.DataFrame:
    """Per controller and failure outcome (most frequent first): the controller's trials, its
    failed trials, the trials of that outcome, and where causes are stored the leading cause
    among them with its count and the outcome's trials that have a cause."""
    rows = []
    for ctrl in controllers:
        mine = trials[trials["controller"] == ctrl]
        failed = mine[~mine["success"].astype(bool)]
        for outcome, k in by_count(failed["outcome"]):
            row = {"controller": ctrl, "n": len(mine), "failed": len(failed)}
            row.update(outcome=outcome, count=k, top_cause=None, top_count=0, with_cause=0)
            if causes is not None:
                c = causes[(causes["controller"] == ctrl) & (causes["outcome"] == outcome)]
                if len(c):
                    top, top_k = by_count(c["cause"])[0]
                    row.update(top_cause=str(top), top_count=top_k, with_cause=len(c))
            rows.append(row)
    return pd.DataFrame(rows)
