"""The frozen step's QP built in one compiled call (smfbench/mpc/fused.py) equals the kernels
called one by one with numpy between them, to the bit, where numpy's float64 functions are
libm's (the portable arithmetic): the functions alone, random steps, whole episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smfbench import ARITHMETIC
from smfbench.mpc import fused

from conftest import CONFIGS

pytestmark = pytest.mark.skipif(
    ARITHMETIC != "portable", reason="the fused build is for a portable process only"
)


def _edge_values(rng) -> np.ndarray:
    return np.concatenate(
        [
            np.abs(rng.normal(0.0, 1.0, 20000)),
            np.abs(rng.normal(0.0, 1e-150, 500)),
            rng.normal(0.0, 1.0, 500),
            [0.0, -0.0, 5e-324, 1e308, np.inf, -np.inf, np.nan],
        ]
    )


def test_numpy_power_is_numpys_array_power_for_every_exponent():
    """x ** g of an array: numpy's fast paths (2, 0.5, -1) and pow elsewhere, NaN and signed
    zeros included; and math.pow really differs from them where numpy takes a fast path."""
    from numba import njit

    power = njit(fused.numpy_power.py_func, error_model="numpy")
    pow_only = njit(lambda x, g: math.pow(x, g), error_model="numpy")
    a = _edge_values(np.random.default_rng(3))
    unequal_pow = 0
    with np.errstate(all="ignore"):
        for g in (2.0, 0.5, -1.0, 1.0, 0.0, 3.0, 1.3, -0.5, 4.0):
            want = a**g
            got = np.array([power(v, g) for v in a])
            same = (got == want) | (np.isnan(got) & np.isnan(want))
            assert same.all() and (np.signbit(got) == np.signbit(want))[~np.isnan(got)].all(), g
            alone = np.array([pow_only(v, g) for v in a])
            unequal_pow += int(np.count_nonzero(~((alone == want) | np.isnan(want))))
    assert unequal_pow > 0  # the fast paths are not pow's: numpy_power must take them


def test_the_kernels_libm_functions_equal_numpys_here():
    """The premise: in this process numba's tan, atan2 and pow(x, 3) are numpy's, value for
    value (they are not on an AVX-512 processor's own dispatch)."""
    from numba import njit

    @njit(error_model="numpy")
    def libm(x, y):
        out = np.empty((3, x.shape[0]))
        for i in range(x.shape[0]):
            out[0, i] = math.tan(x[i])
            out[1, i] = math.atan2(y[i], x[i])
            out[2, i] = math.pow(abs(x[i]), 3.0)
        return out

    rng = np.random.default_rng(11)
    x = np.concatenate([rng.normal(0.0, 1.0, 50000), rng.normal(0.0, 100.0, 20000)])
    y = rng.normal(0.0, 1.0, x.size)
    got = libm(x, y)
    assert (got[0] == np.tan(x)).all() and (got[1] == np.arctan2(y, x)).all()
    assert (got[2] == np.abs(x) ** 3).all()


SMF = "controllers=[{name: smf_mpc, preset: smf_mpc, %s}]"  # the preset with some keys changed
ZONO = "controllers=[{name: smf_zono_mpc, preset: smf_zono_mpc, %s}]"


def _controller(name: str, overrides: list[str] | None = None):
    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve, resolve_all
    from smfbench.mpc.problem import MPCWeights
    from smfbench.mpc.sqp import SQPController

    cfg = load_navigation(CONFIGS / "map_random.yaml", ["mpc.qp_solver=daqp", *(overrides or [])])
    from smfbench.studies.runner import trial_setup

    tcfg, _, _ = trial_setup(cfg, 0)
    ctrl = resolve_all(tcfg)[0] if overrides else resolve(name, tcfg)
    assert ctrl.name == name
    w = MPCWeights.from_config(tcfg)
    obs = np.asarray(tcfg.scene.obstacles, float).reshape(-1, 3)
    b = np.array([0.01, 0.01, 0.005, 0.02])
    return SQPController(w, ctrl, obs, tcfg.mpc, b, np.diag(b**2)), w


@pytest.mark.parametrize(
    "name, overrides",
    [
        ("smf_mpc", None),
        ("ukf_mpc", None),
        ("r_mpc", None),
        ("smf_mpc", [SMF % "risk_gamma: 2.0, margin_scale: 1.5"]),  # numpy's square
        ("smf_mpc", [SMF % "risk_gamma: 0.5, risk_eps: 0.2"]),  # numpy's sqrt
        ("smf_zono_mpc", None),  # a zonotope's generators
        ("smf_zono_mpc", [ZONO % "risk_gamma: 2.0, margin_scale: 0.75"]),
        ("smf_tube_mpc", None),  # the tube's generators, speed floor and input rows
    ],
)
def test_the_one_call_build_equals_the_kernels_one_by_one(name, overrides):
    """300 random steps (estimate, shape and a zonotope's generators, plan, last input,
    reference; near and inside the obstacles, at rest and backwards): x_nom, A, the stage
    shapes (and generators) and the QP values to the bit against rollout_linearise,
    stage_shapes, stage_generators, reference_about and _assemble."""
    from smfbench.mpc import kernels as mk
    from smfbench.mpc.problem import StepProblem

    sq, w = _controller(name, overrides)
    zonotope = name in ("smf_zono_mpc", "smf_tube_mpc")
    assert sq.fused
    if overrides:  # the changed keys took effect
        assert sq.ctrl.risk_gamma != 1.0 and sq._risk_args[2] == sq.ctrl.risk_gamma
    rng = np.random.default_rng(17)
    obs = sq.risk_obstacles
    for i in range(300):
        if i % 3 == 0:  # near an obstacle, or inside it
            o = obs[i % len(obs)]
            x0 = np.array([o[0] + rng.normal(0, o[2]), o[1] + rng.normal(0, o[2]), 0.0, 0.0])
        else:
            x0 = np.array([*rng.uniform(-1, 11, 2), 0.0, 0.0])
        x0[2] = rng.uniform(-4, 4)
        x0[3] = rng.choice([0.0, -0.3, rng.uniform(0, 1.6)])
        L = rng.normal(0, 0.2, (4, 4))
        P_est = L @ L.T + np.diag(rng.uniform(1e-6, 0.05, 4))
        u_red = np.column_stack([rng.uniform(-0.6, 0.6, w.Nc), rng.uniform(-1.2, 1.2, w.Nc)])
        u_prev = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)])
        ref = np.column_stack(
            [rng.uniform(-1, 11, (w.N, 2)), rng.uniform(-7, 7, w.N), rng.uniform(0, 1.5, w.N)]
        )
        G_est = None
        if zonotope:  # 4 to 16 generators, some degenerate (zero, parallel, position-free)
            G_est = rng.normal(0, 0.1, (4, rng.integers(4, 17)))
            G_est[:, 0] *= rng.choice([0.0, 1.0])
            G_est[:2, -1] = 0.0
        pb = StepProblem(w, sq.ctrl, x0, u_prev, ref, sq.obstacles, None)
        got = sq._frozen_step_qp(pb, x0, u_red, P_est, G_est)
        got_shapes = (pb.P_pos, pb.G_pos)
        got_tube = (sq.tube_position, sq.tube_reach, sq.v_min)
        sq.v_min = w.v_min  # as the step before left it: stage_generators sets it anew
        u_nom = u_red[sq.st.u_of_stage]
        x_nom, A, B = mk.rollout_linearise(x0, u_nom, np.tan(u_nom[:, 0]), w.dt, w.wheelbase)
        pb = StepProblem(w, sq.ctrl, x0, u_prev, ref, sq.obstacles, None)
        pb.P_pos = sq.stage_shapes(P_est, x_nom, A)
        pb.G_pos = sq.stage_generators(G_est, x_nom, A, B)
        ref_k = mk.reference_about(ref, x_nom)
        want = (x_nom, A, *sq._assemble(pb, x_nom, u_red, A, B, x_nom[1:], ref_k))
        assert got is not None
        want_tube = (sq.tube_position, sq.tube_reach, sq.v_min)
        for g, e in zip((*got, *got_shapes), (*want, pb.P_pos, pb.G_pos), strict=True):
            if e is None:
                assert g is None
                continue
            assert g.shape == e.shape and g.tobytes() == np.ascontiguousarray(e).tobytes(), i
        if sq.tube:  # the tube's position part, reach and speed floor, as the step keeps them
            assert got_tube[0].tobytes() == want_tube[0].tobytes()
            assert got_tube[1].tobytes() == want_tube[1].tobytes()
            assert got_tube[2] == want_tube[2]


