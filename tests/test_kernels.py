"""The compiled kernels (smfbench/estimators/kernels.py, smfbench/mpc/kernels.py) equal the numpy
code they replace to 1e-12 (relative, or absolute to the array's scale for entries near 0), on
random cases and on the edge cases; the numpy versions are smfbench's own numpy functions (kept
unchanged) and the copies of the replaced methods in tests/reference_impl.py (perf3)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smfbench.config import NavigationConfig
from smfbench.estimators import kernels as ek
from smfbench.estimators import zkernels as ezk
from smfbench.estimators.smf import SetMembershipFilter, _sanitise
from smfbench.estimators.ukf import UnscentedKalmanFilter, bicycle_fx, cholesky_jitter
from smfbench.estimators.zsmf import ZonotopeSMF
from smfbench.mpc import kernels as mk
from smfbench.mpc import margins
from smfbench.mpc import zkernels as zk
from smfbench.mpc.controllers import resolve
from smfbench.mpc.problem import MPCWeights, StepProblem
from smfbench.mpc.sqp import SQPController, linearise
from smfbench.sets import ellipsoid as ell
from smfbench.sets import kernels as set_kernels
from smfbench.sets import zonotope as zono
from smfbench.sets.box import box_generators
from smfbench.sim import model
from smfbench.sim.noise import channel_model

import reference_impl as ref
from conftest import ROOT, random_step_inputs

CFG = NavigationConfig()
W = MPCWeights.from_config(CFG)
OBS = np.asarray(CFG.scene.obstacles, float)
PROC = channel_model(CFG.noise.process)
B_PROC = np.array([0.01, 0.01, 0.005, 0.02])
B_MEAS = np.array([0.10, 0.10, 0.05, 0.10])
TOL = 1e-12
HYP = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def assert_close(new, old, tol: float = TOL) -> None:
    """|new - old| <= tol * max(|old|, max |old| of the array) entrywise (exactly equal if 0)."""
    new, old = np.asarray(new, float), np.asarray(old, float)
    assert new.shape == old.shape
    assert np.all(np.isfinite(new)) == np.all(np.isfinite(old))
    scale = max(float(np.abs(old).max(initial=0.0)), 1e-300)
    np.testing.assert_allclose(new, old, rtol=tol, atol=tol * scale)


def rand_pd(rng: np.random.Generator, n: int, log_spread: float = 2.0) -> np.ndarray:
    """Random PD (n, n) with eigenvalues 10^U(-log_spread/2, log_spread/2) in a random basis."""
    U, _ = np.linalg.qr(rng.normal(size=(n, n)))
    P = (U * 10.0 ** rng.uniform(-log_spread / 2, log_spread / 2, n)) @ U.T
    return 0.5 * (P + P.T)


def not_pd(rng: np.random.Generator, P: np.ndarray) -> np.ndarray:
    """P with its smallest eigenvalue set to 0, -1e-14 or -1e-3 (semidefinite or indefinite)."""
    w, U = np.linalg.eigh(P)
    w[0] = rng.choice([0.0, -1e-14, -1e-3])
    return (U * w) @ U.T


seeds = st.integers(0, 2**32 - 1)


# ---------------------------------------------------------------- helpers and the model


def test_wrap_equals_wrap_angle_bit_for_bit():
    rng = np.random.default_rng(1)
    k = np.arange(-6, 7)
    a = np.concatenate(
        [rng.uniform(-50, 50, 3000), k * np.pi, np.nextafter(k * np.pi, 1e9), [0.0, -0.0, 1e-300]]
    )
    a = np.concatenate([a, np.nextafter(k * np.pi, -1e9), np.nextafter(a, 0.0)])
    np.testing.assert_array_equal([ek.wrap(v) for v in a], model.wrap_angle(a))


@given(seeds, st.sampled_from([2.0, 6.0, 12.0]))
@HYP
def test_cholesky_is_lapack_dpotrf_bit_for_bit_and_agrees_on_definiteness(seed, spread):
    rng = np.random.default_rng(seed)
    P = rand_pd(rng, 4, spread)
    if rng.random() < 0.4:
        P = not_pd(rng, P)
    P = 0.5 * (P + P.T)
    L, ok = ek.cholesky(P)
    L_ref = ell.cholesky_lower(P)
    assert ok == (L_ref is not None)
    if ok:
        np.testing.assert_array_equal(L, L_ref)


def test_lower_inverse_is_dgesv_bit_for_bit():
    from scipy.linalg.lapack import dgesv

    rng = np.random.default_rng(2)
    for _ in range(300):
        L = np.linalg.cholesky(rand_pd(rng, 4, 8.0))
        np.testing.assert_array_equal(ek._lower_inverse(L), dgesv(L, np.eye(4))[2])


@given(seeds, st.sampled_from([1.0, 3.0, 6.0]))
@HYP
def test_remainder_bound_and_jacobian_equal_the_model(seed, spread):
    rng = np.random.default_rng(seed)
    c = rng.normal(size=4) * [5, 5, 3, 1]
    P = rand_pd(rng, 4, spread) * 10.0 ** rng.uniform(-4, 0)
    u = rng.uniform(-0.5, 0.5, 2)
    assert_close(ek.remainder_bound(c, P, 0.1), model.remainder_bound(c, P, 0.1))
    assert_close(ek.jacobian_x(c, u, 0.1, 0.5), model.jacobian_x(c, u, 0.1, 0.5))
    np.testing.assert_array_equal(
        ek.model_step(c, u, 0.1, 0.5, float(np.tan(u[0]))), model.step(c, u, 0.1, 0.5)
    )


# ---------------------------------------------------------------- Minkowski sums, sanitise


@pytest.mark.parametrize("support", [0, 1, 2, 3, 4])
@pytest.mark.parametrize("method", ["volume", "trace"])
def test_minkowski_sum_diag_equals_numpy_for_every_support_size(support, method):
    rng = np.random.default_rng(100 + support)
    for spread in (1.0, 4.0, 8.0):
        for _ in range(150):
            P1 = rand_pd(rng, 4, spread) * 10.0 ** rng.uniform(-4, 0)
            d = np.zeros(4)
            idx = rng.choice(4, support, replace=False)
            d[idx] = np.trace(P1) * 10.0 ** rng.uniform(-6, 1, support)
            new, status = ek.minkowski_sum_diag(P1, d, method == "volume")
            assert status == ek.OK
            assert_close(new, ell.minkowski_sum_diag(P1, d, method))


def test_py_pow_is_cpythons_float_power_bit_for_bit():
    """x ** 2 on a Python float is libm's pow, not x * x (0.1% of these x differ): the kernels
    restating Python-float code use py_pow."""
    rng = np.random.default_rng(7)
    xs = rng.normal(size=100_000) * 10.0 ** rng.uniform(-4, 4, 100_000)
    assert sum(float(x) ** 2 != float(x) * float(x) for x in xs) > 0  # the case exists here
    for y in (2.0, 3.0, 0.5, -1.5):
        assert all(ek.py_pow(abs(float(x)), y) == abs(float(x)) ** y for x in xs[:20_000])
    assert all(ek.py_pow(float(x), 2.0) == float(x) ** 2 for x in xs)


def test_remainder_bound_and_rank_two_minkowski_sums_equal_the_numpy_code_bit_for_bit():
    """The Python-float code paths (model.remainder_bound, the 2x2 eigenvalues of a rank-2
    volume Minkowski sum) to the last bit, over enough cases to meet pow's rare ulp."""
    from numba import njit

    @njit
    def remainder(c, P, dt):  # the kernel as the compiled callers inline it
        return ek.remainder_bound(c, P, dt)

    rng = np.random.default_rng(8)
    for _ in range(20_000):
        L = rng.normal(size=(4, 4)) * 0.1
        P, c = L @ L.T, rng.normal(size=4)
        np.testing.assert_array_equal(remainder(c, P, 0.1), model.remainder_bound(c, P, 0.1))
    for _ in range(3_000):
        P1 = rand_pd(rng, 4, 4.0) * 10.0 ** rng.uniform(-4, 0)
        d = np.zeros(4)
        d[rng.choice(4, 2, replace=False)] = np.trace(P1) * 10.0 ** rng.uniform(-6, 1, 2)
        new, status = ek.minkowski_sum_diag(P1, d, True)
        assert status == ek.OK
        np.testing.assert_array_equal(new, ell.minkowski_sum_diag(P1, d, "volume"))


def test_minkowski_sum_diag_flags_a_first_operand_that_is_not_pd():
    rng = np.random.default_rng(101)
    for _ in range(100):
        P1 = not_pd(rng, rand_pd(rng, 4))
        d = np.abs(rng.normal(size=4)) * 0.1
        P1 = 0.5 * (P1 + P1.T)
        _, status = ek.minkowski_sum_diag(P1, d, True)
        if ell.cholesky_lower(P1) is None:
            assert status == ek.FALLBACK
    P1 = np.diag([1.0, 2.0, 0.0, 0.0])
    assert ek.minkowski_sum_diag(P1, np.array([0.0, 0.0, 0.5, 0.1]), True)[1] == ek.FALLBACK


def test_sanitise_equals_numpy_on_pd_defective_and_non_finite_shapes():
    rng = np.random.default_rng(102)
    for _ in range(300):
        P = rand_pd(rng, 4, 6.0)
        if rng.random() < 0.5:  # the jitter loop runs (to its end for -1)
            w, U = np.linalg.eigh(P)
            w[0] = rng.choice([0.0, -1e-13, -1.0])
            P = (U * w) @ U.T + 1e-17 * rng.normal(size=(4, 4))
        new, status = ek.sanitise(P)
        assert status == ek.OK
        assert_close(new, _sanitise(P))
    bad = np.eye(4)
    bad[1, 2] = np.nan
    assert ek.sanitise(bad)[1] == ek.NON_FINITE
    with pytest.raises(FloatingPointError):
        _sanitise(bad)


def test_ensure_pd_equals_numpy_on_pd_and_indefinite_shapes():
    rng = np.random.default_rng(103)
    for _ in range(300):
        P = rand_pd(rng, 4, 6.0)
        if rng.random() < 0.5:
            P = not_pd(rng, P)
        assert_close(ek.ensure_pd(P), ell._ensure_pd(P))


