"""The pieces of the findings (answer.py, narrative.py): the studies a finding speaks about,
its counts and its recurring phrases, every figure computed."""

from __future__ import annotations

from typing import NamedTuple

import pandas as pd

from smfbench.analysis import filters, roles
from smfbench.analysis.causes import failures
from smfbench.analysis.payoff import payoff_tests, significant
from smfbench.analysis.summaries import controller_rate
from smfbench.config.presets import PAPER
from smfbench.report.sections import FILTERS, OUTCOME_WORDS
from smfbench.store.loading import (
    FilterStudy,
    Loaded,
    MapData,
    NavStudy,
)

FAMILIES = ("bias", "drift", "adversarial")  # bounded noise that is not white (issue 8)
PAPER_SMF_MIXED = 0.80  # the paper: SMF-MPC stays above 80% under mixed noise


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


def paper_scenes(loaded: Loaded) -> list[NavStudy]:
    """Navigation studies that run exactly the paper's three controllers (config.presets.PAPER)."""
    return [s for s in loaded.navigation if set(s.controllers) == set(PAPER)]


def zonotope_of(study: NavStudy) -> str | None:
    """analysis.roles.zonotope_added of a study."""
    return roles.zonotope_added(study.controllers, study.meta.get("controllers") or [], study.facts)


def _with_points(loaded: Loaded) -> list[NavStudy]:
    return loaded.navigation + [p.study for sw in loaded.sweeps for p in sw.points]


def family_studies(loaded: Loaded) -> list[NavStudy]:
    """Navigation studies (and sweep points) under the bounded non-white families."""
    return [s for s in _with_points(loaded) if str(s.noise.get("type")) in FAMILIES]


def zono_studies(loaded: Loaded) -> list[NavStudy]:
    """Studies (and sweep points) comparing SMF-MPC on both sets with UKF-MPC and R-MPC."""
    return [s for s in _with_points(loaded) if zonotope_of(s) is not None]


def filter_rows(
    study: FilterStudy, chosen: tuple[str, ...] = FILTERS, noises: list[str] | None = None
) -> list[tuple]:
    """analysis.filters.filter_rows of a filter study, in the given noise order (default: the
    config's)."""
    df = study.summary
    if noises is None:
        noises = study.meta.get("config", {}).get("noise_types") or sorted(df["noise"].unique())
    return filters.filter_rows(df, chosen, noises)


def containment(rows: list[tuple[str, dict, dict]]) -> str | None:
    """`gaussian 100%, mixed 77% (every step under gaussian; not under mixed)`: per noise the
    share of steps with the true state in the SMF's set, then where it held at every step."""
    got = filters.contained(rows)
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


def failure_phrases(m: MapData, controllers: list[str]) -> list[str]:
    """Per controller with failed trials on a map: `smf_mpc fails 593 of 1800: 443 timeouts
    (most blocked, 88%), ...` (the leading cause where the causes are stored)."""
    trials = pd.concat([c.study.trials for c in m.cells])
    df = failures(trials, m.causes(), controllers)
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
    settings = _with_points(loaded)
    for m in loaded.map_data():
        if m.kind != "filter" and not m.is_frontier:  # a frontier's cells are tunings
            settings += [c.study for c in m.cells]
    studies = {label(s): s for s in settings}
    tests = payoff_tests(
        [
            (
                k,
                s.trials,
                [c for c in roles.smf_type(s.meta.get("controllers") or []) if c in s.controllers],
            )
            for k, s in studies.items()
        ],
        PAPER.ukf,
    )
    if tests.empty:
        return None
    losses = len(significant(tests, better=False))
    return Payoff(tests, significant(tests, better=True), losses, studies)
