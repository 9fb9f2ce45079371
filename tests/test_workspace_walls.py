"""The workspace's walls in the MPC (mpc/workspace.py): the QP gets the nearer wall of each axis,
the farther two are checked at its solution (kernels.rows_hold), and a farther wall that would
bind brings all four back; checked against brute force, numpy's rows, and the four-wall QP."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from smfbench.mpc import kernels as mk
from smfbench.mpc.margins import normals
from smfbench.mpc.workspace import nearer_walls, wall_discs

WS = ((-1.0, 11.0), (-1.0, 11.0))
RV = 0.3


def test_the_nearer_walls_are_the_nearest_edges_of_each_axis():
    """Brute force: per axis the edge with the smaller distance from the point."""
    walls = wall_discs(WS, RV)
    (x0, x1), (y0, y1) = WS
    rng = np.random.default_rng(3)
    for p in rng.uniform(-2.0, 12.0, size=(2000, 2)):
        ix, iy = nearer_walls(walls, p)
        if abs(p[0] - 5.0) > 1e-9:
            assert ix == (0 if x1 - p[0] < p[0] - x0 else 1)
        if abs(p[1] - 5.0) > 1e-9:
            assert iy == (2 if y1 - p[1] < p[1] - y0 else 3)
        # the chosen wall's disc is the one whose boundary is nearer to p
        d = np.linalg.norm(walls[:, :2] - p, axis=1) - walls[:, 2]
        assert d[ix] <= d[ix ^ 1] + 1e-6 and d[iy] <= d[iy ^ 1] + 1e-6


@pytest.mark.parametrize(
    "mode", [mk.MARGIN_NONE, mk.MARGIN_SUPPORT, mk.MARGIN_CONSTANT, mk.MARGIN_ZONOTOPE]
)
def test_rows_hold_is_every_row_of_the_numpy_qp_without_slack(mode):
    """rows_hold against the rows written in numpy (normals at the plan's positions, the margin
    along them), on plans drawn about x_nom so that some rows hold and some do not."""
    rng = np.random.default_rng(11 + mode)
    N, m = 20, 6
    obstacles = np.vstack([[[4.0, 4.0, 0.5], [6.0, 2.0, 0.4]], wall_discs(WS, RV)])
    clear = obstacles[:, 2] + RV + 0.2
    verdicts = []
    for _ in range(300):
        x_nom = np.zeros((N + 1, 4))
        x_nom[:, :2] = rng.uniform(0.0, 10.0, 2) + np.cumsum(rng.normal(0, 0.1, (N + 1, 2)), 0)
        plan = x_nom + rng.normal(0.0, rng.choice([0.01, 0.3, 1.0]), x_nom.shape)
        L = rng.normal(0.0, 0.1, (N, 2, 2))
        P = np.ascontiguousarray(L @ L.transpose(0, 2, 1))
        G = np.ascontiguousarray(rng.normal(0.0, 0.1, (N, 2, m)))
        value = float(rng.uniform(0.5, 2.0))
        n = normals(x_nom[1:, :2], obstacles)  # (N, J, 2)
        if mode == mk.MARGIN_SUPPORT:
            margin = value * np.sqrt(np.einsum("kji,kil,kjl->kj", n, P, n).clip(0.0))
        elif mode == mk.MARGIN_CONSTANT:
            margin = np.full(n.shape[:2], value)
        elif mode == mk.MARGIN_ZONOTOPE:
            margin = value * np.abs(np.einsum("kji,kig->kjg", n, G)).sum(axis=2)
        else:
            margin = np.zeros(n.shape[:2])
        lo = np.einsum("kji,ji->kj", n, obstacles[:, :2]) + clear + margin
        rows = np.einsum("kji,ki->kj", n, plan[1:, :2])
        gap = (rows - lo).min()
        if abs(gap) < 1e-9:
            continue  # on the boundary: the two summation orders may disagree
        got = mk.rows_hold(x_nom, plan, obstacles, clear, mk.MarginInputs(mode, value, P, G))
        assert got == (gap > 0.0)
        verdicts.append(got)
    assert 0 < sum(verdicts) < len(verdicts)  # both outcomes were tried


def _episode(every_wall: bool, trial: int):
    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve
    from smfbench.studies import episode

    cfg = load_navigation(
        Path("configs/map_random.yaml"), ["noise.measurement.type=bias", "mpc.qp_solver=daqp"]
    )
    made, make = [], episode.make_solver

    def solver(*args, **kwargs):
        sq = make(*args, **kwargs)
        if every_wall:
            sq._take_every_wall()
        made.append(sq)
        return sq

    tcfg, path, _ = episode.trial_scene(cfg, trial)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(episode, "make_solver", solver)
        rec, _, log = episode.run_episode(tcfg, resolve("smf_tube_mpc", tcfg), trial, path)
    return rec, log, made[0]


@pytest.mark.parametrize("trial", [0, 1])
def test_two_wall_rows_a_stage_plan_as_the_four(trial):
    """A tube episode on a random scene, once with the nearer walls only and once with all four
    from the start: the same outcome, records and true trajectory (the farther walls never bind
    there, so each QP has the same optimum; DAQP even reaches it by the same iterations)."""
    two, log2, sq2 = _episode(False, trial)
    four, log4, sq4 = _episode(True, trial)
    assert sq2.st.n_obs == sq4.st.n_obs - 2 and sq2.wall_switches == 0
    timing = [k for k in two if "_ms" in k or "_us" in k]
    assert {k: v for k, v in two.items() if k not in timing} == {
        k: v for k, v in four.items() if k not in timing
    }
    t2, t4 = np.asarray(log2.true), np.asarray(log4.true)
    assert t2.shape == t4.shape and np.max(np.abs(t2 - t4)) <= 1e-9


def test_a_farther_wall_that_would_bind_brings_every_wall_back():
    """In a workspace 2.6 m wide, a vehicle left of the middle driving fast to the right plans
    past the right edge unless that (farther) wall is in the QP: the check finds it, the step
    is solved again with all four walls, and the plan is the four-wall controller's."""
    from smfbench.config import NavigationConfig
    from smfbench.mpc.controllers import resolve
    from smfbench.mpc.problem import MPCWeights
    from smfbench.mpc.sqp import SQPController

    cfg = NavigationConfig()
    w = MPCWeights.from_config(cfg)
    obs = np.zeros((0, 3))
    walls = wall_discs(((-1.0, 1.6), (-1.0, 11.0)), w.r_vehicle)
    b = np.array([0.01, 0.01, 0.005, 0.02])
    x_hat = np.array([0.2, 5.0, 0.0, 1.5])
    G = np.diag([0.02, 0.02, 0.01, 0.02])
    ref = np.column_stack(
        [np.linspace(0.5, 6.0, w.N), np.full(w.N, 5.0), np.zeros(w.N), np.full(w.N, 1.5)]
    )
    ctrl = resolve("smf_tube_mpc", cfg)

    def controller(every_wall: bool) -> SQPController:
        sq = SQPController(w, ctrl, obs, cfg.mpc, b, np.diag(b**2), b, walls)
        if every_wall:
            sq._take_every_wall()
        return sq

    two, four = controller(False), controller(True)
    got, want = (
        two.control(x_hat, G @ G.T, np.zeros(2), ref, G),
        four.control(x_hat, G @ G.T, np.zeros(2), ref, G),
    )
    assert two.wall_switches == 1 and two.st.n_obs == four.st.n_obs == 4
    assert not got.qp_failed and np.array_equal(got.plan_x, want.plan_x)
    assert np.array_equal(got.u, want.u)
    # without the farther wall the plan would have crossed the right edge
    bare = SQPController(w, ctrl, obs, cfg.mpc, b, np.diag(b**2), b, walls[[1, 2, 3]])
    crossing = bare.control(x_hat, G @ G.T, np.zeros(2), ref, G)
    assert crossing.plan_x[:, 0].max() > 1.6 - w.r_vehicle


