"""Map tables: per cell success and collision rates, the paired difference, RMSE ratios."""

from __future__ import annotations

import pandas as pd

from smfbench.analysis import maps, roles
from smfbench.analysis.maps import STATES
from smfbench.analysis.rates import ALPHA, rates
from smfbench.errors import ResultsError
from smfbench.report.sections import FILTERS
from smfbench.report.table import P_CELLS, Cell, Section, fmt_p, success_cell, table
from smfbench.store.loading import MapCell, MapData, value_label
from smfbench.store.results import read_parquet


def _short(key: str) -> str:
    return key.split(".")[-1]


def _labels(m: MapData, c: MapCell) -> list[str]:
    return [value_label(c.x), value_label(c.y)]


def axes_cells(m: MapData) -> list[tuple[str, Cell]]:
    """The two leading cells of a map's table: the row's x and y values."""
    return [
        (_short(m.x_key), lambda r: value_label(r.x)),
        (_short(m.y_key), lambda r: value_label(r.y)),
    ]


def _rate_section(m: MapData, name: str, what: str, flag) -> Section:
    """A per-cell, per-controller rate (Wilson 95%) of the trials `flag` holds for."""
    ctrls = m.controllers
    rows, frames = [], []
    for c in m.cells:
        df = rates(c.study.trials, flag).set_index("controller", drop=False)
        df = df.loc[[k for k in ctrls if k in df.index]]
        cells = {
            r.controller: success_cell(r.count, r.n, r.ci_lo, r.ci_hi) for r in df.itertuples()
        }
        rows.append([*_labels(m, c), *(cells.get(k, "-") for k in ctrls)])
        frames.append(df.reset_index(drop=True).assign(x=[c.x] * len(df), y=[c.y] * len(df)))
        frames[-1]["cell"] = c.name
    data = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    if len(data):
        data = data[["x", "y", "cell", "controller", "n", "count", "rate", "ci_lo", "ci_hi"]]
    return Section(
        f"map_{name}",
        f"Map {m.label}: {what} per cell and controller (Wilson 95% interval)",
        [_short(m.x_key), _short(m.y_key), *ctrls],
        rows,
        data,
        left=2,
    )


def in_cell(c: MapCell, df: pd.DataFrame) -> pd.DataFrame:
    """df with the cell's x, y and name as its first columns."""
    lead = pd.DataFrame({"x": [c.x] * len(df), "y": [c.y] * len(df), "cell": c.name}, df.index)
    return pd.concat([lead, df], axis=1)


def default_pair(m: MapData) -> tuple[str, str]:
    """analysis.roles.default_pair among the controllers every cell has (ResultsError: fewer
    than two)."""
    sets = [set(c.study.trials["controller"]) for c in m.cells]
    common = set.intersection(*sets) if sets else set()
    pair = roles.default_pair({n: f for n, f in m.facts.items() if n in common}, common)
    if pair is None:
        raise ResultsError(f"{m.path}: a map needs two controllers in every cell to compare")
    return pair


def _keys(c: MapCell) -> dict:
    """The columns naming a cell in a map's frames."""
    return {"x": c.x, "y": c.y, "cell": c.name, "ix": c.ix, "iy": c.iy}


def paired_cells(m: MapData, pair: tuple[str, str]) -> pd.DataFrame:
    """analysis.maps.paired_cells of the map's cells (ResultsError: a cell lacks a or b)."""
    a, b = pair
    for c in m.cells:
        t = c.study.trials
        if not {a, b} <= set(t["controller"]):
            raise ResultsError(
                f"{c.study.path}: --pair {a},{b}: the cell has controllers "
                f"{sorted(set(t['controller']))}"
            )
    return maps.paired_cells([(_keys(c), c.study.trials) for c in m.cells], a, b)


def _paired_section(m: MapData, pair: tuple[str, str]) -> Section:
    df = paired_cells(m, pair)
    a, b = pair
    return table(
        "map_paired",
        f"Map {m.label}: success rate {a} - {b} per cell, exact McNemar test on trials paired "
        f"by index, Holm-adjusted over the {len(df)} cells (significance {ALPHA})",
        df.drop(columns=["ix", "iy"]),
        [
            *axes_cells(m),
            ("pairs", "pairs"),
            (f"{a} only", "a_only"),
            (f"{b} only", "b_only"),
            ("diff [pp]", lambda r: f"{100 * r.difference:+.1f}"),
            *P_CELLS,
            ("verdict", "verdict"),
        ],
        left=2,
    )


