"""Every function sped up for issue 10 equals its old version (tests/reference_impl.py) on random
cases: to 1e-12 where the floating-point operations were reordered, bit for bit where not."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from smfbench.config import NavigationConfig
from smfbench.estimators.smf import SetMembershipFilter
from smfbench.estimators.ukf import UnscentedKalmanFilter, bicycle_fx, cholesky_jitter
from smfbench.mpc import margins
from smfbench.mpc.controllers import resolve, resolve_all
from smfbench.mpc.problem import MPCWeights, StepProblem
from smfbench.mpc.sqp import SQPController, linearise
from smfbench.sets import ellipsoid as ell
from smfbench.sim.model import remainder_bound, rollout, step, step_one
from smfbench.sim.noise import channel_model
from smfbench.sim.planner import ReferencePath
from smfbench.studies.episode import reference_path

import reference_impl as ref
from conftest import random_step_inputs

CFG = NavigationConfig()
W = MPCWeights.from_config(CFG)
OBS = np.asarray(CFG.scene.obstacles, float)
PROC = channel_model(CFG.noise.process)
B_PROC = np.array([0.01, 0.01, 0.005, 0.02])
B_MEAS = np.array([0.10, 0.10, 0.05, 0.10])


def rand_pd(rng: np.random.Generator, n: int, log_spread: float = 2.0) -> np.ndarray:
    """Random PD (n, n) with eigenvalues 10^U(-log_spread/2, log_spread/2) in a random basis."""
    U, _ = np.linalg.qr(rng.normal(size=(n, n)))
    P = (U * 10.0 ** rng.uniform(-log_spread / 2, log_spread / 2, n)) @ U.T
    return 0.5 * (P + P.T)


def rand_pos_shapes(rng: np.random.Generator, M: int) -> np.ndarray:
    """M random position ellipses (M, 2, 2): axes 0.01-1 m, any orientation and eccentricity."""
    A = rng.normal(size=(M, 2, 2)) * rng.uniform(0.01, 1.0, (M, 1, 1))
    return A @ np.transpose(A, (0, 2, 1)) + 1e-4 * np.eye(2)


def test_batch_ellipse_distance_equals_the_old_newton_loop():
    rng = np.random.default_rng(10)
    for _ in range(50):
        M = 100
        c = rng.normal(size=(M, 2)) * 5
        P = rand_pos_shapes(rng, M)
        o = c + rng.normal(size=(M, 2)) * rng.uniform(0.05, 5.0, (M, 1))
        d_new, g_new = margins.batch_ellipse_distance(o, c, P)
        d_old, g_old = ref.batch_ellipse_distance(o, c, P)
        assert (d_new > 0).sum() > 50 and (d_new == 0).sum() > 0  # both branches exercised
        np.testing.assert_allclose(d_new, d_old, rtol=1e-12, atol=1e-14)
        # the old gradient (x* - o) / dist loses |o| / dist ulps to cancellation; the new
        # -U w / |w| does not: compare within the old one's own rounding
        scale = 1.0 + np.linalg.norm(o, axis=1) / np.maximum(d_old, 1e-3)
        assert np.all(np.abs(g_new - g_old).max(axis=1) <= 1e-13 * scale)


def test_risk_terms_equal_the_old_version_with_frozen_and_propagated_shapes():
    rng = np.random.default_rng(11)
    for frozen in (True, False):
        for _ in range(30):
            pts = rng.uniform(-1, 11, (W.N, 2))
            P = rand_pos_shapes(rng, W.N if not frozen else 1)
            P = np.broadcast_to(P, (W.N, 2, 2)).copy()
            args = (pts, P, OBS, 0.3, rng.uniform(0.5, 2), rng.uniform(0.5, 1.5), 0.05)
            for new, old in zip(margins.risk_terms(*args), ref.risk_terms(*args), strict=True):
                np.testing.assert_allclose(new, old, rtol=1e-11, atol=1e-12)


def test_normals_and_support_margins_equal_the_old_versions():
    rng = np.random.default_rng(12)
    pts = rng.uniform(-1, 11, (W.N, 2))
    pts[3] = OBS[1, :2]  # a stage exactly on an obstacle centre takes the fallback normal
    n_new, n_old = margins.normals(pts, OBS), ref.normals(pts, OBS)
    np.testing.assert_array_equal(n_new, n_old)
    P = rand_pos_shapes(rng, W.N)
    np.testing.assert_allclose(
        margins.support_margins(P, n_new, 2.0), ref.support_margins(P, n_old, 2.0), rtol=1e-13
    )


@pytest.mark.parametrize("rank", [0, 1, 2, 3, 4])
def test_minkowski_sum_diag_equals_the_old_generalised_eigen_brent_route(rank):
    rng = np.random.default_rng(20 + rank)
    for method in ("volume", "trace"):
        for _ in range(200):
            P1 = rand_pd(rng, 4) * 10.0 ** rng.uniform(-4, 0)
            d = np.zeros(4)
            support = rng.choice(4, rank, replace=False)
            d[support] = np.trace(P1) * 10.0 ** rng.uniform(-4, 0, rank)
            new = ell.minkowski_sum_diag(P1, d, method)
            old = ref.minkowski_sum(P1, np.diag(d), method)
            np.testing.assert_allclose(new, old, rtol=1e-12, atol=1e-12 * np.abs(old).max())


def test_minkowski_sum_diag_falls_back_for_a_singular_first_operand():
    P1 = np.diag([1.0, 2.0, 0.0, 0.0])
    d = np.array([0.0, 0.0, 0.5, 0.1])
    np.testing.assert_array_equal(ell.minkowski_sum_diag(P1, d), ref.minkowski_sum(P1, np.diag(d)))


def test_remainder_bound_equals_the_old_matrix_version():
    rng = np.random.default_rng(30)
    for _ in range(1000):
        c = rng.normal(size=4) * [5, 5, 3, 1]
        P = rand_pd(rng, 4, 3.0) * 10.0 ** rng.uniform(-4, 0)
        np.testing.assert_allclose(
            remainder_bound(c, P, 0.1), ref.remainder_bound(c, P, 0.1), rtol=1e-13, atol=0
        )


def test_strip_update_axis_is_strip_update_with_a_unit_vector_bit_for_bit():
    rng = np.random.default_rng(31)
    statuses = set()
    for _ in range(500):
        c = rng.normal(size=4)
        P = rand_pd(rng, 4) * 0.1
        i = int(rng.integers(4))
        sigma = rng.uniform(0.01, 0.5)
        y = c[i] + rng.normal() * (np.sqrt(P[i, i]) + sigma)
        h = np.zeros(4)
        h[i] = 1.0
        for tighten in (True, False):
            a = ell.strip_update_axis(c, P, i, y, sigma, tighten)
            b = ell.strip_update(c, P, h, y, sigma, tighten)
            assert a.status == b.status
            statuses.add(a.status)
            np.testing.assert_array_equal(a.c, b.c)
            np.testing.assert_array_equal(a.P, b.P)
    assert statuses == {ell.UPDATED, ell.UNCHANGED, ell.EMPTY}


@pytest.mark.parametrize("minkowski", ["volume", "trace"])
def test_smf_steps_equal_the_old_predict_and_update(minkowski):
    rng = np.random.default_rng(32)
    outliers = 0
    for _ in range(10):
        x = np.array([0.0, 0.0, rng.uniform(-3, 3), 1.0])
        f = SetMembershipFilter(x, B_PROC, B_MEAS, 0.1, 0.5, minkowski=minkowski)
        g = copy.deepcopy(f)
        for _ in range(150):
            u = rng.uniform([-0.5, -1.0], [0.5, 1.0])
            x = ref.step(x, u, 0.1, 0.5) + rng.uniform(-B_PROC, B_PROC)
            e = rng.uniform(-B_MEAS, B_MEAS) * np.where(rng.random(4) < 0.05, 5.0, 1.0)
            f.predict(u)
            ref.smf_predict(g, u)
            np.testing.assert_allclose(f.center, g.center, rtol=0, atol=1e-12)
            np.testing.assert_allclose(f.shape, g.shape, rtol=1e-12, atol=1e-15)
            f.update(x + e)
            ref.smf_update(g, x + e)
            np.testing.assert_allclose(f.center, g.center, rtol=0, atol=1e-12)
            np.testing.assert_allclose(f.shape, g.shape, rtol=1e-12, atol=1e-15)
            assert (f.outliers_rejected, f.resets) == (g.outliers_rejected, g.resets)
            g.center, g.shape = f.center.copy(), f.shape.copy()  # compare step by step
        outliers += f.outliers_rejected
    assert outliers > 0


def test_horizon_and_project_equal_the_old_versions_bit_for_bit():
    rng = np.random.default_rng(40)
    paths = [reference_path(CFG), ReferencePath(rng.uniform(0, 10, (12, 2)))]
    for path in paths:
        for i in range(300):
            s0 = rng.uniform(-1.0, path.length + 1.0)
            theta0 = rng.uniform(-10, 10) if i % 2 else None
            args = (s0, int(rng.integers(0, 30)), 0.1, rng.uniform(0.2, 1.5), rng.uniform(0.1, 2))
            np.testing.assert_array_equal(
                path.horizon(*args, theta0), ref.horizon(path, *args, theta0)
            )
            p = rng.uniform(-1, 11, 2)
            hint = rng.uniform(0, path.length) if i % 3 else None
            assert path.project(p, hint) == ref.project(path, p, hint)


def test_rollout_equals_scalar_model_steps():
    rng = np.random.default_rng(41)
    ctrl = resolve_all(CFG)[0]
    for _ in range(300):
        x0 = rng.normal(size=4) * [5, 5, 3, 1]
        u = rng.uniform(-0.5, 0.5, (W.Nc, 2))
        pb = StepProblem(W, ctrl, x0, np.zeros(2), np.zeros((W.N, 4)), OBS, None)
        np.testing.assert_allclose(pb.rollout(u), ref.rollout(pb, u), rtol=0, atol=1e-12)
        uk = rng.uniform(-0.5, 0.5, (7, 2))
        loop = [x0]
        for k in range(7):
            loop.append(ref.step(loop[-1], uk[k], 0.1, 0.5))
        np.testing.assert_allclose(rollout(x0, uk, 0.1, 0.5), loop, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["smf_mpc", "ukf_mpc", "r_mpc"])
@pytest.mark.parametrize("propagation", ["frozen", "open_loop"])
def test_qp_assembly_equals_the_old_assembly(name, propagation):
    rng = np.random.default_rng(50)
    ctrl = next(c for c in resolve_all(CFG) if c.name == name)
    ctrl = type(ctrl)(**{**ctrl.__dict__, "propagation": propagation})
    sq = SQPController(W, ctrl, OBS, CFG.mpc, PROC.b, PROC.covariance())
    for _ in range(20):
        x0, u_prev, u_red, ref_states = random_step_inputs(rng, W.N, W.Nc, (0, 1.5))
        P_est = rand_pd(rng, 4) * 0.01
        pb = StepProblem(W, ctrl, x0, u_prev, ref_states, OBS, None)
        x_nom = pb.rollout(u_red)
        A, B, f_nom = linearise(x_nom, pb.expand(u_red), W.dt, W.wheelbase)
        pb.P_pos = sq.stage_shapes(P_est, x_nom, A)
        new = sq._assemble(pb, x_nom, u_red, A, B, f_nom, ref_states)
        old = ref.assemble(sq, pb, x_nom, u_red, A, B, f_nom, ref_states)
        for a, b in zip(new, old, strict=True):
            assert a.shape == b.shape
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_open_loop_shape_propagation_equals_the_old_version():
    rng = np.random.default_rng(51)
    for _ in range(20):
        x_nom = np.column_stack(
            [
                rng.uniform(0, 10, (W.N + 1, 2)),
                rng.uniform(-3, 3, W.N + 1),
                rng.uniform(0, 1.5, W.N + 1),
            ]
        )
        u_nom = rng.uniform(-0.5, 0.5, (W.N, 2))
        A, _, _ = linearise(x_nom, u_nom, W.dt, W.wheelbase)
        P0 = rand_pd(rng, 4) * 0.01
        np.testing.assert_allclose(
            margins.propagate_smf_shapes(P0, x_nom, A, B_PROC, W.dt),
            ref.propagate_smf_shapes(P0, x_nom, A, B_PROC, W.dt),
            rtol=1e-12,
        )


def test_cholesky_lower_and_ensure_pd_equal_numpy_cholesky_and_the_old_version():
    rng = np.random.default_rng(50)
    n_fail = 0
    for _ in range(300):
        P = rand_pd(rng, 4, 6.0)
        if rng.random() < 0.3:  # indefinite or singular
            w, U = np.linalg.eigh(P)
            w[0] = rng.choice([0.0, -1e-3, -1e-14])
            P = (U * w) @ U.T
        try:
            L_np = np.linalg.cholesky(0.5 * (P + P.T))
        except np.linalg.LinAlgError:
            L_np = None
        L = ell.cholesky_lower(0.5 * (P + P.T))
        assert (L is None) == (L_np is None)
        if L is not None:
            np.testing.assert_array_equal(L, L_np)
        else:
            n_fail += 1
        np.testing.assert_array_equal(ell._ensure_pd(P), ref.ensure_pd(P))
    assert n_fail > 0


def test_cholesky_jitter_equals_the_old_version():
    rng = np.random.default_rng(51)
    for _ in range(200):
        P = rand_pd(rng, 4, 8.0)
        if rng.random() < 0.3:
            w, U = np.linalg.eigh(P)
            w[: rng.integers(1, 3)] = rng.choice([0.0, -1e-9])
            P = (U * w) @ U.T
        np.testing.assert_allclose(cholesky_jitter(P), ref.cholesky_jitter(P), rtol=0, atol=1e-12)


@pytest.mark.parametrize("gate_prob", [None, 0.99])
@pytest.mark.parametrize("spread", [1.0, 40.0])
def test_ukf_steps_equal_the_old_predict_and_update(gate_prob, spread):
    """Spread 40: a heading variance wide enough that the sigma points wrap around pi."""
    rng = np.random.default_rng(52)
    dt, L = 0.1, 0.5
    gated = 0
    for _ in range(6):
        Q = np.diag(B_PROC**2 / 3.0) * spread
        R = np.diag(B_MEAS**2 / 3.0) * spread
        x = np.array([0.0, 0.0, rng.uniform(-3.1, 3.1), 1.0])
        f = UnscentedKalmanFilter(x, Q, R, bicycle_fx(dt, L), gate_prob=gate_prob)
        g = copy.deepcopy(f)
        for _ in range(100):
            u = rng.uniform([-0.5, -1.0], [0.5, 1.0])
            x = ref.step(x, u, dt, L) + rng.uniform(-B_PROC, B_PROC) * np.sqrt(spread)
            e = rng.uniform(-B_MEAS, B_MEAS) * np.where(rng.random(4) < 0.05, 8.0 * spread, 1.0)
            f.predict(u)
            ref.ukf_predict(g, u, dt, L)
            np.testing.assert_allclose(f.center, g.center, rtol=0, atol=1e-12)
            np.testing.assert_allclose(f.shape, g.shape, rtol=1e-12, atol=1e-15)
            f.update(x + e)
            ref.ukf_update(g, x + e)
            np.testing.assert_allclose(f.center, g.center, rtol=0, atol=1e-12)
            np.testing.assert_allclose(f.shape, g.shape, rtol=1e-12, atol=1e-15)
            assert (f.outliers_rejected, f.last_outlier) == (g.outliers_rejected, g.last_outlier)
            g.center, g.shape = f.center.copy(), f.shape.copy()  # compare step by step
        gated += f.outliers_rejected
    assert gate_prob is None or gated > 0


def test_sanitise_equals_the_old_version_on_pd_and_defective_shapes():
    from smfbench.estimators.smf import _sanitise

    rng = np.random.default_rng(53)
    for _ in range(200):
        P = rand_pd(rng, 4, 6.0)
        if rng.random() < 0.4:  # indefinite: the jitter loop runs (to its end for -1)
            w, U = np.linalg.eigh(P)
            w[0] = rng.choice([0.0, -1e-13, -1.0])
            P = (U * w) @ U.T + 1e-17 * rng.normal(size=(4, 4))
        np.testing.assert_array_equal(_sanitise(P), ref._sanitise(P))


def test_step_broadcasts_a_single_input_over_many_states_as_before():
    rng = np.random.default_rng(54)
    X = rng.normal(size=(9, 4))
    u = rng.normal(size=2)
    for x, uu in ((X, u), (X, np.broadcast_to(u, (9, 2))), (X[0], u), (X[0], np.tile(u, (3, 1)))):
        np.testing.assert_array_equal(step(x, uu, 0.1, 0.5), ref.step(x, uu, 0.1, 0.5))


def test_scalar_wrap_of_the_smf_equals_wrap_angle_bit_for_bit():
    from smfbench.estimators.smf import _wrap
    from smfbench.sim.model import wrap_angle

    rng = np.random.default_rng(55)
    k = np.arange(-6, 7)
    a = np.concatenate(
        [rng.uniform(-50, 50, 5000), k * np.pi, np.nextafter(k * np.pi, 1e9), [0.0, -0.0, 1e-300]]
    )
    a = np.concatenate([a, np.nextafter(k * np.pi, -1e9), np.nextafter(a, 0.0)])
    np.testing.assert_array_equal([_wrap(v) for v in a], wrap_angle(a))


def test_direct_lapack_calls_equal_np_linalg_bit_for_bit():
    """dgesv for L^-1 and dsyevd for the eigenvalues in minkowski_sum_diag, dgesv for the gain."""
    from scipy.linalg.lapack import dgesv, dsyevd

    from smfbench.estimators.ukf import _solve_right

    rng = np.random.default_rng(56)
    for _ in range(300):
        P = rand_pd(rng, 4, 6.0)
        L = np.linalg.cholesky(P)
        np.testing.assert_array_equal(dgesv(L, np.eye(4))[2], np.linalg.inv(L))
        G = L.T @ L
        np.testing.assert_array_equal(dsyevd(G, compute_v=0, lower=1)[0], np.linalg.eigvalsh(G))
        C = rng.normal(size=(4, 4))
        K = _solve_right(P, C)
        np.testing.assert_array_equal(K, np.linalg.solve(P.T, C.T).T)


def test_linearise_equals_the_old_version_bit_for_bit():
    """perf3: Jacobians written through flat views, the identity set on the diagonal."""
    rng = np.random.default_rng(60)
    for _ in range(300):
        x_nom = rng.normal(size=(W.N + 1, 4)) * rng.uniform(0.1, 10.0)
        u_nom = rng.uniform(-0.6, 0.6, (W.N, 2))
        for new, old in zip(
            linearise(x_nom, u_nom, W.dt, W.wheelbase),
            ref.linearise(x_nom, u_nom, W.dt, W.wheelbase),
            strict=True,
        ):
            assert new.shape == old.shape
            np.testing.assert_array_equal(new, old)


def test_risk_terms_and_ellipse_distance_equal_the_perf2_versions_bit_for_bit():
    """perf3: no np.tile, no np.all/flatnonzero/column_stack; the same operations per element."""
    rng = np.random.default_rng(61)
    for frozen in (True, False):
        for _ in range(100):
            pts = rng.uniform(-1, 11, (W.N, 2))
            P = np.broadcast_to(rand_pos_shapes(rng, 1 if frozen else W.N), (W.N, 2, 2)).copy()
            args = (pts, P, OBS, 0.3, rng.uniform(0.5, 2), rng.uniform(0.5, 1.5), 0.05)
            for new, old in zip(
                margins.risk_terms(*args), ref.risk_terms_perf2(*args), strict=True
            ):
                np.testing.assert_array_equal(new, old)
    for _ in range(50):
        M = 100
        c = rng.normal(size=(M, 2)) * 5
        P = rand_pos_shapes(rng, M)
        o = c + rng.normal(size=(M, 2)) * rng.uniform(0.05, 5.0, (M, 1))
        new = margins.batch_ellipse_distance(o, c, P)
        old = ref.batch_ellipse_distance_perf2(o, c, P)
        assert (new[0] > 0).sum() > 50 and (new[0] == 0).sum() > 0  # both branches
        np.testing.assert_array_equal(new[0], old[0])
        np.testing.assert_array_equal(new[1], old[1])
        ang = rng.uniform(-np.pi, np.pi, M)
        far = c + rng.uniform(8.0, 20.0, (M, 1)) * np.column_stack([np.cos(ang), np.sin(ang)])
        new = margins.batch_ellipse_distance(far, c, P)  # every point outside: no selection
        old = ref.batch_ellipse_distance_perf2(far, c, P)
        assert np.all(new[0] > 0)
        np.testing.assert_array_equal(new[0], old[0])
        np.testing.assert_array_equal(new[1], old[1])


def test_zonotope_risk_terms_equal_the_perf2_version_bit_for_bit():
    rng = np.random.default_rng(62)
    for frozen in (True, False):
        for _ in range(20):
            pts = rng.uniform(-1, 11, (W.N, 2))
            G = rng.normal(size=(1 if frozen else W.N, 2, 6)) * rng.uniform(0.01, 0.3)
            G = np.broadcast_to(G, (W.N, 2, 6)).copy()
            args = (pts, G, OBS, 0.3, rng.uniform(0.5, 2), rng.uniform(0.5, 1.5), 0.05)
            for new, old in zip(
                margins.zonotope_risk_terms(*args),
                ref.zonotope_risk_terms_perf2(*args),
                strict=True,
            ):
                np.testing.assert_array_equal(new, old)


@pytest.mark.parametrize("name", ["smf_mpc", "ukf_mpc", "r_mpc", "smf_zono_mpc"])
@pytest.mark.parametrize("propagation", ["frozen", "open_loop"])
def test_qp_assembly_equals_the_perf2_assembly_bit_for_bit(name, propagation):
    """perf3: A_k entries by flat index, held inputs by the structure's index."""
    rng = np.random.default_rng(63)
    ctrl = resolve(name, CFG)
    ctrl = type(ctrl)(**{**ctrl.__dict__, "propagation": propagation})
    sq = SQPController(W, ctrl, OBS, CFG.mpc, PROC.b, PROC.covariance())
    for _ in range(20):
        x0, u_prev, u_red, ref_states = random_step_inputs(rng, W.N, W.Nc, (0, 1.5))
        P_est = rand_pd(rng, 4) * 0.01
        G_est = np.linalg.cholesky(P_est) if name == "smf_zono_mpc" else None
        pb = StepProblem(W, ctrl, x0, u_prev, ref_states, OBS, None)
        x_nom = pb.rollout(u_red)
        A, B, f_nom = linearise(x_nom, pb.expand(u_red), W.dt, W.wheelbase)
        pb.P_pos = sq.stage_shapes(P_est, x_nom, A)
        pb.G_pos = sq.stage_generators(G_est, x_nom, A)
        # the numpy assembly (the compiled one, sq._assemble, is checked in test_kernels.py)
        new = sq._assemble_numpy(pb, x_nom, u_red, A, B, f_nom, ref_states)
        old = ref.assemble_perf2(sq, pb, x_nom, u_red, A, B, f_nom, ref_states)
        for a, b in zip(new, old, strict=True):
            assert a.shape == b.shape
            np.testing.assert_array_equal(a, b)


