"""Map tables of the predictive safety filter (issue 19, docs/safety.md): per cell, the safety
(collisions from the true trajectories, with the Wilson 95% upper bound, and how many came after
a lapse of the certificate) and the liveness (arrivals, timeouts, overrides) of every controller
behind the filter, and each against its unfiltered self on the same trials (exact McNemar,
Holm over the rows of the table; analysis/map_frames.py computes them)."""

from __future__ import annotations

import math

from smfbench.analysis.map_frames import motion_rows, pair_rows, safety_rows
from smfbench.report.map_sections import axes_cells
from smfbench.report.table import Section, fmt_p, of, slash, table, yes_no
from smfbench.store.loading import MapData
from smfbench.store.pairing import additive_twin


def motion_section(m: MapData, maps: list[MapData]) -> list[Section]:
    """The table of a `motion` map against its additive twin ([] without a twin)."""
    twin = additive_twin(m, maps)
    if twin is None or (df := motion_rows(m, twin)).empty:
        return []
    title = (
        f"Map {m.label} against {twin.label}: every controller under process noise that "
        "scales with motion against itself under additive process noise, on the same trials "
        "(the same scenes and measurement noise; motion / additive; exact McNemar on "
        f"arrivals, Holm over the {len(df)} rows)"
    )
    lapsed = of(
        lambda a, b: "-" if a is None else f"{int(a)} / {int(b)}",
        "lapsed_motion",
        "lapsed_additive",
    )
    cells = [*axes_cells(m), ("controller", "controller"), ("bounded", of(yes_no, "bounded"))]
    cells += [("pairs", "pairs"), ("reached", of(slash, "reached_motion", "reached_additive"))]
    cells += [("Holm p (reached)", of(fmt_p, "p_reached_holm"))]
    cells += [("collisions", of(slash, "collisions_motion", "collisions_additive"))]
    cells += [("lapsed trials", lapsed)]
    return [table("map_safety_motion_vs_additive", title, df, cells, left=3, nulls=True)]


def _opt(fmt: str):
    """A number of the table, or "-" for an unfiltered controller's empty filter column."""

    def cell(v) -> str:
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return "-"
        return format(int(v) if fmt == "d" else float(v), fmt)

    return cell


def safety_sections(m: MapData, maps: list[MapData] | None = None) -> list[Section]:
    """The safety-filter tables of a map with filtered controllers ([] without), and for a `motion`
    map with an additive twin among `maps`, motion_section."""
    df = safety_rows(m)
    if df.empty:
        return []
    more = motion_section(m, maps or [])
    collisions = of(lambda k, hi: f"{k} (<= {100 * hi:.1f}%)", "collisions", "collision_hi")
    first = table(
        "map_safety",
        f"Map {m.label}: safety and liveness behind the safety filter, per cell: collisions from "
        "the true trajectories (Wilson 95% upper bound), those after a lapse of the certificate, "
        "arrivals, timeouts, exits, overrides per trial, the longest run of overrides, trials "
        "with a lapse (bounded: the noise never exceeds the bounds the filter is given)",
        df,
        [*axes_cells(m), ("controller", "controller"), ("bounded", of(yes_no, "bounded"))]
        + [("n", "n"), ("collisions", collisions)]
        + [("after a lapse", of(_opt("d"), "collisions_after_lapse"))]
        + [("reached", "reached"), ("timeout", "timeout"), ("out of bounds", "out_of_bounds")]
        + [("overrides", of(_opt(".1f"), "overrides_mean"))]
        + [("max run", of(_opt("d"), "max_run"))]
        + [("lapsed trials", of(_opt("d"), "lapsed_trials"))],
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
        [*axes_cells(m), ("filtered vs unfiltered", lambda r: f"{r.filtered} vs {r.unfiltered}")]
        + [("pairs", "pairs"), ("reached", of(slash, "reached_filtered", "reached_unfiltered"))]
        + [("Holm p (reached)", of(fmt_p, "p_reached_holm"))]
        + [("collisions", of(slash, "collisions_filtered", "collisions_unfiltered"))]
        + [("Holm p (collisions)", of(fmt_p, "p_collisions_holm"))]
        + [("timeouts", of(slash, "timeout_filtered", "timeout_unfiltered"))],
        left=3,
    )
    return [first, second, *more]