def test_a_zonotope_with_non_finite_risk_inputs_takes_the_kernels_one_by_one():
    """Generators with an infinite entry: the one call declines (None) and the step's QP comes
    from the numpy code, as the kernels one by one give it."""
    sq, w = _controller("smf_zono_mpc")
    from smfbench.mpc.problem import StepProblem

    G_est = np.eye(4) * 0.1
    G_est[0, 1] = np.inf
    pb = StepProblem(
        w,
        sq.ctrl,
        np.array([2.0, 2.0, 0.5, 0.5]),
        np.zeros(2),
        np.zeros((w.N, 4)),
        sq.obstacles,
        None,
    )
    assert sq._frozen_step_qp(pb, pb.x0, np.zeros((w.Nc, 2)), np.eye(4) * 0.01, G_est) is None
    step = (pb.x0, np.eye(4) * 0.01, np.zeros(2), np.zeros((w.N, 4)))
    one_by_one = _controller("smf_zono_mpc")[0]
    one_by_one.fused = False
    with np.errstate(all="ignore"):  # the numpy code's NaN of an infinite set
        res = sq.control(*step, generators=G_est)
        want = one_by_one.control(*step, generators=G_est)
    assert res.u.tobytes() == want.u.tobytes() and res.qp_failed == want.qp_failed


