"""The findings the README's answer and REPORT.md's "What the results say" share: one wording
per finding, each a measured figure and a link to the table behind it, computed from the loaded
studies, never typed.

Each is a function `(Loaded, Links, every) -> str | None` (None when the studies it speaks
about are not stored): the README states the headline item (`every` False: the first frontier at
its tightest budget, the widest filter study, ...), REPORT.md every item in the same words,
with the detail the README leaves out. ANSWERS is the README's order; the certified and
plain frontiers' bullets are followed by their table.
"""

from __future__ import annotations

from collections.abc import Callable

from smfbench.analysis import choices, map_frames
from smfbench.analysis.certified import certified_settings, joint_verdicts
from smfbench.analysis.certify import pct as pct_of
from smfbench.analysis.filter_frames import filter_rows
from smfbench.analysis.filters import centre_wins, contained
from smfbench.analysis.studies import (
    counts,
    label,
    navigation_maps,
    paper_scenes,
    payoff,
    success_rate,
    widest_filter_study,
    zono_studies,
    zonotope_of,
)
from smfbench.analysis.study_frames import kl_r
from smfbench.config.presets import PAPER
from smfbench.report import frontier
from smfbench.report.certified import none_certified_text, test_bound
from smfbench.report.certified_joint import summary as joint_summary
from smfbench.report.falsify_sections import worst_case_finding
from smfbench.report.findings import (
    PAPER_SMF_MIXED,
    containment,
    failure_phrases,
    pct,
    rate_ci,
    safety_phrase,
)
from smfbench.report.links import Links
from smfbench.report.sections import PAPER_R_UKF
from smfbench.report.table import Cell, bound, colon, fmt_p, md_table, of
from smfbench.store.loading import CertifiedData, FilterStudy, Loaded, MapData
from smfbench.store.pairing import process_model, same_held_out

MAX_BULLETS = 10
Finding = Callable[[Loaded, Links, bool], str | None]


def _joined(items: list[str], sep: str = "\n") -> str | None:
    return sep.join(items) or None


def paper_answer(loaded: Loaded, links: Links, every: bool = False) -> str | None:
    """The paper's headline scene (mixed noise): the three presets' success rates; with
    `every`, the paper's other claims too."""
    scenes = {s.label: s for s in paper_scenes(loaded)}
    mixed = scenes.get("mixed")
    if mixed is None:
        return None
    smf, ukf, r = PAPER
    n = counts(mixed, smf)[2]
    held = success_rate(mixed, smf) > PAPER_SMF_MIXED if n else False
    text = (
        f"- **The paper's scene, mixed (impulsive) noise:** SMF-MPC reaches the goal in "
        f"{rate_ci(mixed, smf)} of {n} trials, UKF-MPC in {rate_ci(mixed, ukf)}, R-MPC in "
        f"{rate_ci(mixed, r)} (Wilson 95%). The paper's \"SMF-MPC above "
        f'{PAPER_SMF_MIXED:.0%}" is {"reproduced" if held else "not reproduced"}. '
    )
    if every:
        worst = choices.worst_controller(mixed, PAPER)
        said = "reproduced" if worst == ukf else f"not reproduced ({worst} degrades most)"
        text += f'Its "UKF-MPC degrades most" is {said}'
        pts = [s for s in scenes.values() if s.kl is not None]
        if len(pts) >= 2:  # the KL-correlation table's r over these scenes
            corr, _ = kl_r(pts, ukf)
            rates = ", ".join(sorted({f"{success_rate(s, ukf):.0%}" for s in pts}))
            r_is = f"r undefined, its rate does not vary ({rates})" if corr is None else ""
            text += "; UKF-MPC's success falls with the noise's KL divergence (paper r = "
            text += f"{PAPER_R_UKF}): " + (r_is or f"r = {corr:+.3f}")
        text += ". "
    return text + links.to("Success rate per controller and scenario")


def _filter_studies(loaded: Loaded, every: bool) -> list[FilterStudy]:
    studies = [s for s in loaded.filters if filter_rows(s)]
    widest = widest_filter_study(studies, filter_rows)
    return studies if every or widest is None else [widest]


def _estimate(study: FilterStudy, links: Links) -> str:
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


