"""The README's answer: at most nine short bullets, each a measured figure and a link to the
table of results/REPORT.md behind it; the first (the frontier's arrivals at a collision budget)
is followed by its table. Computed from the loaded studies, never typed.

Each bullet is a function `(Loaded, Links) -> str | None` in ANSWERS; it returns None when the
studies it speaks about are not stored.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

from smfbench.analysis.filters import centre_wins
from smfbench.config.presets import PAPER
from smfbench.report.findings import (
    PAPER_SMF_MIXED,
    certified_settings,
    containment,
    counts,
    failure_phrases,
    filter_rows,
    label,
    paired_on,
    paper_scenes,
    payoff,
    pct,
    rate_ci,
    safety_phrase,
    safety_totals_of,
    success_rate,
    zono_studies,
    zonotope_of,
)
from smfbench.report.map_sections import default_pair
from smfbench.report.sections import fmt_p
from smfbench.store.loading import Loaded
from smfbench.store.pairing import process_model

MAX_BULLETS = 10


def github_slug(heading: str) -> str:
    """The anchor GitHub gives a markdown heading: lower case, punctuation dropped, spaces to -."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def heading_anchors(markdown: str) -> list[tuple[str, str]]:
    """(heading text, anchor) of every heading, repeated anchors numbered as GitHub does."""
    seen: dict[str, int] = {}
    out = []
    for line in markdown.splitlines():
        m = re.match(r"^#{1,6} (.+)$", line)
        if not m:
            continue
        slug = github_slug(m.group(1))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.append((m.group(1), slug if n == 0 else f"{slug}-{n}"))
    return out


@dataclass
class Links:
    """Links into the report: `target` is REPORT.md as the README names it."""

    target: str
    anchors: list[tuple[str, str]]

    def to(self, heading_start: str, text: str = "table") -> str:
        """A markdown link to the first heading starting with `heading_start` (else the file)."""
        anchor = next((a for h, a in self.anchors if h.startswith(heading_start)), None)
        return f"[{text}]({self.target}#{anchor})" if anchor else f"[{text}]({self.target})"


def paper_answer(loaded: Loaded, links: Links) -> str | None:
    """The paper's headline scene (mixed noise): the three presets' success rates."""
    mixed = {s.label: s for s in paper_scenes(loaded)}.get("mixed")
    if mixed is None:
        return None
    smf, ukf, r = PAPER
    n = counts(mixed, smf)[2]
    held = success_rate(mixed, smf) > PAPER_SMF_MIXED if n else False
    return (
        f"- **The paper's scene, mixed (impulsive) noise:** SMF-MPC reaches the goal in "
        f"{rate_ci(mixed, smf)} of {n} trials, UKF-MPC in {rate_ci(mixed, ukf)}, R-MPC in "
        f"{rate_ci(mixed, r)} (Wilson 95%). The paper's \"SMF-MPC above "
        f'{PAPER_SMF_MIXED:.0%}" is {"reproduced" if held else "not reproduced"}. '
        + links.to("Success rate per controller and scenario")
    )


def _widest_filter_study(loaded: Loaded):
    """The filter study with most (state, noise) rows; among equals one on the paper's
    additive plant, then the last by name."""
    studies = [s for s in loaded.filters if filter_rows(s)]

    def additive(s) -> bool:
        process = s.meta.get("config", {}).get("noise", {}).get("process", {})
        return process.get("model", "additive") == "additive"

    return max(studies, key=lambda s: (len(filter_rows(s)), additive(s), s.path.name), default=None)