def test_only_the_frozen_step_takes_it():
    """The open-loop propagation keeps the kernels one by one; switched off, no controller
    takes it."""
    assert _controller("smf_tube_mpc")[0].fused
    open_loop, _ = _controller("smf_mpc", [SMF % "propagation: open_loop"])
    assert open_loop.ctrl.propagation == "open_loop" and not open_loop.fused
    assert _controller("smf_zono_mpc")[0].fused  # frozen generators: one call too
    import smfbench.mpc.fused as f

    old, f.ENABLED = f.ENABLED, False
    try:
        assert not _controller("smf_mpc")[0].fused
    finally:
        f.ENABLED = old


def test_episodes_with_the_one_call_build_equal_the_kernels_one_by_one(monkeypatch):
    """Seven controllers (the paper's three, the filtered SMF-MPC, the zonotopic one, the tube
    with its walls and re-planning, the SMF-MPC with the walls) on map_random's scenes, two
    noises: every record value and every logged array equal, with the build in one call and
    without it."""
    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve_all
    from smfbench.studies.episode import run_episode, trial_scene

    names = ["smf_mpc", "ukf_mpc", "r_mpc", "smf_mpc_safe", "smf_zono_mpc", "smf_tube_mpc"]
    walled = "{name: smf_walls, preset: smf_mpc, workspace_constraint: true}"  # its wall check

    def episodes() -> list:
        out = []
        for noise in ("bias", "adversarial"):
            ov = [f"noise.measurement.type={noise}", "mpc.qp_solver=daqp"]
            ov.append(f"controllers=[{', '.join([*names, walled])}]")
            cfg = load_navigation(CONFIGS / "map_random.yaml", ov)
            for trial in (0, 1):
                tcfg, path, _ = trial_scene(cfg, trial)
                for ctrl in resolve_all(tcfg):
                    rec, _, log = run_episode(tcfg, ctrl, trial, path)
                    rec = {k: v for k, v in rec.items() if "_ms" not in k and "_us" not in k}
                    arrays = {
                        k: np.asarray(v).tobytes()
                        for k, v in vars(log).items()
                        if "_ms" not in k and isinstance(v, list | np.ndarray)
                    }
                    out.append((repr(rec), arrays))
        return out

    one_call = episodes()
    monkeypatch.setattr(fused, "ENABLED", False)
    assert one_call == episodes()