# ---------------------------------------------------------------- strips


def test_strip_update_axis_equals_numpy_for_every_status():
    rng = np.random.default_rng(104)
    statuses = {}
    for _ in range(3000):
        c = rng.normal(size=4)
        P = rand_pd(rng, 4, rng.choice([1.0, 4.0])) * 0.1
        i = int(rng.integers(4))
        sigma = rng.uniform(0.001, 0.5)
        y = c[i] + rng.normal() * (np.sqrt(P[i, i]) + sigma) * rng.choice([0.1, 1.0, 3.0])
        for tighten in (True, False):
            c_new, P_new, status = ek.strip_update_axis(c, P, i, y, sigma, tighten)
            res = ell.strip_update_axis(c, P, i, y, sigma, tighten)
            name = {ek.UPDATED: ell.UPDATED, ek.UNCHANGED: ell.UNCHANGED, ek.EMPTY: ell.EMPTY}
            assert name[status] == res.status
            statuses[res.status] = statuses.get(res.status, 0) + 1
            assert_close(c_new, res.c)
            assert_close(P_new, res.P)
    assert set(statuses) == {ell.UPDATED, ell.UNCHANGED, ell.EMPTY}


def _smf(minkowski: str = "volume", tighten: bool = True, theta: float = 0.3):
    return SetMembershipFilter(
        np.array([1.0, 2.0, theta, 0.8]),
        B_PROC,
        B_MEAS,
        0.1,
        0.5,
        minkowski=minkowski,
        tighten=tighten,
    )


@given(seeds, st.sampled_from(["volume", "trace"]), st.sampled_from([1.0, 3.0, 6.0]))
@HYP
def test_smf_time_update_equals_the_numpy_method(seed, minkowski, spread):
    rng = np.random.default_rng(seed)
    f = _smf(minkowski)
    f.center = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-10, 10), rng.uniform(-0.5, 2.0)])
    f.shape = rand_pd(rng, 4, spread) * 10.0 ** rng.uniform(-5, 0)
    g = copy.deepcopy(f)
    u = rng.uniform([-0.5, -1.0], [0.5, 1.0])
    f.time_update(u)
    ref.smf_time_update_perf3(g, u)
    assert -np.pi < f.center[2] <= np.pi
    assert_close(f.center, g.center)
    assert_close(f.shape, g.shape)


def test_smf_time_update_falls_back_to_numpy_for_a_shape_that_is_not_pd():
    rng = np.random.default_rng(105)
    n_fallback = 0
    for _ in range(50):
        f = _smf()
        f.shape = not_pd(rng, rand_pd(rng, 4) * 0.01)
        f.shape = 0.5 * (f.shape + f.shape.T)
        g = copy.deepcopy(f)
        u = rng.uniform([-0.5, -1.0], [0.5, 1.0])
        F = model.jacobian_x(f.center, u, 0.1, 0.5)
        n_fallback += ell.cholesky_lower(F @ f.shape @ F.T) is None
        f.time_update(u)
        ref.smf_time_update_perf3(g, u)
        assert_close(f.center, g.center)
        assert_close(f.shape, g.shape)
    assert n_fallback > 0


def test_smf_raises_floating_point_error_on_a_non_finite_shape_as_before():
    for method in ("time_update", "apply_measurement"):
        f = _smf()
        f.shape = f.shape.copy()
        f.shape[0, 0] = np.inf
        g = copy.deepcopy(f)
        args = (np.array([0.1, 0.0]),) if method == "time_update" else (f.center + 0.01,)
        with pytest.raises(FloatingPointError):
            getattr(f, method)(*args)
        with pytest.raises(FloatingPointError):
            (
                ref.smf_time_update_perf3
                if method == "time_update"
                else ref.smf_apply_measurement_perf3
            )(g, *args)


@given(
    seeds,
    st.sampled_from([0.0, 0.5, 1.0, 3.0]),
    st.booleans(),
    st.sampled_from([frozenset(), frozenset({0}), frozenset({2, 3}), frozenset({0, 1, 2, 3})]),
)
@HYP
def test_smf_sequential_update_equals_the_numpy_method(seed, miss, tighten, skip):
    """miss 0: the measurement at the centre (strips unchanged); 3: strips missing the set."""
    rng = np.random.default_rng(seed)
    f = _smf(tighten=tighten, theta=rng.uniform(-np.pi, np.pi))
    f.shape = rand_pd(rng, 4, rng.choice([1.0, 4.0])) * 10.0 ** rng.uniform(-4, -1)
    g = copy.deepcopy(f)
    half = B_MEAS + np.sqrt(np.diag(f.shape))
    y = f.center + miss * half * rng.uniform(-1, 1, 4)
    y[2] += rng.choice([0.0, 2 * np.pi, -4 * np.pi])  # heading residuals are wrapped
    rej = f.apply_measurement(y, skip)
    rej_ref = ref.smf_apply_measurement_perf3(g, y, skip)
    assert rej == rej_ref
    assert -np.pi < f.center[2] <= np.pi
    assert_close(f.center, g.center)
    assert_close(f.shape, g.shape)


@pytest.mark.parametrize("outliers", ["reset", "omne"])
@pytest.mark.parametrize("minkowski", ["volume", "trace"])
def test_smf_filter_runs_equal_the_numpy_methods_step_by_step(outliers, minkowski):
    rng = np.random.default_rng(106)
    counted = 0
    for _ in range(6):
        x = np.array([0.0, 0.0, rng.uniform(-3, 3), 1.0])
        f = SetMembershipFilter(x, B_PROC, B_MEAS, 0.1, 0.5, minkowski=minkowski, outliers=outliers)
        g = copy.deepcopy(f)
        g.time_update = lambda u, g=g: ref.smf_time_update_perf3(g, u)
        g.apply_measurement = lambda y, skip=frozenset(), g=g: ref.smf_apply_measurement_perf3(
            g, y, skip
        )
        for _ in range(120):
            u = rng.uniform([-0.5, -1.0], [0.5, 1.0])
            x = model.step(x, u, 0.1, 0.5) + rng.uniform(-B_PROC, B_PROC)
            e = rng.uniform(-B_MEAS, B_MEAS) * np.where(rng.random(4) < 0.05, 5.0, 1.0)
            f.predict(u)
            g.predict(u)
            assert_close(f.center, g.center)
            assert_close(f.shape, g.shape)
            f.update(x + e)
            g.update(x + e)
            assert_close(f.center, g.center)
            assert_close(f.shape, g.shape)
            assert (f.outliers_rejected, f.resets, f.last_outlier) == (
                g.outliers_rejected,
                g.resets,
                g.last_outlier,
            )
            g.center, g.shape = f.center.copy(), f.shape.copy()  # compare step by step
        counted += f.outliers_rejected
    assert counted > 0


# ---------------------------------------------------------------- UKF


@given(seeds, st.sampled_from([2.0, 8.0, 14.0]))
@HYP
def test_cholesky_jitter_equals_numpy(seed, spread):
    rng = np.random.default_rng(seed)
    P = rand_pd(rng, 4, spread)
    if rng.random() < 0.4:
        w, U = np.linalg.eigh(P)
        w[: rng.integers(1, 3)] = rng.choice([0.0, -1e-9, -1.0])
        P = (U * w) @ U.T
    new, old = ek.cholesky_jitter(P), cholesky_jitter(P)
    # the eigenvalue-clipped factor is unique only up to the eigenvectors' signs: compare L L'
    assert_close(new @ new.T, old @ old.T)
    if np.allclose(np.triu(old, 1), 0.0):
        assert_close(new, old)


@pytest.mark.parametrize("gate_prob", [None, 0.99, 1e-6])
@pytest.mark.parametrize("spread", [1.0, 40.0])
def test_ukf_steps_equal_the_numpy_methods(gate_prob, spread):
    """Spread 40: sigma points wrap around pi; gate 1e-6: the gate rejects every component."""
    rng = np.random.default_rng(107)
    dt, L = 0.1, 0.5
    gated = 0
    for _ in range(5):
        Q = np.diag(B_PROC**2 / 3.0) * spread
        R = np.diag(B_MEAS**2 / 3.0) * spread
        x = np.array([0.0, 0.0, rng.uniform(-3.1, 3.1), 1.0])
        f = UnscentedKalmanFilter(x, Q, R, bicycle_fx(dt, L), gate_prob=gate_prob)
        assert f._bicycle == (dt, L)
        g = copy.deepcopy(f)
        for _ in range(80):
            u = rng.uniform([-0.5, -1.0], [0.5, 1.0])
            x = model.step(x, u, dt, L) + rng.uniform(-B_PROC, B_PROC) * np.sqrt(spread)
            e = rng.uniform(-B_MEAS, B_MEAS) * np.where(rng.random(4) < 0.05, 8.0 * spread, 1.0)
            f.predict(u)
            ref.ukf_predict_perf3(g, u)
            assert -np.pi < f.center[2] <= np.pi
            assert_close(f.center, g.center)
            assert_close(f.shape, g.shape)
            f.update(x + e)
            ref.ukf_update_perf3(g, x + e)
            assert_close(f.center, g.center)
            assert_close(f.shape, g.shape)
            assert (f.outliers_rejected, f.last_outlier) == (g.outliers_rejected, g.last_outlier)
            g.center, g.shape = f.center.copy(), f.shape.copy()
        gated += f.outliers_rejected
    assert gate_prob is None or gated > 0


def test_ukf_with_another_process_model_keeps_the_numpy_path():
    fx = bicycle_fx(0.1, 0.5)
    f = UnscentedKalmanFilter(
        np.zeros(4), np.eye(4) * 1e-3, np.eye(4) * 1e-2, lambda X, u: fx(X, u)
    )
    assert f._bicycle is None
    g = copy.deepcopy(f)
    f.predict(np.array([0.1, 0.2]))
    ref.ukf_predict_perf3(g, np.array([0.1, 0.2]))
    np.testing.assert_array_equal(f.shape, g.shape)


# ---------------------------------------------------------------- MPC


