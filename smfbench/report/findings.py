"""What the README's answer (answer.py) and REPORT.md's narrative (narrative.py) both say: the
studies a finding speaks about and one wording per finding, every figure computed."""

from __future__ import annotations

from typing import NamedTuple

import pandas as pd

from smfbench.analysis.causes import failures
from smfbench.analysis.certified import choices_frame, points_frame, verdict_frame
from smfbench.analysis.certify import CERTIFIED, EXCEEDS
from smfbench.analysis.payoff import payoff_tests, significant
from smfbench.analysis.rates import Paired, paired
from smfbench.analysis.safety import safety_totals
from smfbench.analysis.summaries import controller_rate
from smfbench.config.presets import PAPER
from smfbench.config.schema import SMFParams
from smfbench.estimators.registry import is_set
from smfbench.report.safety_sections import safety_rows
from smfbench.report.sections import FILTERS
from smfbench.sets import Box, Ellipsoid, Zonotope
from smfbench.store.facts import variants
from smfbench.store.loading import (
    CertifiedData,
    FilterStudy,
    Loaded,
    MapData,
    NavStudy,
    load_causes,
)

SET_TYPES = (Ellipsoid.kind, Zonotope.kind, Box.kind)
FAMILIES = ("bias", "drift", "adversarial")  # bounded noise that is not white (issue 8)
PAPER_SMF_MIXED = 0.80  # the paper: SMF-MPC stays above 80% under mixed noise
STATES = ("rmse_px", "rmse_py", "rmse_theta", "rmse_v")  # the four states (not rmse_pos)
OUTCOME_WORDS = {  # outcome -> (one, many)
    "reached": ("reached", "reached"),
    "collision": ("collision", "collisions"),
    "timeout": ("timeout", "timeouts"),
    "out_of_bounds": ("out of bounds", "out of bounds"),
    "error": ("error", "errors"),
}


def pct(k: int, n: int) -> str:
    return f"{100.0 * k / n:.0f}%" if n else "-"


def outcomes(k: int, outcome: str) -> str:
    """`1 collision`, `2 collisions`, `63 out of bounds`."""
    one, many = OUTCOME_WORDS.get(outcome, (outcome, outcome))
    return f"{k} {one if k == 1 else many}"


def label(study: NavStudy) -> str:
    """The study's folder, with its sweep's or map's folder for a sweep point or map cell."""
    parent = study.path.parent
    if (parent / "sweep.json").is_file() or (parent / "map.json").is_file():
        return f"{parent.name}/{study.path.name}"
    return study.label


def counts(study: NavStudy, name: str) -> tuple[int, int, int]:
    """(reached, collisions, n) of one controller."""
    grp = study.trials[study.trials["controller"] == name]
    return int(grp["success"].sum()), int((grp["outcome"] == "collision").sum()), len(grp)


def success_rate(study: NavStudy, name: str) -> float:
    return controller_rate(study.trials, name).rate


def rate_ci(study: NavStudy, name: str) -> str:
    """`78% (69-85%)`: a controller's success rate with its Wilson 95% interval."""
    k, n, lo, hi = controller_rate(study.trials, name)
    return f"{pct(k, n)} ({100 * lo:.0f}-{100 * hi:.0f}%)"


def paired_on(study: NavStudy, a: str, b: str, flag: str = "success") -> Paired:
    """The exact McNemar test of a and b on `flag` (analysis.rates.paired)."""
    return paired(study.trials, a, b, flag)


def _sweep_points(loaded: Loaded) -> list[NavStudy]:
    return [p.study for sw in loaded.sweeps for p in sw.points]


def paper_scenes(loaded: Loaded) -> list[NavStudy]:
    """Navigation studies that run exactly the paper's three controllers (config.presets.PAPER)."""
    return [s for s in loaded.navigation if set(s.controllers) == set(PAPER)]


def smf_type(study: NavStudy) -> list[str]:
    """The paper's SMF-MPC of a study and the controllers that differ from it only in the
    set-membership filter's parameters (its set, its outlier rule), the paper's first."""
    return variants(study.meta.get("controllers") or [], PAPER.smf)


def zonotope_of(study: NavStudy) -> str | None:
    """The controller a zonotope study adds to the paper's three (issue 13): an SMF-type
    controller on a zonotope; None when the study is not such a comparison."""
    extra = [c for c in study.controllers if c not in PAPER]
    if len(extra) != 1 or not set(PAPER) <= set(study.controllers):
        return None
    f = study.facts.get(extra[0])
    on_zonotope = f is not None and f.set_type == Zonotope.kind
    return extra[0] if on_zonotope and extra[0] in smf_type(study) else None