def filter_ratios(m: MapData) -> pd.DataFrame:
    """analysis.maps.filter_ratios of a filter map's cells (summaries and per-trial RMSE)."""
    return maps.filter_ratios(
        [
            (_keys(c), c.study.summary, read_parquet(c.study.path / "filter_trials.parquet"))
            for c in m.cells
        ],
        *FILTERS,
    )


def _filter_section(m: MapData) -> Section:
    df = filter_ratios(m)

    def said(r) -> str:
        better = "SMF lower" if r.ratio_pos < 1 else "UKF lower"
        return better if r.p_holm < ALPHA else "no significant difference"

    return table(
        "map_rmse_ratio",
        f"Map {m.label}: SMF/UKF estimation RMSE ratio per cell (< 1: SMF better); Wilcoxon "
        f"signed-rank test on per-trial position RMSE, Holm-adjusted (significance {ALPHA})",
        df.drop(columns=["ix", "iy"]) if len(df) else df,
        [
            *axes_cells(m),
            ("noise", "noise"),
            ("SMF pos [m]", lambda r: f"{r.smf_rmse_pos:.4f}"),
            ("UKF pos [m]", lambda r: f"{r.ukf_rmse_pos:.4f}"),
            *(
                (f"ratio {st}", lambda r, st=st: f"{getattr(r, f'ratio_{st}'):.3f}")
                for st in STATES
            ),
            ("Holm p", lambda r: fmt_p(r.p_holm)),
            ("verdict", said),
        ],
        left=3,
    )


def map_sections(m: MapData, pair: tuple[str, str] | None = None) -> list[Section]:
    """The tables of one map: rates and the paired difference, or the filter RMSE ratios."""
    if m.kind == "filter":
        return [_filter_section(m)]
    pair = pair or default_pair(m)
    sections = [
        _rate_section(m, "success", "success rate", "success"),
        _rate_section(m, "collision", "collision rate", "collision"),
        _paired_section(m, pair),
    ]
    tube = tube_section(m)
    if tube is not None:
        sections.append(tube)
    causes = map_causes_section(m)
    return sections if causes is None else [*sections, causes]


def tube_pairs(m: MapData) -> list[tuple[str, str]]:
    """analysis.roles.tube_pairs of the map's controllers."""
    return roles.tube_pairs(m.facts, m.controllers)


def tube_frame(m: MapData) -> pd.DataFrame:
    """analysis.tube.tube_rows over the map's bounded cells (the noise within the bounds the
    filter is given), with each cell's causes where stored."""
    from smfbench.analysis.safety import is_bounded
    from smfbench.analysis.tube import tube_rows
    from smfbench.store.loading import load_causes

    cells = [
        {"x": c.x, "y": c.y, "trials": c.study.trials, "causes": load_causes(c.study.path)}
        for c in m.cells
        if is_bounded(c.study.meta.get("config", {}))
    ]
    return tube_rows(cells, tube_pairs(m))


def tube_section(m: MapData) -> Section | None:
    """Each tube controller against the controller it extends (docs/tube.md), per bounded
    cell: arrivals paired by trial, collisions and exits, the two causes the tube removes."""
    df = tube_frame(m)
    if df.empty:
        return None

    def both(what: str):
        return lambda r: f"{getattr(r, 'tube_' + what)} / {getattr(r, 'base_' + what)}"

    return table(
        "map_tube",
        f"Map {m.label}: each tube controller against the controller it extends, per bounded "
        f"cell (tube / extended): arrivals, exact McNemar on trials paired by index, Holm over "
        f"the cells; collisions + exits; the failures `smfbench causes` finds speed_underestimated "
        f"and no_edge_constraint (significance {ALPHA})",
        df,
        [
            *axes_cells(m),
            ("tube vs extended", lambda r: f"{r.tube} vs {r.base}"),
            ("pairs", "pairs"),
            ("reached", both("reached")),
            ("discordant", lambda r: f"{r.tube_only}:{r.base_only}"),
            *P_CELLS,
            ("collisions + exits", both("unsafe")),
            ("speed_underestimated", both("speed_underestimated")),
            ("no_edge_constraint", both("no_edge_constraint")),
        ],
        left=3,
    )


def map_causes_section(m: MapData) -> Section | None:
    """Per cell and controller: the causes of the failed trials (cells with causes.parquet)."""
    from smfbench.report.causes import causes_section
    from smfbench.store.loading import load_causes

    labelled = [(_labels(m, c), load_causes(c.study.path)) for c in m.cells]
    return causes_section(
        "map_causes",
        f"Map {m.label}: causes of the failed trials per cell and controller, count (share of "
        "the failed; `smfbench causes`, docs/causes.md)",
        labelled,
        [_short(m.x_key), _short(m.y_key)],
    )
