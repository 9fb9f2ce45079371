"""A certified frontier's tables (`smfbench frontier --certify`, docs/statistics.md): every
point in its testing order with its decision and the trials it used, each controller's chosen
scale at the budget with its held-out rates, the paired verdict, the trials spent.

A collision rate is printed with its one-sided 95% upper bound: exact (Clopper-Pearson) on a
fixed number of trials (ordering, held out), anytime-valid on the sequential test trials (a
number of trials chosen by the data). A controller is said to be within the budget only where
its chosen point is certified (its anytime upper bound <= the budget).
"""

from __future__ import annotations

import math

import pandas as pd

from smfbench.analysis.certify import (
    CERTIFIED,
    EXCEEDS,
    OPEN,
    anytime_upper,
    cp_upper,
    pct,
    rate_text,
    trials_needed,
)
from smfbench.analysis.verdict import held_out_verdicts
from smfbench.report.data import CertifiedData
from smfbench.report.sections import Section, fmt_p, success_cell, table
from smfbench.store.stats import wilson_interval

DECISION_TEXT = {
    CERTIFIED: "certified",
    EXCEEDS: "exceeds the budget",
    OPEN: "not resolved at the cap",
    "not tested": "not tested (an earlier scale was not certified)",
}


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


def _design(c: CertifiedData) -> dict:
    return c.spec["design"]


def points_frame(c: CertifiedData) -> pd.DataFrame:
    """One row per (setting, controller, scale) in testing order: ordering collisions, the test
    trials used, collisions and arrivals on them, the decision, the bounds."""
    d = _design(c)
    rows = []
    for p in c.spec["points"]:
        n, k, arr = int(p["trials"]), int(p["collisions"]), int(p["arrivals"])
        lo, hi = wilson_interval(arr, n) if n else (math.nan, math.nan)
        rows.append(
            {
                **p,
                "setting": c.setting(int(p["ix"])),
                "order_trials": d["order_trials"],
                "order_upper": cp_upper(int(p["order_collisions"]), d["order_trials"], d["alpha"]),
                "anytime_upper": anytime_upper(k, n, d["alpha"]) if n else math.nan,
                "arrival_rate": arr / n if n else math.nan,
                "arrival_lo": lo,
                "arrival_hi": hi,
            }
        )
    return pd.DataFrame(rows)


def choices_frame(c: CertifiedData, points: pd.DataFrame) -> pd.DataFrame:
    """Per (setting, controller): the chosen scale (None: no scale certified, and why) and its
    held-out collisions and arrivals (exact upper bound, Wilson)."""
    d = _design(c)
    chosen = {(int(r["ix"]), str(r["controller"])): float(r["scale"]) for r in c.spec["chosen"]}
    rows = []
    for (ix, ctrl), g in points.groupby(["ix", "controller"], sort=False):
        g = g.sort_values("rank")
        row = {"ix": ix, "setting": c.setting(ix), "controller": ctrl}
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
        t = c.confirm[ix].trials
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


def verdict_frame(c: CertifiedData) -> pd.DataFrame:
    """The paired held-out verdict per setting (analysis.verdict on the confirmation trials)."""
    frames = [s.trials.assign(ix=ix) for ix, s in sorted(c.confirm.items())]
    if not frames:
        return pd.DataFrame()
    return held_out_verdicts(pd.concat(frames, ignore_index=True), _design(c)["alpha"])


def not_resolved_text(k: int, n: int, budget: float, alpha: float) -> str:
    """`not resolved at the cap: 2/400, <= 2.8% (anytime); a fixed design needs 628 trials with
    at most 2 collisions to bound it at 1.0%`."""
    need = trials_needed(k, budget, alpha)
    events = "collision" if k == 1 else "collisions"
    return (
        f"not resolved at the cap: {k}/{n}, <= {pct(anytime_upper(k, n, alpha))} (anytime); a "
        f"fixed design needs {need:,} trials with at most {k} {events} to bound it at "
        f"{pct(budget)}"
    )


