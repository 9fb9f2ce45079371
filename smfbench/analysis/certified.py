"""The frames of a stored certified frontier (`smfbench frontier --certify`, certify.json and its
held-out trials): every point in testing order with its bounds, each controller's choice with
its held-out rates, the paired verdict per setting. DataFrame (and the stored spec) in,
DataFrame out."""

from __future__ import annotations

import math
from typing import NamedTuple

import pandas as pd

from smfbench.analysis.certify import CERTIFIED, EXCEEDS, anytime_upper, cp_upper, trials_needed
from smfbench.analysis.verdict import held_out_verdicts, newcomer_verdicts
from smfbench.store.stats import wilson_interval

CHOICE_COLUMNS = [
    "ix",
    "setting",
    "controller",
    "scale",
    "reason",
    "reason_scale",
    "reason_trials",
    "reason_collisions",
    "test_trials",
    "test_collisions",
    "anytime_upper",
    "held_out_n",
    "held_out_collisions",
    "held_out_upper",
    "held_out_arrivals",
    "arrival_rate",
    "arrival_lo",
    "arrival_hi",
]


def _setting(spec: dict, ix: int) -> str:
    return str(spec["x"]["values"][ix])


def points_frame(spec: dict) -> pd.DataFrame:
    """One row per (setting, controller, scale) of certify.json (`spec`) in testing order:
    ordering collisions, the test trials used, collisions and arrivals on them, the decision,
    the bounds."""
    d = spec["design"]
    rows = []
    for p in spec["points"]:
        n, k, arr = int(p["trials"]), int(p["collisions"]), int(p["arrivals"])
        lo, hi = wilson_interval(arr, n) if n else (math.nan, math.nan)
        rows.append(
            {
                **p,
                "setting": _setting(spec, int(p["ix"])),
                "order_trials": d["order_trials"],
                "order_upper": cp_upper(int(p["order_collisions"]), d["order_trials"], d["alpha"]),
                "anytime_upper": anytime_upper(k, n, d["alpha"]) if n else math.nan,
                "arrival_rate": arr / n if n else math.nan,
                "arrival_lo": lo,
                "arrival_hi": hi,
            }
        )
    return pd.DataFrame(rows)


def choices_frame(
    spec: dict, points: pd.DataFrame, held_out: dict[int, pd.DataFrame]
) -> pd.DataFrame:
    """Per (setting, controller): the chosen scale (None: no scale certified, and why) and its
    collisions and arrivals on the setting's held-out trials (`held_out`: setting index ->
    trials; exact upper bound, Wilson)."""
    d = spec["design"]
    chosen = {(int(r["ix"]), str(r["controller"])): float(r["scale"]) for r in spec["chosen"]}
    rows = []
    for (ix, ctrl), g in points.groupby(["ix", "controller"], sort=False):
        g = g.sort_values("rank")
        row = {"ix": ix, "setting": _setting(spec, ix), "controller": ctrl}
        scale = chosen.get((ix, ctrl))
        row["scale"] = scale
        if scale is None:
            first = (
                g[g["decision"] != CERTIFIED].iloc[0]
                if (g["decision"] != CERTIFIED).any()
                else g.iloc[0]
            )
            row.update(reason=str(first["decision"]), reason_scale=float(first["scale"]))
            row.update(
                reason_trials=int(first["trials"]), reason_collisions=int(first["collisions"])
            )
            rows.append(row)
            continue
        point = g[g["scale"] == scale].iloc[0]
        t = held_out[ix]
        h = t[t["controller"] == ctrl]
        n, k, arr = len(h), int((h["outcome"] == "collision").sum()), int(h["success"].sum())
        lo, hi = wilson_interval(arr, n)
        row.update(
            reason=CERTIFIED,
            test_trials=int(point["trials"]),
            test_collisions=int(point["collisions"]),
            anytime_upper=float(point["anytime_upper"]),
            held_out_n=n,
            held_out_collisions=k,
            held_out_upper=cp_upper(k, n, d["alpha"]),
            held_out_arrivals=arr,
            arrival_rate=arr / n,
            arrival_lo=lo,
            arrival_hi=hi,
        )
        rows.append(row)
    return pd.DataFrame(rows).reindex(columns=CHOICE_COLUMNS)


