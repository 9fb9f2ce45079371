"""The filter study: the manoeuvre, its outputs, containment under uniform noise, any --jobs."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from pandas.testing import assert_frame_equal

from smfbench.config import load_filter
from smfbench.store.results import TIMING_COLUMNS
from smfbench.studies.filter_study import open_loop_inputs, run_filter_study
from smfbench.studies.options import RunOptions

from conftest import CONFIGS, study_trials


def test_manoeuvre_inputs_follow_the_seven_phases():
    cfg = load_filter(CONFIGS / "filter.yaml")
    u = open_loop_inputs(cfg)
    assert u.shape == (200, 2)
    assert u[:, 0].min() >= -0.55 - 1e-12 and u[:, 0].max() <= 0.55 + 1e-12
    assert u[:, 0].min() < -0.45 and u[:, 0].max() > 0.5  # sharp right and emergency left turns
    assert np.all(u[55:80, 0] < -0.39)  # phase 3 (steps 56-80): sharp right turn
    assert np.all(u[150:175, 0] > 0.45)  # phase 6 (151-175): emergency left turn
    assert np.all(u[80:110, 1] == 0.0)  # phase 4: constant speed


@pytest.mark.slow
def test_filter_study_outputs_and_uniform_containment(tmp_path):
    trials = study_trials(20)
    cfg = load_filter(CONFIGS / "filter.yaml", [f"trials={trials}"])
    run_filter_study(cfg, tmp_path / "a", RunOptions(jobs=2, save_steps=2, progress=False))
    t = pd.read_parquet(tmp_path / "a" / "filter_trials.parquet")
    assert len(t) == 2 * 3 * trials
    uni = t[(t["filter"] == "smf") & (t["noise"] == "uniform")]
    assert len(uni) == trials and (uni["containment_rate"] == 1.0).all()  # 100% of steps
    assert t[t["filter"] == "ukf"]["containment_rate"].isna().all()
    steps = pd.read_parquet(tmp_path / "a" / "filter_steps.parquet")
    assert len(steps) == 2 * 3 * 2 * 201 and {"P_00", "P_33", "outlier", "true_theta"} <= set(steps)
    meta = json.loads((tmp_path / "a" / "meta.json").read_text())
    assert meta["ukf_noise"]["uniform"]["R"][0][0] == pytest.approx(0.1**2 / 3)
    assert meta["smf_bounds"]["mixed"]["measurement_bound"] == [0.1, 0.1, 0.05, 0.1]
    summary = pd.read_parquet(tmp_path / "a" / "filter_summary.parquet")
    assert set(summary["filter"]) == {"smf", "ukf"} and len(summary) == 6
    assert summary.filter(like="improvement_rmse_pos_pct").notna().sum().iloc[0] == 3


def test_filter_study_is_identical_for_any_number_of_jobs(tmp_path):
    cfg = load_filter(CONFIGS / "filter.yaml", ["trials=3"])
    run_filter_study(cfg, tmp_path / "j1", RunOptions(jobs=1, progress=False))
    run_filter_study(cfg, tmp_path / "j2", RunOptions(jobs=2, progress=False))
    a, b = (
        pd.read_parquet(tmp_path / d / "filter_trials.parquet").drop(
            columns=list(TIMING_COLUMNS), errors="ignore"
        )
        for d in ("j1", "j2")
    )
    assert_frame_equal(a, b, check_exact=True)
