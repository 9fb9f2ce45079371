"""SMF and UKF: containment by sampling, UKF = Kalman filter on a linear model, angle seams."""

from __future__ import annotations

import math

import numpy as np
import pytest

import smfbench.estimators.smf as smf_module
from smfbench.estimators import SetMembershipFilter, UnscentedKalmanFilter
from smfbench.estimators.ukf import bicycle_fx, cholesky_jitter
from smfbench.sets import ellipsoid as ell
from smfbench.sim.model import step, wrap_angle

DT, L = 0.1, 0.5
BW = np.array([0.01, 0.01, 0.005, 0.02])
BE = np.array([0.10, 0.10, 0.05, 0.10])


def _ellipsoid_samples(rng, c, P, n):
    C = np.linalg.cholesky(P)
    z = rng.normal(size=(n, 4))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    z *= rng.uniform(0, 1, (n, 1)) ** 0.25
    z[: n // 4] /= np.linalg.norm(z[: n // 4], axis=1, keepdims=True)  # a quarter on the boundary
    return c + z @ C.T


def _stressed_filter(rng):
    c = np.array([rng.normal(), rng.normal(), rng.uniform(-3, 3), rng.uniform(0.2, 1.8)])
    A = rng.normal(size=(4, 4)) * rng.uniform(0.05, 0.4)
    P = A @ A.T + 1e-3 * np.eye(4)
    f = SetMembershipFilter(c, BW, BE, DT, L)
    f.center, f.shape = c.copy(), P.copy()
    return f


def test_smf_time_update_contains_every_propagated_sample():
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(150):
        f = _stressed_filter(rng)
        u = rng.uniform([-0.5, -1], [0.5, 1])
        X = _ellipsoid_samples(rng, f.center, f.shape, 800)
        W = rng.uniform(-1, 1, X.shape) * BW
        W[:100] = np.sign(W[:100]) * BW  # box corners of the process noise
        Xn = step(X, np.broadcast_to(u, (len(X), 2)), DT, L) + W
        f.predict(u)
        d = Xn - f.center
        q = ell.quad_form(np.zeros(4), f.shape, d)
        worst = max(worst, float(q.max()))
        assert q.max() <= 1.0 + 1e-9
    assert worst > 0.3  # samples reach well into the set: the check is not vacuous


def test_smf_time_update_without_remainder_loses_samples(monkeypatch):
    """Negative control (MATH.md 2h): leaving D out breaks containment on stressed cases."""
    monkeypatch.setattr(smf_module, "remainder_bound", lambda c, P, dt: np.zeros(4))
    # D can be left out only of the numpy time update (the kernel, tests/test_kernels.py, equals
    # it to 1e-12 with D in)
    cls = smf_module.SetMembershipFilter
    monkeypatch.setattr(cls, "time_update", cls._time_update_numpy)
    rng = np.random.default_rng(1)
    failures = 0
    for _ in range(100):
        f = _stressed_filter(rng)
        f.shape = f.shape * 8.0
        u = rng.uniform([-0.5, -1], [0.5, 1])
        X = _ellipsoid_samples(rng, f.center, f.shape, 800)
        Xn = step(X, np.broadcast_to(u, (len(X), 2)), DT, L)
        f.predict(u)
        q = ell.quad_form(np.zeros(4), f.shape, Xn - f.center)
        failures += bool(q.max() > 1.0 + 1e-9)
    assert failures >= 10


def test_smf_measurement_update_keeps_every_consistent_point():
    rng = np.random.default_rng(2)
    for method in ("sequential", "fusion"):
        for _ in range(100):
            f = _stressed_filter(rng)
            f.measurement_update = method
            x_true = _ellipsoid_samples(rng, f.center, f.shape, 4)[-1]
            y = x_true + rng.uniform(-1, 1, 4) * BE
            X = _ellipsoid_samples(rng, f.center, f.shape, 20_000)
            keep = np.all(np.abs(X - y) <= BE, axis=1)
            f.update(y)
            if f.last_outlier:
                continue
            d = X[keep] - f.center
            d[:, 2] = wrap_angle(d[:, 2])  # the centre's heading is wrapped
            q = ell.quad_form(np.zeros(4), f.shape, d)
            assert q.size == 0 or q.max() <= 1.0 + 1e-9
            assert f.contains(x_true)


def test_smf_contains_truth_at_every_step_under_uniform_noise():
    rng = np.random.default_rng(3)
    for trial in range(10):
        x = np.array([0.0, 0.0, 0.0, 1.0])
        f = SetMembershipFilter(x + rng.uniform(-1, 1, 4) * BE, BW, BE, DT, L)
        assert f.contains(x)
        for k in range(200):
            u = np.array([0.5 * math.sin(0.05 * k + trial), 0.3 * math.cos(0.03 * k)])
            x = step(x, u, DT, L) + rng.uniform(-1, 1, 4) * BW
            f.predict(u)
            f.update(x + rng.uniform(-1, 1, 4) * BE)
            assert f.contains(x), (trial, k)
            assert np.all(np.isfinite(f.shape)) and np.all(np.linalg.eigvalsh(f.shape) > 0)
        assert f.outliers_rejected == 0 and f.resets == 0


def test_smf_rejects_outliers_and_resets_after_five_in_a_row():
    x = np.array([1.0, 2.0, 0.3, 1.0])
    f = SetMembershipFilter(x, BW, BE, DT, L, reset_after=5)
    u = np.zeros(2)
    for _ in range(20):
        x = step(x, u, DT, L)
        f.predict(u)
        f.update(x)
    for k in range(5):
        x = step(x, u, DT, L)
        f.predict(u)
        f.update(x + np.array([2.0, 0, 0, 0]))  # px far outside: an outlier each time
        assert f.last_outlier
        assert f.resets == (1 if k == 4 else 0)
    assert f.outliers_rejected == 5
    assert np.isclose(f.center[0], x[0] + 2.0)  # re-initialised on the measurement


def test_smf_and_ukf_handle_the_heading_seam():
    x = np.array([0.0, 0.0, math.pi - 0.01, 1.0])
    y0 = x.copy()
    s = SetMembershipFilter(y0, BW, BE, DT, L)
    u_ = UnscentedKalmanFilter(
        y0, np.diag((BW / 3) ** 2), np.diag((BE / 3) ** 2), bicycle_fx(DT, L)
    )
    u = np.array([0.05, 0.0])  # turning left: crosses +pi
    rng = np.random.default_rng(4)
    for _ in range(30):
        x = step(x, u, DT, L)
        y = x + rng.uniform(-1, 1, 4) * BE
        y[2] = math.remainder(y[2], 2 * math.pi)
        for f in (s, u_):
            f.predict(u)
            f.update(y)
        assert s.contains(x)
        err = math.remainder(u_.center[2] - x[2], 2 * math.pi)
        assert abs(err) < 0.1
        assert -math.pi < s.center[2] <= math.pi and -math.pi < u_.center[2] <= math.pi


@pytest.mark.parametrize("alpha", [1.0, 0.5])
def test_ukf_equals_kalman_filter_on_a_linear_model(alpha):
    rng = np.random.default_rng(5)
    for _ in range(10):
        A = np.eye(4) + 0.1 * rng.normal(size=(4, 4))
        B = rng.normal(size=(4, 2))
        Q = np.diag(rng.uniform(0.01, 0.1, 4))
        R = np.diag(rng.uniform(0.05, 0.2, 4))
        y0 = rng.normal(size=4)
        ukf = UnscentedKalmanFilter(
            y0, Q, R, lambda X, u, A=A, B=B: X @ A.T + B @ u, alpha=alpha, angle_index=None
        )
        x, P = y0.copy(), R.copy()
        for _ in range(50):
            u = rng.normal(size=2)
            y = rng.normal(size=4)
            ukf.predict(u)
            ukf.update(y)
            x = A @ x + B @ u
            P = A @ P @ A.T + Q
            K = P @ np.linalg.inv(P + R)
            x = x + K @ (y - x)
            P = P - K @ P
            assert np.max(np.abs(ukf.center - x)) < 1e-9
            assert np.max(np.abs(ukf.shape - P)) < 1e-9


def test_cholesky_jitter_survives_singular_and_indefinite_input():
    S = cholesky_jitter(np.zeros((4, 4)))
    assert np.all(np.isfinite(S))
    M = np.diag([1.0, 1.0, 0.0, -1e-14])
    S = cholesky_jitter(M)
    assert np.allclose(S @ S.T, np.diag([1, 1, 0, 0]), atol=1e-6)
