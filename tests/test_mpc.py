"""The SQP-OSQP MPC: linearisation, fixed sparsity, bounds, agreement with independent solvers."""

from __future__ import annotations

import numpy as np
import pytest

from smfbench.config import NavigationConfig
from smfbench.mpc.controllers import resolve_all
from smfbench.mpc.margins import batch_ellipse_distance, risk_terms
from smfbench.mpc.problem import MPCWeights
from smfbench.mpc.qp import MPCStructure
from smfbench.mpc.slsqp import SLSQPController
from smfbench.mpc.sqp import SQPController, linearise
from smfbench.sets import ellipsoid as ell
from smfbench.sim.model import step
from smfbench.sim.noise import channel_model
from smfbench.studies.episode import reference_path

CFG = NavigationConfig()
PATH = reference_path(CFG)
W = MPCWeights.from_config(CFG)
OBS = np.asarray(CFG.scene.obstacles, float)
PROC = channel_model(CFG.noise.process)
P_EST = np.diag([0.04, 0.04, 0.01, 0.04])
STATES = [
    np.array([0.0, 0.0, np.pi / 4, 0.0]),
    np.array([2.0, 1.2, 0.6, 1.0]),
    np.array([4.0, 2.6, 0.5, 1.0]),
    np.array([8.0, 6.3, 0.8, 1.0]),
    np.array([9.6, 9.0, 1.3, 0.6]),
]


def _controller(ctrl, iterations=1, **mpc):
    params = CFG.mpc.model_copy(update={"sqp_iterations": iterations, **mpc})
    return SQPController(W, ctrl, OBS, params, PROC.b, PROC.covariance())


def _ref(x):
    s = PATH.project(x[:2])
    return PATH.horizon(s, W.N, W.dt, CFG.mpc.v_ref, CFG.mpc.decel, x[2])[1:]


def _qp_data(x, ctrl):
    """The assembled QP of one step (values in pattern order) and its nominal plan."""
    sq = _controller(ctrl)
    sq.u_plan = np.tile([0.05, 0.3], (W.Nc, 1))
    captured = {}
    real = sq.backend.solve

    def spy(st, Pv, q, Av, lo, hi):
        captured.update(Pv=Pv, q=q, Av=Av, lo=lo, hi=hi)
        return real(st, Pv, q, Av, lo, hi)

    sq.backend.solve = spy
    sq.control(x, P_EST, np.zeros(2), _ref(x))
    return sq, captured


def test_qp_dynamics_match_the_model_to_first_order():
    ctrl = resolve_all(CFG)[0]
    x0 = np.array([1.0, 0.5, 0.7, 0.8])
    sq, d = _qp_data(x0, ctrl)
    st = sq.st
    A = st.A.csc(d["Av"]).toarray()[: st.n_dyn]
    rhs = d["lo"][: st.n_dyn]
    Ax, Au = A[:, : st.nx], A[:, st.u0 : st.s0]
    u_nom = np.vstack([np.tile([0.05, 0.3], (W.Nc - 1, 1)), [[0.05, 0.3]]])
    direction = np.random.default_rng(0).normal(size=u_nom.shape)
    errs = []
    for eps in (1e-1, 5e-2, 2.5e-2):
        u = u_nom + eps * direction
        x_lin = np.linalg.solve(Ax, rhs - Au @ u.ravel()).reshape(W.N, 4)
        x = x0.copy()
        exact = []
        for k in range(W.N):
            x = step(x, u[min(k, W.Nc - 1)], W.dt, W.wheelbase)
            exact.append(x)
        errs.append(np.max(np.abs(x_lin - np.array(exact))))
    # at the nominal inputs the QP's dynamics are exact; the error is second order in eps
    x_lin = np.linalg.solve(Ax, rhs - Au @ u_nom.ravel()).reshape(W.N, 4)
    xs = [x0]
    for k in range(W.N):
        xs.append(step(xs[-1], u_nom[min(k, W.Nc - 1)], W.dt, W.wheelbase))
    assert np.max(np.abs(x_lin - np.array(xs[1:]))) < 1e-12
    assert 3.0 < errs[0] / errs[1] < 5.0 and 3.0 < errs[1] / errs[2] < 5.0


