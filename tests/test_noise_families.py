"""Bounded families that are not white (bias, drift, adversarial), what the UKF is told, gating."""

from __future__ import annotations

import json
import math
from statistics import NormalDist

import numpy as np
import pandas as pd
import pytest
from scipy import integrate
from typer.testing import CliRunner

from smfbench.cli import app
from smfbench.config import FilterConfig, NavigationConfig, SMFParams, UKFParams, load_filter
from smfbench.estimators.factory import make_estimator
from smfbench.estimators.told import ukf_covariances
from smfbench.estimators.ukf import UnscentedKalmanFilter
from smfbench.mpc.controllers import resolve
from smfbench.sim.noise import NoiseModel, adversarial_error, channel_model, draw_trial_noise
from smfbench.studies.filter_study import run_filter_study, run_filter_trial
from smfbench.studies.options import RunOptions

from conftest import CONFIGS, ROOT, study_trials

runner = CliRunner()
PROC_B = (0.01, 0.01, 0.005, 0.02)
MEAS_B = (0.10, 0.10, 0.05, 0.10)


@pytest.mark.parametrize("kind", ["bias", "drift"])
@pytest.mark.parametrize("bound", [PROC_B, MEAS_B])
def test_bias_and_drift_stay_within_the_bound_at_every_step(kind, bound):
    for f in (0.0, 0.3, 0.8, 1.0):
        nm = NoiseModel(kind, bound, bias_fraction=f, correlation_time_s=0.5, dt=0.1)
        for seed in range(20):
            e = nm.sample(np.random.default_rng(seed), 400)
            assert np.all(np.abs(e) <= np.asarray(bound))
            assert np.all(np.isfinite(e))


@pytest.mark.parametrize("kind", ["bias", "drift"])
def test_exact_covariance_of_bias_and_drift_matches_sampling(kind):
    nm = NoiseModel(kind, MEAS_B, bias_fraction=0.8, correlation_time_s=2.0, dt=0.1)
    e = np.vstack([nm.sample(np.random.default_rng(s), 20) for s in range(20_000)])
    var = nm.variance()
    # 400k draws but only 20k independent offsets (bias) or nearly so (drift): ~1% sampling error
    np.testing.assert_allclose(e.var(axis=0), var, rtol=0.04)
    np.testing.assert_allclose(np.cov(e.T), nm.covariance(), atol=0.04 * var.max())


def test_bias_is_one_offset_per_trial_plus_iid_part():
    nm = NoiseModel("bias", MEAS_B, bias_fraction=0.8)
    e = nm.sample(np.random.default_rng(3), 5000)
    iid = e - e.mean(axis=0)
    # the i.i.d. part is U(-(1-f) b, (1-f) b): its spread is bounded by 2 (1-f) b
    assert np.all(iid.max(axis=0) - iid.min(axis=0) <= 2 * 0.2 * np.asarray(MEAS_B) + 1e-12)
    np.testing.assert_allclose(iid.var(axis=0), (0.2 * np.asarray(MEAS_B)) ** 2 / 3, rtol=0.06)


def test_drift_marginal_is_uniform_and_correlated_in_time():
    f, tau, dt = 1.0, 2.0, 0.1  # f = 1: the drift alone, f b (2 Phi(g) - 1)
    nm = NoiseModel("drift", (1.0,), bias_fraction=f, correlation_time_s=tau, dt=dt)
    e = np.concatenate([nm.sample(np.random.default_rng(s), 200)[:, 0] for s in range(400)])
    hist, _ = np.histogram(e, bins=10, range=(-1, 1))
    np.testing.assert_allclose(hist / hist.mean(), 1.0, atol=0.08)  # U(-1, 1)
    x = np.stack([nm.sample(np.random.default_rng(s), 11)[:, 0] for s in range(20_000)])
    lag = 10  # the Gaussian copula: corr = (6/pi) asin(rho/2), rho = a^lag
    rho = math.exp(-lag * dt / tau)
    expected = 6.0 / math.pi * math.asin(rho / 2.0)
    assert np.corrcoef(x[:, 0], x[:, lag])[0, 1] == pytest.approx(expected, abs=0.03)


