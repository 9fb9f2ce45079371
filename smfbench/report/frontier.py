"""Frontiers (DESIGN.md 11): collision rate against arrival rate as each controller's margin
scale varies, and each controller's arrivals at a collision budget chosen fairly.

Trials split by index: even indices are *tuning* trials, odd ones *held out*. For a budget c a
controller's scale is chosen on the tuning trials (the highest arrival rate among the scales
whose collision rate is at most c; ties to the lower collision rate, then the larger scale) and
both of its rates are reported on the held-out trials, so that picking the best of several
tunings does not flatter anyone. A controller with no scale within the budget on the tuning
trials arrives within budget on no trial. Per setting and budget the controller with the highest
held-out arrival rate is compared with the runner-up on the same held-out trials (exact McNemar,
each at its chosen scale; Holm over the settings): the verdict names it only when that holds.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from smfbench.report.data import MapData
from smfbench.report.map_sections import value_label
from smfbench.report.sections import ALPHA, Section, _fmt_p, success_cell
from smfbench.store.stats import holm, paired_mcnemar, wilson_interval

SET_BASED = ("support",)  # margins from a set that holds the truth (SMF)
COVARIANCE_BASED = ("sigma",)  # margins from a covariance (k sigma)
VERDICT_COLUMNS = (
    "budget",
    "setting",
    "best",
    "runner_up",
    "best_only",
    "runner_up_only",
    "p_value",
    "p_holm",
    "verdict",
)


def budgets(m: MapData) -> list[float]:
    return [float(b) for b in m.spec["frontier"].get("budgets", [])]


def margins_of(m: MapData) -> dict[str, str]:
    """controller -> its margin kind (support, sigma, constant, none), from the cells' meta."""
    out: dict[str, str] = {}
    for c in m.cells:
        for entry in c.study.meta.get("controllers") or []:
            if isinstance(entry, dict) and "name" in entry:
                out.setdefault(str(entry["name"]), str(entry.get("margin", "")))
    return out


def split_of(trials: pd.Series) -> np.ndarray:
    """`tuning` for even trial indices, `held_out` for odd ones."""
    return np.where(trials.to_numpy() % 2 == 0, "tuning", "held_out")


def frontier_points(m: MapData) -> pd.DataFrame:
    """One row per (setting, controller, scale, part): n, collisions, arrivals, their rates
    with Wilson intervals; part is `all`, `tuning` or `held_out`."""
    rows = []
    for c in m.cells:
        t = c.study.trials.assign(part=split_of(c.study.trials["trial"]))
        for ctrl in c.study.controllers:
            g = t[t["controller"] == ctrl]
            for part, sub in (
                ("all", g),
                *((p, g[g["part"] == p]) for p in ("tuning", "held_out")),
            ):
                n = len(sub)
                col = int((sub["outcome"] == "collision").sum())
                arr = int(sub["success"].astype(bool).sum())
                clo, chi = wilson_interval(col, n)
                alo, ahi = wilson_interval(arr, n)
                rows.append(
                    {
                        "setting": value_label(c.x),
                        "ix": c.ix,
                        "controller": ctrl,
                        "scale": float(c.y),
                        "part": part,
                        "n": n,
                        "collisions": col,
                        "arrivals": arr,
                        "collision_rate": col / n if n else math.nan,
                        "collision_lo": clo,
                        "collision_hi": chi,
                        "arrival_rate": arr / n if n else math.nan,
                        "arrival_lo": alo,
                        "arrival_hi": ahi,
                    }
                )
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    order = {c: i for i, c in enumerate(dict.fromkeys(df["controller"]))}
    df = df.sort_values(
        ["ix", "controller", "scale"], key=lambda s: s.map(order) if s.name == "controller" else s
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
    arrival_rate): highest arrivals within the budget, ties to fewer collisions then the larger
    scale; None when no scale is within the budget."""
    ok = tuning[tuning["collision_rate"] <= budget + 1e-12]
    if ok.empty:
        return None
    best = ok.sort_values(
        ["arrival_rate", "collision_rate", "scale"], ascending=[False, True, False], kind="stable"
    )
    return float(best.iloc[0]["scale"])


def _held_out_arrivals(m: MapData, setting_ix: int, ctrl: str, scale: float | None) -> pd.Series:
    """Per held-out trial index, whether ctrl arrived at scale (all False when no scale)."""
    cells = [c for c in m.cells if c.ix == setting_ix]
    trials = cells[0].study.trials
    idx = sorted(int(i) for i in trials["trial"].unique() if int(i) % 2 == 1)
    if scale is None or math.isnan(scale):  # no scale within the budget: never within it
        return pd.Series(False, index=idx)
    cell = next(c for c in cells if float(c.y) == scale)
    t = cell.study.trials
    g = t[(t["controller"] == ctrl) & (t["trial"] % 2 == 1)].set_index("trial")["success"]
    return g.astype(bool).reindex(idx)


def at_budget(m: MapData, points: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per (budget, setting, controller): the scale chosen on tuning trials, its tuning and
    held-out rates (Wilson), and per (budget, setting) the verdict of the paired test."""
    points = frontier_points(m) if points is None else points
    rows = []
    for budget in budgets(m):
        for (setting, ix), g in points.groupby(["setting", "ix"], sort=False):
            for ctrl, gc in g.groupby("controller", sort=False):
                tune = gc[gc["part"] == "tuning"]
                scale = choose_scale(tune, budget)
                row = {"budget": budget, "setting": setting, "ix": ix, "controller": ctrl}
                row["scale"] = scale
                if scale is None:
                    held = gc[(gc["part"] == "held_out")].iloc[:1]
                    n = int(held["n"].iloc[0]) if len(held) else 0
                    row.update(n_held_out=n, arrivals=0, collisions=None)
                    row.update(arrival_rate=0.0, arrival_lo=0.0, arrival_hi=0.0)
                    row.update(collision_rate=math.nan, tuning_arrival_rate=math.nan)
                    row.update(tuning_collision_rate=math.nan)
                else:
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
                    )
                rows.append(row)
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    return df.merge(verdicts(m, df), on=["budget", "setting"], how="left")


