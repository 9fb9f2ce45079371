"""The choices a finding states, computed: a controller's worst scene, a scene's worst
controller and its controllers by success, each controller's clearance range over scenes, the
test of one pair among all of a scene's, the clearest payoff, and the zonotope study with the
most discordant trials."""

from __future__ import annotations

from typing import NamedTuple

import pandas as pd

from smfbench.analysis.rates import Paired, all_pairs, paired
from smfbench.analysis.studies import Payoff, counts, label, success_rate, zonotope_of
from smfbench.store.loading import NavStudy


def worst_scene(scenes: list[NavStudy], name: str) -> NavStudy | None:
    """The scene where `name` succeeds least (ties: by label); None when it does not run
    in every scene or succeeds in every trial there."""
    if not scenes or not all(name in s.controllers for s in scenes):
        return None
    worst = min(scenes, key=lambda s: (success_rate(s, name), s.label))
    return worst if success_rate(worst, name) < 1.0 else None


def worst_controller(study: NavStudy, controllers) -> str:
    """The controller of `controllers` that succeeds least in the study (ties: by name)."""
    return min(controllers, key=lambda c: (success_rate(study, c), c))


def by_success(study: NavStudy) -> list[str]:
    """The study's controllers by success rate, highest first (ties: by name)."""
    return sorted(study.controllers, key=lambda c: (-success_rate(study, c), c))


def clearance_ranges(
    trials: list[pd.DataFrame], controllers: list[str]
) -> list[tuple[str, float, float]]:
    """Per controller: (controller, lowest, highest) of its mean minimum clearance per scene."""
    out = []
    for c in controllers:
        means = [float(t.loc[t["controller"] == c, "min_clearance_m"].mean()) for t in trials]
        out.append((c, min(means), max(means)))
    return out


def pair_test(study: NavStudy, a: str, b: str) -> tuple | None:
    """The row of all_pairs of the study's controllers (Holm over every pair) testing a against
    b, None without one."""
    pairs = all_pairs(study.trials, study.controllers).itertuples()
    return next((t for t in pairs if {t.controller_a, t.controller_b} == {a, b}), None)


class Clearest(NamedTuple):
    """The payoff win on collisions with the lowest Holm p: its setting, controller, Holm p,
    and the controller's and the baseline's collisions in the setting's n trials."""

    label: str
    controller: str
    p_holm: float
    collisions: int
    baseline_collisions: int
    n: int


def clearest_payoff(found: Payoff, baseline: str) -> Clearest | None:
    """The significant win on collisions with the lowest Holm p (ties: by label)."""
    safer = [t for t in found.wins.itertuples() if t.what == "fewer collisions"]
    if not safer:
        return None
    t = min(safer, key=lambda t: (t.p_holm, t.label))
    _, col, n = counts(found.studies[t.label], t.controller)
    _, col_base, _ = counts(found.studies[t.label], baseline)
    return Clearest(t.label, t.controller, t.p_holm, col, col_base, n)


def zonotope_tests(studies: list[NavStudy], smf: str) -> list[tuple[NavStudy, Paired]]:
    """Per zonotope study: the paired test of its zonotopic SMF-MPC against `smf` on success."""
    return [(s, paired(s.trials, str(zonotope_of(s)), smf)) for s in studies]


def most_discordant(tests: list[tuple[NavStudy, Paired]]) -> tuple[NavStudy, Paired]:
    """The zonotope study whose test has the most discordant trials (ties: the greatest label)."""
    return max(tests, key=lambda st: (st[1].a_only + st[1].b_only, label(st[0])))
