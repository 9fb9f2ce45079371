"""Frontiers (DESIGN.md 11) as frames: per setting, controller and margin scale the collision and
arrival rates on all, tuning (even-indexed) and held-out (odd-indexed) trials; the scale chosen
on the tuning trials at a budget and its held-out rates; the verdict of the best against the
runner-up on the held-out trials (exact McNemar, Holm over the settings).

Input: the trials of every cell of one frontier in one frame, with columns setting, ix (the
setting's index), scale, controller, trial, outcome and success.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from smfbench.analysis.certify import cp_upper, trials_needed
from smfbench.analysis.rates import ALPHA, paired, rate, with_holm
from smfbench.analysis.verdict import VERDICT_COLUMNS
from smfbench.store.stats import holm

# a frontier's verdict per budget and setting (analysis.verdict's columns, then the verdict)
FRONTIER_VERDICT_COLUMNS = ("budget", "setting", *VERDICT_COLUMNS, "verdict")


def split_of(trials: pd.Series) -> np.ndarray:
    """`tuning` for even trial indices, `held_out` for odd ones."""
    return np.where(trials.to_numpy() % 2 == 0, "tuning", "held_out")


def frontier_points(trials: pd.DataFrame, order: list[str]) -> pd.DataFrame:
    """One row per (setting, controller, scale, part): n, collisions, arrivals, their rates
    with Wilson intervals; part is `all`, `tuning` or `held_out` (`order`: the controllers)."""
    rows = []
    for (ix, scale), t in trials.groupby(["ix", "scale"], sort=False):
        t = t.assign(part=split_of(t["trial"]))
        for ctrl in (c for c in order if c in set(t["controller"])):
            g = t[t["controller"] == ctrl]
            for part, sub in (
                ("all", g),
                *((p, g[g["part"] == p]) for p in ("tuning", "held_out")),
            ):
                col = rate(sub["outcome"] == "collision")
                arr = rate(sub["success"].astype(bool))
                rows.append(
                    {
                        "setting": t["setting"].iloc[0],
                        "ix": ix,
                        "controller": ctrl,
                        "scale": float(scale),
                        "part": part,
                        "n": col.n,
                        "collisions": col.k,
                        "arrivals": arr.k,
                        "collision_rate": col.rate,
                        "collision_lo": col.lo,
                        "collision_hi": col.hi,
                        "collision_upper": cp_upper(col.k, col.n) if col.n else 1.0,
                        "arrival_rate": arr.rate,
                        "arrival_lo": arr.lo,
                        "arrival_hi": arr.hi,
                    }
                )
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    rank = {c: i for i, c in enumerate(dict.fromkeys(df["controller"]))}
    df = df.sort_values(
        ["ix", "controller", "scale"], key=lambda s: s.map(rank) if s.name == "controller" else s
    ).reset_index(drop=True)
    df["pareto"] = False
    every = df["part"] == "all"
    for _, g in df[every].groupby(["setting", "controller"], sort=False):
        for i, r in g.iterrows():
            dominated = (
                (g["collision_rate"] <= r.collision_rate)
                & (g["arrival_rate"] >= r.arrival_rate)
                & ((g["collision_rate"] < r.collision_rate) | (g["arrival_rate"] > r.arrival_rate))
            ).any()
            df.loc[i, "pareto"] = not dominated
    return df


def choose_scale(tuning: pd.DataFrame, budget: float) -> float | None:
    """The scale chosen on tuning rows of one controller (columns scale, collision_rate,
    arrival_rate): highest arrivals among the scales whose observed collision rate is at most
    the budget, ties to fewer collisions then the larger scale; None when there is none."""
    ok = tuning[tuning["collision_rate"] <= budget + 1e-12]
    if ok.empty:
        return None
    best = ok.sort_values(
        ["arrival_rate", "collision_rate", "scale"], ascending=[False, True, False], kind="stable"
    )
    return float(best.iloc[0]["scale"])


def held_out_arrivals(trials: pd.DataFrame, ix: int, ctrl: str, scale: float | None) -> pd.Series:
    """Per held-out trial index of setting ix, whether ctrl arrived at scale (all False when
    no scale was chosen)."""
    setting = trials[trials["ix"] == ix]
    first = setting[setting["scale"] == setting["scale"].iloc[0]]
    idx = sorted(int(i) for i in first["trial"].unique() if int(i) % 2 == 1)
    if scale is None or math.isnan(scale):  # no scale chosen: it arrives on no trial
        return pd.Series(False, index=idx)
    t = setting[setting["scale"] == scale]
    g = t[(t["controller"] == ctrl) & (t["trial"] % 2 == 1)].set_index("trial")["success"]
    return g.astype(bool).reindex(idx)


def _chosen_row(budget: float, setting: str, ix: int, ctrl: str, gc: pd.DataFrame) -> dict:
    """One controller at one budget: the scale chosen on its tuning rows of gc (the frontier
    points of one setting and controller) and the rates of that scale, held out."""
    tune = gc[gc["part"] == "tuning"]
    scale = choose_scale(tune, budget)
    row = {"budget": budget, "setting": setting, "ix": ix, "controller": ctrl, "scale": scale}
    if scale is None:
        held = gc[(gc["part"] == "held_out")].iloc[:1]
        n = int(held["n"].iloc[0]) if len(held) else 0
        row.update(n_held_out=n, arrivals=0, collisions=None)
        row.update(arrival_rate=0.0, arrival_lo=0.0, arrival_hi=0.0)
        row.update(collision_rate=math.nan, tuning_arrival_rate=math.nan)
        row.update(tuning_collision_rate=math.nan)
        row.update(held_out_upper=math.nan, certified=False, trials_needed=math.nan)
        return row
    h = gc[(gc["part"] == "held_out") & (gc["scale"] == scale)].iloc[0]
    tr = tune[tune["scale"] == scale].iloc[0]
    row.update(
        n_held_out=int(h.n),
        arrivals=int(h.arrivals),
        collisions=int(h.collisions),
        arrival_rate=float(h.arrival_rate),
        arrival_lo=float(h.arrival_lo),
        arrival_hi=float(h.arrival_hi),
        collision_rate=float(h.collision_rate),
        tuning_arrival_rate=float(tr.arrival_rate),
        tuning_collision_rate=float(tr.collision_rate),
        tuning_n=int(tr.n),
        tuning_collisions=int(tr.collisions),
        held_out_upper=cp_upper(int(h.collisions), int(h.n)) if int(h.n) else 1.0,
    )
    row["certified"] = bool(row["held_out_upper"] <= budget)
    row["trials_needed"] = trials_needed(int(h.collisions), budget) if budget > 0 else math.nan
    return row


def chosen_rows(points: pd.DataFrame, budgets: list[float]) -> pd.DataFrame:
    """The scale chosen on the tuning trials for every budget, setting and controller of the
    points, with its tuning and held-out rates."""
    return pd.DataFrame(
        [
            _chosen_row(budget, setting, ix, ctrl, gc)
            for budget in budgets
            for (setting, ix), g in points.groupby(["setting", "ix"], sort=False)
            for ctrl, gc in g.groupby("controller", sort=False)
        ]
    )


def at_budget(trials: pd.DataFrame, points: pd.DataFrame, budgets: list[float]) -> pd.DataFrame:
    """Per (budget, setting, controller): the scale chosen on tuning trials, its tuning and
    held-out rates (Wilson), and per (budget, setting) the verdict of the paired test."""
    df = chosen_rows(points, budgets)
    if df.empty:
        return df
    return df.merge(verdicts(trials, df), on=["budget", "setting"], how="left")


def verdict_rows(chosen: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """at_budget's verdict per (budget, setting) (FRONTIER_VERDICT_COLUMNS), and its rows with
    one (those whose setting has a best controller)."""
    v = chosen.drop_duplicates(["budget", "setting"])
    with_best = v[[isinstance(b, str) for b in v["best"]]]
    return v[list(FRONTIER_VERDICT_COLUMNS)].reset_index(drop=True), with_best


def ranked_held_out(chosen: pd.DataFrame) -> pd.DataFrame:
    """Rows of `at_budget` most held-out arrivals first; ties to fewer held-out collisions
    (none chosen last), then the config's order."""
    return chosen.sort_values(
        ["arrival_rate", "collision_rate"],
        ascending=[False, True],
        na_position="last",
        kind="stable",
    )