def test_trapezoid_kl_matches_quadrature():
    for f in (0.2, 0.5, 0.8, 0.95):
        a, c = max(f, 1 - f), min(f, 1 - f)
        var = (a * a + c * c) / 3

        def p(x, a=a, c=c):
            x = abs(x)
            if x <= a - c:
                return 1 / (2 * a)
            return (a + c - x) / (4 * a * c) if x <= a + c else 0.0

        def integrand(x, p=p, var=var):
            d = p(x)
            return d * (math.log(d) + 0.5 * x * x / var + 0.5 * math.log(2 * math.pi * var))

        val, _ = integrate.quad(integrand, -1, 1, points=[-(a - c), a - c], limit=200)
        nm = NoiseModel("bias", (1.0,), bias_fraction=f)
        assert nm.kl_from_gaussian() == pytest.approx(val, abs=1e-9)
        assert NoiseModel("drift", (1.0,), bias_fraction=f).kl_from_gaussian() == pytest.approx(val)


def test_adversarial_error_is_bounded_and_points_away_from_the_nearest_obstacle():
    rng = np.random.default_rng(0)
    obstacles = np.array([[2.5, 2.9, 0.5], [4.6, 4.1, 0.5], [5.5, 7.0, 0.6]])
    b = np.asarray(MEAS_B)
    for _ in range(500):
        x = np.r_[rng.uniform(-1, 8, 2), rng.uniform(-math.pi, math.pi), rng.uniform(0, 1.5)]
        e = adversarial_error(x, b, obstacles)
        assert np.all(np.abs(e) <= b)
        clear = np.hypot(*(x[:2] - obstacles[:, :2]).T) - obstacles[:, 2]
        j = int(np.argmin(clear))
        n = (x[:2] - obstacles[j, :2]) / np.hypot(*(x[:2] - obstacles[j, :2]))
        # the apparent clearance grows by the box's support b_x |n_x| + b_y |n_y|
        assert n @ e[:2] == pytest.approx(b[0] * abs(n[0]) + b[1] * abs(n[1]))
        # the measured heading is turned by b_theta in the sense that rotates it towards n
        cross = math.cos(x[2]) * n[1] - math.sin(x[2]) * n[0]
        assert e[2] == pytest.approx(math.copysign(b[2], cross))
        assert e[3] == -b[3]


def test_adversarial_is_a_measurement_only_family(tmp_path):
    path = tmp_path / "adv_process.yaml"
    path.write_text("noise: {process: {type: adversarial, bound: [0.01, 0.01, 0.005, 0.02]}}\n")
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code == 2 and "adversarial" in res.output