def estimate_answer(loaded: Loaded, links: Links) -> str | None:
    """Which filter is the better point estimator (filter study, RMSE per state and noise)."""
    study = _widest_filter_study(loaded)
    if study is None:
        return None
    rows = filter_rows(study)
    wins, pairs = centre_wins(rows)
    pos = ", ".join(
        f"{noise} {float(s['rmse_pos']):.3f}/{float(u['rmse_pos']):.3f}" for noise, s, u in rows
    )
    return (
        f"- **Point estimate:** the SMF's centre beats the UKF's mean in {wins} of "
        f"{pairs} (state, noise) pairs of the filter study `{study.path.name}`; "
        f"position RMSE SMF/UKF in m: {pos}. "
        + links.to("Filter study: SMF vs UKF estimation RMSE per state")
    )


def guarantee_answer(loaded: Loaded, links: Links) -> str | None:
    """Where the SMF's set held the true state (filter study containment per noise)."""
    study = _widest_filter_study(loaded)
    if study is None:
        return None
    held = containment(filter_rows(study))
    if held is None:
        return None
    return (
        f"- **The set's guarantee:** share of filter-study steps with the true state inside the "
        f"SMF's set: {held}. " + links.to("Filter study: position-error percentiles")
    )


def zonotope_answer(loaded: Loaded, links: Links) -> str | None:
    """The zonotopic SMF-MPC against the ellipsoidal one on the zonotope study with the most
    discordant trials."""
    best = None
    for s in zono_studies(loaded):
        t = paired_on(s, str(zonotope_of(s)), PAPER.smf)
        if best is None or (t.a_only + t.b_only, label(s)) > (
            best[1].a_only + best[1].b_only,
            label(best[0]),
        ):
            best = (s, t)
    if best is None:
        return None
    s, t = best
    heading = (
        f"Sweep {s.path.parent.name}: success rate"
        if (s.path.parent / "sweep.json").is_file()
        else "Success rate per controller and scenario"
    )
    return (
        f"- **Tight sets:** on `{label(s)}` SMF-MPC on zonotopes arrives in "
        f"{rate_ci(s, str(zonotope_of(s)))}, on ellipsoids in {rate_ci(s, PAPER.smf)} (paired "
        f"trials "
        f"{t.a_only}:{t.b_only}, exact McNemar p = {fmt_p(t.p_value)}). " + links.to(heading)
    )


def payoff_answer(loaded: Loaded, links: Links) -> str | None:
    """Where set membership pays off: the count, and the clearest SMF win on collisions."""
    found = payoff(loaded)
    if found is None:
        return None
    text = (
        f"- **Where set membership pays off:** of {len(found.tests)} paired comparisons of an "
        f"SMF-type controller with UKF-MPC (collisions and arrivals, Holm over all), the SMF is "
        f"significantly better in {len(found.wins)} and worse in {found.losses}."
    )
    safer = [t for t in found.wins.itertuples() if t.what == "fewer collisions"]
    if safer:
        t = min(safer, key=lambda t: (t.p_holm, t.label))
        _, col_smf, n = counts(found.studies[t.label], t.controller)
        _, col_ukf, _ = counts(found.studies[t.label], PAPER.ukf)
        text += (
            f" Clearest: `{t.label}`, {t.controller} collides in {pct(col_smf, n)}, UKF-MPC in "
            f"{pct(col_ukf, n)} (Holm p = {fmt_p(t.p_holm)})."
        )
    return text + " " + links.to("Paired comparisons per scenario", "tables")


def failures_answer(loaded: Loaded, links: Links) -> str | None:
    """How the map's default pair fails on the first random-scene map: per failure outcome its
    count and, where the causes are stored (`smfbench causes`), the leading cause."""
    maps = [m for m in loaded.map_data() if m.kind != "filter" and not m.is_frontier]
    if not maps:
        return None
    m = maps[0]
    per = failure_phrases(m, list(default_pair(m)))
    if not per:
        return None
    causes = m.causes() is not None
    heading = f"Map {m.label}: causes" if causes else f"Map {m.label}: collision rate"
    return (
        f"- **How they fail** on `{m.path.name}`"
        + (" (causes from replays, docs/causes.md)" if causes else "")
        + ": "
        + "; ".join(per)
        + ". "
        + links.to(heading)
    )