def rand_pos_shapes(rng: np.random.Generator, M: int) -> np.ndarray:
    A = rng.normal(size=(M, 2, 2)) * rng.uniform(0.01, 1.0, (M, 1, 1))
    return A @ np.transpose(A, (0, 2, 1)) + 1e-4 * np.eye(2)


@given(seeds, st.booleans(), st.sampled_from([0.05, 1.0, 3.0]))
@HYP
def test_risk_terms_equal_numpy_bit_for_bit_with_points_inside_and_outside(seed, frozen, spread):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 11, (W.N, 2))
    pts[:4] = OBS[rng.integers(len(OBS), size=4), :2] + rng.normal(size=(4, 2)) * 0.05
    P = rand_pos_shapes(rng, 1 if frozen else W.N) * spread
    P = np.broadcast_to(P, (W.N, 2, 2)).copy()
    args = (pts, P, OBS, 0.3, rng.uniform(0.5, 2), rng.uniform(0.5, 1.5), 0.05)
    for new, old in zip(mk.risk_terms(*args), margins.risk_terms(*args), strict=True):
        np.testing.assert_array_equal(new, old)


def test_risk_geometry_equals_the_numpy_expressions_with_degenerate_shapes():
    """risk_geometry's arctan2 arguments and areas against margins.risk_terms' numpy lines,
    bit for bit and sign of zero, for shapes with det > 0, = +-0, < 0 and NaN."""
    rng = np.random.default_rng(141)
    P = rand_pos_shapes(rng, 40)
    P[0] = [[1.0, 1.0], [1.0, 1.0]]  # det = 0
    P[1] = [[-0.0, 0.0], [0.0, 1.0]]  # det = -0.0
    P[2] = [[1.0, 2.0], [2.0, 1.0]]  # det < 0
    P[3, 0, 1] = np.nan
    P[4] = [[0.0, 0.0], [0.0, 0.0]]
    y, x, area = mk.risk_geometry(P)
    det = P[:, 0, 0] * P[:, 1, 1] - P[:, 0, 1] * P[:, 1, 0]
    want = math.pi * np.sqrt(np.maximum(det, 0.0))
    np.testing.assert_array_equal(area, want)
    assert np.array_equal(np.signbit(area), np.signbit(want))
    np.testing.assert_array_equal(0.5 * np.arctan2(y, x), mk.major_angles(P))


def test_ellipse_distance_equals_the_batch_version_bit_for_bit_inside_and_outside():
    """kernels.ellipse_distances (each ellipse's axes once for its J points) against
    margins.batch_ellipse_distance on the pairs as margins.risk_terms lays them out."""
    rng = np.random.default_rng(108)
    for _ in range(20):
        N, J = 40, 6
        c = rng.normal(size=(N, 2)) * 5
        P = rand_pos_shapes(rng, N)
        pts = c[rng.integers(0, N, J)] + rng.normal(size=(J, 2)) * rng.uniform(0.01, 5.0, (J, 1))
        pts[0] = c[3]  # at a centre
        o = np.broadcast_to(pts, (N, J, 2)).reshape(N * J, 2)
        dist, g = margins.batch_ellipse_distance(o, np.repeat(c, J, axis=0), np.repeat(P, J, 0))
        assert (dist == 0).sum() >= 1 and (dist > 0).sum() > 100
        d_k, g_k = mk.ellipse_distances(pts, c, P, mk.major_angles(P))
        np.testing.assert_array_equal(d_k, dist)
        np.testing.assert_array_equal(g_k, g)


def test_rollout_linearise_equals_rollout_and_linearise_bit_for_bit():
    rng = np.random.default_rng(109)
    for _ in range(300):
        x0 = rng.normal(size=4) * [5, 5, 3, 1]
        u = rng.uniform(-0.6, 0.6, (W.N, 2))
        x, A, B = mk.rollout_linearise(x0, u, np.tan(u[:, 0]), W.dt, W.wheelbase)
        x_ref = model.rollout(x0, u, W.dt, W.wheelbase)
        A_ref, B_ref, f_ref = linearise(x_ref, u, W.dt, W.wheelbase)
        np.testing.assert_array_equal(x, x_ref)
        np.testing.assert_array_equal(A, A_ref)
        np.testing.assert_array_equal(B, B_ref)
        np.testing.assert_array_equal(x[1:], f_ref)


@pytest.mark.parametrize("name", ["smf_mpc", "ukf_mpc", "r_mpc"])
@pytest.mark.parametrize("propagation", ["frozen", "open_loop"])
@pytest.mark.parametrize("n_obs", [0, 5])
def test_qp_assembly_kernel_equals_the_numpy_assembly_bit_for_bit(name, propagation, n_obs):
    rng = np.random.default_rng(110)
    ctrl = resolve(name, CFG)
    ctrl = type(ctrl)(**{**ctrl.__dict__, "propagation": propagation})
    obs = OBS[:n_obs]
    sq = SQPController(W, ctrl, obs, CFG.mpc, PROC.b, PROC.covariance())
    for i in range(30):
        x0, u_prev, u_red, ref_states = random_step_inputs(rng, W.N, W.Nc, (-0.5, 2.0))
        P_est = rand_pd(rng, 4) * 0.01
        pb = StepProblem(W, ctrl, x0, u_prev, ref_states, obs, None)
        x_nom = pb.rollout(u_red)
        if i == 0 and n_obs:
            x_nom[3, :2] = obs[1, :2]  # a stage on an obstacle centre: the fallback normal
        A, B, f_nom = linearise(x_nom, pb.expand(u_red), W.dt, W.wheelbase)
        pb.P_pos = sq.stage_shapes(P_est, x_nom, A)
        new = sq._assemble(pb, x_nom, u_red, A, B, f_nom, ref_states)
        old = ref.assemble_perf3(sq, pb, x_nom, u_red, A, B, f_nom, ref_states)
        for a, b in zip(new, old, strict=True):
            np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------- zonotopic and open-loop margins


def test_pairwise_sum_is_numpys_sum_bit_for_bit():
    rng = np.random.default_rng(120)
    for n in [*range(0, 40), 127, 128, 129, 255, 256, 257, 300, 600, 1111, 5000]:
        for _ in range(20):
            a = rng.normal(size=n) * 10.0 ** rng.uniform(-8, 8, n)
            assert ezk.pairwise_sum(a) == np.sum(a)
            assert zk._sequential_sum(a) == (sum(a.tolist()) if n else 0.0)


def rand_generators(rng: np.random.Generator, n: int, N: int, m: int) -> np.ndarray:
    """Random generators (N, n, m): spread scales, some zero, some on an axis, some parallel."""
    G = rng.normal(size=(N, n, m)) * 10.0 ** rng.uniform(-4, 0, (N, 1, m))
    for j in range(m):
        r = rng.random()
        if r < 0.1:
            G[:, :, j] = 0.0
        elif r < 0.2:
            G[:, 1:, j] = 0.0  # along x (a zero y: the orientation's tie rule)
        elif r < 0.25:
            G[:, 0, j] = -G[:, 0, j] if n == 2 else G[:, 0, j]
            G[:, 1:, j] = 0.0
        elif r < 0.35 and j:
            G[:, :, j] = G[:, :, j - 1] * rng.choice([-2.0, 0.5, 1.0])  # parallel: equal angles
        elif r < 0.4:
            G[:, :, j] *= 1e-16  # below zonotope._ZERO: dropped
    return G


@given(
    seeds,
    st.sampled_from(["frozen", "per stage", "held"]),
    st.sampled_from([0, 1, 2, 3, 5, 8, 9, 13, 16, 20]),
)
@HYP
def test_zonotope_risk_terms_equal_numpy_bit_for_bit(seed, stages, m):
    """Points inside, on and far from the sets, frozen and per-stage generators, stages held
    (a tube: each of its first stages its own set, then the last one held, with a repeat
    between), zero, parallel and dropped generators, no generator at all."""
    rng = np.random.default_rng(seed)
    frozen = stages == "frozen"
    G = rand_generators(rng, 2, 1 if frozen else W.N, m) * rng.choice([0.05, 1.0, 3.0])
    G = np.broadcast_to(G, (W.N, 2, m)).copy()
    if stages == "held":
        j_star = int(rng.integers(1, W.N))
        G[j_star:] = G[j_star - 1]
        if j_star > 2:
            G[1] = G[0]
    pts = rng.uniform(-1, 11, (W.N, 2))
    pts[:6] = OBS[rng.integers(len(OBS), size=6), :2] + rng.normal(size=(6, 2)) * 0.05
    pts[6] = OBS[0, :2]  # an obstacle centre on the plan
    args = (pts, G, OBS, 0.3, rng.uniform(0.5, 2), rng.uniform(0.5, 1.5), 0.05)
    for new, old in zip(
        zk.zonotope_risk_terms(*args), margins.zonotope_risk_terms(*args), strict=True
    ):
        np.testing.assert_array_equal(new, old)


def test_zonotope_clearance_and_area_equal_numpy_on_edge_cases():
    """A segment, a square, collinear generators, all-zero and dropped generators, points at
    the centre, on a vertex, on an edge, inside and outside."""
    cases = [
        np.zeros((2, 3)),
        np.array([[0.3], [0.0]]),
        np.array([[-0.3], [0.0]]),
        np.array([[0.0], [-0.2]]),
        np.array([[0.2, 0.0], [0.0, 0.2]]),
        np.array([[0.2, -0.4, 1e-16], [0.1, -0.2, 0.0]]),
        np.array([[0.2, 0.0, -0.1, 0.3], [0.0, -0.2, 0.1, 0.3]]),
    ]
    rng = np.random.default_rng(121)
    for G in cases:
        V = zono.vertices_2d(np.zeros(2), G)
        d = np.concatenate([np.zeros((1, 2)), V, 0.5 * (V + np.roll(V, -1, axis=0)), 0.5 * V])
        d = np.concatenate([d, 2.0 * V, rng.normal(size=(30, 2)) * 0.3])
        obs = np.column_stack([d, np.full(len(d), 0.4)])
        Gs = np.ascontiguousarray(G[None])
        held = np.zeros(1, np.bool_)  # one stage: nothing held
        dist, g = zk.zonotope_clearances(np.zeros((1, 2)), Gs, zk.fresh_angles(Gs, held), obs, held)
        d_ref, g_ref = margins.zonotope_clearance(d, np.zeros((len(d), 2)), G)
        np.testing.assert_array_equal(dist, d_ref)
        np.testing.assert_array_equal(g, g_ref)
        assert (dist == 0).any() or not G.any()
        np.testing.assert_array_equal(zk.vertices_2d(Gs[0], zk.fresh_angles(Gs, held)[0]), V)
        assert zk.area_2d(Gs[0]) == zono.area_2d(G)
        for pts in (np.zeros((W.N, 2)), rng.uniform(-1, 1, (W.N, 2))):
            Gn = np.broadcast_to(G, (W.N, *G.shape)).copy()
            args = (pts, Gn, obs[:5], 0.3, 1.0, 1.0, 0.05)
            for new, old in zip(
                zk.zonotope_risk_terms(*args), margins.zonotope_risk_terms(*args), strict=True
            ):
                np.testing.assert_array_equal(new, old)