def pooled(held_out: dict[int, pd.DataFrame]) -> pd.DataFrame:
    """Every setting's held-out trials (setting index -> trials) in one frame, the index in
    column ix, settings in order (empty without any)."""
    frames = [t.assign(ix=ix) for ix, t in sorted(held_out.items())]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def verdict_frame(held_out: dict[int, pd.DataFrame], alpha: float) -> pd.DataFrame:
    """The paired verdict per setting on its held-out trials (held_out_verdicts)."""
    trials = pooled(held_out)
    return held_out_verdicts(trials, alpha) if len(trials) else pd.DataFrame()


def best_certified(certified: pd.DataFrame) -> pd.Series | None:
    """The certified choice (a choices_frame row) with most held-out arrivals, fewest held-out
    collisions among equals (the first in order among ties); None without one."""
    if certified.empty:
        return None
    order = ["held_out_arrivals", "held_out_collisions"]
    return certified.sort_values(order, ascending=[False, True], kind="stable").iloc[0]


def not_resolved(k: int, n: int, budget: float, alpha: float) -> tuple[float, int]:
    """Of a point the sequential test left open with k collisions in n trials: its anytime upper
    bound, and the trials a fixed design needs with at most k collisions to bound it at
    `budget`."""
    return anytime_upper(k, n, alpha), trials_needed(k, budget, alpha)


def design_shares(trials: dict) -> tuple[float, float]:
    """The trials the sequential test and the fixed design at the cap spent, in percent of the
    fixed design's (certify.json's `trials`; the first NaN without a fixed design)."""
    fixed = trials["fixed_design"]
    sequential = 100 * (trials["sequential"] / fixed if fixed else math.nan)
    return sequential, 100 * trials["cap_design"] / fixed


class NoneCertified(NamedTuple):
    """Why a setting has no certified controller: its choices that exceed the budget, those
    left open (not resolved), and the range (least, most) of the latter's collisions and test
    trials ((0, 0) without any)."""

    exceed: int
    left: int
    collisions: tuple[int, int]
    trials: tuple[int, int]


def none_certified(choices: pd.DataFrame) -> NoneCertified:
    """NoneCertified of a setting's rows of choices_frame."""
    out = choices[choices["reason"] != EXCEEDS]
    k, n = out["reason_collisions"].astype(int), out["reason_trials"].astype(int)
    spans = [(int(v.min()), int(v.max())) if len(out) else (0, 0) for v in (k, n)]
    return NoneCertified(len(choices) - len(out), len(out), *spans)


class CertifiedSetting(NamedTuple):
    """One setting of a certified frontier: its index, its choices (choices_frame rows, in the
    config's order), those certified and the best of them (best_certified; None: none), and
    its held-out verdict (a verdict_frame row; None with fewer than two certified)."""

    ix: int
    choices: pd.DataFrame
    certified: pd.DataFrame
    best: pd.Series | None
    verdict: tuple | None


def certified_settings(spec: dict, held_out: dict[int, pd.DataFrame]) -> list[CertifiedSetting]:
    """Per setting index of a certified frontier, in order: what was certified."""
    choices = choices_frame(spec, points_frame(spec), held_out)
    verdicts = verdict_frame(held_out, spec["design"]["alpha"])
    won = {int(v.ix): v for v in verdicts.itertuples()} if len(verdicts) else {}
    out = []
    for ix, g in choices.groupby("ix", sort=True):
        ok = g[g["reason"] == CERTIFIED]
        out.append(CertifiedSetting(int(ix), g, ok, best_certified(ok), won.get(int(ix))))
    return out


def joint_verdicts(
    old: dict[int, pd.DataFrame], new: dict[int, pd.DataFrame], spec: dict
) -> pd.DataFrame:
    """newcomer_verdicts of new's held-out trials against old's (the same trials; `spec`: new's
    certify.json, its alpha and settings), with each setting's label."""
    v = newcomer_verdicts(pooled(old), pooled(new), float(spec["design"]["alpha"]))
    return v.assign(setting=[_setting(spec, ix) for ix in v["ix"]])


def newcomer_sides(v: pd.DataFrame) -> tuple[list[str], list[str], list[str]]:
    """The settings of joint_verdicts where new's best arrives significantly more than old's,
    significantly fewer, and where only new certified a controller."""
    more, fewer = v["new_arrivals"] > v["old_arrivals"], v["new_arrivals"] < v["old_arrivals"]
    return (
        v[v["significant"] & more]["setting"].tolist(),
        v[v["significant"] & fewer]["setting"].tolist(),
        v[v["old_best"].isna()]["setting"].tolist(),
    )
