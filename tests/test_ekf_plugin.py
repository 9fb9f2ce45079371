"""The example plugin (examples/smfbench-ekf): the EKF against a Kalman filter, the UKF and
finite differences, and run through its entry points like a built-in estimator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from smfbench_ekf import EKF_MPC, ESTIMATOR, ExtendedKalmanFilter

from smfbench.config import NavigationConfig, UKFParams
from smfbench.estimators.base import Estimator, EstimatorPlugin
from smfbench.estimators.factory import make_estimator
from smfbench.estimators.told import ukf_covariances
from smfbench.estimators.ukf import UnscentedKalmanFilter
from smfbench.sim.model import jacobian_x, step, step_one, wrap_angle
from smfbench.sim.noise import channel_model


def _linear_system(rng):
    A = np.eye(4) + 0.1 * rng.standard_normal((4, 4))
    B = 0.1 * rng.standard_normal((4, 2))
    L = rng.standard_normal((4, 4))
    Q = 0.01 * (L @ L.T + np.eye(4))
    M = rng.standard_normal((4, 4))
    R = 0.05 * (M @ M.T + np.eye(4))
    return A, B, Q, R


def _kalman(x, P, u, y, A, B, Q, R):
    """The textbook Kalman filter (H = I), covariance form P - K S K'."""
    x, P = A @ x + B @ u, A @ P @ A.T + Q
    S = P + R
    K = P @ np.linalg.inv(S)
    return x + K @ (y - x), P - K @ S @ K.T


def test_ekf_on_a_linear_model_is_the_kalman_filter_and_the_ukf():
    rng = np.random.default_rng(7)
    A, B, Q, R = _linear_system(rng)
    x_true = rng.standard_normal(4)
    y0 = x_true + rng.multivariate_normal(np.zeros(4), R)
    ekf = ExtendedKalmanFilter(y0, Q, R, lambda x, u: A @ x + B @ u, lambda x, u: A, None)
    ukf = UnscentedKalmanFilter(y0, Q, R, lambda X, u: X @ A.T + u @ B.T, angle_index=None)
    x_kf, P_kf = y0.copy(), R.copy()
    for _ in range(50):
        u = rng.uniform(-1, 1, 2)
        x_true = A @ x_true + B @ u + rng.multivariate_normal(np.zeros(4), Q)
        y = x_true + rng.multivariate_normal(np.zeros(4), R)
        x_kf, P_kf = _kalman(x_kf, P_kf, u, y, A, B, Q, R)
        for f in (ekf, ukf):
            f.predict(u)
            f.update(y)
        np.testing.assert_allclose(ekf.center, x_kf, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ekf.shape, P_kf, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ekf.center, ukf.center, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ekf.shape, ukf.shape, rtol=0, atol=1e-9)


def test_jacobian_the_ekf_uses_matches_central_differences():
    rng = np.random.default_rng(3)
    dt, wheelbase, h = 0.1, 0.5, 1e-6
    for _ in range(20):
        x = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi), rng.uniform(0, 1.5)])
        u = rng.uniform([-0.5, -1], [0.5, 1])
        F = jacobian_x(x, u, dt, wheelbase)
        E = np.eye(4) * h
        fd = (step(x + E, u, dt, wheelbase) - step(x - E, u, dt, wheelbase)).T / (2 * h)
        np.testing.assert_allclose(F, fd, rtol=0, atol=1e-8)


def test_heading_residual_is_wrapped_across_pi():
    R = np.diag([0.01, 0.01, 0.01, 0.01])
    ekf = ExtendedKalmanFilter(
        np.array([0, 0, math.pi - 0.01, 0]),
        1e-4 * np.eye(4),
        R,
        lambda x, u: x.copy(),
        lambda x, u: np.eye(4),
    )
    ekf.predict(np.zeros(2))
    ekf.update(np.array([0, 0, -math.pi + 0.01, 0]))  # 0.02 rad away, not 2 pi - 0.02
    assert abs(wrap_angle(ekf.center[2] - math.pi)) < 0.02  # stays next to +-pi
    assert -math.pi < ekf.center[2] <= math.pi


def test_chi2_gate_skips_an_impulse_like_the_ukf():
    Q, R = 1e-4 * np.eye(4), np.diag([0.01, 0.01, 0.0025, 0.01])
    y0 = np.array([1.0, 2.0, 0.3, 0.5])
    ekf = ExtendedKalmanFilter(
        y0, Q, R, lambda x, u: x.copy(), lambda x, u: np.eye(4), gate_prob=0.999
    )
    before = ekf.center.copy()
    ekf.predict(np.zeros(2))
    ekf.update(y0 + np.array([5.0, 0.0, 0.0, 0.0]))  # 5 m in px: far beyond chi2(1) at 0.999
    assert ekf.outliers_rejected == 1 and ekf.last_outlier
    assert ekf.center[0] == before[0]  # px untouched (the rows are independent, H = I, R diag)


def test_plugin_objects_follow_the_protocol_and_get_the_ukfs_covariances():
    assert isinstance(ESTIMATOR, EstimatorPlugin) and ESTIMATOR.uncertainty == "covariance"
    cfg = NavigationConfig.model_validate(
        {"noise": {"measurement": {"type": "mixed", "bound": [0.1, 0.1, 0.05, 0.1]}}}
    )
    proc = channel_model(cfg.noise.process, cfg.model.dt)
    meas = channel_model(cfg.noise.measurement, cfg.model.dt)
    y0 = np.asarray(cfg.scene.start, float)
    ukf = UKFParams(noise="nominal", noise_scale=2.0)
    est = make_estimator("ekf", y0, cfg.model, proc, meas, cfg.smf, ukf)  # via the entry point
    assert isinstance(est, ExtendedKalmanFilter) and isinstance(est, Estimator)
    Q, R = ukf_covariances(proc, meas, ukf)
    np.testing.assert_array_equal(est.Q, Q)
    np.testing.assert_array_equal(est.R, R)
    np.testing.assert_array_equal(est.shape, R)  # starts like the UKF: x = y0, P = R
    u = np.array([0.2, 0.5])
    F = jacobian_x(y0, u, cfg.model.dt, cfg.model.wheelbase)
    est.predict(u)
    np.testing.assert_array_equal(est.center, step_one(y0, u, cfg.model.dt, cfg.model.wheelbase))
    np.testing.assert_allclose(est.shape, F @ R @ F.T + Q, rtol=1e-14, atol=0)
    assert EKF_MPC == {"estimator": "ekf", "margin": "sigma", "risk": False}


@pytest.mark.parametrize("gate", ["none", "chi2"])
def test_ekf_takes_the_ukf_gate_option(gate):
    cfg = NavigationConfig()
    proc = channel_model(cfg.noise.process, cfg.model.dt)
    meas = channel_model(cfg.noise.measurement, cfg.model.dt)
    est = make_estimator(
        "ekf", np.zeros(4), cfg.model, proc, meas, cfg.smf, UKFParams(gate=gate, gate_prob=0.99)
    )
    if gate == "none":
        assert est.gate is None
    else:
        from scipy.stats import chi2

        assert est.gate == pytest.approx(chi2.ppf(0.99, 1), rel=1e-12)