def test_shifted_plan_and_planned_states_equal_the_old_stacking():
    """perf3: the plan one stage ahead by an index, the planned states by concatenate."""
    rng = np.random.default_rng(64)
    ctrl = next(c for c in resolve_all(CFG) if c.name == "ukf_mpc")
    sq = SQPController(W, ctrl, OBS, CFG.mpc, PROC.b, PROC.covariance())
    for _ in range(20):
        sq.u_plan = rng.normal(size=(W.Nc, 2))
        np.testing.assert_array_equal(
            sq._nominal_inputs(), np.vstack([sq.u_plan[1:], sq.u_plan[-1:]])
        )


def _bits(a) -> bytes:
    """The exact bytes of a float or float array (tells -0.0 from 0.0)."""
    return np.asarray(a, dtype=float).tobytes()


def _turning_paths(rng: np.random.Generator) -> list[ReferencePath]:
    """Paths with corners of every angle, U-turns (heading jumps >= pi) and axis-parallel legs."""
    paths = [reference_path(CFG), ReferencePath(rng.uniform(0, 10, (12, 2)))]
    paths.append(ReferencePath(np.array([[0, 0], [1, 0], [0, 1e-4], [2, 0], [-1, 0], [-1, -2.0]])))
    paths.append(ReferencePath(np.array([[0, 0], [0, 1], [0, 0.5], [3, 0.5]], float)))
    for _ in range(4):
        paths.append(ReferencePath(np.cumsum(rng.normal(size=(int(rng.integers(2, 9)), 2)), 0)))
    return paths