def _plan(rng: np.random.Generator):
    x0 = np.array([*rng.uniform(0, 10, 2), rng.uniform(-3, 3), rng.uniform(-0.5, 2.0)])
    u = rng.uniform([-0.5, -1.0], [0.5, 1.0], (W.N, 2))
    return mk.rollout_linearise(x0, u, np.tan(u[:, 0]), W.dt, W.wheelbase)[:2]


@given(seeds, st.sampled_from([0, 1, 2, 4, 6, 9, 12, 16]), st.booleans(), st.booleans())
@HYP
def test_propagate_zonotope_generators_equals_numpy_bit_for_bit(seed, m, fortran, no_process):
    """C- and F-ordered G0 (numpy sums their rows in different orders), zero and dropped
    generators, a zero process bound, reductions that box many generators."""
    rng = np.random.default_rng(seed)
    G0 = rand_generators(rng, 4, 1, m)[0] * rng.choice([0.01, 0.1, 0.5])
    if fortran:
        G0 = np.asfortranarray(G0)
    x_nom, A = _plan(rng)
    b = np.zeros(4) if no_process else B_PROC * rng.uniform(0.1, 3.0)
    new = zk.propagate_zonotope_generators(G0, x_nom, A, b, W.dt)
    np.testing.assert_array_equal(new, margins.propagate_zonotope_generators(G0, x_nom, A, b, W.dt))


def test_reduce_girard_and_helpers_equal_numpy():
    rng = np.random.default_rng(122)
    for _ in range(500):
        m = int(rng.integers(0, 30))
        G = rand_generators(rng, 4, 1, m)[0]
        G[:, rng.random(m) < 0.3] *= 1e-3  # many ties of the score among box-like columns
        limit = int(rng.integers(4, 16))
        np.testing.assert_array_equal(
            zk.reduce_girard(G, limit), zono.reduce_order(np.zeros(4), G, limit / 4.0)
        )
        key = -np.round(rng.normal(size=m), 1)  # ties
        np.testing.assert_array_equal(zk._stable_argsort(key), np.argsort(key, kind="stable"))
        half = rng.normal(size=4) * (rng.random(4) < 0.6)
        np.testing.assert_array_equal(zk._box_generators(half), zono.from_box(np.zeros(4), half)[1])
        c = rng.normal(size=4) * [5, 5, 3, 1]
        r = np.abs(rng.normal(size=4)) * 10.0 ** rng.uniform(-4, 1)
        np.testing.assert_array_equal(
            zk.remainder_bound_box(c, r, 0.1), model.remainder_bound_box(c, r, 0.1)
        )


@given(seeds, st.sampled_from([1.0, 4.0, 8.0]), st.booleans())
@HYP
def test_propagate_smf_shapes_equals_numpy_bit_for_bit(seed, spread, zero_process):
    rng = np.random.default_rng(seed)
    P0 = rand_pd(rng, 4, spread)
    P0 *= 10.0 ** rng.uniform(-6, -0.5) / np.linalg.eigvalsh(P0)[-1]
    if rng.random() < 0.1:
        P0 = np.zeros((4, 4))
    x_nom, A = _plan(rng)
    b = np.zeros(4) if zero_process else B_PROC * rng.uniform(0.1, 3.0)
    new = zk.propagate_smf_shapes(P0, x_nom, A, b, W.dt)
    np.testing.assert_array_equal(new, margins.propagate_smf_shapes(P0, x_nom, A, b, W.dt))


def test_propagation_kernels_fall_back_to_numpy_as_before():
    """A non-contiguous set takes the numpy code; a shape that overflows raises its error."""
    rng = np.random.default_rng(123)
    x_nom, A = _plan(rng)
    G0 = rng.normal(size=(4, 12))[:, ::2] * 0.05
    np.testing.assert_array_equal(
        zk.propagate_zonotope_generators(G0, x_nom, A, B_PROC, W.dt),
        margins.propagate_zonotope_generators(G0, x_nom, A, B_PROC, W.dt),
    )
    P0 = (rand_pd(rng, 4) * 0.01)[:, [0, 1, 2, 3]]  # F-ordered
    np.testing.assert_array_equal(
        zk.propagate_smf_shapes(P0, x_nom, A, B_PROC, W.dt),
        margins.propagate_smf_shapes(P0, x_nom, A, B_PROC, W.dt),
    )
    with pytest.raises(OverflowError):
        margins.propagate_smf_shapes(np.eye(4) * 1e3, x_nom, A, B_PROC, W.dt)
    with pytest.raises(OverflowError):
        zk.propagate_smf_shapes(np.eye(4) * 1e3, x_nom, A, B_PROC, W.dt)


@pytest.mark.parametrize("tighten", [True, False])
def test_zonotope_smf_update_equals_the_numpy_method_step_by_step(tighten):
    """Rejections (outliers, strips missing the set), skipped components, C- and F-ordered
    generators (a restored snapshot is C-ordered), headings around pi: the centre, the
    generators (their memory order too) and the rejected list bit for bit."""
    rng = np.random.default_rng(124)
    rejected = restored = 0
    for _ in range(12):
        x = np.array([0.0, 0.0, rng.uniform(-3.1, 3.1), 1.0])
        f = ZonotopeSMF(x + rng.uniform(-B_MEAS, B_MEAS), B_PROC, B_MEAS, 0.1, 0.5, tighten=tighten)
        for _ in range(100):
            u = rng.uniform([-0.5, -1.0], [0.5, 1.0])
            x = model.step(x, u, 0.1, 0.5) + rng.uniform(-B_PROC, B_PROC)
            f.time_update(u)
            e = rng.uniform(-B_MEAS, B_MEAS) * np.where(rng.random(4) < 0.05, 5.0, 1.0)
            skip = frozenset(i for i in range(4) if rng.random() < 0.05)
            if rng.random() < 0.1:
                f.restore(f.snapshot())
                restored += 1
            g = copy.deepcopy(f)
            assert f.apply_measurement(x + e, skip) == g._apply_measurement_numpy(x + e, skip)
            _assert_same_zonotope(f, g)
            rejected += f.outliers_rejected + len(g._apply_measurement_numpy(x + 3.0, skip))
            f = g
    assert rejected > 0 and restored > 0


def _assert_same_zonotope(f: ZonotopeSMF, g: ZonotopeSMF) -> None:
    """The same centre and generators to the bit, in the same memory order."""
    np.testing.assert_array_equal(f.center, g.center)
    np.testing.assert_array_equal(f.generators, g.generators)
    assert f.generators.flags.f_contiguous == g.generators.flags.f_contiguous
    assert f.generators.flags.c_contiguous == g.generators.flags.c_contiguous


def _random_generators(rng) -> np.ndarray:
    """A zonotope's generators (4, m), m in 1..44, rows of mixed scale, in C or Fortran order."""
    m = int(rng.integers(1, 45))
    G = rng.normal(size=(4, m)) * 10.0 ** rng.uniform(-4, 0, size=(4, 1))
    return np.asfortranarray(G) if rng.random() < 0.5 else G


@pytest.mark.parametrize("order", [1.0, 2.0, 4.0, 8.0])
def test_zonotope_smf_time_update_equals_the_numpy_method_step_by_step(order):
    """Filter runs with measurements between the steps (F-ordered generators), restored
    snapshots (C-ordered), random generator matrices of up to 44 columns (C and F order, so
    some steps reduce), speeds below 0 and headings around pi: the centre, the generators and
    their memory order bit for bit _time_update_numpy."""
    rng = np.random.default_rng(126)
    reduced = steps = 0
    for _ in range(40):
        x = np.array([0.0, 0.0, rng.uniform(-3.1, 3.1), rng.uniform(-0.5, 2.0)])
        b_w = B_PROC * rng.uniform(0.0, 3.0)
        f = ZonotopeSMF(x + rng.uniform(-B_MEAS, B_MEAS), b_w, B_MEAS, 0.1, 0.5, order=order)
        for _ in range(50):
            u = rng.uniform([-0.5, -1.0], [0.5, 1.0])
            r = rng.random()
            if r < 0.1:
                f.generators = _random_generators(rng)
            elif r < 0.2:
                f.restore(f.snapshot())
            g = copy.deepcopy(f)
            m_before = f.generators.shape[1]
            f.time_update(u)
            g._time_update_numpy(u)
            _assert_same_zonotope(f, g)
            reduced += g.generators.shape[1] < m_before
            steps += 1
            x = model.step(x, u, 0.1, 0.5) + rng.uniform(-b_w, b_w)
            f.apply_measurement(x + rng.uniform(-B_MEAS, B_MEAS))
    assert reduced > 0 and steps == 2000


def test_general_minkowski_sum_kernel_equals_the_numpy_sum_bit_for_bit():
    """kernels.minkowski_sum against ellipsoid.minkowski_sum on random PSD pairs of rank 1-4
    (a singular first operand: the reverse weight; both singular: the trace weight), both
    weight rules: every shape to the bit, and the volume weight found by Brent's search."""
    rng = np.random.default_rng(131)
    for it in range(3000):
        A = rng.normal(size=(4, int(rng.integers(1, 5)))) * 10.0 ** rng.uniform(-4, 1)
        B = rng.normal(size=(4, int(rng.integers(1, 5)))) * 10.0 ** rng.uniform(-4, 1)
        P1, P2 = A @ A.T, B @ B.T
        if it % 3 == 0:
            P1 = P1 + 1e-6 * np.eye(4)
        for volume in (True, False):
            got, status = ek.minkowski_sum(P1, P2, volume)
            assert status == ek.OK
            want = ell.minkowski_sum(P1, P2, "volume" if volume else "trace")
            np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("minkowski", ["volume", "trace"])
