"""Study-sized checks of the product's claim in closed loop, at a reduced trial count (the
100-trial claim on the stored results: test_stored_claims.py)."""

from __future__ import annotations

import pandas as pd
import pytest

from smfbench.config import load_navigation
from smfbench.studies.options import RunOptions
from smfbench.studies.runner import run_study

from conftest import CONFIGS, study_trials


@pytest.mark.slow
def test_smf_contains_the_true_state_at_every_closed_loop_step_under_uniform_noise(tmp_path):
    trials = study_trials(20)
    cfg = load_navigation(CONFIGS / "uniform.yaml", [f"trials={trials}"])
    run_study(
        cfg, tmp_path, RunOptions(jobs=2, controllers=["smf_mpc"], save_steps=2, progress=False)
    )
    t = pd.read_parquet(tmp_path / "trials.parquet")
    assert len(t) == trials
    assert (t["containment_rate"] == 1.0).all()  # computed from the true state at every step
    assert (t["outliers_rejected"] == 0).all() and (t["filter_resets"] == 0).all()
    steps = pd.read_parquet(tmp_path / "steps.parquet")
    assert steps["inside"].all()
    assert (t["outcome"] != "collision").all()
