"""A tube controller against the controller it extends (issue 33, docs/tube.md), per map cell:
arrivals paired by trial (exact McNemar, Holm over the cells), collisions and exits, and the two
failure causes the tube is built to remove (`smfbench causes`: speed_underestimated,
no_edge_constraint). Pure: frames in, a frame out."""

from __future__ import annotations

import pandas as pd

from smfbench.analysis.rates import paired, with_holm
from smfbench.store.summary import UNSAFE_OUTCOMES

TUBE_CAUSES = ("speed_underestimated", "no_edge_constraint")


def _unsafe(trials: pd.DataFrame, ctrl: str) -> int:
    return int(trials.loc[trials["controller"] == ctrl, "outcome"].isin(UNSAFE_OUTCOMES).sum())


def _causes(causes: pd.DataFrame | None, ctrl: str, cause: str) -> int:
    if causes is None or not len(causes):
        return 0
    return int(((causes["controller"] == ctrl) & (causes["cause"] == cause)).sum())


def tube_rows(cells: list[dict], pairs: list[tuple[str, str]]) -> pd.DataFrame:
    """One row per (cell, tube controller, the controller it extends); `cells`: dicts with x, y,
    trials (the cell's trials) and causes (its causes table or None). Holm over the cells, per
    pair."""
    rows = []
    for tube, base in pairs:
        for c in cells:
            t = c["trials"]
            test = paired(t, tube, base)
            row = {"x": c["x"], "y": c["y"], "tube": tube, "base": base, "pairs": test.pairs}
            row.update(
                tube_reached=test.count_a,
                base_reached=test.count_b,
                tube_only=test.a_only,
                base_only=test.b_only,
                p_value=test.p_value,
                tube_unsafe=_unsafe(t, tube),
                base_unsafe=_unsafe(t, base),
            )
            for cause in TUBE_CAUSES:
                row[f"tube_{cause}"] = _causes(c["causes"], tube, cause)
                row[f"base_{cause}"] = _causes(c["causes"], base, cause)
            rows.append(row)
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    return pd.concat([with_holm(g) for _, g in df.groupby(["tube", "base"], sort=False)])