def paired_held_out(trials: pd.DataFrame, ix: int, a, b):
    """The exact McNemar test (analysis.rates.paired) of two chosen points of setting ix (rows
    with controller and scale) on the held-out arrivals both have."""
    x = held_out_arrivals(trials, ix, a.controller, a.scale).dropna()
    y = held_out_arrivals(trials, ix, b.controller, b.scale).dropna()
    both = pd.concat(
        [
            pd.DataFrame({"trial": x.index, "controller": "a", "success": x.to_numpy()}),
            pd.DataFrame({"trial": y.index, "controller": "b", "success": y.to_numpy()}),
        ]
    )
    return paired(both, "a", "b")


def side_leaders(
    kept: pd.DataFrame, trials: pd.DataFrame, budget: float, first: list[str], second: list[str]
) -> pd.DataFrame:
    """Per setting at `budget` of `kept` (chosen rows, e.g. with_guarantee's): the row with the
    most held-out arrivals (ranked_held_out) among `first` and among `second`, and their paired
    held-out test (Holm over the settings); a_* columns of first's, b_* of second's; side: where
    first's rate is (`above`, `below`, `tied`), significant: Holm p < ALPHA."""
    kept = kept[(kept["budget"] == budget) & kept["scale"].notna()]
    rows = []
    for (setting, ix), g in kept.groupby(["setting", "ix"], sort=False):
        tops = [ranked_held_out(g[g["controller"].isin(side)]) for side in (first, second)]
        if any(t.empty for t in tops):
            continue
        a, b = (t.iloc[0] for t in tops)
        test = paired_held_out(trials, ix, a, b)
        rows.append(
            {
                "setting": setting,
                "a": a.controller,
                "a_scale": float(a.scale),
                "a_rate": float(a.arrival_rate),
                "b": b.controller,
                "b_scale": float(b.scale),
                "b_rate": float(b.arrival_rate),
                "a_only": test.a_only,
                "b_only": test.b_only,
                "p_value": test.p_value,
            }
        )
    if not rows:
        return pd.DataFrame()
    df = with_holm(pd.DataFrame(rows))
    above = np.where(df["a_rate"] > df["b_rate"], "above", "below")
    side = np.where(df["a_rate"] == df["b_rate"], "tied", above)
    return df.assign(side=side, significant=df["p_holm"] < ALPHA)


