"""A certified frontier's tables (`smfbench frontier --certify`, docs/statistics.md): every
point in its testing order with its decision and the trials it used, each controller's chosen
scale at the budget with its held-out rates, the paired verdict, the trials spent.

A collision rate is printed with its one-sided 95% upper bound: exact (Clopper-Pearson) on a
fixed number of trials (ordering, held out), anytime-valid on the sequential test trials (a
number of trials chosen by the data). A controller is said to be within the budget only where
its chosen point is certified (its anytime upper bound <= the budget).
"""

from __future__ import annotations

import pandas as pd

from smfbench.analysis.certified import (
    choices_frame,
    design_shares,
    none_certified,
    not_resolved,
    points_frame,
    verdict_frame,
)
from smfbench.analysis.certify import CERTIFIED, EXCEEDS, FUTILE, OPEN, pct
from smfbench.report.table import BEST_CELLS, Section, bound, of, only, success_cell, table
from smfbench.store.loading import CertifiedData

DECISION_TEXT = {
    CERTIFIED: "certified",
    EXCEEDS: "exceeds the budget",
    FUTILE: "not resolved: out of reach by the cap",
    OPEN: "not resolved at the cap",
    "not tested": "not tested (an earlier scale was not certified)",
}


def _collisions(k: int) -> str:
    return "collision" if k == 1 else "collisions"


def _where(n: int, cap: int) -> str:
    return "at the cap" if n >= cap else f"out of reach by the cap of {cap}"


def not_resolved_text(k: int, n: int, budget: float, alpha: float, cap: int) -> str:
    """`not resolved: 2/40, <= 14.1% (anytime), out of reach by the cap of 600; a fixed design
    needs 628 trials with at most 2 collisions to bound it at 1.0%` (`at the cap` once n is
    the cap)."""
    upper, need = not_resolved(k, n, budget, alpha)
    return (
        f"not resolved: {k}/{n}, <= {pct(upper)} (anytime), {_where(n, cap)}; a fixed design "
        f"needs {need:,} trials with at most {k} {_collisions(k)} to bound it at {pct(budget)}"
    )


def test_bound(k, n, upper) -> str:
    """`2/40, <= 14.1%`: collisions on the sequential test trials and their anytime bound."""
    return f"{int(k)}/{int(n)}, <= {pct(upper)}"