def meas_type(study: NavStudy) -> str:
    return str(study.noise.get("type"))


def family_studies(loaded: Loaded) -> list[NavStudy]:
    """Navigation studies (and sweep points) under the bounded non-white families."""
    return [s for s in loaded.navigation + _sweep_points(loaded) if meas_type(s) in FAMILIES]


def zono_studies(loaded: Loaded) -> list[NavStudy]:
    """Studies (and sweep points) comparing SMF-MPC on both sets with UKF-MPC and R-MPC."""
    return [s for s in loaded.navigation + _sweep_points(loaded) if zonotope_of(s) is not None]


def filter_rows(
    study: FilterStudy, filters: tuple[str, ...] = FILTERS, noises: list[str] | None = None
) -> list[tuple]:
    """(noise, one summary row per filter) for every noise with all the filters, in the given
    noise order (default: the config's)."""
    df = study.summary
    if noises is None:
        noises = study.meta.get("config", {}).get("noise_types") or sorted(df["noise"].unique())
    out = []
    for noise in noises:
        rows = [df[(df["filter"] == f) & (df["noise"] == noise)] for f in filters]
        if all(len(r) for r in rows):
            out.append((noise, *(r.iloc[0].to_dict() for r in rows)))
    return out


def set_filters(study: FilterStudy) -> tuple[str, str, str] | None:
    """The study's first filter on an ellipsoid, first on a zonotope and first on a covariance
    box (the zonotope comparison, issue 13); None without all three."""
    facts = study.facts.values()
    first = [next((f.name for f in facts if f.set_type == k), None) for k in SET_TYPES]
    return None if None in first else (first[0], first[1], first[2])


def outlier_twins(study: FilterStudy) -> list[tuple[str, str]]:
    """(set filter under the default outlier rule, the same filter under another rule), in the
    study's order."""
    entries = [e for e in study.meta.get("filters") or [] if is_set(str(e.get("estimator")))]
    by_name = {str(e["name"]): e for e in entries}
    default = SMFParams().outliers

    def but_rule(e: dict) -> dict:
        return {k: v for k, v in e["smf"].items() if k != "outliers"}

    return [
        (str(a["name"]), b)
        for a in entries
        if a["smf"]["outliers"] == default
        for b in variants(entries, str(a["name"]))[1:]
        if by_name[b]["smf"]["outliers"] != default and but_rule(by_name[b]) == but_rule(a)
    ]


def centre_wins(rows: list[tuple[str, dict, dict]]) -> tuple[int, int]:
    """(pairs where the SMF's centre has the lower RMSE than the UKF's mean, (state, noise)
    pairs) over filter_rows."""
    wins = sum(float(s[c]) < float(u[c]) for _, s, u in rows for c in STATES)
    return wins, len(rows) * len(STATES)


def containment(rows: list[tuple[str, dict, dict]]) -> str | None:
    """`gaussian 100%, mixed 77% (every step under gaussian; not under mixed)`: per noise the
    share of steps with the true state in the SMF's set, then where it held at every step."""
    got = [
        (noise, float(s["containment_rate"]))
        for noise, s, _ in rows
        if s.get("containment_rate") == s.get("containment_rate")
    ]
    if not got:
        return None
    cells = ", ".join(f"{noise} {100 * r:.0f}%" for noise, r in got)
    held = [noise for noise, r in got if r == 1.0]
    missed = [noise for noise, r in got if r < 1.0]
    said = [f"every step under {_and(held)}"] if held else []
    said += [f"not under {_and(missed)}"] if missed else []
    return f"{cells} ({'; '.join(said)})"


