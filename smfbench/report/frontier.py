"""A frontier's tables (DESIGN.md 11): every controller's collisions and arrivals per margin
scale, the scale each chooses at a collision budget on the tuning trials with its held-out rates
and whether their exact bound resolves the budget, and the held-out verdict (analysis/frontier.py
computes them; docs/statistics.md)."""

from __future__ import annotations

import pandas as pd

from smfbench.analysis import map_frames
from smfbench.analysis.certify import pct
from smfbench.analysis.frontier import (
    BudgetVerdict,
    Choice,
    has_scale,
    scale_text,
    unresolved,
    verdict_rows,
)
from smfbench.analysis.rates import ALPHA
from smfbench.report.table import (
    BEST_CELLS,
    Section,
    bound,
    budget_pct,
    fmt_p,
    of,
    only,
    success_cell,
    table,
)
from smfbench.store.loading import MapData
from smfbench.store.pairing import joined


def guarantee_note(m: MapData, why: bool = True) -> str:
    """`; † a scale below 1 gives up ...`, naming the controllers it applies to ('' if none);
    with `why`, also what it means and that the safety filter keeps its certificate."""
    unguarded = map_frames.unguarded_below_1(m)
    if not unguarded:
        return ""
    note = f"; † a scale below 1 gives up the set's guarantee ({', '.join(unguarded)}"
    if not why:
        return note + ")"
    note += ": the margin is then smaller than the set's support value"
    filtered = [f.name for f in m.facts.values() if f.set_based and f.name not in unguarded]
    if filtered:
        note += f"; the safety filter of {', '.join(filtered)} certifies against the whole set at"
        note += " every scale"
    return note + ")"


def resolution_text(certified: bool, budget: float, collisions: int, needed: float) -> str:
    """`within 1% (certified)` or `not resolved (299 trials with 0 collisions needed)`."""
    if certified:
        return f"within {pct(budget)} (certified)"
    if needed != needed:  # a zero budget: no number of trials bounds a rate at 0
        return "not resolved (no number of trials bounds a rate at 0)"
    return f"not resolved ({int(needed):,} trials with {collisions} collisions needed)"


def _budget_section(m: MapData, name: str, what: str, chosen: pd.DataFrame) -> Section:
    """A budget table (`at_budget` or `with_guarantee` rows): the chosen scale, its tuning and
    held-out rates with exact bounds, and whether the held-out bound resolves the budget."""
    unguarded = map_frames.unguarded_below_1(m)

    def tuning(r) -> str:
        return f"{bound(r.tuning_collisions, r.tuning_n)} / {100 * r.tuning_arrival_rate:.0f}%"

    def resolved(r) -> str:
        return resolution_text(r.certified, r.budget, int(r.collisions), r.trials_needed)

    held_out = of(success_cell, "arrivals", "n_held_out", "arrival_lo", "arrival_hi")
    return table(
        name,
        f"Frontier {m.label}: {what}",
        chosen.drop(columns=["ix"]),
        [
            ("budget", of(budget_pct, "budget")),
            (m.x_key.split(".")[-1], "setting"),
            ("controller", "controller"),
            (
                "scale",
                lambda r: (
                    scale_text(r.scale, r.controller in unguarded) if has_scale(r) else "none"
                ),
            ),
            ("tuning collisions / arrival", only(has_scale, tuning)),
            ("held-out collisions", only(has_scale, of(bound, "collisions", "n_held_out"))),
            ("held-out arrival", only(has_scale, held_out)),
            ("budget", only(has_scale, resolved)),
        ],
        left=3,
    )


def frontier_sections(m: MapData) -> list[Section]:
    """The frontier tables: every point, the arrivals at each budget, the verdicts."""
    points = map_frames.frontier_points(m)
    unguarded = map_frames.unguarded_below_1(m)
    allp = points[points["part"] == "all"]
    sections = [
        table(
            "frontier_points",
            f"Frontier {m.label}: collisions and arrival rate per setting, controller and margin "
            f"scale (all trials; collisions with the exact one-sided 95% upper bound, arrivals "
            f"Wilson 95%; Pareto: no other scale of the controller has fewer "
            f"collisions and more arrivals){guarantee_note(m)}",
            allp.drop(columns=["ix", "part"]),
            [
                (m.x_key.split(".")[-1], "setting"),
                ("controller", "controller"),
                ("scale", lambda r: scale_text(r.scale, r.controller in unguarded)),
                ("collision", of(bound, "collisions", "n")),
                ("arrival", of(success_cell, "arrivals", "n", "arrival_lo", "arrival_hi")),
                ("Pareto", of(lambda p: "yes" if p else "", "pareto")),
            ],
            left=2,
        )
    ]
    return sections + _choice_sections(
        m,
        points,
        "frontier",
        f"arrivals at a collision budget (scale chosen on the even-indexed tuning trials: "
        f"most arrivals among the scales whose observed collision rate is at most the "
        f"budget; rates of that scale on the odd-indexed held-out trials, collisions with the "
        f"exact one-sided 95% upper bound, arrivals Wilson 95%; within the budget only where "
        f"that bound is, else not resolved; none: no scale observed at most the budget"
        f"{guarantee_note(m, why=False)})",
        "(chosen as above among the scales of at least 1; behind the safety filter, among all "
        "scales)"
        if unguarded
        else None,
    )


