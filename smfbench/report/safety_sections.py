"""Map tables of the predictive safety filter (issue 19, docs/safety.md): per cell, the safety
(collisions from the true trajectories, with the Wilson 95% upper bound, and how many came after
a lapse of the certificate) and the liveness (arrivals, timeouts, overrides) of every controller
behind the filter, and each against its unfiltered self on the same trials (exact McNemar,
Holm over the rows of the table)."""

from __future__ import annotations

import math

import pandas as pd

from smfbench.analysis.rates import with_holm
from smfbench.analysis.safety import (
    against_base,
    against_other_model,
    filtered_with_base,
    is_bounded,
    safety_summary,
)
from smfbench.report.map_sections import axes_cells, in_cell
from smfbench.report.table import Section, fmt_p, table
from smfbench.store.loading import MapCell, MapData
from smfbench.store.pairing import additive_twin


def filter_pairs(m: MapData) -> list[tuple[str, str | None]]:
    """(filtered controller, its unfiltered twin) of a navigation map, from the facts."""
    if m.kind == "filter" or not any("safety_overrides" in c.study.trials for c in m.cells):
        return []
    return filtered_with_base(m.facts, m.controllers)


def _in_cell(c: MapCell, df: pd.DataFrame) -> pd.DataFrame:
    """df with the cell's x, y, name and boundedness as its first columns."""
    out = in_cell(c, df)
    out.insert(3, "bounded", is_bounded(c.study.meta.get("config", {})))
    return out


def _per_cell(m: MapData, frame_of) -> pd.DataFrame:
    """frame_of(cell trials, pairs) for every cell, with its x, y, name and boundedness first."""
    pairs = filter_pairs(m) if not m.is_frontier else []
    frames = [_in_cell(c, frame_of(c.study.trials, pairs)) for c in (m.cells if pairs else [])]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def safety_rows(m: MapData) -> pd.DataFrame:
    """Per cell, every controller behind the filter and its unfiltered twin: safety_summary.
    Empty for a frontier: its cells are tunings, each scale its own controller."""
    return _per_cell(m, safety_summary)


def pair_rows(m: MapData) -> pd.DataFrame:
    """Per cell, each filtered controller against its unfiltered twin (against_base), Holm over
    the rows on arrivals and on collisions apart."""
    df = _per_cell(m, against_base).drop(columns=["bounded"], errors="ignore")
    if len(df):
        df = with_holm(
            with_holm(df, "p_reached", "p_reached_holm"), "p_collisions", "p_collisions_holm"
        )
    return df


def motion_rows(m: MapData, twin: MapData) -> pd.DataFrame:
    """Per cell, every controller of the motion map under `motion` against itself under
    `additive` (the twin map) on the trials both ran (against_other_model); Holm over the rows
    on arrivals."""
    frames = []
    other = {c.name: c for c in twin.cells}
    behind = {n for n, _ in filter_pairs(m)}
    for c in m.cells:
        if c.name not in other:
            continue
        t = other[c.name].study.trials
        frames.append(
            _in_cell(c, against_other_model(c.study.trials, t, c.study.controllers, behind))
        )
    df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    return with_holm(df, "p_reached", "p_reached_holm") if len(df) else df


def motion_section(m: MapData, maps: list[MapData]) -> list[Section]:
    """The table of a `motion` map against its additive twin ([] without a twin)."""
    twin = additive_twin(m, maps)
    if twin is None:
        return []
    df = motion_rows(m, twin)
    if df.empty:
        return []
    title = (
        f"Map {m.label} against {twin.label}: every controller under process noise that "
        "scales with motion against itself under additive process noise, on the same trials "
        "(the same scenes and measurement noise; motion / additive; exact McNemar on "
        f"arrivals, Holm over the {len(df)} rows)"
    )
    cells = [
        *axes_cells(m),
        ("controller", "controller"),
        ("bounded", lambda r: "yes" if r.bounded else "no"),
        ("pairs", "pairs"),
        ("reached", lambda r: f"{r.reached_motion} / {r.reached_additive}"),
        ("Holm p (reached)", lambda r: fmt_p(r.p_reached_holm)),
        ("collisions", lambda r: f"{r.collisions_motion} / {r.collisions_additive}"),
        ("lapsed trials", lambda r: _pair(r.lapsed_motion, r.lapsed_additive)),
    ]
    return [table("map_safety_motion_vs_additive", title, df, cells, left=3, nulls=True)]


def _pair(a, b) -> str:
    """`3 / 1`, or "-" for a controller without the filter's columns."""
    return "-" if a is None else f"{int(a)} / {int(b)}"


def _opt(v, fmt: str) -> str:
    """A number of the table, or "-" for an unfiltered controller's empty filter column."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return format(int(v) if fmt == "d" else float(v), fmt)


def safety_sections(m: MapData, maps: list[MapData] | None = None) -> list[Section]:
    """The two safety-filter tables of a map with filtered controllers ([] without); for a map
    under `motion` with an additive twin among `maps`, a third: each controller against itself
    under additive noise (motion_section)."""
    df = safety_rows(m)
    if df.empty:
        return []
    more = motion_section(m, maps or [])
    first = table(
        "map_safety",
        f"Map {m.label}: safety and liveness behind the safety filter, per cell: collisions from "
        "the true trajectories (Wilson 95% upper bound), those after a lapse of the certificate, "
        "arrivals, timeouts, exits, overrides per trial, the longest run of overrides, trials "
        "with a lapse (bounded: the noise never exceeds the bounds the filter is given)",
        df,
        [
            *axes_cells(m),
            ("controller", "controller"),
            ("bounded", lambda r: "yes" if r.bounded else "no"),
            ("n", "n"),
            ("collisions", lambda r: f"{r.collisions} (<= {100 * r.collision_hi:.1f}%)"),
            ("after a lapse", lambda r: _opt(r.collisions_after_lapse, "d")),
            ("reached", "reached"),
            ("timeout", "timeout"),
            ("out of bounds", "out_of_bounds"),
            ("overrides", lambda r: _opt(r.overrides_mean, ".1f")),
            ("max run", lambda r: _opt(r.max_run, "d")),
            ("lapsed trials", lambda r: _opt(r.lapsed_trials, "d")),
        ],
        left=3,
        nulls=True,
    )
    pairs = pair_rows(m)
    if pairs.empty:
        return [first, *more]
    second = table(
        "map_safety_pairs",
        f"Map {m.label}: each filtered controller against its unfiltered self on the same trials "
        f"(exact McNemar, Holm over the {len(pairs)} rows, each column apart)",
        pairs,
        [
            *axes_cells(m),
            ("filtered vs unfiltered", lambda r: f"{r.filtered} vs {r.unfiltered}"),
            ("pairs", "pairs"),
            ("reached", lambda r: f"{r.reached_filtered} / {r.reached_unfiltered}"),
            ("Holm p (reached)", lambda r: fmt_p(r.p_reached_holm)),
            ("collisions", lambda r: f"{r.collisions_filtered} / {r.collisions_unfiltered}"),
            ("Holm p (collisions)", lambda r: fmt_p(r.p_collisions_holm)),
            ("timeouts", lambda r: f"{r.timeout_filtered} / {r.timeout_unfiltered}"),
        ],
        left=3,
    )
    return [first, second, *more]
