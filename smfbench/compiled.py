"""Compile (or load from numba's cache) the numba kernels a study runs, once per process.

The kernels (KERNEL_SOURCES) compile on first call and cache to __pycache__. They come in groups
(GROUPS: the estimators', the navigation MPC's, the condensed QP's, the safety filter's); a
study warms the groups it runs (navigation_kernels) before its first timed step. Each kernel
compiles to one signature, so processes compiling at once only ever write the same cache files
(atomically); warming every group first (the Makefile's install step, the test session before
its xdist workers start) just avoids paying the compile time in every process.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from smfbench.config import NavigationConfig
    from smfbench.mpc.controllers import Controller

_LOADED: set[str] = set()
_PACKAGE = Path(__file__).resolve().parent
KERNEL_SOURCES = (
    "array_boxing.py",
    "estimators/kernels.py",
    "estimators/zkernels.py",
    "mpc/condensed.py",
    "mpc/fused.py",
    "mpc/kernels.py",
    "mpc/zkernels.py",
    "mpc/skernels.py",
    "mpc/tube.py",
    "sets/kernels.py",
    "sim/kernels.py",
)
_STAMP = _PACKAGE / "__pycache__" / "numba_kernels.sha256"


def refresh_cache() -> bool:
    """Drop numba's cached kernels if any kernel source changed since they were compiled.

    numba invalidates a cached function when its own file changes, not when a kernel it calls
    from another file does (mpc/zkernels.py inlines estimators/kernels.py): a stale entry would
    silently run the old code. Called where one process runs before any worker (the install
    step, the test session); returns whether the cache was dropped.
    """
    digest = hashlib.sha256()
    for rel in KERNEL_SOURCES:
        digest.update(rel.encode() + b"\0" + (_PACKAGE / rel).read_bytes())
    now = digest.hexdigest()
    if _STAMP.is_file() and _STAMP.read_text().strip() == now:
        return False
    for cached in [*_PACKAGE.rglob("*.nbi"), *_PACKAGE.rglob("*.nbc")]:
        cached.unlink(missing_ok=True)
    _STAMP.parent.mkdir(exist_ok=True)
    tmp = _STAMP.with_suffix(".tmp")
    tmp.write_text(now + "\n")
    tmp.replace(_STAMP)
    return True


# the kernel groups a study may need (each warmed through the code that calls its kernels)
ESTIMATORS = "estimators"  # the SMF (ellipsoid, zonotope) and UKF steps: every study
NAVIGATION = "navigation"  # the reference path, the MPC's rollout, QP assembly, margins, risk
DAQP = "daqp"  # the condensed QP (mpc/condensed.py): mpc.qp_solver daqp
SAFETY = "safety"  # the safety filter's certificate and candidate searches (mpc/skernels.py)
TUBE = "tube"  # the tube's propagation and input box (mpc/tube.py): margin tube
GROUPS = (ESTIMATORS, NAVIGATION, DAQP, SAFETY, TUBE)


def navigation_kernels(cfg: NavigationConfig, ctrls: Iterable[Controller]) -> frozenset[str]:
    """The kernel groups a navigation study with these controllers runs."""
    groups = {ESTIMATORS, NAVIGATION}
    if cfg.mpc.qp_solver == "daqp":
        groups.add(DAQP)
    if any(c.safety != "none" for c in ctrls):
        groups.add(SAFETY)
    if any(c.margin == "tube" for c in ctrls):
        groups.add(TUBE)
    return frozenset(groups)


def ensure_loaded(groups: Iterable[str] = GROUPS) -> None:
    """warm_up once per process the groups not yet warm: a study calls it before its first
    timed step, so that no trial's timing includes compiling or loading the cache."""
    wanted = set(groups)
    todo = [g for g in GROUPS if g in wanted and g not in _LOADED]
    if todo:
        warm_up(todo)
        _LOADED.update(todo)


def warm_up(groups: Iterable[str] = GROUPS) -> float:
    """Run every kernel of the groups (all by default) once through the code that calls it;
    return the seconds it took."""
    groups = set(groups)
    unknown = groups - set(GROUPS)
    if unknown:
        raise ValueError(f"unknown kernel groups {sorted(unknown)} (known: {GROUPS})")
    t0 = time.perf_counter()
    if ESTIMATORS in groups:
        _warm_estimators()
    if NAVIGATION in groups:
        _warm_navigation()
    if DAQP in groups:
        _warm_condensed()
    if SAFETY in groups:
        _warm_safety()
    if TUBE in groups:
        _warm_tube()
    return time.perf_counter() - t0


_X0 = np.array([0.0, 0.0, 0.7, 0.5])
_U = np.array([0.1, 0.2])
_B_W = np.array([0.01, 0.01, 0.005, 0.02])
_B_E = np.array([0.1, 0.1, 0.05, 0.1])
_P = np.diag([0.02, 0.02, 0.004, 0.01])
_B_EPS = np.array([0.1, 0.1, 0.025, 0.2, 0.2])  # the motion model's default eps box
_WS = ((-1.0, 3.0), (-1.0, 1.0))  # a workspace for the planner's warm-up
_G0 = np.array(
    [
        [0.1, 0.0, 0.02, 0.01],
        [0.0, 0.1, 0.01, 0.0],
        [0.0, 0.0, 0.05, 0.0],
        [0.0, 0.0, 0.0, 0.1],
    ]
)


