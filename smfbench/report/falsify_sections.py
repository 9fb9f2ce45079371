"""The report of a stored falsification: its tables (analysis/falsify.py's frames, formatted).

Wording: a search that found nothing says "no counterexample found in N episodes", never
"safe"; a filtered controller with a guaranteed set that collided while certified is a failed
proof and says so.
"""

from __future__ import annotations

import pandas as pd

from smfbench.analysis.falsify import (
    BOUNDED_FAMILIES,
    FAILED,
    HEURISTIC,
    against_baseline,
    beside_monte_carlo,
    cross_matrix,
    falsification_rates,
    monte_carlo_rates,
    proof_state,
    worst_case,
)
from smfbench.analysis.studies import navigation_maps
from smfbench.report.table import Section, colon, fmt_p, of, slash, table
from smfbench.store.loading import FalsifyData, Loaded

PROOF_WORDS = {FAILED: "**FAILED PROOF** ", HEURISTIC: "(heuristic set) "}  # the rates table


def guaranteed(fd: FalsifyData, controller: str) -> bool:
    """Whether the controller's certificate rests on a guaranteed set (from its facts)."""
    f = fd.facts.get(controller)
    return f is not None and f.guaranteed


def _m(v) -> str:
    return "" if v is None or pd.isna(v) else f"{v:+.3f}"


def _episodes(v) -> str:
    return "" if v is None or pd.isna(v) else f"{v:g}"


def rates_section(fd: FalsifyData) -> Section:
    df = falsification_rates(fd.searches, fd.order)

    def found(r) -> str:
        text = f"{r.falsified}/{r.searches} ({100 * r.rate_lo:.0f}-{100 * r.rate_hi:.0f}%)"
        if r.falsified == 0:
            text += f"; no counterexample found in {r.episodes} episodes"
        return text

    def proof(r) -> str:
        if not r.filtered:
            return ""
        v = int(r.violated_before_lapse)
        word = PROOF_WORDS.get(proof_state(v, guaranteed(fd, r.controller)), "")
        return f"{word}{v}/{r.searches} (worst {_m(r.worst_cert_robustness_m)})"

    return table(
        f"falsify_rates[{fd.label}]",
        f"Falsification `{fd.label}`: per setting, controller and optimizer, the scenes where a "
        f"search of at most {int(df['budget'].max()) if len(df) else 0} episodes found a collision "
        "or exit (Wilson 95%), the median episodes to the first, the worst robustness (least true "
        "clearance, m; negative: a collision or exit), the episodes run; for a filtered "
        "controller the scenes where one was found while its certificate covered the step and "
        "the worst robustness before a lapse",
        df,
        [("setting", "setting_label"), ("controller", "controller"), ("optimizer", "optimizer")]
        + [("falsified scenes", found)]
        + [("median episodes to falsify", of(_episodes, "median_episodes_to_falsify"))]
        + [("worst robustness (m)", of(_m, "worst_robustness_m")), ("episodes", "episodes")]
        + [("collisions before a lapse", proof)],
        left=3,
    )


def monte_carlo_section(fd: FalsifyData, loaded: Loaded | None) -> Section | None:
    maps = [] if loaded is None else navigation_maps(loaded)
    cells = [
        (m.path.name, c.study.meta.get("config", {}), c.study.trials) for m in maps for c in m.cells
    ]
    mc = monte_carlo_rates(fd.meta.get("settings") or [], fd.order, cells)
    if mc.empty:
        return None
    rates = falsification_rates(fd.searches, fd.order)
    first, rows = rates["optimizer"].iloc[0], []
    for r, cells in beside_monte_carlo(rates, mc):
        by = {c.family: f"{c.collisions_or_exits}/{c.trials}" for c in cells.itertuples()}
        rows.append([r.setting_label, r.controller, f"{r.falsified}/{r.searches}"])
        rows[-1] += [by.get(f, "") for f in BOUNDED_FAMILIES]
        rows[-1] += [", ".join(sorted(set(cells["map"])))]
    if not rows:
        return None
    return Section(
        f"falsify_monte_carlo[{fd.label}]",
        f"Falsification `{fd.label}` beside Monte Carlo: scenes falsified by {first} against the "
        "collisions or exits of the stored maps' trials on the same scenes and bounds, per "
        "bounded noise family (every one inside the searched box)",
        ["setting", "controller", f"falsified ({first})", *(f"MC {f}" for f in BOUNDED_FAMILIES)]
        + ["map"],
        rows,
        mc,
        left=2,
    )


