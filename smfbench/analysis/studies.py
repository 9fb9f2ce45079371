"""Which loaded studies a finding speaks about (the paper's scenes, the bounded noise that is not
white, the zonotope studies, the ablations, the widest filter study, the navigation maps) and
the payoff tests over every stored setting."""

from __future__ import annotations

from typing import NamedTuple

import pandas as pd

from smfbench.analysis import roles
from smfbench.analysis.payoff import payoff_tests, significant
from smfbench.analysis.summaries import controller_rate
from smfbench.config.presets import PAPER
from smfbench.store.loading import FilterStudy, Loaded, MapData, NavStudy

FAMILIES = ("bias", "drift", "adversarial")  # bounded noise that is not white (issue 8)


def label(study: NavStudy) -> str:
    """The study's folder, with its sweep's or map's folder for a sweep point or map cell."""
    if study.grid:
        return f"{study.path.parent.name}/{study.path.name}"
    return study.label


def counts(study: NavStudy, name: str) -> tuple[int, int, int]:
    """(reached, collisions, n) of one controller."""
    grp = study.trials[study.trials["controller"] == name]
    return int(grp["success"].sum()), int((grp["outcome"] == "collision").sum()), len(grp)


def success_rate(study: NavStudy, name: str) -> float:
    """One controller's share of successful trials."""
    return controller_rate(study.trials, name).rate


def paper_scenes(loaded: Loaded) -> list[NavStudy]:
    """Navigation studies that run exactly the paper's three controllers (config.presets.PAPER)."""
    return [s for s in loaded.navigation if set(s.controllers) == set(PAPER)]


def zonotope_of(study: NavStudy) -> str | None:
    """analysis.roles.zonotope_added of a study."""
    return roles.zonotope_added(study.controllers, study.meta.get("controllers") or [], study.facts)


def with_points(loaded: Loaded) -> list[NavStudy]:
    """The navigation studies and every sweep point's study."""
    return loaded.navigation + [p.study for sw in loaded.sweeps for p in sw.points]


def family_studies(loaded: Loaded) -> list[NavStudy]:
    """Navigation studies (and sweep points) under the bounded non-white families."""
    return [s for s in with_points(loaded) if str(s.noise.get("type")) in FAMILIES]


def zono_studies(loaded: Loaded) -> list[NavStudy]:
    """Studies (and sweep points) comparing SMF-MPC on both sets with UKF-MPC and R-MPC."""
    return [s for s in with_points(loaded) if zonotope_of(s) is not None]


def ablations(loaded: Loaded) -> list[NavStudy]:
    """Navigation studies of other controllers than the paper's, not a family or zonotope one."""
    special = {id(s) for s in family_studies(loaded) + zono_studies(loaded)}
    return [
        s for s in loaded.navigation if set(s.controllers) != set(PAPER) and id(s) not in special
    ]


def navigation_maps(loaded: Loaded) -> list[MapData]:
    """The stored maps of navigation studies (no filter map, no frontier)."""
    return [m for m in loaded.map_data() if m.kind != "filter" and not m.is_frontier]


def widest_filter_study(studies: list[FilterStudy], rows) -> FilterStudy | None:
    """The filter study with most `rows(study)`; among equals one on the paper's additive plant,
    then the last by name."""

    def additive(s) -> bool:
        process = s.meta.get("config", {}).get("noise", {}).get("process", {})
        return process.get("model", "additive") == "additive"

    return max(studies, key=lambda s: (len(rows(s)), additive(s), s.path.name), default=None)


class Payoff(NamedTuple):
    """Every payoff test (analysis.payoff.payoff_tests), those where the SMF-type controller is
    significantly better, how many favour UKF-MPC significantly, and each setting's study."""

    tests: pd.DataFrame
    wins: pd.DataFrame
    losses: int
    studies: dict[str, NavStudy]


def payoff(loaded: Loaded) -> Payoff | None:
    """Every stored setting's paired tests of an SMF-type controller against UKF-MPC, on
    collisions and on arrivals (exact McNemar), Holm-adjusted over all of them (a frontier's
    cells are tunings, left out)."""
    settings = with_points(loaded) + [c.study for m in navigation_maps(loaded) for c in m.cells]
    studies = {label(s): s for s in settings}
    smf_type = {k: roles.smf_type(s.meta.get("controllers") or []) for k, s in studies.items()}
    tests = payoff_tests(
        [(k, s.trials, [c for c in smf_type[k] if c in s.controllers]) for k, s in studies.items()],
        PAPER.ukf,
    )
    if tests.empty:
        return None
    losses = len(significant(tests, better=False))
    return Payoff(tests, significant(tests, better=True), losses, studies)