def frontier_answer(loaded: Loaded, links: Links) -> str | None:
    """The first stored frontier at its tightest budget: a bullet with the settings where one
    controller arrives significantly most, then the table of every setting's verdict."""
    from smfbench.report.frontier import (
        budget_verdicts,
        budgets,
        choice_text,
        collision_text,
        guarantee_note,
        resolution_note,
        scale_shown,
        summary,
    )

    frontiers = [m for m in loaded.map_data() if m.is_frontier]
    if not frontiers or not budgets(frontiers[0]):
        return None
    m = frontiers[0]
    b = min(budgets(m))
    verdicts = budget_verdicts(m, b)
    if not verdicts:
        return None
    won = [summary(v) for v in verdicts if v.significant]
    rest = len(verdicts) - len(won)
    text = (
        f"- **At a {100 * b:g}% collision budget** (`{m.path.name}`: each controller at the "
        f"margin scale chosen on the even-indexed tuning trials, arrivals on the "
        f"{verdicts[0].best.n} odd-indexed held-out trials, Wilson 95%; best against "
        f"runner-up by exact McNemar on the held-out trials, Holm over the {len(verdicts)} "
        f"settings{guarantee_note(m, why=False)}): "
    )
    text += "; ".join(won) if won else "no controller arrives significantly more than the rest"
    if won and rest:
        text += f"; no significant winner in the other {rest}"
    note = resolution_note(verdicts, b)
    text += ". " + (note + " " if note else "")
    text += links.to(f"Frontier {m.label}: arrivals at a collision budget")
    key = m.x_key.split(".")[-1]
    rows = [
        f"| {key} | most held-out arrivals (scale) | its held-out collisions | runner-up "
        f"(scale) | discordant | Holm p | verdict | best set-based minus best covariance-based "
        f"| best set-based keeping its guarantee |",
        "|:---|:---|:---|:---|---:|---:|:---|---:|:---|",
    ]
    for v in verdicts:
        b = v.best
        verdict = b.controller if v.significant else ("tie" if v.tie else "none significantly")
        best = (
            f"{b.controller} {100 * b.rate:.0f}% ({100 * b.lo:.0f}-{100 * b.hi:.0f}%) "
            f"at scale {scale_shown(b)}"
        )
        diff = v.set_minus_covariance
        rows.append(
            f"| {v.setting} | {best} | {collision_text(b)} | {choice_text(v.runner_up)} "
            f"| {v.best_only}:{v.runner_up_only} "
            f"| {fmt_p(v.p_holm)} | {verdict} | "
            + ("-" if diff != diff else f"{100 * diff:+.0f} pp")
            + f" | {choice_text(v.kept) if v.kept else '-'} |"
        )
    return text + "\n\n" + "\n".join(rows) + "\n"