def test_smf_motion_time_update_equals_the_numpy_method_step_by_step(minkowski):
    """SMF runs under the motion model (eps bounds from 0 to 3x the default) with measurements
    between the steps, random shapes, inputs at rest (no noise shape), and from each run a set
    whose speed interval straddles 0 and one wholly below 0 (the speed floor's two cases): the
    kernel takes every step (status OK) and gives the centre and the shape of
    _time_update_numpy (the numpy code) to the bit."""
    from smfbench.config import DEFAULT_MOTION_BOUND
    from smfbench.sim import motion

    rng = np.random.default_rng(132)
    steps = 0

    def both(f: SetMembershipFilter, u: np.ndarray) -> None:
        g = copy.deepcopy(f)
        args = (f.center, f.shape, u, f.b_eps, 0.1, 0.5, minkowski == "volume")
        c, P, status = ek.smf_motion_time_update(*args)
        assert status == ek.OK
        f.time_update(u)
        g._time_update_numpy(u)
        for got in ((c, P), (f.center, f.shape)):
            np.testing.assert_array_equal(got[0], g.center)
            np.testing.assert_array_equal(got[1], g.shape)

    for _ in range(30):
        x = np.array([0.0, 0.0, rng.uniform(-3.1, 3.1), rng.uniform(0.0, 1.5)])
        b_eps = np.asarray(DEFAULT_MOTION_BOUND) * rng.uniform(0.0, 3.0)
        y0 = x + rng.uniform(-B_MEAS, B_MEAS)
        f = SetMembershipFilter(y0, b_eps, B_MEAS, 0.1, 0.5, minkowski, motion_model=True)
        for _ in range(40):
            u = rng.uniform([-0.5, -1.0], [0.5, 1.0]) if rng.random() < 0.8 else np.zeros(2)
            if rng.random() < 0.15:
                A = rng.normal(size=(4, 4)) * 10.0 ** rng.uniform(-3, 0)
                f.shape = A @ A.T + 1e-8 * np.eye(4)
            both(f, u)
            steps += 1
            x = motion.step(x, u, rng.uniform(-b_eps, b_eps), 0.1, 0.5)
            f.apply_measurement(x + rng.uniform(-B_MEAS, B_MEAS))
        for v0 in (0.05, -0.4):  # after braking: the speed interval straddles 0 / lies below
            h = copy.deepcopy(f)
            h.center = np.array([1.0, 1.0, 0.3, v0])
            h.shape = np.diag([0.01, 0.01, 0.01, 0.04])
            both(h, np.array([0.1, -1.0]))
    assert steps == 1200


@pytest.mark.parametrize("order", [1.0, 2.0, 4.0, 8.0])
def test_zonotope_smf_motion_time_update_equals_the_numpy_method_step_by_step(order):
    """Zonotopic SMF runs under the motion model (eps bounds from 0 to 3x the default) with
    measurements between the steps, random generator matrices of up to 44 columns (C and F
    order), speeds pushed below 0 (the speed floor's copies), inputs at rest: the kernel takes
    every step, and the centre, the generators and their memory order equal
    _time_update_numpy's to the bit (both orders and some reductions seen)."""
    from smfbench.config import DEFAULT_MOTION_BOUND
    from smfbench.estimators import zsmf
    from smfbench.sim import motion

    rng = np.random.default_rng(134)
    reduced, layouts = 0, set()
    for _ in range(15):
        x = np.array([0.0, 0.0, rng.uniform(-3.1, 3.1), rng.uniform(0.0, 1.5)])
        b = np.asarray(DEFAULT_MOTION_BOUND) * rng.uniform(0.0, 3.0)
        y0 = x + rng.uniform(-B_MEAS, B_MEAS)
        f = ZonotopeSMF(y0, b, B_MEAS, 0.1, 0.5, order=order, motion_model=True)
        for _ in range(40):
            u = rng.uniform([-0.5, -1.0], [0.5, 1.0]) if rng.random() < 0.8 else np.zeros(2)
            r = rng.random()
            if r < 0.1:
                f.generators = _random_generators(rng)
            elif r < 0.2:
                f.center = f.center + np.array([0.0, 0.0, 0.0, rng.uniform(-1.0, 0.2)])
            g = copy.deepcopy(f)
            status = zsmf._ZSMF_MOTION_TIME_UPDATE(
                np.ascontiguousarray(f.center),
                np.ascontiguousarray(f.generators),
                bool(f.generators.flags.c_contiguous),
                u,
                f.b_eps,
                0.1,
                0.5,
                (order + zsmf._HEADROOM) * 4,
                max(int(math.floor(order * 4 + 1e-9)), 4),
            )[3]
            assert status == ezk.OK
            m_before = f.generators.shape[1]
            f.time_update(u)
            g._time_update_numpy(u)
            _assert_same_zonotope(f, g)
            layouts.add(bool(g.generators.flags.c_contiguous))
            reduced += g.generators.shape[1] < m_before
            x = motion.step(x, u, rng.uniform(-b, b), 0.1, 0.5)
            f.apply_measurement(x + rng.uniform(-B_MEAS, B_MEAS))
    assert reduced > 0 and layouts == {True, False}


def test_zonotope_smf_kernels_leave_non_finite_inputs_to_the_numpy_code():
    """A non-finite input takes the numpy code (its own error or result); a state that turns
    non-finite raises FloatingPointError either way."""
    f = ZonotopeSMF(np.zeros(4), B_PROC, B_MEAS, 0.1, 0.5)
    with pytest.raises(ValueError), np.errstate(invalid="ignore"):  # math.tan(inf), as before
        copy.deepcopy(f).time_update(np.array([np.inf, 0.0]))
    with pytest.raises(ValueError):
        copy.deepcopy(f)._time_update_numpy(np.array([np.inf, 0.0]))
    y = np.array([np.nan, 0.0, 0.0, 0.0])  # an accepted NaN strip: the numpy code's error
    with pytest.raises(FloatingPointError):
        copy.deepcopy(f).apply_measurement(y)
    with pytest.raises(FloatingPointError):
        copy.deepcopy(f)._apply_measurement_numpy(y)
    big = copy.deepcopy(f)
    big.center = np.array([0.0, 0.0, 0.0, 1.7e308])
    with pytest.raises(FloatingPointError):
        big.time_update(np.array([0.1, 1e308]))


def test_zonotope_smf_other_options_keep_the_numpy_path(monkeypatch):
    calls = []
    monkeypatch.setattr(ezk, "zsmf_apply_measurement", lambda *a: calls.append(a))
    for opts in ({"strip_gain": "frad"}, {"reduction": "combastel"}):
        f = ZonotopeSMF(np.zeros(4), B_PROC, B_MEAS, 0.1, 0.5, **opts)
        g = copy.deepcopy(f)
        f.time_update(np.array([0.1, 0.2]))
        g.time_update(np.array([0.1, 0.2]))
        y = np.array([0.05, 0.0, 0.01, 0.0])
        assert f.apply_measurement(y) == g._apply_measurement_numpy(y)
        np.testing.assert_array_equal(f.generators, g.generators)
    assert not calls


@pytest.mark.parametrize("propagation", ["frozen", "open_loop"])
@pytest.mark.parametrize("variant", [{}, {"risk": False}, {"margin": "constant"}])
@pytest.mark.parametrize("n_obs", [0, 5])
def test_zonotope_qp_assembly_kernel_equals_the_numpy_assembly_bit_for_bit(
    monkeypatch, propagation, variant, n_obs
):
    """smf_zono_mpc's assembly through kernels.assemble (zonotope support margins, zkernels'
    risk inputs) against _assemble_numpy on margins' numpy risk term."""
    from smfbench.mpc import sqp as sqp_module

    rng = np.random.default_rng(125)
    ctrl = resolve("smf_zono_mpc", CFG)
    extra = {"margin_constant": 0.14} if variant.get("margin") == "constant" else {}
    ctrl = type(ctrl)(**{**ctrl.__dict__, "propagation": propagation, **variant, **extra})
    obs = OBS[:n_obs]
    sq = SQPController(W, ctrl, obs, CFG.mpc, PROC.b, PROC.covariance())
    for i in range(25):
        x0, u_prev, u_red, ref_states = random_step_inputs(rng, W.N, W.Nc, (-0.5, 2.0))
        G_est = rand_generators(rng, 4, 1, int(rng.integers(1, 17)))[0] * 0.1
        if i % 2:
            G_est = np.asfortranarray(G_est)
        pb = StepProblem(W, ctrl, x0, u_prev, ref_states, obs, None)
        x_nom = pb.rollout(u_red)
        if i == 0 and n_obs:
            x_nom[3, :2] = obs[1, :2]  # a stage on an obstacle centre: inside the set
        A, B, f_nom = linearise(x_nom, pb.expand(u_red), W.dt, W.wheelbase)
        pb.P_pos = sq.stage_shapes(zono.outer_ellipsoid(G_est), x_nom, A)
        pb.G_pos = sq.stage_generators(G_est, x_nom, A)
        new = sq._assemble(pb, x_nom, u_red, A, B, f_nom, ref_states)
        with monkeypatch.context() as m:
            m.setattr(sqp_module, "zonotope_risk_terms", margins.zonotope_risk_terms)
            old = sq._assemble_numpy(pb, x_nom, u_red, A, B, f_nom, ref_states)
        for a, b in zip(new, old, strict=True):
            np.testing.assert_array_equal(a, b)


ONE_SIGNATURE = """
import json
import numpy as np
from smfbench.compiled import warm_up
from smfbench.estimators import kernels as ek, zkernels as ezk
from smfbench.mpc import kernels as mk, zkernels as zk

warm_up()
P = np.diag([1.0, 2.0, 3.0, 4.0])
ek.minkowski_sum_diag(P, np.ones(4), True)
ek.strip_update_axis(np.zeros(4), P, 1, 0.1, 0.2, True)
ek.sanitise(P)
ek.ensure_pd(P)
out = {}
for mod in (ek, mk, zk, ezk):
    for name, f in vars(mod).items():
        if hasattr(f, "signatures") and not name.startswith("_"):
            out[mod.__name__ + "." + name] = [str(sig) for sig in f.signatures]
print(json.dumps(out))
"""


