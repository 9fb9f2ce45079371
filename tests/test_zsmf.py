"""The zonotopic SMF: brute-force containment per step, in the filter study and in closed loop."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from smfbench.config import load_filter, load_navigation
from smfbench.estimators import zsmf as zsmf_module
from smfbench.estimators.zsmf import ZonotopeSMF
from smfbench.sets import zonotope as zono
from smfbench.sim.model import step, wrap_angle
from smfbench.studies.filter_study import run_filter_study, run_filter_trial
from smfbench.studies.options import RunOptions
from smfbench.studies.runner import run_study

from conftest import CONFIGS, study_trials

DT, L = 0.1, 0.5
B_W = np.array([0.01, 0.01, 0.005, 0.02])
B_E = np.array([0.10, 0.10, 0.05, 0.10])
ZONO = ["smf.representation=zonotope"]
# truly bounded noise families on both channels (bias and drift join once they exist)
BOUNDED_NOISE = ["uniform", "bias", "drift"]


def random_filter(rng, spread):
    """A filter whose set is a random zonotope around a random state, large heading/speed spread."""
    f = ZonotopeSMF(np.zeros(4), B_W, B_E, DT, L, order=4.0)
    f.center = np.array([0.0, 0.0, rng.uniform(-math.pi, math.pi), rng.uniform(0.2, 1.5)])
    f.generators = rng.normal(size=(4, 8)) * spread
    return f


def zonotope_samples(rng, c, G, k):
    xi = np.vstack([rng.uniform(-1, 1, (k, G.shape[1])), rng.choice([-1.0, 1.0], (k, G.shape[1]))])
    return c + xi @ G.T


@pytest.mark.parametrize("seed", range(10))
def test_predict_contains_every_propagated_sample(seed):
    rng = np.random.default_rng(seed)
    f = random_filter(rng, np.array([0.1, 0.1, 0.3, 0.2])[:, None])
    u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)])
    x = zonotope_samples(rng, f.center, f.generators, 300)
    w = rng.choice([-1.0, 1.0], size=x.shape) * B_W  # process-box corners
    x_next = step(x, np.broadcast_to(u, (len(x), 2)), DT, L) + w
    f.predict(u)
    assert all(f.contains(p, 1e-7) for p in x_next)


def test_predict_without_the_remainder_box_breaks_containment(monkeypatch):
    """Negative control: the Taylor remainder box is what keeps predict an outer bound."""
    monkeypatch.setattr(zsmf_module, "remainder_bound_box", lambda c, half, dt: np.zeros(4))
    # the box can be left out only of the numpy time update (the kernel equals it bit for bit
    # with the box in, tests/test_kernels.py)
    monkeypatch.setattr(ZonotopeSMF, "time_update", ZonotopeSMF._time_update_numpy)
    misses = 0
    for seed in range(10):
        rng = np.random.default_rng(seed)
        f = random_filter(rng, np.array([0.1, 0.1, 0.3, 0.2])[:, None])
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)])
        x = zonotope_samples(rng, f.center, f.generators, 300)
        x_next = step(x, np.broadcast_to(u, (len(x), 2)), DT, L)
        f.predict(u)
        misses += sum(not f.contains(p, 1e-7) for p in x_next)
    assert misses > 0


@pytest.mark.parametrize("seed", range(10))
def test_update_contains_every_sample_consistent_with_the_measurement(seed):
    rng = np.random.default_rng(seed)
    f = random_filter(rng, np.array([0.1, 0.1, 0.08, 0.1])[:, None])
    x = zonotope_samples(rng, f.center, f.generators, 4000)
    truth = x[rng.integers(len(x))]
    y = truth + rng.uniform(-1, 1, 4) * B_E
    keep = np.all(np.abs(x - y) <= B_E, axis=1)  # the exact Z ∩ measurement box, sampled
    f.update(y)
    assert f.outliers_rejected == 0
    assert all(f.contains(p, 1e-7) for p in np.vstack([x[keep], truth]))


def test_heading_strip_across_the_seam_keeps_the_truth():
    truth = np.array([1.0, 2.0, math.pi - 0.01, 1.0])
    f = ZonotopeSMF(truth + np.array([0.05, -0.05, 0.0, 0.05]), B_W, B_E, DT, L)
    for k in range(30):
        u = np.array([0.05, 0.0])
        truth = step(truth, u, DT, L)
        f.predict(u)
        y = truth + np.array([0.09, -0.09, 0.049, 0.09]) * (-1) ** k
        y[2] = wrap_angle(y[2])
        f.update(y)
        assert f.contains(truth) and f.outliers_rejected == 0
    assert truth[2] > math.pi and f.center[2] < 0.0  # truth and estimate crossed the seam


def test_consecutive_position_outliers_reset_the_set_to_the_measurement_box():
    f = ZonotopeSMF(np.zeros(4), B_W, B_E, DT, L, reset_after=3)
    far = np.array([5.0, 5.0, 0.0, 0.0])
    for _ in range(3):
        f.predict(np.zeros(2))
        f.update(far)
    assert f.resets == 1 and f.outliers_rejected == 6
    assert np.allclose(f.center, far)
    lo, hi = f.interval_hull()
    assert np.allclose(hi - lo, 2 * B_E)


def test_shape_is_an_ellipsoid_containing_the_zonotope():
    rng = np.random.default_rng(3)
    f = random_filter(rng, 0.1)
    corners = zonotope_samples(rng, np.zeros(4), f.generators, 500)
    Pinv = np.linalg.inv(f.shape)
    assert np.einsum("ki,ij,kj->k", corners, Pinv, corners).max() <= 1.0 + 1e-9


@pytest.mark.parametrize("noise", BOUNDED_NOISE)
def test_filter_study_containment_at_every_step_under_bounded_noise(noise):
    for bound_scale in (1.0, 3.0):
        meas = [round(float(b) * bound_scale, 6) for b in B_E]
        cfg = load_filter(
            CONFIGS / "filter.yaml", [*ZONO, f"noise.measurement.bound={meas}", "trials=3"]
        )
        for trial in range(3):
            rec = run_filter_trial(cfg, noise, trial, False).records[0]
            assert rec["filter"] == "smf" and rec["containment_rate"] == 1.0
            assert rec["outliers_rejected"] == 0 and rec["filter_resets"] == 0


def test_filter_study_no_nan_under_outliers_and_hull_exports(tmp_path):
    cfg = load_filter(CONFIGS / "filter.yaml", [*ZONO, "trials=2", "noise_types=[mixed,gaussian]"])
    run_filter_study(cfg, tmp_path, RunOptions(jobs=1, save_steps=1, progress=False))
    t = pd.read_parquet(tmp_path / "filter_trials.parquet")
    smf = t[t["filter"] == "smf"]
    assert np.isfinite(smf[["rmse_pos", "halfwidth_px_m", "halfwidth_py_m"]].to_numpy()).all()
    assert t.loc[t["filter"] == "ukf", "halfwidth_px_m"].isna().all()
    s = pd.read_parquet(tmp_path / "filter_steps.parquet")
    sm = s[s["filter"] == "smf"]
    lo = sm[[f"lo_{n}" for n in ("px", "py", "theta", "v")]].to_numpy()
    hi = sm[[f"hi_{n}" for n in ("px", "py", "theta", "v")]].to_numpy()
    est = sm[[f"est_{n}" for n in ("px", "py", "theta", "v")]].to_numpy()
    assert np.isfinite(lo).all() and np.all(lo <= est) and np.all(est <= hi)
    half = 0.5 * (hi[1:, :2] - lo[1:, :2])  # the trial metric is the mean half-width
    first = sm["trial"].to_numpy()[1:] == 0
    assert smf.loc[smf["noise"] == sm["noise"].iloc[0]]["halfwidth_px_m"].iloc[0] == pytest.approx(
        half[first & (sm["noise"].to_numpy()[1:] == sm["noise"].iloc[0]), 0].mean()
    )
    assert s.loc[s["filter"] == "ukf", "lo_px"].isna().all()


def test_ellipsoid_hull_is_centre_plus_minus_root_diagonal(tmp_path):
    cfg = load_filter(CONFIGS / "filter.yaml", ["trials=1", "noise_types=[uniform]"])
    run_filter_study(cfg, tmp_path, RunOptions(jobs=1, save_steps=1, progress=False))
    s = pd.read_parquet(tmp_path / "filter_steps.parquet")
    sm = s[s["filter"] == "smf"]
    assert np.allclose(sm["hi_px"] - sm["est_px"], np.sqrt(sm["P_00"]))
    assert np.allclose(sm["est_v"] - sm["lo_v"], np.sqrt(sm["P_33"]))


def test_zonotope_is_tighter_than_the_ellipsoid_on_the_same_data():
    """Both contain the truth; the zonotope's interval hull is the smaller one (measured claim)."""
    widths = {}
    for rep in ("ellipsoid", "zonotope"):
        cfg = load_filter(CONFIGS / "filter.yaml", [f"smf.representation={rep}", "trials=1"])
        rec = run_filter_trial(cfg, "uniform", 0, False).records[0]
        assert rec["containment_rate"] == 1.0
        widths[rep] = rec["halfwidth_px_m"]
    assert widths["zonotope"] < widths["ellipsoid"]


