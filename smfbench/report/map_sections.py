"""Map tables: per cell success and collision rates, the paired difference, RMSE ratios, the
tube pairs and the causes of the failed trials."""

from __future__ import annotations

from smfbench.analysis import map_frames
from smfbench.analysis.maps import STATES, ratio_verdict
from smfbench.analysis.rates import ALPHA
from smfbench.report.causes import causes_section
from smfbench.report.table import (
    P_CELLS,
    Cell,
    Section,
    colon,
    fmt_p,
    of,
    slash,
    success_cell,
    table,
    wide,
)
from smfbench.store.loading import MapData, value_label


def _short(key: str) -> str:
    return key.split(".")[-1]


def axes_cells(m: MapData) -> list[tuple[str, Cell]]:
    """The two leading cells of a map's table: the row's x and y values."""
    return [(_short(m.x_key), of(value_label, "x")), (_short(m.y_key), of(value_label, "y"))]


def _rate_section(m: MapData, name: str, what: str, flag) -> Section:
    """A per-cell, per-controller rate (Wilson 95%) of the trials `flag` holds for."""
    data = map_frames.cell_rates(m, flag)
    rate = of(success_cell, "count", "n", "ci_lo", "ci_hi")
    cells = [(c.name, [value_label(c.x), value_label(c.y)]) for c in m.cells]
    return Section(
        f"map_{name}",
        f"Map {m.label}: {what} per cell and controller (Wilson 95% interval)",
        [_short(m.x_key), _short(m.y_key), *m.controllers],
        wide(data, "cell", cells, "controller", m.controllers, rate),
        data,
        left=2,
    )


def _paired_section(m: MapData, pair: tuple[str, str]) -> Section:
    df = map_frames.paired_cells(m, pair)
    a, b = pair
    return table(
        "map_paired",
        f"Map {m.label}: success rate {a} - {b} per cell, exact McNemar test on trials paired "
        f"by index, Holm-adjusted over the {len(df)} cells (significance {ALPHA})",
        df.drop(columns=["ix", "iy"]),
        [*axes_cells(m), ("pairs", "pairs"), (f"{a} only", "a_only"), (f"{b} only", "b_only")]
        + [("diff [pp]", of(lambda d: f"{100 * d:+.1f}", "difference")), *P_CELLS]
        + [("verdict", "verdict")],
        left=2,
    )


def _filter_section(m: MapData) -> Section:
    df = map_frames.filter_ratios(m)
    ratios = [(f"ratio {st}", of(lambda v: f"{v:.3f}", f"ratio_{st}")) for st in STATES]
    return table(
        "map_rmse_ratio",
        f"Map {m.label}: SMF/UKF estimation RMSE ratio per cell (< 1: SMF better); Wilcoxon "
        f"signed-rank test on per-trial position RMSE, Holm-adjusted (significance {ALPHA})",
        df.drop(columns=["ix", "iy"]) if len(df) else df,
        [*axes_cells(m), ("noise", "noise")]
        + [("SMF pos [m]", of(lambda v: f"{v:.4f}", "smf_rmse_pos"))]
        + [("UKF pos [m]", of(lambda v: f"{v:.4f}", "ukf_rmse_pos"))]
        + [
            *ratios,
            ("Holm p", of(fmt_p, "p_holm")),
            ("verdict", of(ratio_verdict, "ratio_pos", "p_holm")),
        ],
        left=3,
    )


def map_sections(m: MapData, pair: tuple[str, str] | None = None) -> list[Section]:
    """The tables of one map: rates and the paired difference, or the filter RMSE ratios."""
    if m.kind == "filter":
        return [_filter_section(m)]
    sections = [
        _rate_section(m, "success", "success rate", "success"),
        _rate_section(m, "collision", "collision rate", "collision"),
        _paired_section(m, pair or map_frames.default_pair(m)),
    ]
    return sections + [s for s in (tube_section(m), map_causes_section(m)) if s is not None]


def tube_section(m: MapData) -> Section | None:
    """Each tube controller against the controller it extends (docs/tube.md), per bounded cell."""
    df = map_frames.tube_frame(m)
    if df.empty:
        return None
    both = {
        w: of(slash, f"tube_{w}", f"base_{w}")
        for w in ("reached", "unsafe", "speed_underestimated", "no_edge_constraint")
    }
    return table(
        "map_tube",
        f"Map {m.label}: each tube controller against the controller it extends, per bounded "
        f"cell (tube / extended): arrivals, exact McNemar on trials paired by index, Holm over "
        f"the cells; collisions + exits; the failures `smfbench causes` finds speed_underestimated "
        f"and no_edge_constraint (significance {ALPHA})",
        df,
        [*axes_cells(m), ("tube vs extended", lambda r: f"{r.tube} vs {r.base}")]
        + [("pairs", "pairs"), ("reached", both["reached"])]
        + [("discordant", of(colon, "tube_only", "base_only")), *P_CELLS]
        + [("collisions + exits", both["unsafe"])]
        + [(w, both[w]) for w in ("speed_underestimated", "no_edge_constraint")],
        left=3,
    )


def map_causes_section(m: MapData) -> Section | None:
    """Per cell and controller: the causes of the failed trials (cells with causes.parquet)."""
    return causes_section(
        "map_causes",
        f"Map {m.label}: causes of the failed trials per cell and controller, count (share of "
        "the failed; `smfbench causes`, docs/causes.md)",
        [([value_label(c.x), value_label(c.y)], c.causes()) for c in m.cells],
        [_short(m.x_key), _short(m.y_key)],
    )