def test_linearise_matches_finite_differences():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(4, 4))
    x[:, 3] = np.abs(x[:, 3])
    u = rng.uniform(-0.4, 0.4, (3, 2))
    x_nom = np.vstack([x[0], [step(x[k], u[k], W.dt, W.wheelbase) for k in range(3)]])
    A, B, f = linearise(x_nom, u, W.dt, W.wheelbase)
    h = 1e-6
    for k in range(3):
        for i in range(4):
            e = np.zeros(4)
            e[i] = h
            fd = (
                step(x_nom[k] + e, u[k], W.dt, W.wheelbase)
                - step(x_nom[k] - e, u[k], W.dt, W.wheelbase)
            ) / (2 * h)
            assert np.allclose(A[k][:, i], fd, atol=1e-8)
        for i in range(2):
            e = np.zeros(2)
            e[i] = h
            fd = (
                step(x_nom[k], u[k] + e, W.dt, W.wheelbase)
                - step(x_nom[k], u[k] - e, W.dt, W.wheelbase)
            ) / (2 * h)
            assert np.allclose(B[k][:, i], fd, atol=1e-8)
    assert np.allclose(f, x_nom[1:])


def test_sparsity_pattern_has_no_duplicates_and_osqp_is_set_up_once():
    st = MPCStructure(20, 10, 5)
    assert st.P.rows.size == np.unique(st.P.rows * st.nz + st.P.cols).size
    assert np.all(st.P.rows <= st.P.cols)  # OSQP takes the upper triangle
    ctrl = resolve_all(CFG)[0]
    sq = _controller(ctrl, iterations=2)
    x = STATES[1].copy()
    u_prev = np.zeros(2)
    for _ in range(30):
        res = sq.control(x, P_EST, u_prev, _ref(x))
        assert not res.qp_failed
        x = step(x, res.u, W.dt, W.wheelbase)
        u_prev = res.u
    assert sq.backend.setups == 1 and sq.qp_failures == 0


@pytest.mark.parametrize("name", ["smf_mpc", "ukf_mpc", "r_mpc"])
def test_plan_respects_input_rate_and_speed_bounds(name):
    ctrl = next(c for c in resolve_all(CFG) if c.name == name)
    for x in STATES:
        sq = _controller(ctrl)
        u_prev = np.array([0.3, 0.0])
        res = sq.control(x, P_EST, u_prev, _ref(x))
        u = sq.u_plan
        tol = 2e-3  # OSQP at eps 1e-4
        assert np.all(np.abs(u[:, 0]) <= W.delta_max + tol)
        assert np.all(np.abs(u[:, 1]) <= W.accel_max + tol)
        rate = np.diff(np.r_[u_prev[0], u[:, 0]])
        assert np.all(np.abs(rate) <= W.delta_rate_max * (1 + 0.02) + tol)
        assert np.all(res.plan_x[1:, 3] >= W.v_min - tol) and np.all(
            res.plan_x[1:, 3] <= W.v_max + tol
        )
        # the applied input is projected exactly
        assert abs(res.u[0] - u_prev[0]) <= W.delta_rate_max + 1e-12
        assert abs(res.u[0]) <= W.delta_max and abs(res.u[1]) <= W.accel_max


# The setting every study uses: ONE SQP iteration per control step, warm-started from the previous
# step's plan. Measured (noise-free closed loop, 10 steps from STATES[1:4], then one step compared
# with SLSQP solving the same nonlinear program; relative cost gap (J_sqp - J_slsqp) / J_slsqp):
#   smf_mpc +4.7%, +5.9%, +0.5%;  ukf_mpc +5.9%, +0.0%, -2.7%;  r_mpc +28.4%, +46.4%, +0.2%
# (mean +9.9%). The worst cases are r_mpc's constant margin next to the first two obstacles.
SQP1_VS_SLSQP_WORST = 0.50  # the worst measured gap is 46.4%
SQP1_VS_SLSQP_MEAN = 0.12  # the measured mean is 9.9%
WARM_STEPS = 10


def test_one_warm_started_sqp_iteration_is_close_to_the_slsqp_optimum():
    from smfbench.sim.model import step

    gaps = []
    for ctrl in resolve_all(CFG):
        for x0 in STATES[1:4]:
            sq = _controller(ctrl, iterations=1)
            x, u = x0.copy(), np.zeros(2)
            for _ in range(WARM_STEPS):  # closed loop without noise: the plan is warm-started
                u = sq.control(x, P_EST, u, _ref(x)).u
                x = step(x, u, W.dt, CFG.model.wheelbase)
            res = sq.control(x, P_EST, u, _ref(x))
            sl = SLSQPController(W, ctrl, OBS, CFG.mpc, PROC.b, PROC.covariance())
            res2 = sl.control(x, P_EST, u, _ref(x))
            j_sqp, j_nlp = res.problem.cost(sq.u_plan), res2.problem.cost(sl.u_plan)
            gaps.append((j_sqp - j_nlp) / j_nlp)
            assert gaps[-1] <= SQP1_VS_SLSQP_WORST, (ctrl.name, x0, j_sqp, j_nlp)
    assert float(np.mean(gaps)) <= SQP1_VS_SLSQP_MEAN, gaps