def test_horizon_kernel_equals_the_numpy_horizon_bit_for_bit():
    """sim/kernels.path_horizon: the same states as the float recursion and numpy interpolation,
    on stages that start at nodes, before the start, past the end, and across U-turns."""
    rng = np.random.default_rng(70)
    for path in _turning_paths(rng):
        for i in range(400):
            s0 = rng.uniform(-1.0, path.length + 1.0)
            if i % 5 == 0:
                s0 = float(rng.choice(path._s))
            theta0 = rng.uniform(-10, 10) if i % 2 else None
            args = (s0, int(rng.integers(0, 30)), 0.1, rng.uniform(0.0, 1.5), rng.uniform(0.1, 2))
            new, old = path.horizon(*args, theta0), ref.horizon_numpy(path, *args, theta0)
            assert new.shape == old.shape and _bits(new) == _bits(old)


def test_project_kernel_equals_the_numpy_projection_bit_for_bit():
    """sim/kernels.path_project: the same arc length for points on, near and far from the path,
    with and without a hint, the hint's window clipped at both ends."""
    rng = np.random.default_rng(71)
    for path in _turning_paths(rng):
        lo, hi = path.points.min(0) - 1.0, path.points.max(0) + 1.0
        for i in range(400):
            p = rng.uniform(lo, hi)
            if i % 4 == 0:
                p = path.point(rng.uniform(0, path.length))  # on the path
            hint = rng.uniform(-0.5, path.length + 0.5) if i % 3 else None
            new, old = path.project(p, hint), ref.project_numpy(path, p, hint)
            assert _bits(new) == _bits(old)


