"""analysis/'s frames of a stored map or frontier (store.loading.MapData): the one place that
hands a loaded map's cells, trials and facts to the pure functions, for the report and the
figures alike; what a cell stores is read by store/loading.py (MapCell.causes, filter_trials),
never here."""

from __future__ import annotations

import pandas as pd

from smfbench.analysis import frontier, maps, roles
from smfbench.analysis.causes import failures
from smfbench.analysis.frontier import BudgetVerdict
from smfbench.analysis.rates import rates, with_holm
from smfbench.analysis.safety import (
    against_base,
    against_other_model,
    filtered_with_base,
    is_bounded,
    safety_summary,
    safety_totals,
)
from smfbench.analysis.tube import tube_rows
from smfbench.config.schema import DEFAULT_FILTERS
from smfbench.errors import ResultsError
from smfbench.store.facts import COVARIANCE_MARGINS
from smfbench.store.loading import MapCell, MapData

# ---------------------------------------------------------------------------------------------
# a map's cells


def keys(c: MapCell) -> dict:
    """The columns naming a cell in a map's frames."""
    return {"x": c.x, "y": c.y, "cell": c.name, "ix": c.ix, "iy": c.iy}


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


def cell_rates(m: MapData, flag: str) -> pd.DataFrame:
    """Per cell and controller (the map's order): analysis.rates.rates of the trials `flag`
    holds for, with the cell's x, y and name."""
    frames = []
    for c in m.cells:
        df = rates(c.study.trials, flag).set_index("controller", drop=False)
        df = df.loc[[k for k in m.controllers if k in df.index]].reset_index(drop=True)
        frames.append(df.assign(x=[c.x] * len(df), y=[c.y] * len(df), cell=c.name))
    data = _concat(frames)
    if len(data):
        data = data[["x", "y", "cell", "controller", "n", "count", "rate", "ci_lo", "ci_hi"]]
    return data


def paired_cells(m: MapData, pair: tuple[str, str]) -> pd.DataFrame:
    """analysis.maps.paired_cells of the map's cells (ResultsError: a cell lacks a or b)."""
    a, b = pair
    for c in m.cells:
        present = set(c.study.trials["controller"])
        if not {a, b} <= present:
            raise ResultsError(
                f"{c.study.path}: --pair {a},{b}: the cell has controllers {sorted(present)}"
            )
    return maps.paired_cells([(keys(c), c.study.trials) for c in m.cells], a, b)


def filter_ratios(m: MapData) -> pd.DataFrame:
    """analysis.maps.filter_ratios of a filter map's cells (summaries and per-trial RMSE)."""
    cells = [(keys(c), c.study.summary, c.filter_trials()) for c in m.cells]
    return maps.filter_ratios(cells, *DEFAULT_FILTERS)


def tube_frame(m: MapData) -> pd.DataFrame:
    """analysis.tube.tube_rows over the map's bounded cells (the noise within the bounds the
    filter is given), with each cell's causes where stored."""
    cells = [
        {"x": c.x, "y": c.y, "trials": c.study.trials, "causes": c.causes()}
        for c in m.cells
        if is_bounded(c.study.meta.get("config", {}))
    ]
    return tube_rows(cells, roles.tube_pairs(m.facts, m.controllers))


# ---------------------------------------------------------------------------------------------
# behind the safety filter


def filter_pairs(m: MapData) -> list[tuple[str, str | None]]:
    """(filtered controller, its unfiltered twin) of a navigation map, from the facts."""
    if m.kind == "filter" or not any("safety_overrides" in c.study.trials for c in m.cells):
        return []
    return filtered_with_base(m.facts, m.controllers)


def _bounded_cell(c: MapCell, df: pd.DataFrame) -> pd.DataFrame:
    """df with the cell's x, y, name and boundedness as its first columns."""
    out = in_cell(c, df)
    out.insert(3, "bounded", is_bounded(c.study.meta.get("config", {})))
    return out


def _concat(frames: list[pd.DataFrame]) -> pd.DataFrame:
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _per_cell(m: MapData, frame_of) -> pd.DataFrame:
    """frame_of(cell trials, pairs) for every cell, with its x, y, name and boundedness first."""
    pairs = filter_pairs(m) if not m.is_frontier else []
    cells = m.cells if pairs else []
    return _concat([_bounded_cell(c, frame_of(c.study.trials, pairs)) for c in cells])


def safety_rows(m: MapData) -> pd.DataFrame:
    """Per cell, every controller behind the filter and its unfiltered twin: safety_summary.
    Empty for a frontier: its cells are tunings, each scale its own controller."""
    return _per_cell(m, safety_summary)


def safety_totals_of(m: MapData) -> pd.DataFrame:
    """The map's safety_rows summed per (bounded, controller) (analysis.safety.safety_totals)."""
    rows = safety_rows(m)
    return safety_totals(rows) if len(rows) else rows