def test_every_kernel_compiles_to_one_signature():
    """One signature per kernel after the warm-up: processes compiling at once write the same
    cache entries. In a fresh process: in this one, other tests call kernels with arrays of
    other layouts (their own business), and the order xdist runs them in is not fixed. A
    private helper that compiled kernels call with constant arguments is typed once per
    constant (Literal[int]) while its callers compile (a cold cache): the rule is the kernels'."""
    import json
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-c", ONE_SIGNATURE], cwd=ROOT, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    sigs = json.loads(proc.stdout.strip().splitlines()[-1])
    assert sigs and all(len(v) <= 1 for v in sigs.values()), {
        k: v for k, v in sigs.items() if len(v) > 1
    }


def test_ukf_update_raises_linalg_error_on_a_singular_innovation_covariance_as_before():
    f = UnscentedKalmanFilter(np.zeros(4), np.zeros((4, 4)), np.eye(4), bicycle_fx(0.1, 0.5))
    f.R = np.zeros((4, 4))
    f.shape = np.zeros((4, 4))
    g = copy.deepcopy(f)
    with pytest.raises(np.linalg.LinAlgError):
        f.update(np.ones(4))
    with pytest.raises(np.linalg.LinAlgError):
        ref.ukf_update_perf3(g, np.ones(4))


def _reference_about_numpy(ref: np.ndarray, x_nom: np.ndarray) -> np.ndarray:
    """SQPController.control's reference headings as numpy computed them before the kernel."""
    ref_k = ref.copy()
    ref_k[:, 2] = x_nom[1:, 2] + model.wrap_angle(ref[:, 2] - x_nom[1:, 2])
    return ref_k


def test_reference_about_equals_the_numpy_column_bit_for_bit():
    rng = np.random.default_rng(135)
    k = np.arange(-4, 5)
    for _ in range(300):
        ref = rng.uniform(-10.0, 10.0, (20, 4))
        x_nom = rng.uniform(-10.0, 10.0, (21, 4))
        ref[:, 2] = x_nom[1:, 2] + rng.choice(k, 20) * np.pi + rng.choice([0.0, 1e-15, -1e-15], 20)
        np.testing.assert_array_equal(
            mk.reference_about(ref, x_nom), _reference_about_numpy(ref, x_nom)
        )


def _numpy_route(monkeypatch) -> None:
    """Every class back on the numpy code the kernels replaced (main before the kernels)."""
    from smfbench.mpc import sqp as sqp_module

    S, U, Q = SetMembershipFilter, UnscentedKalmanFilter, SQPController
    monkeypatch.setattr(S, "time_update", S._time_update_numpy)
    monkeypatch.setattr(S, "apply_measurement", S._apply_measurement_numpy)
    monkeypatch.setattr(U, "predict", U._predict_numpy)
    monkeypatch.setattr(U, "update", U._update_numpy)
    monkeypatch.setattr(Q, "_assemble", Q._assemble_numpy)

    def rollout_linearise(x0, u, tan_u, dt, L):
        x = model.rollout(x0, u, dt, L)
        A, B, _ = linearise(x, u, dt, L)
        return x, A, B

    monkeypatch.setattr(sqp_module.kernels, "rollout_linearise", rollout_linearise)
    from smfbench.mpc import problem as problem_module

    for name in ("propagate_smf_shapes", "propagate_zonotope_generators", "zonotope_risk_terms"):
        monkeypatch.setattr(sqp_module, name, getattr(margins, name))
    monkeypatch.setattr(problem_module, "zonotope_risk_terms", margins.zonotope_risk_terms)
    monkeypatch.setattr(ZonotopeSMF, "time_update", ZonotopeSMF._time_update_numpy)
    monkeypatch.setattr(ZonotopeSMF, "apply_measurement", ZonotopeSMF._apply_measurement_numpy)
    monkeypatch.setattr(ZonotopeSMF, "contains", ZonotopeSMF._contains_numpy)
    monkeypatch.setattr(ezk, "outer_ellipsoid", zono.outer_ellipsoid)
    monkeypatch.setattr(mk, "reference_about", _reference_about_numpy)
    monkeypatch.setattr(S, "interval_hull", lambda f: f.uncertainty_set().interval_hull())
    monkeypatch.setattr(ZonotopeSMF, "interval_hull", lambda f: f.uncertainty_set().interval_hull())
    monkeypatch.setattr(set_kernels, "principal_parallelotope", ell.principal_parallelotope)
    monkeypatch.setattr(set_kernels, "outer_generators", _outer_generators_numpy)
    monkeypatch.setattr(S, "contains", S._contains_numpy)


def _outer_generators_numpy(P: np.ndarray) -> tuple[bool, np.ndarray, np.ndarray]:
    """sets/kernels.outer_generators in numpy: the parallelotope and the hull's box."""
    if not np.isfinite(P).all():
        return False, np.empty((0, 0)), np.empty((0, 0))
    half = ell.Ellipsoid(np.zeros(len(P)), P).half_widths()
    return True, ell.principal_parallelotope(P), box_generators(half)


def test_closed_loop_trials_equal_the_numpy_code_bit_for_bit(monkeypatch):
    """On this machine the kernels change no stored result: navigation (every controller) and
    filter trials are identical to the last bit with and without them. (If this fails on
    another machine, its numpy and libm round apart there: the 1e-12 tests above still hold.)"""
    from smfbench.config import load_filter, load_navigation
    from smfbench.mpc.controllers import resolve_all
    from smfbench.studies import filter_study as fs
    from smfbench.studies.episode import reference_path, run_episode

    cfg = load_navigation(ROOT / "configs" / "mixed.yaml")
    path = reference_path(cfg)
    fcfg = load_filter(ROOT / "configs" / "filter.yaml")
    tasks = [fs.filter_tasks(fcfg)[i] for i in (0, 100, 200)]  # gaussian, uniform, mixed
    timing = ("_ms", "_us")

    def records():
        nav = [run_episode(cfg, c, 1, path)[0] for c in resolve_all(cfg)]
        return nav + [r for t in tasks for r in fs.run_filter_trial(*t).records]

    fast = records()
    with monkeypatch.context() as m:
        _numpy_route(m)
        slow = records()
    for a, b in zip(fast, slow, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            if not any(t in k for t in timing):
                same = a[k] == b[k] or (a[k] != a[k] and b[k] != b[k])  # NaN == NaN here
                assert same, (k, a[k], b[k])


def test_open_loop_and_zonotope_trials_equal_the_numpy_code_bit_for_bit(monkeypatch):
    """smf_open_loop and smf_zono_open_loop (ablation_mixed) and smf_zono_mpc (zonotope_mixed):
    trial 1 with the kernels and on the numpy code, every record value but the timings."""
    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve_all
    from smfbench.studies.episode import reference_path, run_episode

    runs = [("ablation_mixed", "smf_open_loop"), ("ablation_mixed", "smf_zono_open_loop")]
    runs.append(("zonotope_mixed", "smf_zono_mpc"))

    def records():
        out = []
        for config, name in runs:
            cfg = load_navigation(ROOT / "configs" / f"{config}.yaml")
            (ctrl,) = [c for c in resolve_all(cfg) if c.name == name]
            out.append(run_episode(cfg, ctrl, 1, reference_path(cfg))[0])
        return out

    fast = records()
    with monkeypatch.context() as m:
        _numpy_route(m)
        slow = records()
    for a, b in zip(fast, slow, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            if not any(t in k for t in ("_ms", "_us")):
                assert a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]), (k, a[k], b[k])


def test_motion_ukf_steps_equal_the_numpy_methods_bit_for_bit():
    """MotionUKF runs (eps bounds from 0 to 3x the default, with and without the chi-square
    gate, outlying measurements, inputs at rest): the compiled predict (Q(x, u) included) and
    update give _predict_motion_numpy's and _update_numpy's mean, covariance and Q to the bit,
    signs of zero too."""
    from smfbench.config import DEFAULT_MOTION_BOUND
    from smfbench.estimators.ukf import MotionUKF
    from smfbench.sim import motion

    rng = np.random.default_rng(133)
    rejected = 0
    for run in range(20):
        x = np.array([0.0, 0.0, rng.uniform(-3.1, 3.1), rng.uniform(0.0, 1.5)])
        b = np.asarray(DEFAULT_MOTION_BOUND) * rng.uniform(0.0, 3.0)
        y0 = x + rng.uniform(-B_MEAS, B_MEAS)
        gate = 0.99 if run % 2 else None
        f = MotionUKF(y0, np.diag(b**2 / 3), np.diag(B_MEAS**2 / 3), 0.1, 0.5, gate_prob=gate)
        assert f._compiled_update
        for _ in range(50):
            u = rng.uniform([-0.5, -1.0], [0.5, 1.0]) if rng.random() < 0.8 else np.zeros(2)
            g = copy.deepcopy(f)
            f.predict(u)
            g._predict_motion_numpy(u)
            for a, b_ in ((f.center, g.center), (f.shape, g.shape), (f.Q, g.Q)):
                assert a.tobytes() == b_.tobytes()
            x = motion.step(x, u, rng.uniform(-b, b), 0.1, 0.5)
            y = x + rng.uniform(-B_MEAS, B_MEAS) * (8.0 if rng.random() < 0.05 else 1.0)
            g = copy.deepcopy(f)
            f.update(y)
            g._update_numpy(y)
            assert f.center.tobytes() == g.center.tobytes()
            assert f.shape.tobytes() == g.shape.tobytes()
            assert f.outliers_rejected == g.outliers_rejected
        rejected += f.outliers_rejected
    assert rejected > 0