def baseline_section(fd: FalsifyData) -> Section | None:
    df = against_baseline(fd.searches)
    if df.empty:
        return None
    episodes = of(
        lambda a, b: slash(_episodes(a), _episodes(b)),
        "cma_median_episodes",
        "random_median_episodes",
    )
    worst = of(
        lambda a, b: slash(_m(a), _m(b)), "cma_worst_robustness_m", "random_worst_robustness_m"
    )
    return table(
        f"falsify_baseline[{fd.label}]",
        f"Falsification `{fd.label}`: CMA-ES against uniform random search with the same budget, "
        "paired by scene: scenes falsified by each, by one only (exact McNemar), median episodes "
        "to falsify, worst robustness, scenes where CMA-ES found the lower robustness",
        df,
        [("setting", "setting_label"), ("controller", "controller"), ("scenes", "scenes")]
        + [("falsified (cma / random)", of(slash, "cma_falsified", "random_falsified"))]
        + [("only cma : only random", of(colon, "only_cma", "only_random"))]
        + [("p", of(fmt_p, "p_mcnemar")), ("median episodes (cma / random)", episodes)]
        + [("worst robustness m (cma / random)", worst)]
        + [("cma lower", lambda r: f"{r.cma_lower_robustness}/{r.scenes}")],
        left=2,
    )


def cross_section(fd: FalsifyData) -> Section | None:
    df = cross_matrix(fd.cross, fd.order)
    if df.empty:
        return None
    return Section(
        f"falsify_cross[{fd.label}]",
        f"Falsification `{fd.label}`: every counterexample (the worst sequence of a search that "
        "found a collision or exit) replayed on every other controller, same scene and noise: "
        "replays that collided or left the workspace / replays, by the controller it was found on "
        "(rows) and replayed on (columns)",
        ["found on", *df.columns],
        [[src, *(str(v) for v in df.loc[src])] for src in df.index],
        df.reset_index(),
    )


def falsify_sections(fd: FalsifyData, loaded: Loaded | None = None) -> list[Section]:
    """Every table of a falsification (with the Monte Carlo rates of the maps in `loaded`)."""
    more = (monte_carlo_section(fd, loaded), baseline_section(fd), cross_section(fd))
    return [rates_section(fd), *(s for s in more if s is not None)]


def worst_case_finding(fd: FalsifyData, search: str = "cma", baseline: str = "random") -> str:
    """One sentence for the README and REPORT.md: per controller the searches that found a collision
    or exit (beside the baseline's), those that found none, and collisions while certified."""
    budget = int(fd.searches["budget"].max())
    found, none, proofs = [], [], []
    for r in worst_case(fd.searches, fd.order, search, baseline).itertuples():
        if r.falsified:
            base = r.baseline_falsified
            versus = "" if pd.isna(base) else f" (random search {int(base)})"
            found.append(f"{r.controller} {r.falsified} of {r.searches}{versus}")
        else:
            none.append(f"{r.controller} ({r.episodes} episodes)")
        if r.filtered:
            v = r.violated_before_lapse
            state = proof_state(v, guaranteed(fd, r.controller))
            what = f"least clearance while certified {r.worst_cert_robustness_m:+.3f} m"
            what = "its set is a heuristic: no proof" if state == HEURISTIC else what
            proofs.append(
                f"{'FAILED PROOF ' if state == FAILED else ''}{r.controller} {v} ({what})"
            )
    n_settings = fd.searches["setting"].nunique()
    scenes = fd.searches["scene"].nunique()
    parts = [
        f"`{fd.path.name}`: {scenes} scenes in each of {n_settings} setting"
        f"{'s' if n_settings > 1 else ''}, every noise sequence in the box of the bounds searched "
        f"by CMA-ES, at most {budget} episodes a search, against random search of the same budget"
    ]
    if found:
        parts.append("a collision or exit found on " + ", ".join(found) + " searches")
    if none:
        parts.append("no counterexample found for " + ", ".join(none))
    if proofs:
        parts.append(
            "collisions or exits while the certificate covered the step: " + "; ".join(proofs)
        )
    return "; ".join(parts)