@pytest.mark.parametrize("preset", ["smf_tube_mpc", "smf_mpc", "ukf_mpc"])
def test_rows_hold_reads_the_rows_that_assemble_writes(preset):
    """For a controller's assembled QP (its margin rule, its set), rows_hold on its obstacles
    says whether a plan keeps every obstacle row of Av, lo without slack (the rows read back)."""
    from smfbench.config import NavigationConfig
    from smfbench.mpc.controllers import resolve
    from smfbench.mpc.problem import MPCWeights, StepProblem
    from smfbench.mpc.sqp import SQPController

    cfg = NavigationConfig()
    w = MPCWeights.from_config(cfg)
    obs = np.asarray(cfg.scene.obstacles, float)
    b = np.array([0.01, 0.01, 0.005, 0.02])
    ctrl = resolve(preset, cfg)
    sq = SQPController(w, ctrl, obs, cfg.mpc, b, np.diag(b**2), b, wall_discs(WS, w.r_vehicle))
    rng = np.random.default_rng(5)
    verdicts = []
    for _ in range(60):
        x0 = np.array([*rng.uniform(0.0, 10.0, 2), rng.uniform(-np.pi, np.pi), 0.8])
        G0 = np.diag(rng.uniform(0.01, 0.2, 4))
        u_red = rng.uniform(-0.3, 0.3, (w.Nc, 2))
        u_nom = np.ascontiguousarray(u_red[sq.st.u_of_stage])
        x_nom, A, B = mk.rollout_linearise(x0, u_nom, np.tan(u_nom[:, 0]), w.dt, w.wheelbase)
        pb = StepProblem(w, ctrl, x0, np.zeros(2), np.zeros((w.N, 4)), sq.obstacles, None)
        pb.P_pos = sq.stage_shapes(G0 @ G0.T, x_nom, A)
        pb.G_pos = sq.stage_generators(G0 if sq.set_based else None, x_nom, A, B)
        _, _, Av, lo, _ = sq._assemble(pb, x_nom, u_red, A, B, x_nom[1:], np.zeros((w.N, 4)))
        ns, k0, r0 = sq.st.ns, sq._av_n, sq.st.row_obs
        n = np.stack([Av[k0 : k0 + ns], Av[k0 + ns : k0 + 2 * ns]], axis=1)  # (N J, 2)
        plan = x_nom + rng.normal(0.0, rng.choice([0.05, 0.5, 2.0]), x_nom.shape)
        p = np.repeat(plan[1:, :2], sq.st.n_obs, axis=0)  # stage-major, as the rows
        want = bool(np.all(n[:, 0] * p[:, 0] + n[:, 1] * p[:, 1] >= lo[r0 : r0 + ns]))
        got = mk.rows_hold(x_nom, plan, sq.obstacles, sq._clear_j, sq._last_margin)
        assert got == want
        verdicts.append(got)
    assert 0 < sum(verdicts) < len(verdicts)