def _guarantee(study: FilterStudy, links: Links, why: bool) -> str | None:
    rows = filter_rows(study)
    held = containment(rows)
    if held is None:
        return None
    text = (
        f"- **The set's guarantee:** share of the steps of the filter study `{study.path.name}` "
        f"with the true state inside the SMF's set: {held}."
    )
    if why and any(noise == "mixed" and r < 1.0 for noise, r in contained(rows)):
        text += (
            " Under mixed noise an impulse that lands within b + sqrt(P_ii) of the centre is "
            "not recognised as an outlier: it is fused as data and pulls the set off the truth."
        )
    return text + " " + links.to("Filter study: position-error percentiles")


def filter_answer(loaded: Loaded, links: Links, every: bool = False) -> str | None:
    """Per filter study (`every` False: the widest) which filter is the better point estimator
    (RMSE per state and noise), then where the SMF's set held the true state (containment)."""
    found = [
        (_estimate(s, links), _guarantee(s, links, every)) for s in _filter_studies(loaded, every)
    ]
    return _joined([line for pair in found for line in pair if line])


def zonotope_answer(loaded: Loaded, links: Links, every: bool = False) -> str | None:
    """The zonotopic SMF-MPC against the ellipsoidal one: on the zonotope study with the most
    discordant trials (`every`: on every zonotope study)."""
    tested = choices.zonotope_tests(zono_studies(loaded), PAPER.smf)
    if not tested:
        return None
    tested = tested if every else [choices.most_discordant(tested)]
    said, to = [], []
    for s, t in tested:
        said.append(
            f"on `{label(s)}` SMF-MPC on zonotopes arrives in "
            f"{rate_ci(s, str(zonotope_of(s)))}, on ellipsoids in {rate_ci(s, PAPER.smf)} (paired "
            f"trials {t.a_only}:{t.b_only}, exact McNemar p = {fmt_p(t.p_value)})"
        )
        table = "Success rate per controller and scenario"
        if s.grid == "sweep":
            table = f"Sweep {s.path.parent.name}: success rate"
        to += [link] if (link := links.to(table)) not in to else []
    return "- **Tight sets:** " + "; ".join(said) + ". " + " ".join(to)


def payoff_answer(loaded: Loaded, links: Links, every: bool = False) -> str | None:
    """Where set membership pays off: the count, and the clearest SMF win on collisions; with
    `every`, each significant win."""
    found = payoff(loaded)
    if found is None:
        return None
    text = (
        f"- **Where set membership pays off:** of {len(found.tests)} paired comparisons of an "
        f"SMF-type controller with UKF-MPC (collisions and arrivals, Holm over all), the SMF is "
        f"significantly better in {len(found.wins)} and worse in {found.losses}."
    )
    if (t := choices.clearest_payoff(found, PAPER.ukf)) is not None:
        text += (
            f" Clearest: `{t.label}`, {t.controller} collides in {pct(t.collisions, t.n)}, "
            f"UKF-MPC in {pct(t.baseline_collisions, t.n)} (Holm p = {fmt_p(t.p_holm)})."
        )
    if every and len(found.wins):
        text += " Every one: " + "; ".join(
            f"`{t.label}` {t.controller} {t.what} (discordant trials {t.controller} {t.a_only} "
            f"vs UKF-MPC {t.b_only}, Holm p = {fmt_p(t.p_holm)})"
            for t in found.wins.itertuples()
        )
        text += "."
    return text + " " + links.to("Paired comparisons per scenario", "tables")


def failures_answer(loaded: Loaded, links: Links, every: bool = False) -> str | None:
    """How the first random-scene map's default pair fails, per outcome with its leading stored
    cause (`every`: every replayed controller of every map with stored causes)."""
    said = []
    for m in navigation_maps(loaded)[: None if every else 1]:
        causes = m.causes()
        ctrls = map_frames.failure_controllers(m, causes, every)
        if not ctrls or not (per := failure_phrases(m, ctrls)):
            continue
        heading = f"Map {m.label}: causes" if causes is not None else f"Map {m.label}: collision"
        how = " (causes from replays, docs/causes.md)" if causes is not None else ""
        said.append(f"on `{m.path.name}`{how}: " + "; ".join(per) + ". " + links.to(heading))
    return ("- **How they fail** " + " ".join(said)) if said else None