def _warm_estimators() -> None:
    """The SMF's (both Minkowski rules, additive and motion noise), the UKF's and the zonotopic
    SMF's steps and containment tests."""
    from smfbench.estimators import kernels as ek
    from smfbench.estimators.smf import SetMembershipFilter
    from smfbench.estimators.ukf import MotionUKF, UnscentedKalmanFilter, bicycle_fx
    from smfbench.estimators.zsmf import ZonotopeSMF

    x0, u, b_w, b_e = _X0, _U, _B_W, _B_E
    for minkowski in ("volume", "trace"):
        f = SetMembershipFilter(x0, b_w, b_e, 0.1, 0.5, minkowski=minkowski)
        f.predict(u)
        f.update(x0 + 0.01)
        f.contains(x0)  # the containment test of the truth (estimators/kernels.py)
        f.interval_hull()
        # the motion model's time update (noise.process.model: motion)
        m = SetMembershipFilter(x0, _B_EPS, b_e, 0.1, 0.5, minkowski=minkowski, motion_model=True)
        m.predict(u)
    g = UnscentedKalmanFilter(
        x0, np.diag(b_w**2), np.diag(b_e**2), bicycle_fx(0.1, 0.5), gate_prob=0.99
    )
    g.predict(u)
    g.update(x0 + 0.01)
    ek.cholesky_jitter(np.diag(b_w))
    MotionUKF(x0, np.diag(_B_EPS**2), np.diag(b_e**2), 0.1, 0.5).predict(u)  # motion noise
    z = ZonotopeSMF(x0, b_w, b_e, 0.1, 0.5)  # estimators/zkernels.py
    z.predict(u)
    z.update(x0 + 0.01)
    z.contains(x0)
    z.interval_hull()
    z.shape  # noqa: B018 (its outer ellipsoid, computed when read)
    ZonotopeSMF(x0, _B_EPS, b_e, 0.1, 0.5, motion_model=True).predict(u)  # motion noise


def _mpc_step():
    """One assembled MPC step of every default controller: (structure, QP values, the last
    controller's nominal states (N + 1, 4), Jacobians A, position shapes, weights, obstacles)."""
    from smfbench.config import NavigationConfig
    from smfbench.mpc import kernels as mk
    from smfbench.mpc.controllers import resolve_all
    from smfbench.mpc.problem import MPCWeights, StepProblem
    from smfbench.mpc.sqp import SQPController

    cfg = NavigationConfig()
    w = MPCWeights.from_config(cfg)
    obs = np.asarray(cfg.scene.obstacles, float)
    x0, b_w = _X0, _B_W
    for ctrl in resolve_all(cfg):
        sq = SQPController(w, ctrl, obs, cfg.mpc, b_w, np.diag(b_w**2))
        u_red = np.zeros((w.Nc, 2))
        pb = StepProblem(w, ctrl, x0, np.zeros(2), np.zeros((w.N, 4)), obs, None)
        u_nom = u_red[sq.st.u_of_stage]
        x_nom, A, B = mk.rollout_linearise(x0, u_nom, np.tan(u_nom[:, 0]), w.dt, w.wheelbase)
        pb.P_pos = sq.stage_shapes(_P, x_nom, A)
        qp = sq._assemble(pb, x_nom, u_red, A, B, x_nom[1:], np.zeros((w.N, 4)))
        if sq.fused:  # the same step's QP in one call (mpc/fused.py: a portable process)
            sq._frozen_step_qp(pb, x0, u_red, _P, None)
            if sq.set_based:  # a zonotopic set's: its generators
                sq._frozen_step_qp(pb, x0, u_red, _P, _G0)
    return sq.st, qp, x_nom, A, pb.P_pos, w, obs


