"""The recurring phrases of the findings (answer.py, narrative.py), every figure computed (the
studies they speak about: analysis/studies.py)."""

from __future__ import annotations

from smfbench.analysis import filters
from smfbench.analysis.map_frames import map_failures
from smfbench.analysis.summaries import controller_rate
from smfbench.report.sections import OUTCOME_WORDS
from smfbench.store.loading import MapData, NavStudy

PAPER_SMF_MIXED = 0.80  # the paper: SMF-MPC stays above 80% under mixed noise


def pct(k: int, n: int) -> str:
    return f"{100.0 * k / n:.0f}%" if n else "-"


def outcomes(k: int, outcome: str) -> str:
    """`1 collision`, `2 collisions`, `63 out of bounds`."""
    one, many = OUTCOME_WORDS.get(outcome, (outcome, outcome))
    return f"{k} {one if k == 1 else many}"


def rate_ci(study: NavStudy, name: str) -> str:
    """`78% (69-85%)`: a controller's success rate with its Wilson 95% interval."""
    k, n, lo, hi = controller_rate(study.trials, name)
    return f"{pct(k, n)} ({100 * lo:.0f}-{100 * hi:.0f}%)"


def containment(rows: list[tuple[str, dict, dict]]) -> str | None:
    """`gaussian 100%, mixed 77% (every step under gaussian; not under mixed)`: per noise the
    share of steps with the true state in the SMF's set, then where it held at every step."""
    got = filters.contained(rows)
    if not got:
        return None
    cells = ", ".join(f"{noise} {100 * r:.0f}%" for noise, r in got)
    held, missed = filters.held_or_missed(got)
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
    out = []
    for ctrl, g in map_failures(m, controllers).groupby("controller", sort=False):
        kinds = []
        for r in g.itertuples():
            text = outcomes(r.count, r.outcome)
            if r.top_cause is not None:
                text += f" (most {r.top_cause}, {pct(r.top_count, r.with_cause)})"
            kinds.append(text)
        out.append(f"{ctrl} fails {g['failed'].iloc[0]} of {g['n'].iloc[0]}: " + ", ".join(kinds))
    return out