def verdicts(trials: pd.DataFrame, chosen: pd.DataFrame) -> pd.DataFrame:
    """Per (budget, setting): the best and runner-up on held-out arrivals, the exact McNemar p
    of the two on the held-out trials, its Holm adjustment over the settings, the verdict."""
    rows = []
    for budget, gb in chosen.groupby("budget", sort=False):
        tests = []
        for (setting, ix), g in gb.groupby(["setting", "ix"], sort=False):
            ranked = ranked_held_out(g)
            if len(ranked) < 2:
                continue
            best, second = ranked.iloc[0], ranked.iloc[1]
            test = paired_held_out(trials, ix, best, second)
            tests.append((setting, best.controller, second.controller, test))
        adj = holm([t[-1].p_value for t in tests]) if tests else []
        for (setting, best, second, test), q in zip(tests, adj, strict=True):
            rows.append(
                {
                    "budget": budget,
                    "setting": setting,
                    "best": best,
                    "runner_up": second,
                    "best_only": test.a_only,
                    "runner_up_only": test.b_only,
                    "p_value": test.p_value,
                    "p_holm": float(q),
                    "verdict": best if q < ALPHA else "none significantly",
                }
            )
    return pd.DataFrame(rows, columns=list(FRONTIER_VERDICT_COLUMNS))


def with_guarantee(
    points: pd.DataFrame, budgets: list[float], set_based: set[str], unguarded: set[str]
) -> pd.DataFrame:
    """As `chosen_rows`, for the set-based controllers only and choosing only among the scales
    that keep the set's guarantee (at least 1 for the `unguarded` ones, any scale for others)."""
    kept = ~points["controller"].isin(unguarded) | (points["scale"] >= 1)
    return chosen_rows(points[points["controller"].isin(set_based) & kept], budgets)


def set_minus_covariance(
    chosen: pd.DataFrame, budget: float, set_based: set[str], covariance_based: set[str]
) -> pd.DataFrame:
    """Per setting: the best set-based and the best covariance-based held-out arrival rate at
    the budget and their difference (NaN where a family is absent)."""
    rows = []
    for (setting, ix), g in chosen[chosen["budget"] == budget].groupby(["setting", "ix"]):
        best = {}
        for name, family in (("set", set_based), ("covariance", covariance_based)):
            sub = g[g["controller"].isin(family)]
            best[name] = float(sub["arrival_rate"].max()) if len(sub) else math.nan
        rows.append(
            {
                "setting": setting,
                "ix": ix,
                "iy": 0,
                "best_set_based": best["set"],
                "best_covariance_based": best["covariance"],
                "difference": best["set"] - best["covariance"],
            }
        )
    return pd.DataFrame(rows)