def verdicts(m: MapData, chosen: pd.DataFrame) -> pd.DataFrame:
    """Per (budget, setting): the best and runner-up on held-out arrivals, the exact McNemar p
    of the two on the held-out trials, its Holm adjustment over the settings, the verdict."""
    rows = []
    for budget, gb in chosen.groupby("budget", sort=False):
        tests = []
        for (setting, ix), g in gb.groupby(["setting", "ix"], sort=False):
            ranked = g.sort_values(["arrival_rate", "controller"], ascending=[False, True])
            if len(ranked) < 2:
                continue
            best, second = ranked.iloc[0], ranked.iloc[1]
            a = _held_out_arrivals(m, ix, best.controller, best.scale)
            b = _held_out_arrivals(m, ix, second.controller, second.scale)
            keep = a.notna() & b.notna()
            a_only, b_only, p = paired_mcnemar(
                a[keep].astype(bool).to_numpy(), b[keep].astype(bool).to_numpy()
            )
            tests.append((setting, best.controller, second.controller, a_only, b_only, p))
        adj = holm([t[-1] for t in tests]) if tests else []
        for (setting, best, second, a_only, b_only, p), q in zip(tests, adj, strict=True):
            rows.append(
                {
                    "budget": budget,
                    "setting": setting,
                    "best": best,
                    "runner_up": second,
                    "best_only": a_only,
                    "runner_up_only": b_only,
                    "p_value": p,
                    "p_holm": float(q),
                    "verdict": best if q < ALPHA else "none significantly",
                }
            )
    return pd.DataFrame(rows, columns=list(VERDICT_COLUMNS))


def set_minus_covariance(m: MapData, chosen: pd.DataFrame, budget: float) -> pd.DataFrame:
    """Per setting: the best set-based and the best covariance-based held-out arrival rate at
    the budget and their difference (NaN where a family is absent)."""
    kinds = margins_of(m)
    rows = []
    for (setting, ix), g in chosen[chosen["budget"] == budget].groupby(["setting", "ix"]):
        best = {}
        for name, family in (("set", SET_BASED), ("covariance", COVARIANCE_BASED)):
            sub = g[g["controller"].map(lambda c, f=family: kinds.get(c) in f)]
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


def _pct_cell(k: int, n: int, lo: float, hi: float) -> str:
    return success_cell(k, n, lo, hi)


def _guarantee_note(m: MapData) -> str:
    kinds = margins_of(m)
    set_based = sorted(c for c, k in kinds.items() if k in SET_BASED)
    if not set_based:
        return ""
    return (
        f"; † a scale below 1 gives up the set's guarantee ({', '.join(set_based)}: the margin "
        f"is then smaller than the set's support value)"
    )


