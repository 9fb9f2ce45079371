"""Where set membership pays off: every setting's paired tests of its SMF-type controllers
against one baseline, on collisions and on arrivals (exact McNemar on trials paired by index),
Holm-adjusted over all of them together. Frames in, a frame out."""

from __future__ import annotations

import pandas as pd

from smfbench.analysis.rates import ALPHA, paired, with_holm

# (what is tested, the trials' flag, whether more of it is better)
ASPECTS = (("fewer collisions", "collision", False), ("more arrivals", "success", True))
COLUMNS = ["label", "controller", "what", "a_only", "b_only", "p_value", "smf_better", "p_holm"]


def payoff_tests(
    settings: list[tuple[str, pd.DataFrame, list[str]]], baseline: str
) -> pd.DataFrame:
    """Per setting (label, trials, its SMF-type controllers), controller and aspect: the
    discordant trials of the controller (a_only) and the baseline (b_only), the exact p, whether
    the controller does better, and p Holm-adjusted over every row; settings without the
    baseline are left out."""
    rows = []
    for label, trials, controllers in settings:
        if baseline not in set(trials["controller"]):
            continue
        for c in controllers:
            for what, flag, good in ASPECTS:
                t = paired(trials, c, baseline, flag)
                better = (t.a_only > t.b_only) if good else (t.a_only < t.b_only)
                rows.append([label, c, what, t.a_only, t.b_only, t.p_value, better])
    return with_holm(pd.DataFrame(rows, columns=COLUMNS[:-1]))


def significant(tests: pd.DataFrame, better: bool) -> pd.DataFrame:
    """The tests where the SMF-type controller is significantly better (or, with `better`
    False, significantly worse) than the baseline, after Holm."""
    return tests[(tests["smf_better"] == better) & (tests["p_holm"] < ALPHA)]