def _and(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def safety_totals_of(m: MapData) -> pd.DataFrame:
    """The map's safety_rows summed per (bounded, controller) (analysis.safety.safety_totals)."""
    rows = safety_rows(m)
    return safety_totals(rows) if len(rows) else rows


def safety_phrase(r) -> str:
    """`smf_mpc_safe 1 collision in 1200 (<= 0.5%; 0 before a lapse of its certificate),
    arrives in 19%, lapsed in 43% of the trials`: one safety_totals row."""
    k = outcomes(int(r.collisions), "collision")
    text = f"{r.controller} {k} in {r.n} (<= {100 * r.collision_hi:.1f}%"
    if r.filtered:
        text += f"; {int(r.before_lapse)} before a lapse of its certificate"
    text += f"), arrives in {pct(int(r.reached), int(r.n))}"
    if r.filtered:
        text += f", lapsed in {pct(int(r.lapsed_trials), int(r.n))} of the trials"
    return text


def map_causes(m: MapData) -> pd.DataFrame | None:
    """Every cell's causes table of a map in one frame, None when no cell has one."""
    tables = [t for t in (load_causes(c.study.path) for c in m.cells) if t is not None]
    return pd.concat(tables, ignore_index=True) if tables else None


def failure_phrases(m: MapData, controllers: list[str]) -> list[str]:
    """Per controller with failed trials on a map: `smf_mpc fails 593 of 1800: 443 timeouts
    (most blocked, 88%), ...` (the leading cause where the causes are stored)."""
    trials = pd.concat([c.study.trials for c in m.cells])
    df = failures(trials, map_causes(m), controllers)
    out = []
    for ctrl, g in df.groupby("controller", sort=False):
        kinds = []
        for r in g.itertuples():
            text = outcomes(r.count, r.outcome)
            if r.top_cause is not None:
                text += f" (most {r.top_cause}, {pct(r.top_count, r.with_cause)})"
            kinds.append(text)
        out.append(f"{ctrl} fails {g['failed'].iloc[0]} of {g['n'].iloc[0]}: " + ", ".join(kinds))
    return out


class Payoff(NamedTuple):
    """Every payoff test (analysis.payoff.payoff_tests), those where the SMF-type controller is
    significantly better, how many favour UKF-MPC significantly, and each setting's study."""

    tests: pd.DataFrame
    wins: pd.DataFrame
    losses: int
    studies: dict[str, NavStudy]


def payoff(loaded: Loaded) -> Payoff | None:
    """Every stored setting's paired tests of an SMF-type controller against UKF-MPC, on
    collisions and on arrivals (exact McNemar), Holm-adjusted over all of them."""
    settings = list(loaded.navigation)
    for sw in loaded.sweeps:
        settings += [p.study for p in sw.points]
    for m in loaded.map_data():
        if m.kind != "filter" and not m.is_frontier:  # a frontier's cells are tunings
            settings += [c.study for c in m.cells]
    studies = {label(s): s for s in settings}
    tests = payoff_tests(
        [(k, s.trials, [c for c in smf_type(s) if c in s.controllers]) for k, s in studies.items()],
        PAPER.ukf,
    )
    if tests.empty:
        return None
    losses = len(significant(tests, better=False))
    return Payoff(tests, significant(tests, better=True), losses, studies)


class CertifiedSetting(NamedTuple):
    """One setting of a certified frontier: its certified choices (choices_frame rows, in the
    config's order), why none is certified (`none_certified_text`; "" when one is), and the
    held-out verdict (a verdict_frame row; None with fewer than two certified)."""

    setting: str
    certified: pd.DataFrame
    why_none: str
    verdict: tuple | None


def _span(lo: int, hi: int) -> str:
    return f"{lo:,}" if lo == hi else f"{lo:,}-{hi:,}"


def none_certified_text(choices: pd.DataFrame, cap: int) -> str:
    """Why a setting has no certified controller, from its rows of `choices_frame`: `1 exceeds
    the budget, 7 not resolved (1-2 collisions in 20-130 test trials: out of reach by the cap
    of 600)` (a count left out when 0)."""
    reason = choices["reason"]
    n_exceed = int((reason == EXCEEDS).sum())
    parts = (
        [f"{n_exceed} {'exceeds' if n_exceed == 1 else 'exceed'} the budget"] if n_exceed else []
    )
    out = choices[reason != EXCEEDS]
    if len(out):
        k, n = out["reason_collisions"].astype(int), out["reason_trials"].astype(int)
        events = "collision" if k.max() == 1 else "collisions"
        where = "at the cap" if n.min() >= cap else f"out of reach by the cap of {cap}"
        parts.append(
            f"{len(out)} not resolved ({_span(k.min(), k.max())} {events} in "
            f"{_span(n.min(), n.max())} test trials: {where})"
        )
    return ", ".join(parts)


def certified_settings(c: CertifiedData) -> list[CertifiedSetting]:
    """Per setting of a certified frontier, in the settings' order: what was certified."""
    choices = choices_frame(c.spec, points_frame(c.spec), c.held_out)
    verdicts = verdict_frame(c.held_out, c.spec["design"]["alpha"])
    won = {int(v.ix): v for v in verdicts.itertuples()} if len(verdicts) else {}
    out = []
    cap = int(c.spec["design"]["cap"])
    for ix, g in choices.groupby("ix", sort=True):
        ok = g[g["reason"] == CERTIFIED]
        why = "" if len(ok) else none_certified_text(g, cap)
        out.append(CertifiedSetting(c.setting(ix), ok, why, won.get(ix)))
    return out
