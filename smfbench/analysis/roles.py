"""Which stored controllers and filters play which part in a comparison, read from their
resolved entries and facts (never from their names): the paper's SMF-MPC and its variants in
the set-membership filter's parameters, the controller a zonotope study adds to the paper's
three, a filter study's first filter on each set type, and its outlier-rule twins, the pair a
map compares unless told, each tube controller with the controller it extends."""

from __future__ import annotations

from smfbench.config.presets import PAPER
from smfbench.config.schema import SMFParams
from smfbench.estimators.registry import is_set
from smfbench.sets import Box, Ellipsoid, Zonotope
from smfbench.store.facts import ControllerFacts, set_and_box, variants

SET_TYPES = (Ellipsoid.kind, Zonotope.kind, Box.kind)


def smf_type(entries: list[dict]) -> list[str]:
    """The paper's SMF-MPC among resolved controller entries and the controllers that differ
    from it only in the set-membership filter's parameters (its set, its outlier rule), the
    paper's first; [] without it."""
    return variants(entries, PAPER.smf)


def zonotope_added(
    controllers: list[str], entries: list[dict], facts: dict[str, ControllerFacts]
) -> str | None:
    """The controller a zonotope study adds to the paper's three (issue 13): an SMF-type
    controller on a zonotope; None when the controllers are not such a comparison."""
    extra = [c for c in controllers if c not in PAPER]
    if len(extra) != 1 or not set(PAPER) <= set(controllers):
        return None
    f = facts.get(extra[0])
    on_zonotope = f is not None and f.set_type == Zonotope.kind
    return extra[0] if on_zonotope and extra[0] in smf_type(entries) else None


def set_filters(facts: dict[str, ControllerFacts]) -> tuple[str, str, str] | None:
    """The first filter on an ellipsoid, the first on a zonotope and the first on a covariance
    box (the zonotope comparison, issue 13); None without all three."""
    first = [next((f.name for f in facts.values() if f.set_type == k), None) for k in SET_TYPES]
    return None if None in first else (first[0], first[1], first[2])


def outlier_twins(entries: list[dict]) -> list[tuple[str, str]]:
    """(set filter under the default outlier rule, the same filter under another rule) among
    a filter study's entries, in their order."""
    entries = [e for e in entries if is_set(str(e.get("estimator")))]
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


def default_pair(facts: dict[str, ControllerFacts], common) -> tuple[str, str] | None:
    """The pair a map's report compares unless told, among the controllers every cell has
    (`common`; `facts` of those): the first unfiltered one on an ellipsoidal set against the
    first unfiltered one on a covariance box (the paper's SMF-MPC against UKF-MPC), else the
    first filtered controller against its unfiltered twin, else the first two by name; None
    with fewer than two."""
    pair = set_and_box(facts, list(facts))
    if pair is not None:
        return pair
    for f in sorted(facts.values(), key=lambda f: f.name):
        if f.filtered and f.base in common:
            return f.name, f.base
    names = sorted(common)
    return (names[0], names[1]) if len(names) >= 2 else None


def tube_pairs(facts: dict[str, ControllerFacts], present) -> list[tuple[str, str]]:
    """Each tube controller with the controller it extends (ControllerFacts.extends), both
    in `present`."""
    present = set(present)
    return [
        (f.name, f.extends)
        for f in facts.values()
        if f.extends is not None and f.name in present and f.extends in present
    ]