def test_motion_noise_trials_equal_the_numpy_estimators_bit_for_bit(monkeypatch):
    """Under noise.process.model: motion (map_safety's scene of trial 1), the SMF, UKF, R-MPC
    and zonotopic SMF controllers (one filtered) with the motion estimators compiled and on their
    numpy code: every record value but the timings, and every logged shape."""
    from smfbench.config import load_navigation
    from smfbench.estimators.ukf import MotionUKF
    from smfbench.studies.episode import run_episode, trial_scene

    overrides = ["mpc.qp_solver=daqp", "noise.process.model=motion"]
    cfg = load_navigation(ROOT / "configs" / "map_safety.yaml", overrides)
    tcfg, path, _ = trial_scene(cfg, 1)

    def runs():
        out = []
        for name in ("smf_mpc", "smf_mpc_safe", "ukf_mpc", "r_mpc", "smf_zono_mpc"):
            rec, _, log = run_episode(tcfg, resolve(name, tcfg), 1, path)
            out.append(({k: v for k, v in rec.items() if "_ms" not in k}, np.asarray(log.shape)))
        return out

    fast = runs()
    with monkeypatch.context() as m:
        m.setattr(SetMembershipFilter, "time_update", SetMembershipFilter._time_update_numpy)
        m.setattr(MotionUKF, "predict", MotionUKF._predict_motion_numpy)
        m.setattr(UnscentedKalmanFilter, "update", UnscentedKalmanFilter._update_numpy)
        m.setattr(ZonotopeSMF, "time_update", ZonotopeSMF._time_update_numpy)
        slow = runs()
    for (rec_a, shapes_a), (rec_b, shapes_b) in zip(fast, slow, strict=True):
        assert rec_a == rec_b
        assert shapes_a.tobytes() == shapes_b.tobytes()
        assert len(shapes_a) > 50


def test_the_kernel_cache_is_dropped_when_any_kernel_source_changes(tmp_path, monkeypatch):
    """numba keys a cached kernel on its own file only; refresh_cache covers the callees."""
    import smfbench.compiled as compiled

    for rel in compiled.KERNEL_SOURCES:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(f"# {rel}\n")
    monkeypatch.setattr(compiled, "_PACKAGE", tmp_path)
    monkeypatch.setattr(compiled, "_STAMP", tmp_path / "__pycache__" / "numba_kernels.sha256")
    cached = tmp_path / "mpc" / "__pycache__" / "zkernels.f-1.py311.nbi"
    cached.parent.mkdir()

    def refresh_with_cache_file() -> bool:
        cached.write_text("index")
        return compiled.refresh_cache()

    assert refresh_with_cache_file() and not cached.exists()  # no stamp yet: rebuilt
    assert not refresh_with_cache_file() and cached.exists()  # nothing changed: kept
    (tmp_path / "estimators" / "kernels.py").write_text("# edited\n")  # a callee, another file
    assert refresh_with_cache_file() and not cached.exists()


# ---------------------------------------------------------------- containment of the truth


def _zonotope_fast_paths(c: np.ndarray, G: np.ndarray, x: np.ndarray, tol: float) -> int:
    """Which of zonotope.contains' fast paths decides Zonotope(c, G).contains(x, tol), in its
    own numpy code: the hull (OUTSIDE), the least-norm xi (INSIDE), else UNDECIDED."""
    from smfbench.sets.base import offset

    d = offset(c, x) - np.zeros(4)
    if np.any(np.abs(d) > zono.radius(G) * (1.0 + tol) + tol):
        return ek.OUTSIDE
    if G.shape[1] == 0:
        return ek.INSIDE if np.all(np.abs(d) <= tol) else ek.OUTSIDE
    xi, *_ = np.linalg.lstsq(G, d, rcond=None)
    if np.all(np.abs(xi) <= 1.0 + tol) and np.allclose(G @ xi, d, atol=tol, rtol=0.0):
        return ek.INSIDE
    return ek.UNDECIDED


def _zonotope_cases(rng: np.random.Generator, k: int):
    """Random zonotopes (C and F order, 0-20 generators, ranks below 4 too) and points inside,
    on the boundary, just outside and far outside, headings around pi."""
    for _ in range(k):
        m = int(rng.integers(0, 21))
        G = rng.normal(size=(4, m)) * 10.0 ** rng.uniform(-3, 0, size=(4, 1))
        if m > 1 and rng.random() < 0.2:
            G[:, -1] = G[:, 0] * rng.uniform(-2, 2)  # a repeated direction
        if rng.random() < 0.6:
            G = np.asfortranarray(G)
        c = rng.normal(size=4)
        c[2] = rng.choice([rng.uniform(-3.2, 3.2), np.pi, -np.pi + 1e-3])
        xi = rng.uniform(-1.0, 1.0, m)
        if m and rng.random() < 0.4:
            xi[rng.integers(m)] = rng.choice([-1.0, 1.0])  # on a face
        x = c + G @ xi * rng.choice([1.0, 1.0 + 1e-9, 1.0 + 1e-6, 1.5, 3.0])
        x = x + rng.normal(size=4) * rng.choice([0.0, 1e-12, 1e-3])
        yield c, G, x, float(rng.choice([1e-9, 0.0, 1e-6]))


def test_zonotope_contains_kernel_decides_as_the_numpy_fast_paths():
    """zkernels.zonotope_contains returns the verdict of the fast path of zonotope.contains
    that decides (hull, least-norm coordinates) or UNDECIDED where neither does; every case
    the estimator's contains gives Zonotope.contains' answer."""
    rng = np.random.default_rng(131)
    seen = set()
    for c, G, x, tol in _zonotope_cases(rng, 3000):
        c_order = bool(G.flags.c_contiguous)
        verdict = ezk.zonotope_contains(c, np.ascontiguousarray(G), c_order, x, tol)
        assert verdict == _zonotope_fast_paths(c, G, x, tol)
        seen.add(verdict)
        f = ZonotopeSMF(np.zeros(4), B_PROC, B_MEAS, 0.1, 0.5)
        f.center, f.generators = c, G
        assert (
            f.contains(x, tol) == f._contains_numpy(x, tol) == zono.Zonotope(c, G).contains(x, tol)
        )
    assert seen == {ek.INSIDE, ek.OUTSIDE, ek.UNDECIDED}


def test_zonotope_contains_kernel_leaves_non_finite_inputs_to_the_numpy_code():
    G = np.asfortranarray(np.eye(4) * 0.1)
    G_inf = G.copy()
    G_inf[0, 0] = np.inf
    for x, G_ in ((np.array([np.nan, 0.0, 0.0, 0.0]), G), (np.zeros(4), G_inf)):
        assert ezk.zonotope_contains(np.zeros(4), np.ascontiguousarray(G_), False, x, 1e-9) == (
            ek.UNDECIDED
        )


def test_outer_ellipsoid_kernel_equals_numpy_bit_for_bit():
    """zkernels.outer_ellipsoid against zonotope.outer_ellipsoid: C- and F-ordered generators
    of 0-30 columns, zero columns, scales 1e-4 to 1; the zonotopic SMF's shape along a run."""
    rng = np.random.default_rng(133)
    for _ in range(2000):
        m = int(rng.integers(0, 31))
        G = rng.normal(size=(4, m)) * 10.0 ** rng.uniform(-4, 0, size=(4, 1))
        if m and rng.random() < 0.3:
            G[:, rng.integers(m)] = 0.0
        if rng.random() < 0.5:
            G = np.asfortranarray(G)
        want = zono.outer_ellipsoid(G)
        np.testing.assert_array_equal(ezk.outer_ellipsoid(np.ascontiguousarray(G)), want)
    x = np.array([0.0, 0.0, 0.3, 1.0])
    f = ZonotopeSMF(x, B_PROC, B_MEAS, 0.1, 0.5)
    for _ in range(60):
        u = rng.uniform([-0.5, -1.0], [0.5, 1.0])
        x = model.step(x, u, 0.1, 0.5) + rng.uniform(-B_PROC, B_PROC)
        f.time_update(u)
        f.apply_measurement(x + rng.uniform(-B_MEAS, B_MEAS))
        np.testing.assert_array_equal(f.shape, zono.outer_ellipsoid(f.generators))


def test_principal_parallelotope_kernel_equals_numpy_bit_for_bit():
    """sets/kernels.principal_parallelotope against ellipsoid.principal_parallelotope: PD,
    semidefinite, indefinite and slightly asymmetric shapes; the Ellipsoid's outer zonotopes
    (a non-finite shape takes the numpy code, its error)."""
    rng = np.random.default_rng(134)
    for _ in range(2000):
        P = rand_pd(rng, 4, float(rng.choice([1.0, 4.0, 10.0])))
        if rng.random() < 0.3:
            P = not_pd(rng, P)
        P = P + rng.normal(size=(4, 4)) * 1e-12 * rng.integers(0, 2)
        want = ell.principal_parallelotope(P)
        np.testing.assert_array_equal(set_kernels.principal_parallelotope(P), want)
        if rng.random() < 0.2:  # a diagonal entry at -0.0 or below 0: the hull's box clips it
            P[(i := int(rng.integers(4))), i] = float(rng.choice([-0.0, -1e-3]))
            want = ell.principal_parallelotope(P)
        E = ell.Ellipsoid(np.zeros(4), P)
        (_, G), (_, box) = E.outer_zonotopes()
        np.testing.assert_array_equal(G, want)
        assert G.flags.c_contiguous
        want_box = box_generators(E.half_widths())
        assert box.tobytes() == want_box.tobytes() and box.flags.c_contiguous
    with pytest.raises(np.linalg.LinAlgError):
        ell.Ellipsoid(np.zeros(4), np.full((4, 4), np.nan)).outer_zonotopes()