def scale_text(scale: float, rests_on_margin: bool) -> str:
    """A margin scale as the report prints it: `0.5†` where a scale below 1 gives up the set's
    guarantee (rests_on_margin: ControllerFacts.rests_on_margin of the controller)."""
    return f"{scale:g}" + ("†" if scale < 1 and rests_on_margin else "")


@dataclass(frozen=True)
class Choice:
    """One controller at the scale chosen for a budget (None: no scale observed at most the
    budget; gives_up: a scale below 1 that gives up the set's guarantee), its held-out arrivals
    with their Wilson interval, its held-out collisions (None without a scale) and whether
    their exact upper bound is within the budget."""

    controller: str
    scale: float | None
    gives_up: bool
    arrivals: int
    n: int
    lo: float
    hi: float
    collisions: int | None = None
    certified: bool = False

    @property
    def rate(self) -> float:
        return self.arrivals / self.n if self.n else math.nan


@dataclass(frozen=True)
class BudgetVerdict:
    """One setting at one budget: the best and the runner-up on held-out arrivals, their paired
    test, the best set-based minus the best covariance-based held-out arrival rate, and the best
    set-based controller keeping the set's guarantee (None without set-based controllers)."""

    setting: str
    best: Choice
    runner_up: Choice
    best_only: int
    runner_up_only: int
    p_holm: float
    significant: bool
    set_minus_covariance: float
    kept: Choice | None

    @property
    def tie(self) -> bool:
        return self.best.arrivals == self.runner_up.arrivals


def has_scale(row) -> bool:
    """Whether a row of `at_budget` (or `with_guarantee`) chose a scale (else no scale was
    observed at most the budget)."""
    return not (row.scale is None or (isinstance(row.scale, float) and math.isnan(row.scale)))


def choice_of(row, unguarded: set[str]) -> Choice:
    """The Choice of one row of `at_budget` (or `with_guarantee`)."""
    missing = not has_scale(row)
    scale = None if missing else float(row.scale)
    gives_up = scale is not None and scale < 1 and row.controller in unguarded
    n, lo, hi = int(row.n_held_out), float(row.arrival_lo), float(row.arrival_hi)
    k = None if missing else int(row.collisions)
    ok = bool(row.certified) if not missing else False
    return Choice(str(row.controller), scale, gives_up, int(row.arrivals), n, lo, hi, k, ok)


def budget_verdicts(
    chosen: pd.DataFrame,
    kept: pd.DataFrame,
    difference: pd.Series,
    budget: float,
    unguarded: set[str],
) -> list[BudgetVerdict]:
    """Per setting with a verdict at `budget` (in the order of `chosen`, at_budget's rows):
    its best and runner-up, their test, the set-minus-covariance `difference` (by setting) and
    the best of `kept` (with_guarantee's rows)."""
    kept = kept[kept["budget"] == budget] if not kept.empty else kept
    out = []
    for (setting, _), g in chosen[chosen["budget"] == budget].groupby(
        ["setting", "ix"], sort=False
    ):
        r = g.iloc[0]
        if not isinstance(r.best, str):
            continue
        per = g.set_index("controller", drop=False)
        kept_here = kept[kept["setting"] == setting] if not kept.empty else kept
        out.append(
            BudgetVerdict(
                setting=setting,
                best=choice_of(per.loc[r.best], unguarded),
                runner_up=choice_of(per.loc[r.runner_up], unguarded),
                best_only=int(r.best_only),
                runner_up_only=int(r.runner_up_only),
                p_holm=float(r.p_holm),
                significant=r.verdict == r.best,
                set_minus_covariance=float(difference.get(setting, math.nan)),
                kept=choice_of(ranked_held_out(kept_here).iloc[0], unguarded)
                if len(kept_here)
                else None,
            )
        )
    return out


def unresolved(best: list[Choice], budget: float) -> tuple[int, Choice | None, float, int | None]:
    """Of the settings' best choices with a scale: how many the held-out trials leave
    unresolved at `budget`, the one with the widest exact upper bound among them and that
    bound, and the collision-free trials a bound at the budget needs (None at a zero budget)."""
    left = [b for b in best if b.collisions is not None and not b.certified]
    if not left:
        return 0, None, math.nan, None
    worst = max(left, key=lambda b: cp_upper(b.collisions, b.n))
    need = trials_needed(0, budget) if budget > 0 else None
    return len(left), worst, cp_upper(worst.collisions, worst.n), need