def _frontier(m: MapData, b: float, links: Links) -> str | None:
    """One frontier at one budget: its significant winners and resolution, then its verdicts."""
    verdicts = map_frames.budget_verdicts(m, b)
    if not verdicts:
        return None
    won = [frontier.summary(v) for v in verdicts if v.significant]
    rest = len(verdicts) - len(won)
    text = (
        f"- **At a {100 * b:g}% collision budget** (`{m.path.name}`: each controller at the "
        f"margin scale chosen on the even-indexed tuning trials, arrivals on the "
        f"{verdicts[0].best.n} odd-indexed held-out trials, Wilson 95%; best against "
        f"runner-up by exact McNemar on the held-out trials, Holm over the {len(verdicts)} "
        f"settings{frontier.guarantee_note(m, why=False)}): "
    )
    text += "; ".join(won) if won else "no controller arrives significantly more than the rest"
    if won and rest:
        text += f"; no significant winner in the other {rest}"
    note = frontier.resolution_note(verdicts, b)
    text += ". " + (note + " " if note else "")
    text += links.to(f"Frontier {m.label}: arrivals at a collision budget")
    return text + md_table(verdicts, _frontier_cells(m), left=4)


def _frontier_cells(m: MapData) -> list[tuple[str, Cell]]:
    """The columns of a frontier's verdict table under its bullet (a BudgetVerdict a row)."""

    def most(v) -> str:
        b = v.best
        interval = f"({100 * b.lo:.0f}-{100 * b.hi:.0f}%)"
        return f"{b.controller} {100 * b.rate:.0f}% {interval} at scale {frontier.scale_shown(b)}"

    def said(v) -> str:
        return v.best.controller if v.significant else ("tie" if v.tie else "none significantly")

    def diff(v) -> str:
        d = v.set_minus_covariance
        return "-" if d != d else f"{100 * d:+.0f} pp"

    return [
        (m.x_key.split(".")[-1], "setting"),
        ("most held-out arrivals (scale)", most),
        ("its held-out collisions", lambda v: frontier.collision_text(v.best)),
        ("runner-up (scale)", lambda v: frontier.choice_text(v.runner_up)),
        ("discordant", of(colon, "best_only", "runner_up_only")),
        ("Holm p", of(fmt_p, "p_holm")),
        ("verdict", said),
        ("best set-based minus best covariance-based", diff),
        (
            "best set-based keeping its guarantee",
            lambda v: frontier.choice_text(v.kept) if v.kept else "-",
        ),
    ]


def frontier_answer(loaded: Loaded, links: Links, every: bool = False) -> str | None:
    """The first frontier at its tightest budget (`every`: each at each) with its verdicts."""
    frontiers = [m for m in loaded.map_data() if m.is_frontier]
    if not frontiers:
        return None
    items = [(m, b) for m in frontiers for b in map_frames.budgets(m)]
    if not every:
        items = (
            [(frontiers[0], min(map_frames.budgets(frontiers[0])))]
            if map_frames.budgets(frontiers[0])
            else []
        )
    return _joined([t for t in (_frontier(m, b, links) for m, b in items) if t])


def _certified(c: CertifiedData, links: Links, beside: str = "") -> str:
    """One certified frontier: its settings with a certified controller, `beside`, its table."""
    d = c.spec["design"]
    settings = certified_settings(c.spec, c.held_out)
    resolved = sum(not st.certified.empty for st in settings)
    text = (
        f"- **Certified at a {pct_of(d['budget'])} collision budget** (`{c.path.name}`: each "
        f"controller's scales tested most cautious first by an anytime-valid rule, at most "
        f"{d['cap']} trials a point, Learn-then-Test; the chosen scale's arrivals on "
        f"{d['confirm_trials']} fresh held-out trials, best against runner-up by exact McNemar, "
        f"Holm): {resolved} of the {len(settings)} settings have a certified controller. "
        + links.to(f"Certified frontier {c.label}: arrivals at a")
        + beside
    )
    return text + md_table(settings, _certified_cells(c), left=5)


