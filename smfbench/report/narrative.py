"""REPORT.md's "What the results say": bullets computed from the loaded studies, never typed.

The findings the README states too come from answer.py, every item in the README's words;
the others are functions `(Loaded) -> str | None` here (None when the studies they speak about
are not stored). A new study family adds one entry to BULLETS.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from smfbench.analysis import map_frames
from smfbench.analysis.choices import by_success, clearance_ranges, pair_test, worst_scene
from smfbench.analysis.filter_frames import outlier_rows, set_filter_rows
from smfbench.analysis.maps import better_cells, lower_rmse_cells
from smfbench.analysis.studies import (
    ablations,
    counts,
    family_studies,
    label,
    paper_scenes,
)
from smfbench.analysis.study_frames import all_controllers, everywhere_kl_r, rate_pct
from smfbench.analysis.summaries import failure_tally, top_failure
from smfbench.config.presets import PAPER
from smfbench.report import answer
from smfbench.report.findings import outcomes, pct
from smfbench.report.links import Links
from smfbench.report.table import fmt_p
from smfbench.store.loading import Loaded
from smfbench.store.pairing import joined, same_trials


def navigation_bullet(loaded: Loaded) -> str | None:
    """Success rates of the presets per scene, clearance, and SMF-MPC's failures."""
    scenes = paper_scenes(loaded)
    if not scenes:
        return None
    ctrls = [c for c in PAPER if all(c in s.controllers for s in scenes)]
    rates = "; ".join(
        f"{s.label} " + " / ".join(pct(*rate_pct(s, c)) for c in ctrls) for s in scenes
    )
    ranges = clearance_ranges([s.trials for s in scenes], ctrls)
    clear = ", ".join(f"{lo:.2f}-{hi:.2f} m {c}" for c, lo, hi in ranges)
    text = (
        f"- *Navigation* ({', '.join(s.label for s in scenes)}). Success rate "
        f"{' / '.join(ctrls)}: {rates}. Mean minimum clearance over the scenes: {clear}."
    )
    worst = worst_scene(scenes, PAPER.smf)
    if worst is not None:
        tally = failure_tally(worst.trials, PAPER.smf)
        kinds = ("collision", "timeout", "out_of_bounds", "error")
        fails = ", ".join(outcomes(int(tally[k]), k) for k in kinds if k in tally)
        text += f" SMF-MPC's worst scene is {worst.label} ({fails})"
        if tally.idxmax() == "timeout":
            text += ", mostly timeouts"
        if (t := pair_test(worst, PAPER.smf, PAPER.ukf)) is not None:
            p, holm = fmt_p(t.p_value), fmt_p(t.p_holm)
            text += f"; exact McNemar p = {p} (Holm {holm}) against UKF-MPC"
        text += "."
    return text


def sweep_bullet(loaded: Loaded) -> str | None:
    """Per sweep: each controller's success rate from the first to the last point."""
    parts = []
    for sw in loaded.sweeps:
        studies = [p.study for p in sw.points]
        ctrls = all_controllers(studies)
        per = []
        for c in ctrls:
            seq = [pct(*rate_pct(s, c)) if c in s.controllers else "-" for s in studies]
            per.append(f"{c} {' → '.join(seq)}")
        corr = [f"{c} {r:+.2f}" for c, r in everywhere_kl_r(studies)]
        points = ", ".join(p.name for p in sw.points)
        text = f"- *Sweep `{sw.label}`* ({points}): {'; '.join(per)}."
        if corr:
            text += f" Pearson r of success vs KL: {', '.join(corr)}."
        parts.append(text)
    return "\n".join(parts) or None


def ablation_bullet(loaded: Loaded) -> str | None:
    """Per ablation study: every variant's success rate and its most frequent failure."""
    parts = []
    for s in ablations(loaded):
        cells = []
        for c in by_success(s):
            top = top_failure(s.trials, c)
            cells.append(f"{c} {pct(*rate_pct(s, c))}" + (f" ({outcomes(*top)})" if top else ""))
        parts.append(f"- *Ablation* (`{s.label}`): {', '.join(cells)}.")
    return "\n".join(parts) or None