def test_track_equals_project_then_horizon_bit_for_bit():
    """ReferencePath.track (kernels.path_track): the arc length project gives and the states
    horizon gives from it, on the paths above (U-turns included), points on, near and far from
    them, hints clipped at both ends, windows of several widths; a non-finite point, hint or
    heading raises as project and horizon do."""
    rng = np.random.default_rng(74)
    for path in _turning_paths(rng):
        lo, hi = path.points.min(0) - 1.0, path.points.max(0) + 1.0
        for i in range(300):
            p = path.point(rng.uniform(0, path.length)) if i % 4 == 0 else rng.uniform(lo, hi)
            hint = rng.uniform(-0.5, path.length + 0.5)
            window, back = (2.0, 0.5) if i % 2 else (rng.uniform(0, 3), rng.uniform(0, 1))
            n, dt = int(rng.integers(0, 30)), rng.uniform(0.05, 0.2)
            v_ref, decel, theta0 = rng.uniform(0.0, 1.5), rng.uniform(0.1, 2), rng.uniform(-9, 9)
            s, states = path.track(p, hint, n, dt, v_ref, decel, theta0, window, back)
            s_old = path.project(p, hint, window, back)
            assert _bits(s) == _bits(s_old)
            assert _bits(states) == _bits(path.horizon(s_old, n, dt, v_ref, decel, theta0))
    path = reference_path(CFG)
    for p, hint, theta0 in ((np.array([np.nan, 0.0]), 0.0, 0.0), (np.zeros(2), np.inf, 0.0)):
        with pytest.raises(ValueError, match="finite point and hint"):
            path.track(p, hint, 5, 0.1, 1.0, 1.0, theta0)
    with pytest.raises(ValueError, match="theta0 must be finite"):
        path.track(np.zeros(2), 0.0, 5, 0.1, 1.0, 1.0, np.nan)


