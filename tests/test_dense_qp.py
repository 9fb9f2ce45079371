"""The condensed QP and the DAQP backend (issue 21): the condensing against a dense elimination of
the states, DAQP's solution against Clarabel on the sparse QP, hot against cold starts, failures."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from test_mpc import CFG, PATH, STATES, _controller, _qp_data, _ref, resolve_all

from smfbench.mpc.condensed import condense, expand_solution

daqp = pytest.importorskip("daqp")

from smfbench.mpc.dense import DAQPBackend  # noqa: E402


def _cases():
    for ctrl in resolve_all(CFG):
        for x in STATES:
            sq, d = _qp_data(x, ctrl)
            yield ctrl.name, sq.st, (d["Pv"], d["q"], d["Av"], d["lo"], d["hi"])


CASES = list(_cases())


def _dense(st, Pv, q, Av):
    P = st.P.csc(Pv).toarray()
    return P + np.triu(P, 1).T, q, st.A.csc(Av).toarray()


@pytest.mark.parametrize("case", range(len(CASES)))
def test_condensing_equals_eliminating_the_states_by_a_dense_solve(case):
    _, st, (Pv, q, Av, lo, hi) = CASES[case]
    P, q, A = _dense(st, Pv, q, Av)
    nx, nu, d = st.nx, st.nu, st.n_dyn
    # the dynamics rows D_x x + D_u u = c solved for x by a dense solve (no stage recursion)
    Dx, Du = A[:d, :nx], A[:d, nx : nx + nu]
    T_ref = -np.linalg.solve(Dx, Du)
    t_ref = np.linalg.solve(Dx, lo[:d])
    Z = np.vstack([T_ref, np.eye(nu), np.zeros((st.ns, nu))])  # z = Z u + z0, slacks at 0
    z0 = np.concatenate([t_ref, np.zeros(nu + st.ns)])
    dims = np.array([st.N, nu, st.ns, d, st.m], np.int64)
    T, t, H, f, G, g0, srow, scoef, Ps, qs, err = condense(
        st.P.rows, st.P.cols, Pv, q, st.A.rows, st.A.cols, Av, lo, dims
    )
    assert err == 0
    np.testing.assert_allclose(T, T_ref, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(t, t_ref, rtol=1e-10, atol=1e-10)
    scale = np.abs(Z.T @ np.abs(P) @ Z).max()
    np.testing.assert_allclose(H, Z.T @ P @ Z, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(f, Z.T @ (P @ z0 + q), rtol=1e-10, atol=1e-9 * scale)
    A_rest = A[d:]
    np.testing.assert_allclose(G, A_rest @ Z, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(g0, A_rest @ z0, rtol=1e-10, atol=1e-10)
    # every slack: one obstacle row (coefficient 1) and its bound row
    obs = np.arange(st.row_obs, st.row_obs + st.ns) - d
    np.testing.assert_array_equal(srow[obs], np.arange(st.ns))
    np.testing.assert_array_equal(scoef[obs], 1.0)
    np.testing.assert_array_equal(Ps, P.diagonal()[st.s0 :])
    np.testing.assert_array_equal(qs, q[st.s0 :])


def test_condensing_reports_a_pattern_it_cannot_condense():
    _, st, (Pv, q, Av, lo, hi) = CASES[0]
    dims = np.array([st.N, st.nu, st.ns, st.n_dyn, st.m], np.int64)
    bad = Av.copy()
    diag = np.flatnonzero((st.A.rows < st.n_dyn) & (st.A.cols == st.A.rows))
    bad[diag[3]] = 2.0  # x_{k+1} no longer with a unit coefficient in its dynamics row
    assert condense(st.P.rows, st.P.cols, Pv, q, st.A.rows, st.A.cols, bad, lo, dims)[-1] == 1
    with pytest.raises(ValueError, match="not MPCStructure's"):
        DAQPBackend().solve(st, Pv, q, bad, lo, hi)


@pytest.mark.parametrize("case", range(len(CASES)))
def test_daqp_solves_the_sparse_qp_that_clarabel_solves(case):
    pytest.importorskip("clarabel")
    from smfbench.mpc.qp import QpsolversBackend

    name, st, args = CASES[case]
    a = DAQPBackend().solve(st, *args)
    b = QpsolversBackend("clarabel", 1e-10, 1e-10).solve(st, *args)
    assert a.found and b.found, (name, a.status)
    P, q, A = _dense(st, *args[:3])
    lo, hi = args[3], args[4]

    def obj(z):
        return 0.5 * z @ P @ z + q @ z

    # the same optimum of the sparse problem (states, inputs and slacks all recovered)
    assert abs(obj(a.z) - obj(b.z)) <= 1e-8 * (1 + abs(obj(b.z))), (name, obj(a.z), obj(b.z))
    Az = A @ a.z
    assert max(np.max(lo - Az), np.max(Az - hi)) <= 1e-9
    assert np.max(np.abs(a.z[st.u0 : st.s0] - b.z[st.u0 : st.s0])) < 5e-3


@pytest.mark.parametrize(("a", "b", "ratio"), [(0.5, 1.0, 1.0), (0.0, 1.0, 1.0), (0.1, 1.0, 2.0)])
def test_daqp_soft_row_weights_are_the_slack_costs(a, b, ratio):
    """min 1/2 x^2 + a s + b s^2 over x, s >= 0 with ratio x + s >= ratio: the soft row with
    w = a and rho = 1 / (2 b) is this problem (its optimum by hand: x = ratio (a + 2 b ratio)
    / (1 + 2 b ratio^2) while that violates the row, else the row's boundary x = 1)."""
    m = daqp.Model()
    m.setup(
        np.eye(1),
        np.zeros(1),
        np.array([[ratio]]),
        np.array([1e30]),
        np.array([ratio]),
        np.array([8], np.int32),
    )
    m.soft_weights(rho_l=np.array([1.0 / (2.0 * b)]), w_l=np.array([a]))
    x, _, flag, _ = m.solve()
    by_hand = min(1.0, ratio * (a + 2 * b * ratio) / (1 + 2 * b * ratio**2))
    assert flag > 0
    assert x[0] == pytest.approx(by_hand, abs=1e-12)


def _episode_qps(ctrl, steps=12):
    """The QP sequence of a few closed-loop steps (OSQP in the loop, nominal motion)."""
    from smfbench.sim.model import step

    sq = _controller(ctrl)
    seq = []
    real = sq.backend.solve

    def spy(st, *args):
        seq.append((st, *(np.array(v, copy=True) for v in args)))
        return real(st, *args)

    sq.backend.solve = spy
    x, u = STATES[1].copy(), np.zeros(2)
    for _ in range(steps):
        u = sq.control(x, np.diag([0.04, 0.04, 0.01, 0.04]), u, _ref(x)).u
        x = step(x, u, CFG.model.dt, CFG.model.wheelbase)
    return seq


def test_hot_started_solves_equal_cold_ones():
    for ctrl in resolve_all(CFG):
        seq = _episode_qps(ctrl)
        hot, cold = DAQPBackend(), DAQPBackend(hot_start=False)
        for st, *args in seq:
            a, b = hot.solve(st, *args), cold.solve(st, *args)
            assert a.found and b.found
            np.testing.assert_allclose(a.z, b.z, rtol=1e-7, atol=1e-7)
        assert hot.setups == cold.setups == 1


def test_the_hot_start_keeps_the_last_working_set():
    """The same QP again: hot, DAQP starts on the optimal working set (one iteration, the
    check); cold, it builds the working set again from empty."""
    name, st, args = CASES[4]  # SMF-MPC near an obstacle: many active rows
    hot, cold = DAQPBackend(), DAQPBackend(hot_start=False)
    first = hot.solve(st, *args)
    cold.solve(st, *args)
    again_hot, again_cold = hot.solve(st, *args), cold.solve(st, *args)
    assert again_hot.iterations <= 1 < first.iterations == again_cold.iterations, name
    np.testing.assert_allclose(again_hot.z, first.z, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("how", ["unreachable", "crossed"])
def test_an_infeasible_qp_is_a_failure_and_the_next_step_starts_afresh(how):
    _, st, (Pv, q, Av, lo, hi) = CASES[2]
    be = DAQPBackend()
    assert be.solve(st, Pv, q, Av, lo, hi).found
    bad_lo, bad_hi = lo.copy(), hi.copy()
    if how == "unreachable":  # v_1 >= 5 m/s within one step of the acceleration bound
        bad_lo[st.row_speed], bad_hi[st.row_speed] = 5.0, 6.0
    else:  # v_5 in [2, 1]
        bad_lo[st.row_speed + 5], bad_hi[st.row_speed + 5] = 2.0, 1.0
    sol = be.solve(st, Pv, q, Av, bad_lo, bad_hi)
    assert not sol.found and sol.z is None and sol.status.startswith("infeasible")
    again = be.solve(st, Pv, q, Av, lo, hi)
    assert again.found


def test_expand_solution_returns_nothing_for_a_non_finite_input():
    _, st, args = CASES[0]
    be = DAQPBackend()
    be.condensed(st, *args)
    u = np.full(st.nu, np.nan)
    assert expand_solution(be._layout_ix, be._ws, be._slack, u).size == 0


def test_daqp_in_the_closed_loop_plans_as_osqp_does():
    """The controller with qp_solver daqp against Clarabel (interior point), step by step."""
    pytest.importorskip("clarabel")
    from smfbench.sim.model import step

    for ctrl in resolve_all(CFG):
        a = _controller(ctrl, qp_solver="daqp")
        b = _controller(ctrl, qp_solver="clarabel")
        x, u = STATES[1].copy(), np.zeros(2)
        for _ in range(10):
            ra = a.control(x, np.diag([0.04, 0.04, 0.01, 0.04]), u, _ref(x))
            rb = b.control(x, np.diag([0.04, 0.04, 0.01, 0.04]), u, _ref(x))
            assert not ra.qp_failed and not rb.qp_failed
            np.testing.assert_allclose(ra.u, rb.u, atol=1e-3)  # flat optimum: see case tests
            u = rb.u
            x = step(x, u, CFG.model.dt, CFG.model.wheelbase)


def test_a_missing_daqp_is_a_clear_config_error(monkeypatch):
    from smfbench.errors import ConfigError
    from smfbench.mpc.qp import check_qp_solver

    check_qp_solver("daqp")
    monkeypatch.setitem(sys.modules, "daqp", None)  # import daqp now raises ImportError
    with pytest.raises(ConfigError, match=r"mpc\.qp_solver.*'daqp' cannot be imported"):
        check_qp_solver("daqp")


@pytest.mark.parametrize(("N", "Nc", "n_obs"), [(8, 1, 1), (12, 12, 5), (10, 4, 0), (20, 10, 2)])
def test_other_horizons_and_obstacle_counts_condense_and_solve_as_clarabel(N, Nc, n_obs):
    pytest.importorskip("clarabel")
    from dataclasses import replace

    from test_mpc import OBS, PROC, W

    from smfbench.mpc.qp import QpsolversBackend
    from smfbench.mpc.sqp import SQPController

    w = replace(W, N=N, Nc=Nc)
    params = CFG.mpc.model_copy(update={"horizon": N, "control_horizon": Nc})
    ctrl = resolve_all(CFG)[0]
    for x in STATES[1:4]:
        sq = SQPController(w, ctrl, OBS[:n_obs], params, PROC.b, PROC.covariance())
        sq.u_plan = np.tile([0.05, 0.3], (Nc, 1))
        got = {}
        real = sq.backend.solve

        def spy(st, *args, got=got, real=real):
            got["qp"] = (st, args)
            return real(st, *args)

        sq.backend.solve = spy
        s = PATH.project(x[:2])
        ref = PATH.horizon(s, N, W.dt, CFG.mpc.v_ref, CFG.mpc.decel, x[2])[1:]
        sq.control(x, np.diag([0.04, 0.04, 0.01, 0.04]), np.zeros(2), ref)
        st, args = got["qp"]
        a = DAQPBackend().solve(st, *args)
        b = QpsolversBackend("clarabel", 1e-10, 1e-10).solve(st, *args)
        assert a.found and b.found
        P, q, A = _dense(st, *args[:3])
        ja, jb = (0.5 * z @ P @ z + q @ z for z in (a.z, b.z))
        assert abs(ja - jb) <= 1e-8 * (1 + abs(jb))
        Az = A @ a.z
        assert max(np.max(args[3] - Az), np.max(Az - args[4])) <= 1e-9


def test_the_workspace_views_are_where_the_kernel_writes():
    """workspace_layout's views (Python) and workspace_offsets (compiled) place the outputs
    alike: the views hold the values condense computes."""
    from smfbench.mpc.condensed import workspace_layout, workspace_offsets

    _, st, (Pv, q, Av, lo, hi) = CASES[4]
    be = DAQPBackend()
    H, f, A, bu, bl, w, rho, err = be.condensed(st, Pv, q, Av, lo, hi)
    assert err == 0
    dims = np.array([st.N, st.nu, st.ns, st.n_dyn, st.m], np.int64)
    layout, where = workspace_layout(
        st.P.rows, st.P.cols, st.A.rows, st.A.cols, dims, be._rows, st.nu, st.ns
    )
    offsets = workspace_offsets(layout)
    assert [where[k][0] for k in where] == list(offsets[:-1])
    assert offsets[-1] == be._ws.size
    T, t, H0, f0, G, g0, *_ = condense(
        st.P.rows, st.P.cols, Pv, q, st.A.rows, st.A.cols, Av, lo, dims
    )
    np.testing.assert_array_equal(H, H0)
    np.testing.assert_array_equal(f, f0)
    np.testing.assert_array_equal(A, G[be._rows[st.nu :]])
    np.testing.assert_array_equal(bl, lo[st.n_dyn :][be._rows] - g0[be._rows])
    top = np.minimum(hi[st.n_dyn :][be._rows] - g0[be._rows], 1e30)
    np.testing.assert_array_equal(bu, top)
    # the slack costs: linear weight slack_linear, quadratic 1 / (2 slack_quadratic)
    np.testing.assert_array_equal(w, np.full(st.ns, CFG.mpc.slack_linear))
    np.testing.assert_array_equal(rho, np.full(st.ns, 1.0 / (2.0 * CFG.mpc.slack_quadratic)))


def _captured_qps(names, every=7):
    """(layout, plan, Pv, q, Av, lo, hi) of every `every`-th QP of one map_random episode of each
    controller (ellipsoidal, zonotopic, the tube with the workspace's walls)."""
    from pathlib import Path

    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve
    from smfbench.studies.episode import run_episode, trial_scene

    root = Path(__file__).resolve().parents[1]
    cfg = load_navigation(root / "configs" / "map_random.yaml", ["mpc.qp_solver=daqp"])
    got = []
    orig = DAQPBackend.condensed

    def grab(self, st, *values):
        out = orig(self, st, *values)
        got.append((self._layout_ix, self._plan, *(v.copy() for v in values)))
        return out

    DAQPBackend.condensed = grab
    try:
        for name in names:
            tcfg, path, _ = trial_scene(cfg, 1)
            run_episode(tcfg, resolve(name, tcfg), 1, path)
    finally:
        DAQPBackend.condensed = orig
    return got[::every]


def _variants(rng, Pv, q, Av, lo, hi):
    """The values as they are, then changed where the arithmetic branches: zero and -0.0 inputs'
    coefficients (a vehicle at rest), infinite and crossed bounds, a dynamics diagonal not 1, a
    slack coefficient 0, scaled costs."""
    yield Pv, q, Av, lo, hi
    for kind in range(6):
        P2, q2, A2, l2, h2 = Pv.copy(), q.copy(), Av.copy(), lo.copy(), hi.copy()
        pick = rng.random(len(Av)) < 0.1
        if kind == 0:
            A2[pick] = rng.choice([0.0, -0.0], size=int(pick.sum()))
        elif kind == 1:
            rows = rng.random(len(lo)) < 0.1
            l2[rows], h2[rows] = -np.inf, np.inf
            l2[rng.random(len(lo)) < 0.02] = 1e9  # crossed
        elif kind == 2:
            A2[rng.integers(len(Av))] = 0.999
        elif kind == 3:
            A2[-1] = 0.0
        elif kind == 4:
            P2 *= rng.uniform(0.5, 2.0, len(Pv))
            q2 += rng.normal(size=len(q))
        else:
            A2 += pick * rng.normal(size=len(Av))
        yield P2, q2, A2, l2, h2


def test_the_structured_condensing_equals_condense_into_to_the_bit():
    """condense_structured (the patterns parsed once, structured_plan) writes condense_into's
    workspace, slacks and error code to the bit, on QPs of episodes and on their variants."""
    from smfbench.mpc.condensed import condense_into, condense_structured, workspace_offsets
    from smfbench.mpc.dense import DAQP_INF

    rng = np.random.default_rng(91)
    qps = _captured_qps(["smf_mpc", "smf_zono_mpc", "smf_tube_mpc"])
    layouts = {id(layout) for layout, *_ in qps}
    assert len(qps) > 40 and len(layouts) >= 2  # with and without the walls' rows
    errors = set()
    for layout, plan, *values in qps:
        assert plan is not None
        size, n_soft = workspace_offsets(layout)[-1], int(layout[4])
        for Pv, q, Av, lo, hi in _variants(rng, *values):
            ws_a, ws_b = np.full(size, np.nan), np.full(size, np.nan)
            s_a, s_b = np.full(n_soft, -7), np.full(n_soft, -7)
            a = condense_into(layout, Pv, q, Av, lo, hi, DAQP_INF, ws_a, s_a)
            b = condense_structured(layout, plan, Pv, q, Av, lo, hi, DAQP_INF, ws_b, s_b)
            assert a == b and ws_a.tobytes() == ws_b.tobytes() and (s_a == s_b).all()
            errors.add(int(a))
    assert {0, 1, 3, 4} <= errors


def test_a_pattern_the_structured_condensing_does_not_take_has_no_plan():
    """structured_plan is None (condense_into runs) for a dynamics entry outside its blocks and
    for a row twice in the solver's order."""
    from smfbench.mpc.condensed import _HEAD, structured_plan

    _, st, _ = CASES[0]
    be = DAQPBackend()
    be._layout(st)
    layout = be._layout_ix
    assert structured_plan(layout) is not None
    nP, nA, ms = layout[0], layout[1], layout[2]
    bad = layout.copy()
    a0 = _HEAD + 2 * nP
    dyn = np.flatnonzero(bad[a0 : a0 + nA] >= 8)[0]  # a dynamics row of stage 2 or later
    bad[a0 + nA + dyn] = 0  # its column: x_1, two stages back
    assert structured_plan(bad) is None
    twice = layout.copy()
    sel = _HEAD + 2 * nP + 2 * nA
    twice[sel + ms - 1] = twice[sel + ms - 2]
    assert structured_plan(twice) is None