def families_bullet(loaded: Loaded) -> str | None:
    """Safety (collisions) and liveness (reached) per controller under bias, drift, adversarial."""

    def cell(s, c) -> str:
        k, col, n = counts(s, c)
        return f"{c} {pct(k, n)} reached, {pct(col, n)} collided"

    parts = [
        f"`{label(s)}`: " + "; ".join(cell(s, c) for c in s.controllers)
        for s in family_studies(loaded)
    ]
    head = "- *Bounded noise that is not white* (navigation; liveness = reached the goal, safety = "
    return _bullet(head + "never collided, reported apart): ", parts, ". ")


def zonotope_bullet(loaded: Loaded) -> str | None:
    """The zonotopic SMF against the ellipsoidal SMF and the UKF in the filter studies."""
    parts = []
    for study in loaded.filters:
        rows = [
            f"{noise} {float(e['rmse_pos']):.3f} / {float(z['rmse_pos']):.3f} / "
            f"{float(u['rmse_pos']):.3f} m, half-width {float(e['halfwidth_px_m']):.3f} vs "
            f"{float(z['halfwidth_px_m']):.3f} m, containment "
            f"{100 * float(e['containment_rate']):.0f}% vs "
            f"{100 * float(z['containment_rate']):.1f}%"
            for noise, e, z, u in set_filter_rows(study)
        ]
        if rows:
            parts.append(
                f"filter study `{study.path.name}` (position RMSE ellipsoid / zonotope / UKF, "
                f"x half-width ellipsoid vs zonotope): " + "; ".join(rows)
            )
    return _bullet("- *Tight sets (zonotopic SMF).* ", parts, ". ")


def outliers_bullet(loaded: Loaded) -> str | None:
    """The outlier-robust SMF rule (omne) against today's reset rule, per set and noise."""
    parts = []
    for study in loaded.filters:
        for a, b, noise, ra, rb in outlier_rows(study):
            parts.append(
                f"{a} vs {b} under {noise}: position RMSE {float(ra['rmse_pos']):.3f} vs "
                f"{float(rb['rmse_pos']):.3f} m, containment "
                f"{100 * float(ra['containment_rate']):.1f}% vs "
                f"{100 * float(rb['containment_rate']):.1f}%, resets per trial "
                f"{float(ra['filter_resets']):.2f} vs {float(rb['filter_resets']):.2f}"
            )
    return _bullet("- *Outlier-robust SMF* (`omne`, filter study): ", parts, "; ")


def map_bullet(loaded: Loaded) -> str | None:
    """Per stored map: the cells where the chosen pair differs significantly (Holm)."""
    parts = []
    for m in loaded.map_data():
        if m.is_frontier:  # its own section and bullet (report/frontier.py)
            continue
        if m.kind == "filter":
            df = map_frames.filter_ratios(m)
            if df.empty:
                continue
            lower, higher = lower_rmse_cells(df)
            parts.append(
                f"`{m.path.name}` (filter study, SMF/UKF position-RMSE ratio "
                f"{df['ratio_pos'].min():.2f}"
                f"-{df['ratio_pos'].max():.2f} over {len(df)} cells): SMF significantly lower in "
                f"{len(lower)} cells{_which(lower, df['cell'])}, UKF in {len(higher)}"
                + _which(higher, df["cell"], lower)
            )
            continue
        a, b = map_frames.default_pair(m)
        df = map_frames.paired_cells(m, (a, b))
        better_a, better_b = better_cells(df, a, b)
        parts.append(
            f"`{m.path.name}` ({len(df)} cells, success {a} vs {b}, Holm over the cells): {a} "
            f"significantly better in {len(better_a)}{_which(better_a, df['cell'])}, "
            f"{b} in {len(better_b)}{_which(better_b, df['cell'], better_a)}"
        )
    return _bullet("- *Maps* (where each controller or filter wins): ", parts, "; ")


