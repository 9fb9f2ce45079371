"""The figures of a navigation study, drawn from it and its sibling study folders."""

from __future__ import annotations

from pathlib import Path

from smfbench.figures.common import Drawn, _scenario, _siblings, _steps
from smfbench.figures.errors import _fig_cdf_nav, _fig_rmse_grid, _fig_sliding_nav
from smfbench.figures.noise import _fig_noise_pdfs, _model_of
from smfbench.figures.rates import _fig_success
from smfbench.figures.trajectories import _fig_inputs, _fig_speed, _fig_trajectories
from smfbench.store.loading import controller_order
from smfbench.store.results import read_parquet


def plot_navigation(study_dir: Path, meta: dict, out: Path, skipped: list[str]) -> list[Drawn]:
    """The figures of a navigation study; unreadable siblings are named in `skipped`."""
    steps = _steps(study_dir, "steps.parquet")
    trials_path = study_dir / "trials.parquet"
    trials = read_parquet(trials_path)
    ctrls = controller_order(meta, steps["controller"].unique())
    sibs = _siblings(study_dir, skipped)
    drawn = [
        _fig_trajectories(study_dir, meta, trials, steps, ctrls, out),
        _fig_success(sibs, out),
        _fig_rmse_grid(sibs, out),
        _fig_cdf_nav(study_dir, meta, steps, ctrls, out),
        _fig_sliding_nav(study_dir, meta, trials, steps, ctrls, out),
        _fig_inputs(study_dir, meta, steps, ctrls, out),
        _fig_speed(study_dir, meta, steps, ctrls, out),
        _fig_noise_pdfs(
            [
                (f"{_scenario(d, m)}", _model_of(m["config"]["noise"]["measurement"]))
                for d, m in sibs
            ],
            out,
        ),
    ]
    return [d for d in drawn if d is not None]