@pytest.mark.slow
@pytest.mark.parametrize("noise", BOUNDED_NOISE)
def test_zonotope_smf_mpc_contains_the_truth_at_every_closed_loop_step(tmp_path, noise):
    trials = study_trials(3)
    cfg = load_navigation(CONFIGS / f"{noise}.yaml", [*ZONO, f"trials={trials}"])
    run_study(
        cfg, tmp_path, RunOptions(jobs=1, controllers=["smf_mpc"], save_steps=1, progress=False)
    )
    t = pd.read_parquet(tmp_path / "trials.parquet")
    assert len(t) == trials and (t["containment_rate"] == 1.0).all()
    assert (t["filter_resets"] == 0).all() and (t["outcome"] != "collision").all()
    steps = pd.read_parquet(tmp_path / "steps.parquet")
    assert steps["inside"].all() and np.isfinite(steps[["lo_px", "hi_v"]].to_numpy()).all()


def test_filter_keeps_its_order_limit_and_the_truth():
    """After every update the generators respect the order limit (order 2: 8) and hold the truth."""
    rng = np.random.default_rng(0)
    truth = np.array([0.0, 0.0, 0.3, 1.0])
    f = ZonotopeSMF(truth + rng.uniform(-1, 1, 4) * B_E, B_W, B_E, DT, L, order=2.0)
    for _ in range(50):
        u = np.array([0.2, 0.1])
        truth = step(truth, u, DT, L) + rng.uniform(-1, 1, 4) * B_W
        f.predict(u)
        f.update(truth + rng.uniform(-1, 1, 4) * B_E)
        assert f.generators.shape[1] <= 8 and f.contains(truth)
        assert zono.compact(f.generators).shape == f.generators.shape