def frontier_sections(m: MapData) -> list[Section]:
    """The frontier tables: every point, the arrivals at each budget, the verdicts."""
    points = frontier_points(m)
    chosen = at_budget(m, points)
    kinds = margins_of(m)
    allp = points[points["part"] == "all"]
    rows = []
    for r in allp.itertuples():
        mark = "†" if r.scale < 1 and kinds.get(r.controller) in SET_BASED else ""
        rows.append(
            [
                r.setting,
                r.controller,
                f"{r.scale:g}{mark}",
                _pct_cell(r.collisions, r.n, r.collision_lo, r.collision_hi),
                _pct_cell(r.arrivals, r.n, r.arrival_lo, r.arrival_hi),
                "yes" if r.pareto else "",
            ]
        )
    sections = [
        Section(
            "frontier_points",
            f"Frontier {m.label}: collision and arrival rate per setting, controller and margin "
            f"scale (all trials, Wilson 95%; Pareto: no other scale of the controller has fewer "
            f"collisions and more arrivals){_guarantee_note(m)}",
            [m.x_key.split(".")[-1], "controller", "scale", "collision", "arrival", "Pareto"],
            rows,
            allp.drop(columns=["ix", "part"]),
            left=2,
        )
    ]
    rows = []
    for r in chosen.itertuples():
        if r.scale is None or (isinstance(r.scale, float) and math.isnan(r.scale)):
            rows.append([f"{100 * r.budget:g}%", r.setting, r.controller, "none", "-", "-", "-"])
            continue
        rows.append(
            [
                f"{100 * r.budget:g}%",
                r.setting,
                r.controller,
                f"{r.scale:g}",
                f"{100 * r.tuning_collision_rate:.0f}% / {100 * r.tuning_arrival_rate:.0f}%",
                f"{100 * r.collision_rate:.0f}%",
                _pct_cell(r.arrivals, r.n_held_out, r.arrival_lo, r.arrival_hi),
            ]
        )
    sections.append(
        Section(
            "frontier_budget",
            f"Frontier {m.label}: arrivals at a collision budget (scale chosen on the even-indexed "
            f"tuning trials: most arrivals with collisions within the budget; rates of that scale "
            f"on the odd-indexed held-out trials, Wilson 95%; none: no scale within the budget)",
            [
                "budget",
                m.x_key.split(".")[-1],
                "controller",
                "scale",
                "tuning collision / arrival",
                "held-out collision",
                "held-out arrival",
            ],
            rows,
            chosen.drop(columns=["ix"]),
            left=3,
        )
    )
    v = chosen.drop_duplicates(["budget", "setting"])
    rows = [
        [
            f"{100 * r.budget:g}%",
            r.setting,
            str(r.best),
            str(r.runner_up),
            f"{r.best_only}:{r.runner_up_only}",
            _fmt_p(r.p_value),
            _fmt_p(r.p_holm),
            str(r.verdict),
        ]
        for r in v.itertuples()
        if isinstance(r.best, str)
    ]
    sections.append(
        Section(
            "frontier_verdict",
            f"Frontier {m.label}: verdict per setting and budget (best vs runner-up on held-out "
            f"arrivals, exact McNemar on the held-out trials paired by index, Holm over the "
            f"settings; significance {ALPHA})",
            [
                "budget",
                m.x_key.split(".")[-1],
                "best",
                "runner-up",
                "discordant",
                "p",
                "Holm p",
                "verdict",
            ],
            rows,
            v[list(VERDICT_COLUMNS)].reset_index(drop=True),
            left=2,
        )
    )
    return sections


def budget_summary(m: MapData, budget: float, chosen: pd.DataFrame | None = None) -> list[str]:
    """Per setting: `setting: best <rate> (verdict)` at one budget, e.g.
    `uniform: smf_zono_mpc 88% held out, better than ukf_mpc (Holm p = 0.003)`."""
    chosen = at_budget(m) if chosen is None else chosen
    out = []
    for (setting, _), g in chosen[chosen["budget"] == budget].groupby(
        ["setting", "ix"], sort=False
    ):
        r = g.iloc[0]
        if not isinstance(r.best, str):
            continue
        rate = float(g.loc[g["controller"] == r.best, "arrival_rate"].iloc[0])
        p = _fmt_p(float(r.p_holm))
        if r.verdict == r.best:
            out.append(f"{setting}: {r.best} {100 * rate:.0f}%, above {r.runner_up} (Holm p = {p})")
        else:
            out.append(
                f"{setting}: {r.best} {100 * rate:.0f}%, not significantly above {r.runner_up} "
                f"(Holm p = {p})"
            )
    return out