def test_horizon_and_project_keep_their_errors():
    path = reference_path(CFG)
    bad_horizon = [
        (0.0, -1, 0.1, 1.0, 1.0, None),
        (float("nan"), 5, 0.1, 1.0, 1.0, None),
        (0.0, 5, 0.0, 1.0, 1.0, None),
        (0.0, 5, 0.1, 1.0, 1.0, float("inf")),
        (0.0, 5, 0.1, 1.0, 0.0, None),
        (0.0, 5, 0.1, -1.0, 1.0, None),
    ]
    for args in bad_horizon:
        with pytest.raises(ValueError) as new:
            path.horizon(*args)
        with pytest.raises(ValueError) as old:
            ref.horizon_numpy(path, *args)
        assert str(new.value) == str(old.value)
    for p, hint in ((np.array([np.nan, 0.0]), 0.0), (np.zeros(2), float("inf"))):
        with pytest.raises(ValueError) as new:
            path.project(p, hint)
        with pytest.raises(ValueError) as old:
            ref.project_numpy(path, p, hint)
        assert str(new.value) == str(old.value)


def test_step_one_equals_step_bit_for_bit():
    """model.step_one (the episode's true state) is model.step on one state and input."""
    rng = np.random.default_rng(72)
    for _ in range(2000):
        x = rng.normal(size=4) * [5, 5, 10, 2]
        u = rng.uniform([-0.7, -2], [0.7, 2])
        dt, wheelbase = rng.uniform(0.01, 0.5), rng.uniform(0.1, 2)
        assert _bits(step_one(x, u, dt, wheelbase)) == _bits(step(x, u, dt, wheelbase))