def test_adversarial_in_the_filter_study_exits_2(tmp_path):
    path = tmp_path / "filter_adv.yaml"
    text = (CONFIGS / "filter.yaml").read_text()
    path.write_text(
        text.replace("noise_types: [gaussian, uniform, mixed]", "noise_types: [adversarial]")
    )
    res = runner.invoke(app, ["filter", str(path), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2
    assert str(path) in res.output and "adversarial" in res.output
    assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1


def test_older_families_draw_exactly_the_stored_noise():
    """gaussian/uniform/mixed: the stored filter study's measurement minus truth, step by step."""
    steps = pd.read_parquet(ROOT / "results" / "filter" / "filter_steps.parquet")
    cfg = load_filter(CONFIGS / "filter.yaml")
    from smfbench.studies.channels import channels_for

    cols_m = ["meas_px", "meas_py", "meas_theta", "meas_v"]
    cols_t = ["true_px", "true_py", "true_theta", "true_v"]
    for noise in ("gaussian", "uniform", "mixed"):
        for trial in (0, 1):
            rows = steps[(steps["filter"] == "smf") & (steps["noise"] == noise)]
            rows = rows[rows["trial"] == trial].sort_values("step")
            stored = rows[cols_m].to_numpy() - rows[cols_t].to_numpy()
            proc, meas = channels_for(cfg, noise)
            _, e = draw_trial_noise(proc, meas, cfg.seed, trial, cfg.steps)
            np.testing.assert_allclose(e, stored, rtol=0, atol=1e-12)


def test_filter_study_smf_contains_the_truth_under_bias_and_drift():
    cfg = load_filter(CONFIGS / "filter_families.yaml")
    assert cfg.process_type == "uniform"
    for noise in ("bias", "drift", "uniform"):
        for trial in range(study_trials(2)):
            ft = run_filter_trial(cfg, noise, trial, False)
            smf = [r for r in ft.records if r["filter"] == "smf"]
            assert smf[0]["containment_rate"] == 1.0, (noise, trial)


@pytest.mark.slow
@pytest.mark.parametrize("family", ["bias", "drift", "adversarial"])
def test_closed_loop_smf_contains_the_truth_and_the_error_is_bounded(family):
    from smfbench.config import load_navigation
    from smfbench.studies.episode import reference_path, run_episode

    cfg = load_navigation(CONFIGS / f"{family}.yaml")
    assert cfg.noise.process.type == "uniform"
    ctrl = resolve("smf_mpc", cfg)
    path = reference_path(cfg)
    b = np.asarray(cfg.noise.measurement.bound)
    for trial in range(study_trials(1)):
        rec, _, log = run_episode(cfg, ctrl, trial, path)
        e = np.asarray(log.meas) - np.asarray(log.true)
        assert np.all(np.abs(e) <= b * (1 + 1e-12))
        assert rec["containment_rate"] == 1.0 and all(log.inside), (family, trial)


def test_nominal_covariance_is_the_datasheet_part_and_scales():
    b = np.asarray(MEAS_B)
    mixed = NoiseModel("mixed", MEAS_B, outlier_prob=0.05)
    bias = NoiseModel("bias", MEAS_B, bias_fraction=0.8)
    proc = NoiseModel("uniform", PROC_B)
    nominal = UKFParams(noise="nominal")
    _, R = ukf_covariances(proc, mixed, nominal)
    np.testing.assert_allclose(R, np.diag((b / 3) ** 2))
    _, R = ukf_covariances(proc, bias, nominal)
    np.testing.assert_allclose(R, np.diag((0.2 * b) ** 2 / 3))
    Q, R = ukf_covariances(proc, mixed, UKFParams(noise_scale=4.0))
    np.testing.assert_allclose(R, 4.0 * mixed.covariance())
    np.testing.assert_allclose(Q, 4.0 * np.diag(np.asarray(PROC_B) ** 2 / 3))


def test_chi2_gate_quantile_is_bit_for_bit_scipy_chi2_ppf():
    """The gate the stored gated-UKF results were run with came from scipy.stats.chi2.ppf."""
    from scipy import stats

    from smfbench.estimators.ukf import _chi2_1_quantile

    probs = np.concatenate([np.linspace(1e-6, 1 - 1e-6, 2001), [0.9, 0.95, 0.99, 0.999, 0.9999]])
    for p in probs:
        assert _chi2_1_quantile(p) == float(stats.chi2.ppf(p, 1)), p


def test_chi2_gate_skips_exactly_the_components_past_an_independent_quantile():
    prob = 0.999
    z = NormalDist().inv_cdf(0.5 + prob / 2)  # chi2(1) quantile = z^2, without scipy
    gate = z * z
    P = np.diag([0.04, 0.03, 0.01, 0.02])
    R = np.diag([0.01, 0.02, 0.005, 0.01])
    S = np.diag(P + R)  # y = x + e: innovation variance P_ii + R_ii

    def fx(X, u):
        return X

    for scale in (0.99, 1.01):
        ukf = UnscentedKalmanFilter(np.zeros(4), np.zeros((4, 4)), R, fx, gate_prob=prob)
        ukf.shape = P.copy()
        nu = np.array([scale * math.sqrt(gate * S[0]), 0.1, 0.05, 0.1])
        ukf.update(nu)
        keep = np.array([scale < 1, True, True, True])
        assert ukf.outliers_rejected == int((~keep).sum())
        # Kalman update with H = the kept rows of I
        H = np.eye(4)[keep]
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + H @ R @ H.T)
        np.testing.assert_allclose(ukf.center, K @ (H @ nu), atol=1e-12)
        np.testing.assert_allclose(ukf.shape, P - K @ H @ P, atol=1e-12)


def test_controller_overrides_merge_onto_the_study_sections():
    cfg = NavigationConfig(
        smf=SMFParams(reset_after=7),
        controllers=[
            "ukf_mpc_gated",
            {"name": "u2", "preset": "ukf_mpc", "ukf": {"noise": "nominal", "noise_scale": 2}},
            {"name": "s2", "preset": "smf_mpc_omne", "smf": {"omne_window": 3}},
        ],
    )
    gated, u2, s2 = (resolve(c, cfg) for c in cfg.controllers)
    assert gated.ukf.gate == "chi2" and gated.ukf.noise == "exact"
    assert u2.ukf.noise == "nominal" and u2.ukf.noise_scale == 2.0 and u2.ukf.gate == "none"
    assert s2.smf.outliers == "omne" and s2.smf.omne_window == 3 and s2.smf.reset_after == 7


@pytest.mark.parametrize(
    "entry, field",
    [
        ("{name: x, preset: ukf_mpc, ukf: {bogus: 1}}", "controllers[1].ukf.bogus"),
        ("{name: x, preset: smf_mpc, smf: {reset_after: -1}}", "controllers[1].smf.reset_after"),
        ("{name: x, preset: ukf_mpc, ukf: {gate: sometimes}}", "controllers[1].ukf.gate"),
    ],
)
def test_cli_rejects_a_bad_controller_override_naming_it(tmp_path, entry, field):
    path = tmp_path / "bad.yaml"
    path.write_text(f"controllers:\n  - smf_mpc\n  - {entry}\n")
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code == 2, res.output
    assert field in res.output and str(path) in res.output and "Traceback" not in res.output


def test_cli_rejects_a_bad_filter_entry_naming_it(tmp_path):
    path = tmp_path / "bad_filter.yaml"
    text = (CONFIGS / "filter.yaml").read_text()
    path.write_text(text + "filters: [smf, {name: u, estimator: ukf, ukf: {noise: guessed}}]\n")
    res = runner.invoke(app, ["filter", str(path), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2 and "filters[1].ukf.noise" in res.output


def test_default_filters_keep_the_stored_filter_names_and_config_hash():
    from smfbench.config import config_hash

    cfg = load_filter(CONFIGS / "filter.yaml")
    assert [e[0] for e in cfg.filter_entries()] == ["smf", "ukf"]
    stored = json.loads((ROOT / "results" / "filter" / "meta.json").read_text())
    assert config_hash(cfg) == stored["config_hash"]
    assert FilterConfig.model_validate(stored["config"]).filters == ["smf", "ukf"]


def test_filter_study_with_named_entries_writes_their_rows_and_what_each_ukf_was_told(tmp_path):
    cfg = load_filter(CONFIGS / "filter_families.yaml").model_copy(
        update={"trials": 1, "noise_types": ["mixed", "bias"]}
    )
    summary = run_filter_study(cfg, tmp_path, RunOptions(jobs=1, progress=False))
    assert set(summary["filter"]) == {"smf", "smf_zonotope", "ukf", "ukf_nominal", "ukf_gated"}
    smf = summary[summary["filter"] == "smf"]
    assert smf["improvement_rmse_pos_pct"].notna().all()  # over the first UKF entry
    meta = json.loads((tmp_path / "meta.json").read_text())
    told = meta["ukf_noise_by_filter"]
    b = np.asarray(MEAS_B)
    np.testing.assert_allclose(np.diag(told["ukf_nominal"]["mixed"]["R"]), (b / 3) ** 2)
    np.testing.assert_allclose(np.diag(told["ukf_nominal"]["bias"]["R"]), (0.2 * b) ** 2 / 3)
    assert told["ukf"]["mixed"]["noise"] == "exact" and told["ukf_gated"]["bias"]["gate"] == "chi2"


def test_channel_model_carries_the_new_parameters():
    cfg = load_filter(CONFIGS / "filter_families.yaml")
    nm = channel_model(cfg.noise.measurement.model_copy(update={"type": "drift"}), 0.1)
    assert nm.bias_fraction == 0.8 and nm.correlation_time_s == 2.0
    assert nm.ar_coefficient == pytest.approx(math.exp(-0.05))
    est = make_estimator("ukf", np.zeros(4), cfg.model, nm, nm, cfg.smf, UKFParams(gate="chi2"))
    assert est.gate == pytest.approx(NormalDist().inv_cdf(0.9995) ** 2)