def certified_answer(loaded: Loaded, links: Links) -> str | None:
    """The first stored certified frontier: per setting the best certified controller's
    held-out arrivals beside its certified collision bound, or why the budget is not resolved;
    then a table with every setting."""
    from smfbench.analysis.certify import pct, rate_text

    if not loaded.certified:
        return None
    c = loaded.certified[0]
    d = c.spec["design"]
    settings = certified_settings(c)
    rows = [
        f"| {c.x_key.split('.')[-1]} | most held-out arrivals, certified (scale) | its test "
        f"collisions (anytime bound) | its held-out collisions | runner-up | discordant | Holm p "
        f"| verdict |",
        "|:---|:---|:---|:---|:---|---:|---:|:---|",
    ]
    for st in settings:
        if st.certified.empty:
            why = f"none certified: {st.why_none}"
            rows.append(f"| {st.setting} | {why} | - | - | - | - | - | - |")
            continue
        b = st.certified.sort_values(
            ["held_out_arrivals", "held_out_collisions"], ascending=[False, True], kind="stable"
        ).iloc[0]
        best = (
            f"{b.controller} {100 * b.arrival_rate:.0f}% ({100 * b.arrival_lo:.0f}-"
            f"{100 * b.arrival_hi:.0f}%) at scale {b.scale:g}"
        )
        v = st.verdict
        if v is not None:
            second, disc, p = str(v.runner_up), f"{v.best_only}:{v.runner_up_only}", fmt_p(v.p_holm)
            verdict = str(v.best) if v.significant else "none significantly"
        else:
            second, disc, p, verdict = "-", "-", "-", "the only one certified"
        rows.append(
            f"| {st.setting} | {best} | {int(b.test_collisions)}/{int(b.test_trials)}, <= "
            f"{pct(b.anytime_upper)} | "
            f"{rate_text(int(b.held_out_collisions), int(b.held_out_n))} | {second} | {disc} "
            f"| {p} | {verdict} |"
        )
    resolved = sum(not st.certified.empty for st in settings)
    text = (
        f"- **Certified at a {pct(d['budget'])} collision budget** (`{c.path.name}`: each "
        f"controller's scales tested most cautious first by an anytime-valid rule, at most "
        f"{d['cap']} trials a point, Learn-then-Test; the chosen scale's arrivals on "
        f"{d['confirm_trials']} fresh held-out trials, best against runner-up by exact McNemar, "
        f"Holm): {resolved} of the {len(settings)} settings have a certified controller. "
        + links.to(f"Certified frontier {c.label}: arrivals at a")
    )
    return text + "\n\n" + "\n".join(rows) + "\n"


def safety_answer(loaded: Loaded, links: Links) -> str | None:
    """Every map with controllers behind the safety filter: over its bounded cells, the
    controllers on a guaranteed set behind the filter and their unfiltered twins (collisions,
    arrivals: findings.safety_phrase), with the map's process-noise model."""
    parts = []
    for m in loaded.map_data():
        df = safety_totals_of(m)
        if df.empty:
            continue
        on_set = {n for n, f in m.facts.items() if f.guaranteed}
        bounded = df[df["bounded"] & df["controller"].isin(on_set)]
        if bounded.empty:
            continue
        motion = process_model(m) == "motion"
        model = "process noise that vanishes at rest" if motion else "additive process noise"
        parts.append(
            f"`{m.path.name}` ({int(bounded['cells'].max())} bounded-noise settings, {model}): "
            + "; ".join(safety_phrase(r) for r in bounded.itertuples())
            + " "
            + links.to(f"Map {m.path.name}: safety and liveness behind the safety filter")
        )
    if not parts:
        return None
    return (
        "- **Behind the safety filter** (collisions counted from the true trajectories, Wilson "
        "95% upper bound): " + ". ".join(parts)
    )


def worst_case_answer(loaded: Loaded, links: Links) -> str | None:
    """Every stored falsification: what the search found, per controller."""
    from smfbench.report.falsify_sections import worst_case_finding

    if not loaded.falsifications:
        return None
    found = "; ".join(worst_case_finding(fd) for fd in loaded.falsifications)
    return (
        f'- **The worst case, by search** ({found}; "no counterexample found" is the strongest '
        "wording a search earns). "
        + " ".join(
            links.to(f"Falsification `{fd.label}`: per setting") for fd in loaded.falsifications
        )
    )


ANSWERS: list[Callable[[Loaded, Links], str | None]] = [
    certified_answer,
    frontier_answer,
    worst_case_answer,
    safety_answer,
    paper_answer,
    estimate_answer,
    guarantee_answer,
    zonotope_answer,
    payoff_answer,
    failures_answer,
]


def answer(loaded: Loaded, links: Links) -> str:
    """The README's answer bullets (at most MAX_BULLETS), from the stored studies."""
    bullets = [b for b in (fn(loaded, links) for fn in ANSWERS) if b][:MAX_BULLETS]
    return "\n".join(bullets) if bullets else "No stored studies yet: run `make results`."