def _certified_cells(c: CertifiedData) -> list[tuple[str, Cell]]:
    """The columns of a certified frontier's table under its bullet (a CertifiedSetting a row)."""
    cap = int(c.spec["design"]["cap"])

    def most(st) -> str:
        if st.best is None:
            return f"none certified: {none_certified_text(st.choices, cap)}"
        b = st.best
        interval = f"({100 * b.arrival_lo:.0f}-{100 * b.arrival_hi:.0f}%)"
        return f"{b.controller} {100 * b.arrival_rate:.0f}% {interval} at scale {b.scale:g}"

    def best(cell) -> Cell:
        return lambda st: "-" if st.best is None else cell(st.best)

    def versus(cell) -> Cell:
        return lambda st: "-" if st.best is None or st.verdict is None else cell(st.verdict)

    def said(st) -> str:
        if st.best is None:
            return "-"
        v = st.verdict
        if v is None:
            return "the only one certified"
        return str(v.best) if v.significant else "none significantly"

    test = of(test_bound, "test_collisions", "test_trials", "anytime_upper")
    return [
        (c.x_key.split(".")[-1], lambda st: c.setting(st.ix)),
        ("most held-out arrivals, certified (scale)", most),
        ("its test collisions (anytime bound)", best(test)),
        ("its held-out collisions", best(of(bound, "held_out_collisions", "held_out_n"))),
        ("runner-up", versus(lambda v: str(v.runner_up))),
        ("discordant", versus(of(colon, "best_only", "runner_up_only"))),
        ("Holm p", versus(of(fmt_p, "p_holm"))),
        ("verdict", said),
    ]


def _beside(old: CertifiedData, new: CertifiedData, links: Links) -> str:
    """The joint table's sentence of a later certified frontier on old's held-out trials."""
    text = joint_summary(
        joint_verdicts(old.held_out, new.held_out, new.spec), old.path.name, new.path.name
    )
    return (
        f" Beside it on the same held-out trials (the best each certified, paired by trial, "
        f"exact McNemar, Holm), {text}. "
        + links.to(f"Certified frontier {new.label} beside {old.label}", "joint table")
    )


def certified_answer(loaded: Loaded, links: Links, every: bool = False) -> str | None:
    """The first certified frontier (`every`: each), later ones on its held-out trials beside it."""
    parts = []
    for i, c in enumerate(loaded.certified[: None if every else 1]):
        later = [b for b in loaded.certified[i + 1 :] if same_held_out(c, b)]
        parts.append(_certified(c, links, "".join(_beside(c, b, links) for b in later)))
    return _joined(parts)


def _settings(totals, what: str = "") -> str:
    """`12 bounded-noise settings`: the cells a safety_totals frame sums over."""
    n = int(totals["cells"].max())
    return f"{n} {what}setting" + ("s" if n != 1 else "")


def safety_answer(loaded: Loaded, links: Links, every: bool = False) -> str | None:
    """Per map behind the safety filter: its bounded cells' guaranteed-set controllers and their
    twins (`every`: every controller, and the cells outside the bounds too)."""
    parts = []
    for m in loaded.map_data():
        bounded, outside = map_frames.safety_findings(m, every)
        if bounded.empty:
            continue
        motion = process_model(m) == "motion"
        model = "process noise that vanishes at rest" if motion else "additive process noise"
        text = f"`{m.path.name}` ({_settings(bounded, 'bounded-noise ')}, {model}): "
        text += "; ".join(safety_phrase(r) for r in bounded.itertuples())
        if every and len(outside):
            text += f"; outside the bounds ({_settings(outside)}): "
            text += "; ".join(safety_phrase(r) for r in outside.itertuples())
        parts.append(
            text + " " + links.to(f"Map {m.path.name}: safety and liveness behind the safety")
        )
    if not parts:
        return None
    return (
        "- **Behind the safety filter** (collisions counted from the true trajectories, Wilson "
        "95% upper bound): " + ". ".join(parts)
    )


def worst_case_answer(loaded: Loaded, links: Links, every: bool = False) -> str | None:
    """Every stored falsification: what the search found, per controller."""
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


ANSWERS: list[Finding] = [
    certified_answer,
    frontier_answer,
    worst_case_answer,
    safety_answer,
    paper_answer,
    filter_answer,
    zonotope_answer,
    payoff_answer,
    failures_answer,
]


def answer(loaded: Loaded, links: Links) -> str:
    """The README's answer bullets (at most MAX_BULLETS), from the stored studies."""
    bullets = [b for b in (fn(loaded, links, False) for fn in ANSWERS) if b][:MAX_BULLETS]
    return "\n".join(bullets) if bullets else "No stored studies yet: run `make results`."