def certified_sections(c: CertifiedData) -> list[Section]:
    """The tables of one certified frontier."""
    d = _design(c)
    budget, alpha = float(d["budget"]), float(d["alpha"])
    key = c.x_key.split(".")[-1]
    points = points_frame(c)

    def tested(cell):
        """A cell of a point the sequential test ran; "-" for one it never reached."""
        return lambda r: cell(r) if r.trials > 0 else "-"

    sections = [
        table(
            "certified_points",
            f"Certified frontier {c.label}: every point in its testing order (fewest collisions "
            f"on {d['order_trials']} ordering trials first), the sequential test at a "
            f"{pct(budget)} budget (blocks of {d['block']}, cap {d['cap']}, alpha {alpha:g}; "
            f"collisions with the anytime-valid upper bound, arrivals with Wilson 95%)",
            points,
            [
                (key, "setting"),
                ("controller", "controller"),
                ("order", lambda r: str(r.rank + 1)),
                ("scale", lambda r: f"{r.scale:g}"),
                (
                    "ordering collisions",
                    lambda r: rate_text(r.order_collisions, r.order_trials, alpha),
                ),
                (
                    "test collisions",
                    tested(lambda r: f"{r.collisions}/{r.trials}, <= {pct(r.anytime_upper)}"),
                ),
                (
                    "test arrivals",
                    tested(
                        lambda r: success_cell(r.arrivals, r.trials, r.arrival_lo, r.arrival_hi)
                    ),
                ),
                ("decision", lambda r: DECISION_TEXT.get(r.decision, r.decision)),
            ],
            left=2,
        )
    ]
    choices = choices_frame(c, points)
    rows = []
    for r in choices.itertuples():
        if r.reason != CERTIFIED:
            why = (
                not_resolved_text(int(r.reason_collisions), int(r.reason_trials), budget, alpha)
                if r.reason == OPEN
                else f"scale {r.reason_scale:g} {DECISION_TEXT[r.reason]} "
                f"({int(r.reason_collisions)}/{int(r.reason_trials)})"
            )
            rows.append([r.setting, r.controller, "none", "-", "-", "-", why])
            continue
        rows.append(
            [
                r.setting,
                r.controller,
                f"{r.scale:g}",
                f"{int(r.test_collisions)}/{int(r.test_trials)}, <= {pct(r.anytime_upper)}",
                rate_text(int(r.held_out_collisions), int(r.held_out_n), alpha),
                success_cell(
                    int(r.held_out_arrivals), int(r.held_out_n), r.arrival_lo, r.arrival_hi
                ),
                f"within {pct(budget)} (certified)"
                if r.held_out_upper <= budget
                else f"certified on the test trials; the held-out bound does not confirm "
                f"{pct(budget)}",
            ]
        )
    sections.append(
        Section(
            "certified_choice",
            f"Certified frontier {c.label}: arrivals at a {pct(budget)} collision budget "
            f"(Learn-then-Test: the certified scales are the prefix of the order up to the "
            f"first not certified; among them the most test arrivals; its rates on "
            f"{d['confirm_trials']} fresh held-out trials, collisions with the exact one-sided "
            f"upper bound, arrivals with Wilson 95%)",
            [
                key,
                "controller",
                "scale",
                "test collisions",
                "held-out collisions",
                "held-out arrival",
                "budget",
            ],
            rows,
            choices,
            left=2,
        )
    )
    sections.append(
        table(
            "certified_verdict",
            f"Certified frontier {c.label}: verdict per setting among the certified choices "
            f"(best vs runner-up on held-out arrivals, exact McNemar paired by trial, Holm over "
            f"the settings; significance {alpha:g})",
            verdict_frame(c),
            [
                (key, lambda r: c.setting(int(r.ix))),
                ("best", "best"),
                ("runner-up", "runner_up"),
                ("discordant", lambda r: f"{r.best_only}:{r.runner_up_only}"),
                ("p", lambda r: fmt_p(r.p_value)),
                ("Holm p", lambda r: fmt_p(r.p_holm)),
                ("verdict", lambda r: str(r.best) if r.significant else "none significantly"),
            ],
        )
    )
    sections.append(trials_section(c))
    return sections


def trials_section(c: CertifiedData) -> Section:
    """Trials spent by the sequential test against fixed designs on the same grid."""
    t = c.spec["trials"]
    n_points = len(c.spec["points"])
    data = pd.DataFrame([{**t, "points": n_points}])
    share = t["sequential"] / t["fixed_design"] if t["fixed_design"] else math.nan
    rows = [
        ["sequential test (this run)", f"{t['sequential']:,}", f"{100 * share:.0f}%"],
        [
            f"fixed design, {t['fixed_design_per_point']} trials a point (the fewest that can "
            f"certify the budget)",
            f"{t['fixed_design']:,}",
            "100%",
        ],
        [
            "fixed design at the cap",
            f"{t['cap_design']:,}",
            f"{100 * t['cap_design'] / t['fixed_design']:.0f}%",
        ],
        ["ordering trials (both designs)", f"{t['order']:,}", "-"],
        ["held-out confirmation (both designs)", f"{t['confirm']:,}", "-"],
    ]
    return Section(
        "certified_trials",
        f"Certified frontier {c.label}: trials spent on its {n_points} points (episodes: a "
        f"trial of one controller at one scale in one setting)",
        ["design", "trials", "of the fixed design"],
        rows,
        data,
    )