def safety_findings(m: MapData, every: bool = False) -> tuple[pd.DataFrame, pd.DataFrame]:
    """safety_totals_of the map: its bounded rows of the controllers on a guaranteed set
    (`every`: of every controller), and its rows outside the bounds."""
    df = safety_totals_of(m)
    if df.empty:
        return df, df
    on_set = {n for n, f in m.facts.items() if f.guaranteed}
    return df[df["bounded"] & (df["controller"].isin(on_set) | every)], df[~df["bounded"]]


def failure_controllers(m: MapData, causes: pd.DataFrame | None, every: bool) -> list[str]:
    """The controllers whose failures a finding names: the map's default pair, or (`every`)
    every controller of its stored `causes` (none without)."""
    if not every:
        return list(default_pair(m))
    return [] if causes is None or causes.empty else sorted(set(causes["controller"]))


def map_failures(m: MapData, controllers: list[str]) -> pd.DataFrame:
    """analysis.causes.failures of every cell's trials, with the map's stored causes."""
    return failures(pd.concat([c.study.trials for c in m.cells]), m.causes(), controllers)


def pair_rows(m: MapData) -> pd.DataFrame:
    """Per cell, each filtered controller against its unfiltered twin (against_base), Holm over
    the rows on arrivals and on collisions apart."""
    df = _per_cell(m, against_base).drop(columns=["bounded"], errors="ignore")
    if len(df):
        df = with_holm(df, "p_reached", "p_reached_holm")
        df = with_holm(df, "p_collisions", "p_collisions_holm")
    return df


def motion_rows(m: MapData, twin: MapData) -> pd.DataFrame:
    """Per cell, every controller of the motion map under `motion` against itself under
    `additive` (the twin map) on the trials both ran (against_other_model); Holm over the rows
    on arrivals."""
    other = {c.name: c for c in twin.cells}
    behind = {n for n, _ in filter_pairs(m)}
    df = _concat(
        [
            _bounded_cell(
                c,
                against_other_model(
                    c.study.trials, other[c.name].study.trials, c.study.controllers, behind
                ),
            )
            for c in m.cells
            if c.name in other
        ]
    )
    return with_holm(df, "p_reached", "p_reached_holm") if len(df) else df


# ---------------------------------------------------------------------------------------------
# a frontier


def budgets(m: MapData) -> list[float]:
    """The collision budgets of a frontier."""
    return [float(b) for b in m.spec["frontier"].get("budgets", [])]


def unguarded_below_1(m: MapData) -> list[str]:
    """The controllers whose only guarantee is the set's support value in the margin
    (ControllerFacts.rests_on_margin): a scale below 1 gives their guarantee up."""
    return [f.name for f in m.facts.values() if f.rests_on_margin]


def frontier_points(m: MapData) -> pd.DataFrame:
    """analysis.frontier.frontier_points of the map's cells."""
    return frontier.frontier_points(m.setting_trials(), m.controllers)


def at_budget(m: MapData, points: pd.DataFrame | None = None) -> pd.DataFrame:
    """analysis.frontier.at_budget at the map's budgets."""
    points = frontier_points(m) if points is None else points
    return frontier.at_budget(m.setting_trials(), points, budgets(m))


def _set_based(m: MapData) -> set[str]:
    return {f.name for f in m.facts.values() if f.set_based}


def with_guarantee(m: MapData, points: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per (budget, setting, set-based controller): as `at_budget`, but choosing only among the
    scales that keep the set's guarantee (at least 1, any scale behind the safety filter)."""
    points = frontier_points(m) if points is None else points
    return frontier.with_guarantee(points, budgets(m), _set_based(m), set(unguarded_below_1(m)))


def set_minus_covariance(m: MapData, chosen: pd.DataFrame, budget: float) -> pd.DataFrame:
    """analysis.frontier.set_minus_covariance of the map's set- and covariance-based margins."""
    cov = {f.name for f in m.facts.values() if f.margin in COVARIANCE_MARGINS}
    return frontier.set_minus_covariance(chosen, budget, _set_based(m), cov)


def budget_verdicts(
    m: MapData,
    budget: float,
    points: pd.DataFrame | None = None,
    chosen: pd.DataFrame | None = None,
) -> list[BudgetVerdict]:
    """analysis.frontier.budget_verdicts of the map at one budget (`points`: frontier_points,
    `chosen`: at_budget of them, when the caller has them already)."""
    points = frontier_points(m) if points is None else points
    chosen = at_budget(m, points) if chosen is None else chosen
    diff = set_minus_covariance(m, chosen, budget).set_index("setting")["difference"]
    kept = with_guarantee(m, points)
    return frontier.budget_verdicts(chosen, kept, diff, budget, set(unguarded_below_1(m)))


def guarantee_leaders(m: MapData, budget: float, first: list[str], second: list[str]):
    """Per setting at `budget`, among the set-based controllers keeping the set's guarantee
    (with_guarantee): the most arriving of `first` against the most arriving of `second`
    (analysis.frontier.side_leaders)."""
    return frontier.side_leaders(with_guarantee(m), m.setting_trials(), budget, first, second)
