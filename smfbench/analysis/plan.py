"""What a certified frontier would cost: its Learn-then-Test chains simulated on Bernoulli
streams whose rates are drawn from what a stored (fixed-design) frontier observed."""

from __future__ import annotations

import numpy as np
import pandas as pd

from smfbench.analysis.certify import (
    ALPHA,
    BLOCK,
    CAP,
    CERTIFIED,
    caution_order,
    sequential,
    trials_needed,
)


def simulate_chains(
    points: pd.DataFrame,
    budget: float,
    alpha: float = ALPHA,
    block: int = BLOCK,
    cap: int = CAP,
    runs: int = 200,
    seed: int = 0,
) -> pd.DataFrame:
    """Per point of `points` (columns ix, controller, scale, collisions, n: one stored frontier
    point each): the mean test trials and the share of runs in which it is certified, when each
    (ix, controller) chain is tested in the order of its observed collisions (fewest first) and
    each point's rate is drawn per run from the Jeffreys posterior Beta(k + 1/2, n - k + 1/2)."""
    rng = np.random.default_rng(seed)
    spent: dict[tuple, float] = {}
    certified: dict[tuple, float] = {}
    for (ix, ctrl), g in points.groupby(["ix", "controller"], sort=False):
        order = caution_order(list(g["scale"]), list(g["collisions"]))
        by_scale = g.set_index("scale")
        for s in order:
            spent[(ix, ctrl, s)] = 0.0
            certified[(ix, ctrl, s)] = 0.0
        for _ in range(runs):
            for s in order:
                k, n = int(by_scale.loc[s, "collisions"]), int(by_scale.loc[s, "n"])
                rate = rng.beta(k + 0.5, n - k + 0.5)
                d = sequential(rng.random(cap) < rate, budget, alpha, block, cap)
                spent[(ix, ctrl, s)] += d.trials / runs
                if d.outcome != CERTIFIED:
                    break
                certified[(ix, ctrl, s)] += 1 / runs
    out = points[["ix", "controller", "scale"]].copy()
    keys = list(zip(out["ix"], out["controller"], out["scale"], strict=True))
    out["expected_trials"] = [spent[k] for k in keys]
    out["certified_share"] = [certified[k] for k in keys]
    return out


def cost_summary(
    plan: pd.DataFrame,
    budget: float,
    alpha: float = ALPHA,
    cap: int = CAP,
    order_trials: int = 50,
    seconds_per_episode: float = 0.1,
) -> dict:
    """Totals of a simulated plan against the fixed design of the same resolution (every point
    at the fewest trials that can certify the budget), in trials (episodes) and CPU hours."""
    n = len(plan)
    fixed = n * trials_needed(0, budget, alpha)
    seq = float(plan["expected_trials"].sum())
    return {
        "points": n,
        "sequential_trials": seq,
        "fixed_design_trials": fixed,
        "cap_design_trials": n * cap,
        "share_of_fixed": seq / fixed,
        "order_trials": n * order_trials,
        "sequential_cpu_h": seq * seconds_per_episode / 3600,
        "fixed_cpu_h": fixed * seconds_per_episode / 3600,
    }