def test_osqp_and_clarabel_solve_the_same_qp():
    pytest.importorskip("clarabel")
    from smfbench.mpc.qp import OSQPBackend, QpsolversBackend

    for ctrl in resolve_all(CFG):
        for x in STATES:
            sq, d = _qp_data(x, ctrl)
            st = sq.st
            args = (d["Pv"], d["q"], d["Av"], d["lo"], d["hi"])
            a = OSQPBackend(1e-6, 1e-6, 20_000).solve(st, *args)
            b = QpsolversBackend("clarabel", 1e-8, 1e-8).solve(st, *args)
            assert a.found and b.found
            P = st.P.csc(d["Pv"]).toarray()
            P = P + np.triu(P, 1).T

            def obj(z, P=P, q=d["q"]):
                return 0.5 * z @ P @ z + q @ z

            assert abs(obj(a.z) - obj(b.z)) <= 1e-4 * (1 + abs(obj(b.z)))
            assert np.max(np.abs(a.z[st.u0 : st.s0] - b.z[st.u0 : st.s0])) < 5e-3


def test_missing_qp_solver_is_a_clear_config_error():
    from smfbench.errors import ConfigError

    with pytest.raises(ConfigError, match="not installed.*pip install"):
        _controller(resolve_all(CFG)[0], qp_solver="no_such_solver")


def test_batch_ellipse_distance_matches_the_scalar_routine_and_brute_force():
    rng = np.random.default_rng(2)
    M = 300
    c = rng.normal(size=(M, 2))
    A = rng.normal(size=(M, 2, 2)) * rng.uniform(0.05, 1.0, (M, 1, 1))
    P = A @ np.transpose(A, (0, 2, 1)) + 1e-3 * np.eye(2)
    o = c + rng.normal(size=(M, 2)) * 3
    dist, grad = batch_ellipse_distance(o, c, P)
    t = np.linspace(0, 2 * np.pi, 20_000, endpoint=False)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1)
    for m in range(M):
        if ell.quad_form(c[m], P[m], o[m]) <= 1.0:
            assert dist[m] == 0.0
            continue
        d_ref, g_ref = ell.point_ellipse_distance(o[m], c[m], P[m])
        assert abs(dist[m] - d_ref) < 1e-9
        assert np.allclose(grad[m], g_ref, atol=1e-6)
        boundary = c[m] + circle @ np.linalg.cholesky(P[m]).T
        brute = np.min(np.linalg.norm(boundary - o[m], axis=1))
        assert dist[m] <= brute + 1e-12 and brute - dist[m] < 1e-3 * (1 + brute)


def test_risk_gradient_matches_finite_differences_and_hessian_is_psd():
    rng = np.random.default_rng(3)
    N = 6
    pts = np.array([[2.0, 1.5], [3.5, 3.0], [4.0, 5.0], [6.0, 6.5], [8.5, 8.0], [9.5, 9.0]])
    A = rng.normal(size=(N, 2, 2)) * 0.1
    P = A @ np.transpose(A, (0, 2, 1)) + 1e-3 * np.eye(2)
    val, g, H = risk_terms(pts, P, OBS, 0.3, 1.0, 1.0, 0.05)
    dist, _ = batch_ellipse_distance(
        np.tile(OBS[:, :2], (N, 1)), np.repeat(pts, len(OBS), 0), np.repeat(P, len(OBS), 0)
    )
    smooth = (dist.reshape(N, -1) > 0).all(axis=1)  # every obstacle outside the ellipse
    assert smooth.sum() >= 3
    h = 1e-6
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        vp, _, _ = risk_terms(pts + e, P, OBS, 0.3, 1.0, 1.0, 0.05)
        vm, _, _ = risk_terms(pts - e, P, OBS, 0.3, 1.0, 1.0, 0.05)
        fd = (vp - vm) / (2 * h)
        assert np.allclose(fd[smooth], g[smooth, i], rtol=1e-5, atol=1e-8)
    assert np.all(np.linalg.eigvalsh(H) >= -1e-12)
    assert np.all(np.isfinite(val)) and np.all(val > 0)