def certified_sections(c: CertifiedData) -> list[Section]:
    """The tables of one certified frontier."""
    d = c.spec["design"]
    budget, alpha, cap = float(d["budget"]), float(d["alpha"]), int(d["cap"])
    key = c.x_key.split(".")[-1]
    points = points_frame(c.spec)
    choices = choices_frame(c.spec, points, c.held_out)

    def tested(r) -> bool:
        return r.trials > 0

    def certified(r) -> bool:
        return r.reason == CERTIFIED

    def budget_cell(r) -> str:
        if r.reason in (OPEN, FUTILE):
            k, n = int(r.reason_collisions), int(r.reason_trials)
            return not_resolved_text(k, n, budget, alpha, cap)
        if r.reason != CERTIFIED:
            return (
                f"scale {r.reason_scale:g} {DECISION_TEXT[r.reason]} "
                f"({int(r.reason_collisions)}/{int(r.reason_trials)})"
            )
        if r.held_out_upper <= budget:
            return f"within {pct(budget)} (certified)"
        return f"certified on the test trials; the held-out bound does not confirm {pct(budget)}"

    def at_alpha(k, n) -> str:
        return bound(k, n, alpha)

    points_cells = [(key, "setting"), ("controller", "controller")]
    points_cells += [("order", of(lambda rank: str(rank + 1), "rank"))]
    points_cells += [("scale", of(lambda s: f"{s:g}", "scale"))]
    points_cells += [("ordering collisions", of(at_alpha, "order_collisions", "order_trials"))]
    test = of(test_bound, "collisions", "trials", "anytime_upper")
    arrivals = of(success_cell, "arrivals", "trials", "arrival_lo", "arrival_hi")
    points_cells += [("test collisions", only(tested, test))]
    points_cells += [("test arrivals", only(tested, arrivals))]
    points_cells += [("decision", of(lambda d: DECISION_TEXT.get(d, d), "decision"))]
    choice_cells = [(key, "setting"), ("controller", "controller")]
    choice_cells += [("scale", lambda r: f"{r.scale:g}" if certified(r) else "none")]
    test = of(test_bound, "test_collisions", "test_trials", "anytime_upper")
    held_out = of(at_alpha, "held_out_collisions", "held_out_n")
    arrivals = of(success_cell, "held_out_arrivals", "held_out_n", "arrival_lo", "arrival_hi")
    choice_cells += [("test collisions", only(certified, test))]
    choice_cells += [("held-out collisions", only(certified, held_out))]
    choice_cells += [("held-out arrival", only(certified, arrivals)), ("budget", budget_cell)]
    return [
        table(
            "certified_points",
            f"Certified frontier {c.label}: every point in its testing order (fewest collisions "
            f"on {d['order_trials']} ordering trials first), the sequential test at a "
            f"{pct(budget)} budget (blocks of {d['block']}, cap {cap}, alpha {alpha:g}; "
            f"collisions with the anytime-valid upper bound, arrivals with Wilson 95%)",
            points,
            points_cells,
            left=2,
        ),
        table(
            "certified_choice",
            f"Certified frontier {c.label}: arrivals at a {pct(budget)} collision budget "
            f"(Learn-then-Test: the certified scales are the prefix of the order up to the "
            f"first not certified; among them the most test arrivals; its rates on "
            f"{d['confirm_trials']} fresh held-out trials, collisions with the exact one-sided "
            f"upper bound, arrivals with Wilson 95%)",
            choices,
            choice_cells,
            left=2,
        ),
        table(
            "certified_verdict",
            f"Certified frontier {c.label}: verdict per setting among the certified choices "
            f"(best vs runner-up on held-out arrivals, exact McNemar paired by trial, Holm over "
            f"the settings; significance {alpha:g})",
            verdict_frame(c.held_out, alpha),
            [
                (key, lambda r: c.setting(int(r.ix))),
                *BEST_CELLS,
                ("verdict", lambda r: str(r.best) if r.significant else "none significantly"),
            ],
        ),
        trials_section(c),
    ]


def trials_section(c: CertifiedData) -> Section:
    """Trials spent by the sequential test against fixed designs on the same grid."""
    t = c.spec["trials"]
    n_points = len(c.spec["points"])
    sequential, cap = design_shares(t)
    fixed = (
        f"fixed design, {t['fixed_design_per_point']} trials a point (the fewest that can "
        f"certify the budget)"
    )
    rows = [
        ["sequential test (this run)", f"{t['sequential']:,}", f"{sequential:.0f}%"],
        [fixed, f"{t['fixed_design']:,}", "100%"],
        ["fixed design at the cap", f"{t['cap_design']:,}", f"{cap:.0f}%"],
        ["ordering trials (both designs)", f"{t['order']:,}", "-"],
        ["held-out confirmation (both designs)", f"{t['confirm']:,}", "-"],
    ]
    return Section(
        "certified_trials",
        f"Certified frontier {c.label}: trials spent on its {n_points} points (episodes: a "
        f"trial of one controller at one scale in one setting)",
        ["design", "trials", "of the fixed design"],
        rows,
        pd.DataFrame([{**t, "points": n_points}]),
    )


def _span(lo: int, hi: int) -> str:
    return f"{lo:,}" if lo == hi else f"{lo:,}-{hi:,}"


def none_certified_text(choices: pd.DataFrame, cap: int) -> str:
    """Why a setting has no certified controller, from its rows of `choices_frame`: `1 exceeds
    the budget, 7 not resolved (1-2 collisions in 20-130 test trials: out of reach by the cap
    of 600)` (a count left out when 0)."""
    w = none_certified(choices)
    parts = (
        [f"{w.exceed} {'exceeds' if w.exceed == 1 else 'exceed'} the budget"] if w.exceed else []
    )
    if w.left:
        (k_lo, k_hi), (n_lo, n_hi) = w.collisions, w.trials
        parts.append(
            f"{w.left} not resolved ({_span(k_lo, k_hi)} {_collisions(k_hi)} in "
            f"{_span(n_lo, n_hi)} test trials: {_where(n_lo, cap)})"
        )
    return ", ".join(parts)