def _bullet(head: str, parts: list[str], sep: str) -> str | None:
    """`head`, then the parts joined by `sep`, then a full stop; None without parts."""
    return f"{head}{sep.join(parts)}." if parts else None


def _which(chosen: Iterable[str], every: Iterable[str], named: Iterable[str] = ()) -> str:
    """` (a, b)` naming the chosen cells; ` (every other cell)` when they are all but the cells
    `named` just before; ` (all but c, d)` when they are most of them."""
    chosen, every, named = list(chosen), list(every), list(named)
    if not chosen:
        return ""
    if named and set(chosen) == set(every) - set(named):
        return " (every other cell)"
    if len(chosen) > len(every) / 2:
        rest = [c for c in every if c not in chosen]
        return f" (all but {', '.join(rest)})" if rest else " (all)"
    return f" ({', '.join(chosen)})"


def _side(r) -> str:
    """`tied with`, `significantly above`, `not significantly below`: a guarantee_leaders row."""
    if r.side == "tied":
        return "tied with"
    return f"{'' if r.significant else 'not '}significantly {r.side}"


def joint_frontier_bullet(loaded: Loaded) -> str | None:
    """Per pair of frontiers on the same trials and budget: per setting, the added frontier's best
    set-based controller keeping its guarantee against the first frontier's."""
    maps = [m for m in loaded.map_data() if m.is_frontier]
    parts = []
    for a in maps:
        for b in (b for b in maps if same_trials(a, b)):
            m = joined(a, b)
            for budget in map_frames.budgets(m):
                df = map_frames.guarantee_leaders(m, budget, b.controllers, a.controllers)
                if df.empty:
                    continue
                per = [
                    f"{r.setting}: {r.a} {100 * r.a_rate:.0f}% at scale {r.a_scale:g}, "
                    f"{_side(r)} {r.b} {100 * r.b_rate:.0f}% at scale {r.b_scale:g} "
                    f"({r.a_only}:{r.b_only}, Holm p = {fmt_p(r.p_holm)})"
                    for r in df.itertuples()
                ]
                best = df.loc[df["side"] == "above", "setting"].tolist()
                parts.append(
                    f"`{b.path.name}` against `{a.path.name}` at a {100 * budget:g}% collision "
                    f"budget: " + "; ".join(per) + f" ({b.path.name}'s controller arrives most in "
                    f"{len(best)} of the {len(df)} settings"
                    + (f": {', '.join(best)})" if best else ")")
                )
    return _bullet(
        "- *The best set-based controller that keeps its guarantee* (scales of at least 1, "
        "any scale behind the safety filter; chosen on the tuning trials; held-out arrivals "
        "paired by trial, exact McNemar, Holm over the settings): ",
        parts,
        ". ",
    )


# REPORT.md's findings in order: True marks one the README states too (answer.py), every item
# of it in the README's words; the others, `(Loaded) -> str | None`, only REPORT.md states
BULLETS: list[tuple[Callable, bool]] = [
    (answer.certified_answer, True),
    (answer.frontier_answer, True),
    (joint_frontier_bullet, False),
    (answer.paper_answer, True),
    (answer.filter_answer, True),
    (navigation_bullet, False),
    (sweep_bullet, False),
    (ablation_bullet, False),
    (families_bullet, False),
    (zonotope_bullet, False),
    (answer.zonotope_answer, True),
    (outliers_bullet, False),
    (map_bullet, False),
    (answer.safety_answer, True),
    (answer.worst_case_answer, True),
    (answer.failures_answer, True),
    (answer.payoff_answer, True),
]


def narrative(loaded: Loaded, links: Links) -> str:
    """The paragraph "What the results say", one bullet per stored study family."""
    found = (fn(loaded, links, True) if shared else fn(loaded) for fn, shared in BULLETS)
    bullets = [b for b in found if b]
    head = (
        "**What the results say** (generated by `make readme` from the stored results; "
        "`smfbench check` verifies it):"
    )
    return "\n".join([head, "", *bullets]) if bullets else head + " no stored studies."