def test_plant_step_equals_step_one_plus_the_noise_bit_for_bit():
    """sim.kernels.plant_step (the episode's true state) is model.step_one(x, u) + w, with
    numpy's tan of the steering passed in, at rest, at +-0.0 and at large headings too."""
    from smfbench.sim.kernels import plant_step

    rng = np.random.default_rng(75)
    for i in range(3000):
        x = rng.normal(size=4) * [5, 5, 10 if i % 3 else 1e4, 2]
        u = rng.uniform([-0.7, -2], [0.7, 2])
        w = rng.uniform(-0.05, 0.05, size=4)
        if i % 7 == 0:
            x[3], u[0], w[:] = (0.0, -0.0, 0.0) if i % 2 else (-0.0, 0.0, -0.0)
        dt, wheelbase = rng.uniform(0.01, 0.5), rng.uniform(0.1, 2)
        new = plant_step(x, u, float(np.tan(u[0])), w, dt, wheelbase)
        assert _bits(new) == _bits(step_one(x, u, dt, wheelbase) + w)


def test_episode_decider_equals_classify_of_the_newest_position():
    """episode._decider: the outcome classify() gives the newest true position, on positions
    near obstacles, walls and the goal, and with no obstacles."""
    from smfbench.studies.episode import _decider

    rng = np.random.default_rng(73)
    for cfg in (
        CFG,
        CFG.model_copy(update={"scene": CFG.scene.model_copy(update={"obstacles": []})}),
    ):
        decide = _decider(cfg)
        sc = cfg.scene
        (x0, x1), (y0, y1) = sc.workspace
        anchors = [np.asarray(o[:2], float) for o in sc.obstacles] + [np.asarray(sc.goal, float)]
        anchors += [np.array([x0, y0]), np.array([x1, y1])]
        seen = set()
        for i in range(3000):
            if i % 2:
                p = anchors[i % len(anchors)] + rng.normal(scale=0.4, size=2)
            else:
                p = rng.uniform([x0 - 1, y0 - 1], [x1 + 1, y1 + 1])
            old, _ = ref.decide([p.copy()], cfg)
            assert decide(p) == old
            seen.add(old)
        assert {"out_of_bounds", "reached", None} <= seen


