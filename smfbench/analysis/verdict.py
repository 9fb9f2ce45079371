"""Paired verdicts on held-out trials: best against runner-up, exact McNemar, Holm."""

from __future__ import annotations

import pandas as pd

from smfbench.store.stats import holm, paired_mcnemar

# every verdict of the best against the runner-up: who, their discordant trials, p and Holm p
VERDICT_COLUMNS = ("best", "runner_up", "best_only", "runner_up_only", "p_value", "p_holm")


def _counts(g: pd.DataFrame) -> pd.DataFrame:
    """Arrivals and collisions per controller of held-out trials g, in order of appearance."""
    return g.groupby("controller", sort=False).agg(
        arrivals=("success", "sum"), collisions=("outcome", lambda o: (o == "collision").sum())
    )


def ranked(g: pd.DataFrame) -> list[str]:
    """The controllers of held-out trials g by arrivals, most first (ties: fewer collisions,
    then the order of first appearance)."""
    stats = _counts(g)
    order = list(dict.fromkeys(g["controller"]))
    return sorted(order, key=lambda c: (-stats.loc[c, "arrivals"], stats.loc[c, "collisions"]))


def held_out_verdicts(trials: pd.DataFrame, alpha: float = 0.05) -> pd.DataFrame:
    """Per setting (`ix`) of held-out trials (columns ix, controller, trial, success, outcome;
    every controller on the same trial indices): the controller with the most arrivals (ties:
    fewer collisions, then the order of first appearance) against the runner-up, the exact
    McNemar p on arrivals paired by trial, its Holm adjustment over the settings."""
    tests = []
    for ix, g in trials.groupby("ix", sort=True):
        order = ranked(g)
        if len(order) < 2:
            continue
        best, second = order[:2]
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


NEWCOMER_COLUMNS = [
    "ix",
    "new_best",
    "new_arrivals",
    "new_collisions",
    "old_best",
    "old_arrivals",
    "old_collisions",
    "trials",
    "new_only",
    "old_only",
    "p_value",
    "p_holm",
    "significant",
]


def newcomer_verdicts(old: pd.DataFrame, new: pd.DataFrame, alpha: float = 0.05) -> pd.DataFrame:
    """Per setting (`ix`) of two sets of held-out trials on the same trial indices (the
    controllers of a study, `old`, and those another study ran on its trials, `new`; columns as
    held_out_verdicts'): the best of `new` (ranked) against the best of `old`, their arrivals
    and collisions, the exact McNemar p on arrivals paired by trial and its Holm adjustment over
    the settings tested. A setting only `new` has a controller in: its best, no test."""
    rows = []
    for ix, g in new.groupby("ix", sort=True):
        stats = _counts(g)
        best = ranked(g)[0]
        row = {"ix": int(ix), "new_best": best, "trials": int((g["controller"] == best).sum())}
        row.update(new_arrivals=int(stats.loc[best, "arrivals"]))
        row.update(new_collisions=int(stats.loc[best, "collisions"]))
        h = old[old["ix"] == ix]
        if len(h):
            o_stats, o_best = _counts(h), ranked(h)[0]
            both = pd.concat([g[g["controller"] == best], h[h["controller"] == o_best]])
            wide = both.pivot(index="trial", columns="controller", values="success").dropna()
            n_only, o_only, p = paired_mcnemar(
                wide[best].astype(bool).to_numpy(), wide[o_best].astype(bool).to_numpy()
            )
            row.update(old_best=o_best, old_arrivals=int(o_stats.loc[o_best, "arrivals"]))
            row.update(old_collisions=int(o_stats.loc[o_best, "collisions"]), trials=len(wide))
            row.update(new_only=n_only, old_only=o_only, p_value=p)
        rows.append(row)
    out = pd.DataFrame(rows).reindex(columns=NEWCOMER_COLUMNS)
    tested = out["p_value"].notna()
    out["p_holm"] = float("nan")
    if tested.any():
        out.loc[tested, "p_holm"] = holm(out.loc[tested, "p_value"].to_numpy())
    out["significant"] = out["p_holm"] < alpha
    return out
