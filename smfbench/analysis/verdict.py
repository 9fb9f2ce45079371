"""Paired verdicts on held-out trials: best against runner-up, exact McNemar, Holm."""

from __future__ import annotations

import pandas as pd

from smfbench.store.stats import holm, paired_mcnemar

# every verdict of the best against the runner-up: who, their discordant trials, p and Holm p
VERDICT_COLUMNS = ("best", "runner_up", "best_only", "runner_up_only", "p_value", "p_holm")


def held_out_verdicts(trials: pd.DataFrame, alpha: float = 0.05) -> pd.DataFrame:
    """Per setting (`ix`) of held-out trials (columns ix, controller, trial, success, outcome;
    every controller on the same trial indices): the controller with the most arrivals (ties:
    fewer collisions, then the order of first appearance) against the runner-up, the exact
    McNemar p on arrivals paired by trial, its Holm adjustment over the settings."""
    tests = []
    for ix, g in trials.groupby("ix", sort=True):
        order = list(dict.fromkeys(g["controller"]))
        if len(order) < 2:
            continue
        stats = g.groupby("controller", sort=False).agg(
            arrivals=("success", "sum"), collisions=("outcome", lambda o: (o == "collision").sum())
        )
        ranked = sorted(
            order, key=lambda c: (-stats.loc[c, "arrivals"], stats.loc[c, "collisions"])
        )
        best, second = ranked[:2]
        wide = g.pivot(index="trial", columns="controller", values="success").dropna()
        a_only, b_only, p = paired_mcnemar(
            wide[best].astype(bool).to_numpy(), wide[second].astype(bool).to_numpy()
        )
        tests.append({"ix": int(ix), "best": best, "runner_up": second, "best_only": a_only})
        tests[-1].update(runner_up_only=b_only, p_value=p)
    out = pd.DataFrame(tests, columns=["ix", *VERDICT_COLUMNS[:-1]])
    out["p_holm"] = holm(out["p_value"].to_numpy()) if len(out) else []
    out["significant"] = out["p_holm"] < alpha
    return out