def test_closed_loop_trials_equal_the_old_episode_code_bit_for_bit(monkeypatch):
    """The path kernels (track: project then horizon), the plant's step, the decider,
    project_input and the direct osqp calls change no result: every controller's episode
    (record and logged arrays) equals the old code's."""
    from smfbench.config import load_navigation
    from smfbench.mpc import sqp as sqp_module
    from smfbench.mpc.qp import OSQPBackend
    from smfbench.sim import planner
    from smfbench.studies import episode

    root = Path(__file__).resolve().parents[1]
    cfg = load_navigation(root / "configs" / "mixed.yaml")
    path = reference_path(cfg)

    def run():
        out = []
        for c in resolve_all(cfg):
            rec, _, log = episode.run_episode(cfg, c, 2, path)
            arrays = [np.asarray(getattr(log, f)) for f in ("true", "meas", "est", "shape", "u")]
            out.append((rec, arrays))
        return out

    def old_track(path, p, s_hint, n, dt, v_ref, decel, theta0):
        s = ref.project_numpy(path, p, s_hint)
        return s, ref.horizon_numpy(path, s, n, dt, v_ref, decel, float(theta0))

    def old_decider(cfg):
        def decide(p):
            return ref.decide([p], cfg)[0]

        return decide

    new = run()
    with monkeypatch.context() as m:
        m.setattr(planner.ReferencePath, "horizon", ref.horizon_numpy)
        m.setattr(planner.ReferencePath, "project", ref.project_numpy)
        m.setattr(planner.ReferencePath, "track", old_track)
        m.setattr(episode, "_PLANT_STEP", lambda x, u, tan, w, dt, L: step(x, u, dt, L) + w)
        m.setattr(episode, "_decider", old_decider)
        m.setattr(OSQPBackend, "use_extension", False)
        m.setattr(sqp_module, "project_input", ref.project_input)
        old = run()
    for (ra, aa), (rb, ab) in zip(new, old, strict=True):
        assert ra.keys() == rb.keys()
        for k in ra:
            if not k.endswith("_ms_mean") and not k.endswith("_ms_p95"):
                assert ra[k] == rb[k] or (ra[k] != ra[k] and rb[k] != rb[k]), k
        for a, b in zip(aa, ab, strict=True):
            assert a.shape == b.shape and _bits(a) == _bits(b)


def test_project_input_equals_the_old_version_bit_for_bit():
    from smfbench.mpc.sqp import project_input

    rng = np.random.default_rng(74)
    for _ in range(2000):
        u = rng.uniform([-1, -3], [1, 3])
        u_prev = rng.uniform([-1, -3], [1, 3])
        if rng.random() < 0.2:
            u[0] = u_prev[0] + rng.choice([-1, 1]) * W.delta_rate_max  # on the rate bound
        assert _bits(project_input(u, u_prev, W)) == _bits(ref.project_input(u, u_prev, W))