def test_interval_hull_kernels_equal_the_sets_bit_for_bit():
    """The SMF's and the zonotopic SMF's interval hulls (compiled) against their sets' numpy
    interval_hull: PD and defective shapes (a negative or NaN diagonal), C- and F-ordered
    generators of 0-30 columns."""
    rng = np.random.default_rng(136)
    f = SetMembershipFilter(np.zeros(4), B_PROC, B_MEAS, 0.1, 0.5)
    z = ZonotopeSMF(np.zeros(4), B_PROC, B_MEAS, 0.1, 0.5)
    for _ in range(1000):
        c = rng.normal(size=4)
        P = rand_pd(rng, 4, 6.0)
        P[rng.integers(4), rng.integers(4)] *= rng.choice([1.0, -1.0, np.nan])
        f.center, f.shape = c, P
        for a, b in zip(f.interval_hull(), ell.Ellipsoid(c, P).interval_hull(), strict=True):
            np.testing.assert_array_equal(a, b)
        m = int(rng.integers(0, 31))
        G = rng.normal(size=(4, m)) * 10.0 ** rng.uniform(-4, 0, size=(4, 1))
        z.center, z.generators = c, (np.asfortranarray(G) if rng.random() < 0.5 else G)
        want = zono.Zonotope(c, z.generators).interval_hull()
        for a, b in zip(z.interval_hull(), want, strict=True):
            np.testing.assert_array_equal(a, b)


def test_ellipsoid_contains_kernel_is_the_numpy_quadratic_form_bit_for_bit():
    """The verdict at tolerances placed on the numpy quadratic form's value and its neighbours
    (1 + tol on either side of it): one ulp apart would show. Singular and non-finite shapes
    are UNDECIDED (numpy then raises or decides); the filter's contains is Ellipsoid's."""
    from smfbench.sets.base import offset

    rng = np.random.default_rng(132)
    for _ in range(1500):
        P = rand_pd(rng, 4, float(rng.choice([1.0, 4.0, 8.0])))
        c = rng.normal(size=4)
        c[2] = rng.choice([rng.uniform(-3.2, 3.2), np.pi])
        x = c + rng.normal(size=4) * rng.uniform(0.01, 2.0)
        q = ell.quad_form(np.zeros(4), P, offset(c, x))
        for thr in (q, np.nextafter(q, -np.inf), np.nextafter(q, np.inf), 1.0):
            tol = float(thr - 1.0)
            verdict = ek.ellipsoid_contains(c, P, x, tol)
            assert verdict == (ek.INSIDE if q <= 1.0 + tol else ek.OUTSIDE)
            assert (verdict == ek.INSIDE) == ell.Ellipsoid(c, P).contains(x, tol)
    assert ek.ellipsoid_contains(np.zeros(4), np.zeros((4, 4)), np.ones(4), 1e-9) == ek.UNDECIDED
    assert ek.ellipsoid_contains(np.zeros(4), np.eye(4), np.full(4, np.nan), 1e-9) == ek.UNDECIDED
    f = SetMembershipFilter(np.zeros(4), B_PROC, B_MEAS, 0.1, 0.5)
    f.shape = np.zeros((4, 4))
    with pytest.raises(np.linalg.LinAlgError):  # a singular shape: numpy's error, as before
        f.contains(np.ones(4))


# ---------------------------------------------------------------- dispatch.direct call sites


def test_direct_call_sites_run_the_kernel_or_what_replaced_it(monkeypatch):
    """A direct call site returns the kernel's results (through its entry point once compiled);
    a replaced module attribute (a test's reference, a benchmark's timer) is what it calls; with
    DIRECT off it calls through numba's dispatcher."""
    import types

    from numba import njit

    from smfbench import dispatch

    # a kernel of this test's own (a product kernel may hold other signatures here: other
    # tests' calls, or its compiled callers' on a cold cache)
    mod = types.ModuleType("direct_test")
    mod.wrap = njit(ek.wrap.py_func)
    call = dispatch.direct(mod, "wrap")
    assert call(4.0) == ek.wrap(4.0) and call(-7.5) == ek.wrap(-7.5)
    assert len(mod.wrap.signatures) == 1
    entry = mod.wrap.overloads[mod.wrap.signatures[0]].entry_point
    monkeypatch.setattr(type(mod.wrap), "__call__", lambda self, *a: "dispatched")
    assert call(1.0) == entry(1.0)  # the entry point, not the dispatcher
    monkeypatch.undo()
    monkeypatch.setattr(mod, "wrap", lambda a: "replaced")
    assert call(4.0) == "replaced"
    monkeypatch.undo()
    seen = []
    monkeypatch.setattr(dispatch, "DIRECT", False)
    monkeypatch.setattr(type(mod.wrap), "__call__", lambda self, *a: seen.append(a) or 0.0)
    call(1.0)
    assert seen == [(1.0,)]


def test_episodes_through_direct_call_sites_equal_the_dispatchers(monkeypatch):
    """Every kind of controller (ellipsoidal, zonotopic, UKF, robust, the tube, behind the
    safety filter) on map_safety's scenes with DAQP: the same records with dispatch.direct's
    entry points as through numba's dispatcher, which would compile any argument of another
    type anew (here: none, each kernel keeps one signature)."""
    from smfbench import dispatch
    from smfbench.config import load_navigation
    from smfbench.mpc import condensed, fused, skernels, tube
    from smfbench.mpc.controllers import resolve_all
    from smfbench.sim import kernels as simk
    from smfbench.studies.episode import run_episode, trial_scene

    names = ["smf_mpc", "smf_zono_mpc", "ukf_mpc", "r_mpc", "smf_mpc_safe", "smf_zono_mpc_safe"]
    names += ["smf_tube_mpc", "smf_tube_mpc_safe"]
    cfg = load_navigation(ROOT / "configs" / "map_safety.yaml", ["mpc.qp_solver=daqp"])
    cfg = cfg.model_copy(update={"controllers": names})
    ctrls = resolve_all(cfg)

    def records():
        out = []
        for trial in (0, 3):
            tcfg, path, _ = trial_scene(cfg, trial)
            out += [run_episode(tcfg, c, trial, path)[0] for c in ctrls]
        return out

    def signatures() -> dict[str, set[str]]:
        return {
            f"{mod.__name__}.{name}": {str(sig) for sig in f.signatures}
            for mod in (ek, ezk, mk, zk, skernels, simk, condensed, tube, fused)
            for name, f in vars(mod).items()
            if hasattr(f, "signatures") and f.py_func.__module__ == mod.__name__
        }

    fast = records()
    before = signatures()
    monkeypatch.setattr(dispatch, "DIRECT", False)
    slow = records()
    for a, b in zip(fast, slow, strict=True):
        for k in a:
            if not any(t in k for t in ("_ms", "_us")):
                assert a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]), (k, a[k], b[k])
    # through the dispatcher the episodes compiled no signature the direct calls had not used
    # (other tests' own signatures aside: test_warm_up checks a fresh worker's, one each)
    added = {k: v - before.get(k, set()) for k, v in signatures().items()}
    assert not any(added.values()), {k: v for k, v in added.items() if v}


def _project_input_python(u: np.ndarray, u_prev: np.ndarray, w: MPCWeights) -> np.ndarray:
    """sqp.project_input before its kernel (Python's min and max on floats)."""
    delta, a, delta_prev = float(u[0]), float(u[1]), float(u_prev[0])
    lo = max(-w.delta_max, delta_prev - w.delta_rate_max)
    hi = min(w.delta_max, delta_prev + w.delta_rate_max)
    return np.array([min(max(delta, lo), hi), min(max(a, -w.accel_max), w.accel_max)])


def test_project_input_and_the_plan_equal_the_python_code_bit_for_bit():
    """The clip with Python's min/max (NaN, signed zeros, infinities, the bounds themselves)
    and the plan taken from a QP solution (the old reshape and concatenate)."""
    from smfbench.mpc.sqp import project_input

    rng = np.random.default_rng(137)
    special = [0.0, -0.0, np.nan, np.inf, -np.inf, W.delta_max, -W.delta_max, W.accel_max]
    for _ in range(3000):
        u = rng.uniform([-1, -3], [1, 3])
        u_prev = rng.uniform([-1, -3], [1, 3])
        for v in (u, u_prev):
            if rng.random() < 0.3:
                v[rng.integers(2)] = rng.choice(special)
        new, old = project_input(u, u_prev, W), _project_input_python(u, u_prev, W)
        assert new.tobytes() == old.tobytes(), (u, u_prev, new, old)
    st = SQPController(W, resolve("ukf_mpc", CFG), OBS, CFG.mpc, B_PROC, np.eye(4)).st
    for _ in range(50):
        z, x_hat = rng.normal(size=st.nx + st.nu + st.ns), rng.normal(size=4)
        u_red, plan = mk.plan_from_solution(z, x_hat, st.u0, W.Nc, W.N)
        np.testing.assert_array_equal(u_red, z[st.u0 : st.s0].reshape(W.Nc, 2))
        want = np.concatenate((np.reshape(x_hat, (1, 4)), z[: st.nx].reshape(W.N, 4)))
        np.testing.assert_array_equal(plan, want)


def test_clamped_cubes_and_the_finite_check_equal_their_numpy_expressions():
    """clamped_cubes (its clamp compiled, numpy's power) against the numpy expression it
    replaces, bit for bit and sign of zero, over ties at -eps/2, NaN and infinities; all_finite
    against np.isfinite over the four risk inputs."""
    rng = np.random.default_rng(131)
    for _ in range(1000):
        N, J = int(rng.integers(1, 21)), int(rng.integers(1, 12))
        obs = np.column_stack([rng.normal(size=(J, 2)), rng.uniform(0, 1, J)])
        dist = rng.uniform(-1, 3, N * J) * rng.choice([1e-3, 1.0, 10.0])
        eps, r = float(rng.choice([1e-3, 0.05, 1.0])), float(rng.uniform(0, 0.6))
        k = int(rng.integers(N * J))
        dist[k] = -0.5 * eps + r + obs[k % J, 2]  # the clamp's tie
        if rng.uniform() < 0.2:
            dist[rng.integers(N * J)] = rng.choice([np.nan, np.inf, -np.inf])
        s = (dist.reshape(N, J) - r - obs[:, 2]).ravel()
        expected = (np.maximum(s, -0.5 * eps) + eps) ** 3
        new = mk.clamped_cubes(dist, obs, r, eps)
        np.testing.assert_array_equal(new, expected)
        assert np.array_equal(np.signbit(new), np.signbit(expected))
        g = rng.normal(size=(N * J, 2))
        if rng.uniform() < 0.2:
            g[rng.integers(N * J), rng.integers(2)] = np.nan
        K = rng.uniform(0, 2, N)
        arrays = (dist, g, K, new)
        assert mk.all_finite(*arrays) == all(np.isfinite(a).all() for a in arrays)
