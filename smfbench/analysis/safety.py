"""The predictive safety filter's figures (docs/safety.md), one cell's trials in, frames out:
per filtered controller and its unfiltered twin the safety (collisions from the true
trajectories, Wilson upper bound, those after a lapse of the certificate) and the liveness
(arrivals, timeouts, exits, overrides); each against its twin on the same trials; a controller
under one process model against itself under another. Which controller is filtered and which is
its twin comes from the controllers' facts (smfbench.store.facts), never from their names."""

from __future__ import annotations

import pandas as pd

from smfbench.analysis.rates import count_rate, paired, rate
from smfbench.store.facts import ControllerFacts

BOUNDED = ("uniform", "bias", "drift", "adversarial", "none")  # |noise| <= its bound, always


def is_bounded(config: dict) -> bool:
    """Whether a config's process and measurement noise stay within their bounds at every step
    (where the set-based certificate is a proof)."""
    noise = config.get("noise", {})
    kinds = [noise.get(k, {}).get("type", "uniform") for k in ("process", "measurement")]
    return all(k in BOUNDED for k in kinds)


def filtered_with_base(facts: dict[str, ControllerFacts], present) -> list[tuple[str, str | None]]:
    """(filtered controller, its unfiltered twin or None) for every filtered one in `present`."""
    present = list(present)
    return [
        (n, facts[n].base if facts[n].base in present else None)
        for n in present
        if n in facts and facts[n].filtered
    ]


def after_lapse(g: pd.DataFrame) -> pd.Series:
    """Per trial: whether its deciding step came after the filter's first uncertified input."""
    lapse = pd.to_numeric(g["safety_lapse_step"], errors="coerce")
    return lapse.notna() & (g["steps"] > lapse)


def safety_summary(trials: pd.DataFrame, pairs: list[tuple[str, str | None]]) -> pd.DataFrame:
    """Per filtered controller of `pairs` and its twin: n, collisions (Wilson upper bound),
    collisions after a lapse, arrivals, timeouts, exits, mean overrides, longest run of
    overrides, trials with a lapse (the last four None for the unfiltered twin)."""
    rows = []
    for name, base in pairs:
        for ctrl, filtered in ((name, True), (base, False)):
            g = trials[trials["controller"] == ctrl]
            if ctrl is None or g.empty:
                continue
            col = g["outcome"] == "collision"
            r = rate(col)
            rows.append(
                {
                    "controller": ctrl,
                    "filtered": filtered,
                    "n": r.n,
                    "collisions": r.k,
                    "collision_hi": r.hi,
                    "collisions_after_lapse": int((col & after_lapse(g)).sum())
                    if filtered
                    else None,
                    "reached": int((g["outcome"] == "reached").sum()),
                    "timeout": int((g["outcome"] == "timeout").sum()),
                    "out_of_bounds": int((g["outcome"] == "out_of_bounds").sum()),
                    "overrides_mean": float(g["safety_overrides"].mean()) if filtered else None,
                    "max_run": int(g["safety_max_run"].max()) if filtered else None,
                    "lapsed_trials": int(g["safety_lapse_step"].notna().sum())
                    if filtered
                    else None,
                }
            )
    return pd.DataFrame(rows)


def safety_totals(rows: pd.DataFrame) -> pd.DataFrame:
    """safety_summary rows of many cells summed per (bounded, controller): n, collisions, the
    Wilson upper bound of the sum, collisions before a lapse, arrivals, trials with a lapse."""
    out = []
    for (bounded, ctrl), g in rows.groupby(["bounded", "controller"], sort=False):
        filtered = bool(g["filtered"].iloc[0])
        r = count_rate(g["collisions"].sum(), g["n"].sum())
        out.append(
            {
                "bounded": bool(bounded),
                "controller": ctrl,
                "filtered": filtered,
                "cells": g["cell"].nunique(),
                "n": r.n,
                "collisions": r.k,
                "collision_hi": r.hi,
                "before_lapse": r.k - int(g["collisions_after_lapse"].sum()) if filtered else None,
                "reached": int(g["reached"].sum()),
                "lapsed_trials": int(g["lapsed_trials"].sum()) if filtered else None,
            }
        )
    return pd.DataFrame(out)


def against_base(trials: pd.DataFrame, pairs: list[tuple[str, str | None]]) -> pd.DataFrame:
    """Each filtered controller against its twin on the trials both ran: arrivals and
    collisions of each, the exact McNemar p of each (not yet Holm-adjusted), timeouts."""
    rows = []
    for name, base in pairs:
        if base is None:
            continue
        reach, coll = paired(trials, name, base, "reached"), paired(trials, name, base, "collision")
        to = paired(trials, name, base, "timeout")
        rows.append(
            {
                "filtered": name,
                "unfiltered": base,
                "pairs": reach.pairs,
                "reached_filtered": reach.count_a,
                "reached_unfiltered": reach.count_b,
                "p_reached": reach.p_value,
                "collisions_filtered": coll.count_a,
                "collisions_unfiltered": coll.count_b,
                "p_collisions": coll.p_value,
                "timeout_filtered": to.count_a,
                "timeout_unfiltered": to.count_b,
            }
        )
    return pd.DataFrame(rows)


def against_other_model(
    mine: pd.DataFrame, other: pd.DataFrame, controllers: list[str], filtered: set[str]
) -> pd.DataFrame:
    """Every controller of one cell under one process model (`mine`) against itself under
    another (`other`, the same scenes and measurement noise) on the trials both ran: arrivals
    (exact McNemar p), collisions and trials with a lapse of each."""
    rows = []
    for ctrl in controllers:
        gm = mine[mine["controller"] == ctrl].set_index("trial")
        ga = other[other["controller"] == ctrl].set_index("trial")
        common = gm.index.intersection(ga.index)
        if common.empty:
            continue
        gm, ga = gm.loc[common], ga.loc[common]
        both = pd.concat(
            [gm.assign(controller="motion"), ga.assign(controller="additive")]
        ).reset_index()
        test = paired(both, "motion", "additive", "reached")
        lapsed = ctrl in filtered
        rows.append(
            {
                "controller": ctrl,
                "pairs": test.pairs,
                "reached_motion": test.count_a,
                "reached_additive": test.count_b,
                "p_reached": test.p_value,
                "collisions_motion": int((gm["outcome"] == "collision").sum()),
                "collisions_additive": int((ga["outcome"] == "collision").sum()),
                "lapsed_motion": int(gm["safety_lapse_step"].notna().sum()) if lapsed else None,
                "lapsed_additive": int(ga["safety_lapse_step"].notna().sum()) if lapsed else None,
            }
        )
    return pd.DataFrame(rows)