def _warm_navigation() -> None:
    """The reference path (its A* too), the MPC step (rollout, linearisation, QP assembly), the
    risk terms, the open-loop and zonotopic margins and the walls' check."""
    from smfbench.mpc import kernels as mk
    from smfbench.mpc import zkernels as zk
    from smfbench.sim import kernels as sim_kernels
    from smfbench.sim.planner import ReferencePath, shortest_path

    path = ReferencePath(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]))
    path.horizon(0.1, 20, 0.1, 0.8, 0.5, 0.2)  # sim/kernels.py
    path.project(_X0[:2], 0.1)
    path.track(_X0[:2], 0.1, 20, 0.1, 0.8, 0.5, 0.2)  # the episode's projection and horizon
    # the planner's A* (sim/kernels.py astar), around one obstacle on the straight line
    shortest_path(np.zeros(2), np.array([2.0, 0.0]), np.array([[1.0, 0.0, 0.3]]), 0.1, _WS, 0.1)
    _, _, x_nom, A, P_pos, w, obs = _mpc_step()
    # the episode's outcome of a position (studies/episode.py _decider)
    sim_kernels.position_outcome(_X0[:2].copy(), obs, 0.3, np.zeros(4), np.zeros(2), 0.3)
    sim_kernels.plant_step(_X0, _U, float(np.tan(_U[0])), _B_W, 0.1, 0.5)  # the true state's step
    mk.risk_terms(x_nom[1:, :2].copy(), P_pos, obs, 0.3, 1.0, 1.0, 0.05)
    mk.reference_about(np.zeros((w.N, 4)), x_nom)  # the control step's reference headings
    from smfbench.mpc.sqp import project_input

    project_input(_U, _U, w)
    mk.plan_from_solution(np.zeros(4 * w.N + 2 * w.Nc), _X0, 4 * w.N, w.Nc, w.N)
    # the open-loop and zonotopic margins (mpc/zkernels.py)
    zk.propagate_smf_shapes(_P, x_nom, A, _B_W, w.dt)
    G_pos = zk.propagate_zonotope_generators(_G0, x_nom, A, _B_W, w.dt)
    zk.zonotope_risk_terms(x_nom[1:, :2].copy(), G_pos, obs, 0.3, 1.0, 1.0, 0.05)
    # the zonotopic MPC step's finite check of its risk inputs (SQPController._assemble)
    mk.all_finite(*zk.zonotope_risk_prepare(x_nom[1:, :2].copy(), G_pos, obs, 0.3, 1.0, 1.0, 0.05))
    # the farther walls' check of a solution (mpc.workspace_constraint, SQPController.control)
    margin = mk.MarginInputs(mk.MARGIN_ZONOTOPE, 1.0, np.ascontiguousarray(P_pos), G_pos)
    mk.rows_hold(x_nom, x_nom, obs, obs[:, 2].copy(), margin)


def _warm_safety() -> None:
    """The safety filter's kernels through SafetyFilter.filter: a certified step, then an
    override step with nothing certified (the override's search, then the hold's two), from
    each kind of estimate's sets. (propagate_sets and propagate_slack, called alone only by the
    tests, compile there.)"""
    from smfbench.config import NavigationConfig
    from smfbench.mpc.safety import SafetyFilter
    from smfbench.sets import Box, Ellipsoid, Zonotope

    cfg = NavigationConfig()
    ox, oy, r = cfg.scene.obstacles[0]
    threat = np.array([ox - r - 0.35, oy, 0.0, 1.5])  # too fast to stop before the obstacle
    kinds = (
        lambda x: Ellipsoid(x.copy(), _P.copy()),
        lambda x: Zonotope(x.copy(), _G0.copy()),
        lambda x: Box.k_sigma(x.copy(), _P, 2.0),
    )
    for make in kinds:
        sf = SafetyFilter(cfg.safety, cfg.model, cfg.scene, _B_W)
        for x in (_X0, threat):
            sf.filter(make(x), _U, np.zeros(2))


def _warm_tube() -> None:
    """The tube's kernels (mpc/tube.py) through the tube preset's stage generators, input
    rows and position reach (the re-planner's margin), and its one-call build."""
    from smfbench.config import NavigationConfig
    from smfbench.config.presets import TUBE
    from smfbench.config.schema import ControllerSpec
    from smfbench.mpc import kernels as mk
    from smfbench.mpc.controllers import resolve
    from smfbench.mpc.problem import MPCWeights, StepProblem
    from smfbench.mpc.sqp import SQPController

    cfg = NavigationConfig()
    w = MPCWeights.from_config(cfg)
    obs = np.asarray(cfg.scene.obstacles, float)
    tube = resolve(ControllerSpec(name="tube", **TUBE), cfg)  # the tube presets' fields
    sq = SQPController(w, tube, obs, cfg.mpc, _B_W, np.diag(_B_W**2), _B_E)
    u_nom = np.zeros((w.N, 2))
    x_nom, A, B = mk.rollout_linearise(_X0, u_nom, np.tan(u_nom[:, 0]), w.dt, w.wheelbase)
    sq.stage_generators(_G0, x_nom, A, B)
    pb = StepProblem(w, sq.ctrl, _X0, np.zeros(2), np.zeros((w.N, 4)), obs, None)
    sq._tighten_inputs(pb, None, None, None, np.zeros(sq.st.m), np.zeros(sq.st.m))
    sq.position_reach()
    if sq.fused:  # the tube's step in one call (mpc/fused.py: a portable process)
        sq._frozen_step_qp(pb, _X0, np.zeros((w.Nc, 2)), _P, _G0)


def _warm_condensed() -> None:
    """The condensed QP's kernels (mpc/condensed.py), through the DAQP backend when daqp is
    installed, else directly."""
    from smfbench.mpc import condensed as ck
    from smfbench.mpc.dense import DAQPBackend

    st, qp, *_ = _mpc_step()
    be = DAQPBackend()
    try:
        be.solve(st, *qp)
    except ImportError:
        be.condensed(st, *qp)
        ck.expand_solution(be._layout_ix, be._ws, be._slack, np.zeros(st.nu))
    ck.same_weights(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1))


if __name__ == "__main__":
    dropped = refresh_cache()
    print(f"numba kernels ready in {warm_up():.1f} s" + (" (cache rebuilt)" if dropped else ""))