def test_warm_start_shift_moves_every_block_one_stage_ahead():
    st = MPCStructure(20, 10, 5)
    z = np.arange(st.nz, dtype=float)
    x = z[: st.nx].reshape(20, 4)
    u = z[st.u0 : st.s0].reshape(10, 2)
    s = z[st.s0 :].reshape(20, 5)
    zs = z[st.shift_z]
    np.testing.assert_array_equal(zs[: st.nx].reshape(20, 4), np.vstack([x[1:], x[-1:]]))
    np.testing.assert_array_equal(zs[st.u0 : st.s0].reshape(10, 2), np.vstack([u[1:], u[-1:]]))
    np.testing.assert_array_equal(zs[st.s0 :].reshape(20, 5), np.vstack([s[1:], s[-1:]]))
    y = np.arange(st.m, dtype=float)
    ys = y[st.shift_y]
    assert ys.shape == (st.m,)
    speed = ys[st.row_speed : st.row_speed + 20]
    np.testing.assert_array_equal(speed, np.r_[y[st.row_speed + 1 : st.row_speed + 20], speed[-1]])
    obs = ys[st.row_obs : st.row_obs + st.ns].reshape(20, 5)
    y_obs = y[st.row_obs : st.row_obs + st.ns].reshape(20, 5)
    np.testing.assert_array_equal(obs, np.vstack([y_obs[1:], y_obs[-1:]]))


@pytest.mark.parametrize("v", [-0.8, -0.05, 0.0, 0.05, 0.8])
def test_a_first_failed_qp_brakes_to_rest_from_either_direction(v):
    """With no plan yet to fall back on, a failed QP brakes towards rest: the acceleration
    opposes the estimated speed, reaches rest within the step when it can (-v/dt) and never
    goes past it; the steering moves towards straight within its rate limit."""
    from smfbench.mpc.qp import QPSolution

    sq = _controller(resolve_all(CFG)[0])
    sq.backend.solve = lambda *args: QPSolution(False, None, "failed (test)", 0.0)
    x_hat = np.array([0.0, 0.0, 0.0, v])
    u_prev = np.array([0.3, 0.0])
    res = sq.control(x_hat, np.eye(4) * 1e-3, u_prev, np.zeros((W.N, 4)))
    assert res.qp_failed and sq.qp_failures == 1
    a = res.u[1]
    assert a == pytest.approx(float(np.clip(-v / W.dt, -W.accel_max, W.accel_max)))
    assert abs(v + a * W.dt) <= abs(v) + 1e-12  # towards rest, never past it
    assert 0.0 <= res.u[0] < u_prev[0]  # towards straight, by at most the rate limit


def _structure_arrays(st: MPCStructure) -> dict[str, np.ndarray]:
    """Every array of an MPCStructure (its own and its two patterns'), by name."""
    out = {k: v for k, v in vars(st).items() if isinstance(v, np.ndarray)}
    for name in ("P", "A"):
        out.update(
            {
                f"{name}.{k}": v
                for k, v in vars(getattr(st, name)).items()
                if isinstance(v, np.ndarray)
            }
        )
    return out


@pytest.mark.parametrize("qp_solver", ["osqp", "daqp"])
def test_the_shared_mpc_structure_is_unchanged_by_the_episodes_that_use_it(qp_solver):
    """mpc_structure builds one MPCStructure per (N, Nc, n_obs) a process; every controller's
    episode reads it: after episodes of each controller it still equals a fresh build, array for
    array and scalar for scalar."""
    from smfbench.mpc.qp import mpc_structure
    from smfbench.studies.episode import run_episode

    cfg = CFG.model_copy(update={"mpc": CFG.mpc.model_copy(update={"qp_solver": qp_solver})})
    path = reference_path(cfg)
    n_obs = len(cfg.scene.obstacles)
    shared = mpc_structure(W.N, W.Nc, n_obs)
    for ctrl in resolve_all(cfg):
        if ctrl.workspace_constraint:
            continue  # its QP has two more rows a stage: another structure
        run_episode(cfg, ctrl, 1, path)
    assert mpc_structure(W.N, W.Nc, n_obs) is shared
    fresh = MPCStructure(W.N, W.Nc, n_obs)
    got, want = _structure_arrays(shared), _structure_arrays(fresh)
    assert got.keys() == want.keys()
    for name in want:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    scalars = [k for k, v in vars(fresh).items() if isinstance(v, (int, float))]
    assert [getattr(shared, k) for k in scalars] == [getattr(fresh, k) for k in scalars]
    if qp_solver == "daqp":  # the DAQP layout cached for it (dense.daqp_layout): as built anew
        from smfbench.mpc.dense import daqp_layout

        *arrays, where, plan = daqp_layout(shared)
        *again, where_again, plan_again = daqp_layout.__wrapped__(fresh)
        assert where == where_again
        for a, b in zip([*arrays, plan], [*again, plan_again], strict=True):
            np.testing.assert_array_equal(a, b)