def _choice_sections(
    m: MapData, points: pd.DataFrame, prefix: str, what: str, kept_what: str | None
) -> list[Section]:
    """The arrivals at each budget, those keeping the guarantee (`kept_what`), the verdicts."""
    chosen = map_frames.at_budget(m, points)
    kept = map_frames.with_guarantee(m, points)
    out = [_budget_section(m, f"{prefix}_budget", what, chosen)]
    if not kept.empty and kept_what is not None:
        what = "the set-based controllers at a collision budget keeping the set's guarantee "
        out.append(_budget_section(m, f"{prefix}_guarantee", what + kept_what, kept))
    data, shown = verdict_rows(chosen)
    verdicts = table(
        f"{prefix}_verdict",
        f"Frontier {m.label}: verdict per setting and budget (best vs runner-up on held-out "
        f"arrivals, exact McNemar on the held-out trials paired by index, Holm over the "
        f"settings; significance {ALPHA})",
        data,
        [
            ("budget", of(budget_pct, "budget")),
            (m.x_key.split(".")[-1], "setting"),
            *BEST_CELLS,
            ("verdict", "verdict"),
        ],
        left=2,
        shown=shown,
    )
    return [*out, verdicts]


def scale_shown(c: Choice) -> str:
    """The chosen scale as the report prints it (`0.5†`, `none` without one)."""
    return "none" if c.scale is None else scale_text(c.scale, c.gives_up)


def collision_text(c: Choice) -> str:
    """`0/50, <= 5.8%` (held out), or `-` without a scale."""
    return "-" if c.collisions is None else bound(c.collisions, c.n)


def choice_text(c: Choice) -> str:
    """`smf_zono_mpc 92% at scale 0.5†`, or `r_mpc (no scale observed at most the budget)`."""
    if c.scale is None:
        return f"{c.controller} (no scale observed at most the budget)"
    return f"{c.controller} {100 * c.rate:.0f}% at scale {scale_shown(c)}"


def summary(v: BudgetVerdict) -> str:
    """`uniform: smf_zono_mpc 88% at scale 1.5, above ukf_mpc 60% at scale 2 (Holm p =
    0.0030)`, `... tied with ...` or `... not significantly above ...`."""
    best, second, p = choice_text(v.best), choice_text(v.runner_up), fmt_p(v.p_holm)
    if v.significant:
        return f"{v.setting}: {best}, above {second} (Holm p = {p})"
    if v.tie:
        return f"{v.setting}: {best}, tied with {second}"
    return f"{v.setting}: {best}, not significantly above {second} (Holm p = {p})"


def resolution_note(verdicts: list[BudgetVerdict], budget: float) -> str:
    """Whether the held-out trials resolve the budget for each setting's best controller."""
    best = [v.best for v in verdicts if v.best.collisions is not None]
    if not best:
        return ""
    n, worst, upper, need = unresolved(best, budget)
    if worst is None:
        return f"Every best controller's held-out collisions are within {pct(budget)} (certified)."
    text = (
        f"The {pct(budget)} budget is not resolved for {n} of the {len(best)} best controllers: "
        f"{worst.collisions} held-out collisions in {worst.n} trials bound a rate at "
        f"{pct(upper)} only"
    )
    if need is not None:
        text += f" ({need:,} collision-free trials would bound it at {pct(budget)})"
    return text + "."


def joint_sections(a: MapData, b: MapData) -> list[Section]:
    """Frontier a with b's controllers on the same trials, every controller ranked together."""
    m = joined(a, b)
    return _choice_sections(
        m,
        map_frames.frontier_points(m),
        "frontier_joint",
        "arrivals at a collision budget, every controller of both frontiers (chosen as in "
        f"each frontier's own table){guarantee_note(m, why=False)}",
        "(among the scales of at least 1; behind the safety filter, among all scales)",
    )
