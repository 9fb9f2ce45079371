"""SQP-linearised MPC: linearise about the shifted plan, assemble the QP values, solve, repeat."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from smfbench import dispatch
from smfbench.estimators.registry import is_set
from smfbench.mpc import fused, kernels, tube
from smfbench.mpc.backends import make_backend
from smfbench.mpc.controllers import Controller
from smfbench.mpc.margins import normals, propagate_covariance, risk_terms
from smfbench.mpc.problem import MPCWeights, StepProblem
from smfbench.mpc.qp import mpc_structure
from smfbench.mpc.tube import TubeGains
from smfbench.mpc.workspace import nearer_walls

# the compiled versions of margins.propagate_smf_shapes, propagate_zonotope_generators and
# zonotope_risk_terms (bit for bit the numpy code: tests/test_kernels.py)
from smfbench.mpc.zkernels import (
    propagate_smf_shapes,
    propagate_zonotope_generators,
    zonotope_risk_prepare,
    zonotope_risk_terms,
)

# the per-step kernels without numba's type dispatch (dispatch.direct: their arguments are
# always of the one signature)
_ROLLOUT_LINEARISE = dispatch.direct(kernels, "rollout_linearise")
_ASSEMBLE = dispatch.direct(kernels, "assemble")
_REFERENCE_ABOUT = dispatch.direct(kernels, "reference_about")
_PLAN_FROM_SOLUTION = dispatch.direct(kernels, "plan_from_solution")
_PROJECT_INPUT = dispatch.direct(kernels, "project_input")
_ALL_FINITE = dispatch.direct(kernels, "all_finite")
_ROWS_HOLD = dispatch.direct(kernels, "rows_hold")
_TUBE_STAGE_GENERATORS = dispatch.direct(tube, "tube_stage_generators")
_TUBE_INPUT_ROWS = dispatch.direct(tube, "tube_input_rows")
_POSITION_REACH = dispatch.direct(tube, "position_reach")
_FROZEN_STEP_QP = dispatch.direct(fused, "frozen_step_qp")
_FROZEN_ZONOTOPE_STEP_QP = dispatch.direct(fused, "frozen_zonotope_step_qp")
_TUBE_STEP_QP = dispatch.direct(fused, "tube_step_qp")
TUBE_GAINS = TubeGains()  # the tube's ancillary feedback (mpc/tube.py, docs/tube.md)
TUBE_SPEED_EPS = 0.01  # m/s below -r_v the nominal speed may go (margin: tube)
REACH_DIRECTIONS = 16  # over a half turn: the tube's position reach (position_reach)
_REACH_NORMALS = np.stack(
    [
        np.cos(np.pi * np.arange(REACH_DIRECTIONS) / REACH_DIRECTIONS),
        np.sin(np.pi * np.arange(REACH_DIRECTIONS) / REACH_DIRECTIONS),
    ],
    axis=1,
)  # (REACH_DIRECTIONS, 2)
TUBE_INPUT_KEEP = 0.2  # an input box is never tightened below this share of its bound


@dataclass
class ControlResult:
    """The input to apply and how it was obtained."""

    u: np.ndarray  # (2,) projected onto the input and rate bounds
    plan_x: np.ndarray | None  # (N+1, 4) planned states (None on a failure)
    qp_failed: bool
    build_ms: float
    solve_ms: float
    problem: StepProblem | None = None


def linearise(x_nom: np.ndarray, u_nom: np.ndarray, dt: float, L: float):
    """Jacobians A_k (N, 4, 4), B_k (N, 4, 2) and f(x_k, u_k) (N, 4) along a nominal plan."""
    th, v = x_nom[:-1, 2], x_nom[:-1, 3]
    delta = u_nom[:, 0]
    N = len(u_nom)
    c, s = np.cos(th), np.sin(th)
    dv = dt * v
    A = np.zeros((N, 4, 4))
    Af = A.reshape(N, 16)  # a view: the entries (i, j) at 4 i + j
    Af[:, ::5] = 1.0  # the diagonal
    np.multiply(-dv, s, out=Af[:, 2])  # -dt v sin as (-(dt v)) sin: the same rounding
    np.multiply(dt, c, out=Af[:, 3])
    np.multiply(dv, c, out=Af[:, 6])
    np.multiply(dt, s, out=Af[:, 7])
    np.divide(dt * np.tan(delta), L, out=Af[:, 11])
    B = np.zeros((N, 4, 2))
    Bf = B.reshape(N, 8)
    np.divide(dv, L * np.cos(delta) ** 2, out=Bf[:, 4])
    Bf[:, 7] = dt
    return A, B, x_nom[1:]


def project_input(u: np.ndarray, u_prev: np.ndarray, w: MPCWeights) -> np.ndarray:
    """Clip an input onto the steering, rate and acceleration bounds."""
    delta, a, delta_prev = float(u[0]), float(u[1]), float(u_prev[0])  # floats: numpy's values
    # compiled (kernels.project_input, Python's min and max), bit for bit:
    # lo = max(-delta_max, delta_prev - rate), hi = min(delta_max, delta_prev + rate),
    # [min(max(delta, lo), hi), min(max(a, -accel_max), accel_max)]
    return _PROJECT_INPUT(
        delta, a, delta_prev, float(w.delta_max), float(w.delta_rate_max), float(w.accel_max)
    )


def reachable_speed_bounds(v0: float, w: MPCWeights) -> tuple[np.ndarray, np.ndarray]:
    """Speed bounds (N,) per stage, relaxed only as far as the acceleration bound forces.

    An estimate outside [v_min, v_max] (an outlier, a reset) would otherwise make the QP
    infeasible: the bound is reached as fast as the acceleration bound allows instead.
    """
    k = np.arange(1, w.N + 1)
    reach = k * w.dt * w.accel_max
    lo = np.minimum(w.v_min, v0 + reach - 1e-9)
    hi = np.maximum(w.v_max, v0 - reach + 1e-9)
    return lo, hi


class SQPController:
    """One controller's MPC for one episode: OSQP set up at the first step, updated after."""

    def __init__(
        self,
        weights: MPCWeights,
        ctrl: Controller,
        obstacles: np.ndarray,
        mpc_params,
        process_bound: np.ndarray,
        process_cov: np.ndarray,
        measurement_bound: np.ndarray | None = None,
        walls: np.ndarray | None = None,
    ) -> None:
        self.w = weights
        self.ctrl = ctrl
        # margin: tube (mpc/tube.py): the stages it grows over, its reduction, the error box
        self.tube = ctrl.margin == "tube"
        self.tube_stages = int(mpc_params.tube_stages)
        order = ctrl.smf.zonotope_order if ctrl.smf is not None else 4.0
        self.tube_limit = max(int(math.floor(order * 4 + 1e-9)), 4)
        self.b_meas = None if measurement_bound is None else np.asarray(measurement_bound, float)
        self.tube_reach: np.ndarray | None = None  # (N, 2) the feedback's input reach
        self.tube_position: np.ndarray | None = None  # (N, 2, m) the last tube's position part
        self.v_min = weights.v_min  # the nominal speed's floor (tube: below 0 by the set's r_v)
        self.set_based = is_set(ctrl.estimator)  # its shape is a set's (else a covariance)
        # the risk term sees the scene's obstacles; the constraints also the walls, if given
        # (mpc/workspace.py: the workspace edges as discs, appended after the obstacles)
        self.risk_obstacles = np.asarray(obstacles, float).reshape(-1, 3)
        self.obstacles = self.risk_obstacles
        # four walls: the QP gets the nearer of each axis (workspace.nearer_walls), the farther
        # two are checked at its solution, and the first time one would bind the controller
        # takes all four for the rest of the episode (_take_every_wall)
        self._walls: np.ndarray | None = None
        self._far_walls = np.zeros((0, 3))
        self._wall_pick: tuple[int, int] | None = None
        if walls is not None:
            walls = np.asarray(walls, float).reshape(-1, 3)
            if len(walls) == 4:
                self._walls = walls
                self._far_walls = walls[[1, 3]]  # until the first step picks
                walls = walls[[0, 2]]
            self.obstacles = np.vstack([self.risk_obstacles, walls])
        self.wall_switches = 0  # times a farther wall would have bound (0 or 1 an episode)
        self.iterations = mpc_params.sqp_iterations
        self.st = mpc_structure(weights.N, weights.Nc, len(self.obstacles))
        self._solver_args = (
            mpc_params.qp_solver,
            mpc_params.eps_abs,
            mpc_params.eps_rel,
            mpc_params.max_iter,
        )
        self.backend = make_backend(*self._solver_args)
        self.process_bound = np.asarray(process_bound, float)
        self._process_bound_c = np.ascontiguousarray(self.process_bound, float)
        # the tube's error box is clipped to the measurement strips (none given: to 0)
        b_meas = self.b_meas if self.b_meas is not None else np.zeros(4)
        self._b_meas_tube = np.array(np.broadcast_to(b_meas, (4,)), float)  # a writable copy
        self._input_bound = np.array([weights.delta_max, weights.accel_max], float)
        # the tube's constants of its one-call build (fused.tube_step_qp's tube_in)
        self._tube_in = (self._b_meas_tube, self._process_bound_c, TUBE_GAINS, self.tube_stages)
        self._tube_in += (self.tube_limit, TUBE_SPEED_EPS)
        self.process_cov = np.asarray(process_cov, float)
        self.u_plan: np.ndarray | None = None  # (Nc, 2) last successful plan, reduced
        self.qp_failures = 0
        # the last SQP iteration's linearisation point (N+1, 4) and QP solution: read by the
        # failure diagnostics (studies/diagnostics.py), never by the controller itself
        self.last_x_nom: np.ndarray | None = None
        self.last_sol = None
        # the build of a frozen set's step (an ellipsoid's or covariance's, a zonotope's, the
        # tube's) in one compiled call where numpy's float64 functions are libm's
        # (mpc/fused.py; the open-loop propagation keeps the kernels one by one)
        self.fused = fused.ENABLED and ctrl.propagation == "frozen"
        self._Qs = weights.stage_Q()
        self._u_count = np.ones(weights.Nc)
        self._u_count[-1] = weights.N - weights.Nc + 1
        self._rd_count = np.ones(weights.Nc)
        self._rd_count[:-1] += 1.0
        self._templates()

    def _templates(self) -> None:
        """The QP values that never change within an episode, and where the others go."""
        w, st = self.w, self.st
        N, Nc, ns = w.N, w.Nc, st.ns
        Qs = self._Qs
        Pv = [2.0 * Qs[:, 0], np.zeros(N), 2.0 * Qs[:, 1], 2.0 * Qs[:, 2], 2.0 * Qs[:, 3]]
        Pv.append(2.0 * (w.R[0] * self._u_count + w.Rd[0] * self._rd_count))
        Pv.append(2.0 * (w.R[1] * self._u_count + w.Rd[1] * self._rd_count))
        if Nc > 1:
            Pv += [np.full(Nc - 1, -2.0 * w.Rd[0]), np.full(Nc - 1, -2.0 * w.Rd[1])]
        Pv.append(np.full(ns, 2.0 * w.slack_quadratic))
        self._Pv = np.concatenate(Pv)
        self._q = np.concatenate([np.zeros(4 * N + 2 * Nc), np.full(ns, w.slack_linear)])
        self._neg2Qs = -2.0 * Qs
        n_dyn_vals = len(st.dyn_A_entries) * (N - 1)
        self._dyn_i = np.array([i for i, _ in st.dyn_A_entries])
        self._dyn_j = np.array([j for _, j in st.dyn_A_entries])
        self._av_dyn = slice(4 * N, 4 * N + n_dyn_vals)  # -A_k entries, then -B_k entries
        self._av_b = 4 * N + n_dyn_vals
        tail = [np.ones(st.nu), np.ones(Nc)]
        if Nc > 1:
            tail.append(-np.ones(Nc - 1))
        tail.append(np.ones(N))
        self._av_n = self._av_b + 2 * N + sum(len(t) for t in tail)  # normals start here
        if st.n_obs:
            tail += [np.zeros(2 * ns), np.ones(ns)]
        tail.append(np.ones(ns))
        self._Av = np.concatenate([np.ones(4 * N), np.zeros(n_dyn_vals + 2 * N), *tail])
        ubox = np.tile([w.delta_max, w.accel_max], Nc)
        rate = np.full(Nc, w.delta_rate_max)
        m_dyn = st.n_dyn
        self._lo = np.concatenate([np.zeros(m_dyn), -ubox, -rate, np.zeros(N + ns), np.zeros(ns)])
        self._hi = np.concatenate(
            [np.zeros(m_dyn), ubox, rate, np.zeros(N), np.full(2 * ns, math.inf)]
        )
        self._row_v = slice(st.row_speed, st.row_speed + N)
        self._tube_rows = tube.InputRows(
            self._input_bound,
            TUBE_INPUT_KEEP,
            float(w.delta_rate_max),
            float(w.v_max),
            float(w.dt),
            int(st.row_ubox),
            int(st.row_speed),
            int(w.Nc),
            np.ascontiguousarray(st.u_of_stage, np.int64),
        )
        self._reach = np.arange(1, N + 1) * w.dt * w.accel_max
        # the step's scalar arguments, as its kernels take them
        self._dt_wheelbase = (float(w.dt), float(w.wheelbase))
        self._plan_dims = (int(st.u0), int(Nc), int(N))
        self._dyn_flat = 4 * self._dyn_i + self._dyn_j  # the entries in A_k.ravel()
        self._shift_u = np.minimum(np.arange(1, Nc + 1), Nc - 1)  # a plan one stage ahead
        # StepProblem.required_distance without its margins (added last there too)
        self._clear = self.obstacles[None, :, 2] + w.r_vehicle + w.safety_margin
        # the compiled assembly (kernels.assemble): index layout, margin rule, risk parameters
        self._layout = np.array(
            [4 * N, self._av_b, self._av_n, st.row_obs, st.row_rate, st.n_dyn, st.row_speed],
            np.int64,
        )
        self._dyn_flat = self._dyn_flat.astype(np.int64)
        self._clear_j = np.ascontiguousarray(self._clear[0])
        self._far_clear = self._far_walls[:, 2] + w.r_vehicle + w.safety_margin  # as _clear's
        self._obs_c = np.ascontiguousarray(self.obstacles)
        self._risk_obs_c = np.ascontiguousarray(self.risk_obstacles)
        c = self.ctrl
        s = float(c.margin_scale)  # x * 1.0 is x: the default leaves every margin bit for bit
        self._margin_rule = {
            "support": (kernels.MARGIN_SUPPORT, 1.0 * s),
            "sigma": (kernels.MARGIN_SUPPORT, float(c.kappa_sigma) * s),
            "constant": (kernels.MARGIN_CONSTANT, float(c.margin_constant or 0.0) * s),
            "tube": (kernels.MARGIN_ZONOTOPE, 1.0 * s),
        }.get(c.margin, (kernels.MARGIN_NONE, 0.0))
        risk = (c.risk_weight, c.risk_gamma, c.risk_eps) if c.risk else (0.0, 0.0, 0.0)
        self._risk_args = (float(w.r_vehicle), *(float(v) for v in risk))
        self._risk_finish_args = np.array([w.r_vehicle, risk[2]], float)
        self._no_risk = (np.zeros(0), np.zeros((0, 2)), np.zeros(0), np.zeros(0))
        self._Rd = np.ascontiguousarray(w.Rd, float)
        self._no_G = np.zeros((1, 2, 0))  # kernels.assemble's G_pos for ellipsoidal sets
        # the frozen step's QP in one call (mpc/fused.py): its scalars, in its order
        self._fused_scalars = np.array(
            [w.dt, w.wheelbase, self._margin_rule[1], w.v_min, w.v_max, *self._risk_args]
        )
        self._u_of_stage = np.ascontiguousarray(st.u_of_stage, np.int64)
        self._risk_on = bool(c.risk) and len(self.risk_obstacles) > 0
        self._template = kernels.QPTemplate(
            self._Pv,
            self._q,
            self._Av,
            self._lo,
            self._hi,
            self._neg2Qs,
            self._Rd,
            self._dyn_flat,
            self._layout,
            self._reach,
            self._obs_c,
            self._clear_j,
        )

    def _pick_walls(self, x_hat: np.ndarray) -> None:
        """The QP's two wall rows a stage: the nearer wall of each axis to the estimate
        (workspace.nearer_walls); the farther two are kept for the check of the solution."""
        pick = nearer_walls(self._walls, x_hat)
        if pick != self._wall_pick:
            J = len(self.risk_obstacles)
            ix, iy = pick
            self.obstacles[J] = self._walls[ix]
            self.obstacles[J + 1] = self._walls[iy]
            self._far_walls[0] = self._walls[ix ^ 1]
            self._far_walls[1] = self._walls[iy ^ 1]
            self._wall_pick = pick

    def _take_every_wall(self) -> None:
        """All four walls in the QP from now on: its structure, templates and backend anew."""
        assert self._walls is not None
        self.obstacles = np.vstack([self.risk_obstacles, self._walls])
        self._walls = None
        self.st = mpc_structure(self.w.N, self.w.Nc, len(self.obstacles))
        clock = getattr(self.backend, "cpu_clock", None)
        self.backend = make_backend(*self._solver_args)
        if clock is not None:
            self.backend.cpu_clock = clock
        self.wall_switches += 1
        self._templates()

    def _nominal_inputs(self) -> np.ndarray:
        if self.u_plan is None:
            return np.zeros((self.w.Nc, 2))
        return self.u_plan[self._shift_u]

    def stage_shapes(self, P_est: np.ndarray, x_nom: np.ndarray, A: np.ndarray) -> np.ndarray:
        """Position shapes per stage (N, 2, 2): frozen posterior or open-loop propagation."""
        if self.ctrl.propagation == "frozen":  # P_est's position block at every stage
            P = np.asarray(P_est)
            shapes = np.empty((self.w.N, 2, 2), P.dtype)
            shapes[:] = P[:2, :2]
            return shapes
        if self.set_based:
            full = propagate_smf_shapes(P_est, x_nom, A, self.process_bound, self.w.dt)
        else:
            full = propagate_covariance(P_est, A, self.process_cov)
        return full[:, :2, :2].copy()

    def stage_generators(
        self,
        G_est: np.ndarray | None,
        x_nom: np.ndarray,
        A: np.ndarray,
        B: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """Zonotope position generators per stage (N, 2, m) for a zonotopic SMF, else None:
        the frozen set, its open-loop propagation, or the tube (margin: tube, mpc/tube.py; it
        also lowers v_min to -(r_v + TUBE_SPEED_EPS), r_v the set's speed radius)."""
        if G_est is None or not self.set_based:
            return None
        if self.tube:
            # hull_half_widths, tube_generators and v_min = min(v_min, -(r_v + eps)) in one call
            pos, self.tube_reach, self.v_min = _TUBE_STAGE_GENERATORS(
                np.ascontiguousarray(G_est, float),
                self._b_meas_tube,
                np.ascontiguousarray(x_nom, float),
                np.ascontiguousarray(A, float),
                np.ascontiguousarray(B, float),
                self._process_bound_c,
                TUBE_GAINS,
                self.tube_stages,
                self.tube_limit,
                float(self.w.dt),
                float(self.w.v_min),
                TUBE_SPEED_EPS,
            )
            self.tube_position = pos
            return pos
        if self.ctrl.propagation == "frozen":
            frozen = np.empty((self.w.N, 2, G_est.shape[1]))
            frozen[:] = G_est[:2]  # every stage the set's position part
            return frozen
        return propagate_zonotope_generators(G_est, x_nom, A, self.process_bound, self.w.dt)

    def position_reach(self) -> float | None:
        """The widest position reach of the last tube over its stages, or None without a tube:
        what a re-planned reference must make room for (m: the radius of the smallest centred
        disc holding every stage's position zonotope; its support sum_i |n . g_i| at
        REACH_DIRECTIONS directions over a half turn, divided by cos(pi / (2 REACH_DIRECTIONS)):
        the farthest point lies within that angle of a sampled direction or its opposite)."""
        if self.tube_position is None:
            return None
        support = _POSITION_REACH(self.tube_position, _REACH_NORMALS)  # the widest support
        return float(support / math.cos(math.pi / (2 * REACH_DIRECTIONS)))

    def control(
        self,
        x_hat: np.ndarray,
        P_est: np.ndarray,
        u_prev: np.ndarray,
        ref: np.ndarray,
        generators: np.ndarray | None = None,
    ) -> ControlResult:
        """Plan from the estimate x_hat (4,) with shape P_est (4, 4) (and the generators (4, m) of
        a zonotopic SMF, whose set then gives the margins and risk); ref (N, 4) for stages 1..N."""
        w, st = self.w, self.st
        u_red = self._nominal_inputs()
        build_ms = solve_ms = 0.0
        problem = None
        plan_x = None
        found = False
        if self._walls is not None:
            self._pick_walls(x_hat)
        x0 = np.ascontiguousarray(x_hat, float)
        for _ in range(self.iterations):
            t0 = time.perf_counter()
            problem = StepProblem(w, self.ctrl, x_hat, u_prev, ref, self.obstacles, None)
            # the lines below in one compiled call (mpc/fused.py), where it takes the step
            built = (
                self._frozen_step_qp(problem, x0, u_red, P_est, generators) if self.fused else None
            )
            if built is not None:
                x_nom, A, Pv, q, Av, lo, hi = built
                build_ms += 1e3 * (time.perf_counter() - t0)
            else:
                u_nom = u_red[st.u_of_stage]  # problem.expand(u_red)
                # problem.rollout(u_red), then linearise(x_nom, u_nom, w.dt, w.wheelbase);
                # numpy's tan, as rollout() and linearise() take it
                x_nom, A, B = _ROLLOUT_LINEARISE(
                    x0, u_nom, np.tan(u_nom[:, 0]), *self._dt_wheelbase
                )
                f_nom = x_nom[1:]
                problem.P_pos = self.stage_shapes(P_est, x_nom, A)
                problem.G_pos = self.stage_generators(generators, x_nom, A, B)
                # ref, its headings about the plan's: x_nom[1:, 2] + wrap_angle(ref[:, 2] - ...)
                ref_k = _REFERENCE_ABOUT(np.ascontiguousarray(ref, float), x_nom)
                Pv, q, Av, lo, hi = self._assemble(problem, x_nom, u_red, A, B, f_nom, ref_k, u_nom)
                build_ms += 1e3 * (time.perf_counter() - t0)
            sol = self.backend.solve(st, Pv, q, Av, lo, hi)
            solve_ms += sol.solve_ms
            self.last_x_nom, self.last_sol = x_nom, sol
            if not sol.found:
                found = False
                break
            found = True
            # z[u0:s0] by input pair and [x_hat; z[:nx] by stage], copied (plan_from_solution)
            u_red, plan_x = _PLAN_FROM_SOLUTION(
                np.ascontiguousarray(sol.z, float), x0, *self._plan_dims
            )
            if self._walls is not None and not _ROWS_HOLD(
                x_nom, plan_x, self._far_walls, self._far_clear, self._last_margin
            ):  # a farther wall's row would bind: this step again, with all four walls
                self._take_every_wall()
                res = self.control(x_hat, P_est, u_prev, ref, generators)
                res.build_ms += build_ms  # the step's time: both attempts
                res.solve_ms += solve_ms
                return res
        if found:
            self.u_plan = u_red
            u = project_input(u_red[0], u_prev, w)
            return ControlResult(u, plan_x, False, build_ms, solve_ms, problem)
        self.qp_failures += 1
        if self.u_plan is not None:  # previous plan, shifted
            self.u_plan = self.u_plan[self._shift_u]
            u = project_input(self.u_plan[0], u_prev, w)
        else:  # brake to rest from either direction (never past it), steering towards straight
            a = -float(x_hat[3]) / w.dt
            u = project_input(np.array([0.0, a]), u_prev, w)  # a clipped to +-accel_max
        return ControlResult(u, None, True, build_ms, solve_ms, problem)

    def _frozen_step_qp(self, pb: StepProblem, x0, u_red, P_est, G_est) -> tuple | None:
        """fused.frozen_step_qp, or frozen_zonotope_step_qp with a zonotopic set's generators
        G_est (4, m), or tube_step_qp (margin: tube, its tube and speed floor kept as
        stage_generators keeps them): (x_nom, A, Pv, q, Av, lo, hi) as the kernels one by one
        give them, pb's stage shapes (and generators) set; None where a zonotope's risk inputs
        are not all finite (the numpy code's case: the kernels one by one take the step)."""
        mode, value = self._margin_rule
        u_prev = np.ascontiguousarray(pb.u_prev, float)
        ref = np.ascontiguousarray(pb.ref, float)
        P = np.ascontiguousarray(P_est, float)
        common = (self._template, self._fused_scalars)
        risk = (self._risk_on, self._risk_obs_c, self._risk_finish_args)
        if self.tube:
            if G_est is None:
                return None
            G = np.ascontiguousarray(G_est, float)
            args = (x0, u_red, self._u_of_stage, P, G, u_prev, ref, *common, mode, *risk)
            out = _TUBE_STEP_QP(*args, self._tube_in, self._tube_rows)
            x_nom, A, P_pos, G_pos, reach, v_min, Pv, q, Av, lo, hi, finite = out
            self.tube_position, self.tube_reach, self.v_min = G_pos, reach, v_min
            if not finite:
                return None
            pb.P_pos, pb.G_pos = P_pos, G_pos
        elif G_est is None or not self.set_based:
            x_nom, A, pb.P_pos, Pv, q, Av, lo, hi = _FROZEN_STEP_QP(
                x0, u_red, self._u_of_stage, P, u_prev, ref, *common, mode, *risk, self._no_G
            )
            G_pos = self._no_G
        else:
            if self.ctrl.margin == "support":  # StepProblem.margins: the zonotope's support
                mode = kernels.MARGIN_ZONOTOPE
            G = np.ascontiguousarray(G_est, float)
            args = (x0, u_red, self._u_of_stage, P, G, u_prev, ref, *common, mode, *risk)
            x_nom, A, P_pos, G_pos, Pv, q, Av, lo, hi, finite = _FROZEN_ZONOTOPE_STEP_QP(*args)
            if not finite:
                return None
            pb.P_pos, pb.G_pos = P_pos, G_pos
        if self._walls is not None:
            self._last_margin = kernels.MarginInputs(mode, value, pb.P_pos, G_pos)
        return x_nom, A, Pv, q, Av, lo, hi

    def _assemble(self, pb: StepProblem, x_nom, u_red, A, B, f_nom, ref, u_nom=None):
        """QP values in the COO order of the fixed patterns (see MPCStructure); u_nom, if given,
        is u_red[st.u_of_stage] (the inputs by stage).

        The compiled kernels.assemble, for zonotopic sets with zkernels' risk inputs and the
        zonotope support margin (bit for bit _assemble_numpy); a zonotope set that is not
        C-contiguous float64, or non-finite risk inputs, take _assemble_numpy.
        f_nom must be x_nom[1:] (as linearise returns it).
        """
        mode, value = self._margin_rule
        P_pos = np.ascontiguousarray(pb.P_pos, float)
        G_pos = self._no_G
        if pb.G_pos is not None:
            G_pos = pb.G_pos
            if self.ctrl.margin == "support":  # StepProblem.margins: the zonotope's support
                mode = kernels.MARGIN_ZONOTOPE
            if not (G_pos.dtype == np.float64 and G_pos.ndim == 3 and G_pos.flags.c_contiguous):
                G_c = np.ascontiguousarray(G_pos, float).reshape(self.w.N, 2, -1)
                self._last_margin = kernels.MarginInputs(mode, value, P_pos, G_c)
                return self._assemble_numpy(pb, x_nom, u_red, A, B, f_nom, ref)
        risk_ok = True
        if self.ctrl.risk and len(self.risk_obstacles):
            ra = self._risk_args
            points = np.ascontiguousarray(x_nom[1:, :2])
            if pb.G_pos is None:
                risk = kernels.risk_prepare(points, P_pos, self._risk_obs_c, *ra)
            else:
                risk = zonotope_risk_prepare(points, G_pos, self._risk_obs_c, *ra)
                risk_ok = _ALL_FINITE(*risk)
        else:
            risk = self._no_risk
        lin = kernels.Linearisation(
            np.ascontiguousarray(ref, float),
            np.ascontiguousarray(x_nom, float),
            np.ascontiguousarray(u_red[self.st.u_of_stage] if u_nom is None else u_nom, float),
            np.ascontiguousarray(A, float),
            np.ascontiguousarray(B, float),
            np.ascontiguousarray(pb.u_prev, float),
            np.array([float(pb.x0[3]), self.v_min, self.w.v_max]),
        )
        margin = kernels.MarginInputs(mode, value, P_pos, G_pos)
        self._last_margin = margin  # the farther walls' check of the solution (control)
        if not risk_ok:
            return self._assemble_numpy(pb, x_nom, u_red, A, B, f_nom, ref)
        risk_on = bool(self.ctrl.risk) and len(self.risk_obstacles) > 0
        risk_in = kernels.RiskInputs(risk_on, *risk, self._risk_finish_args)
        return self._tighten_inputs(pb, *_ASSEMBLE(self._template, lin, margin, risk_in))

    def _tighten_inputs(self, pb: StepProblem, Pv, q, Av, lo, hi):
        """margin: tube: each input's box shrunk by what the tube's feedback may use at its
        stage (the held last input by the most of its stages), never below TUBE_INPUT_KEEP of
        the bound, then widened where the steering rate limit cannot reach it from the last
        input; the speed rows relaxed by the accelerations that box allows (not the bound's),
        so that the tightening never makes the QP infeasible. Other margins: unchanged."""
        if not self.tube or self.tube_reach is None:
            return Pv, q, Av, lo, hi
        _TUBE_INPUT_ROWS(
            self.tube_reach,
            float(pb.u_prev[0]),
            float(pb.x0[3]),
            float(self.v_min),
            lo,
            hi,
            self._tube_rows,
        )
        return Pv, q, Av, lo, hi

    def _assemble_numpy(self, pb: StepProblem, x_nom, u_red, A, B, f_nom, ref, u_nom=None):
        """_assemble in numpy (the tests' reference; zonotopic sets it cannot take).

        The episode's constant values come from the templates of _templates(); only the values
        that change with the linearisation point are filled in.
        """
        w, st = self.w, self.st
        N, J, ns = w.N, st.n_obs, st.ns
        # ---- cost: 1/2 z'Pz + q'z
        Pv = self._Pv.copy()
        q = self._q.copy()
        qx = self._neg2Qs * ref  # (N, 4)
        p_nom = x_nom[1:, :2]
        if self.ctrl.risk and len(self.risk_obstacles):
            _, g, H = (risk_terms if pb.G_pos is None else zonotope_risk_terms)(
                p_nom,
                pb.P_pos if pb.G_pos is None else pb.G_pos,
                self.risk_obstacles,
                w.r_vehicle,
                self.ctrl.risk_weight,
                self.ctrl.risk_gamma,
                self.ctrl.risk_eps,
            )
            Pv[:N] += H[:, 0, 0]
            Pv[N : 2 * N] += H[:, 0, 1]
            Pv[2 * N : 3 * N] += H[:, 1, 1]
            qx[:, :2] += g - np.einsum("kij,kj->ki", H, p_nom)
        q[: 4 * N] = qx.ravel()
        q[4 * N : 4 * N + 2] = -2.0 * w.Rd * pb.u_prev
        # ---- constraints
        Av = self._Av.copy()
        Av[self._av_dyn] = (-A.reshape(N, 16)[1:, self._dyn_flat]).T.ravel()
        b0 = self._av_b
        Av[b0 : b0 + N] = -B[:, 2, 0]
        Av[b0 + N : b0 + 2 * N] = -B[:, 3, 1]
        lo, hi = self._lo.copy(), self._hi.copy()
        if J:
            n = normals(p_nom, self.obstacles)
            k0 = self._av_n
            Av[k0 : k0 + ns] = n[:, :, 0].ravel()
            Av[k0 + ns : k0 + 2 * ns] = n[:, :, 1].ravel()
            o = self.obstacles
            n_o = n[:, :, 0] * o[:, 0] + n[:, :, 1] * o[:, 1]
            lo[st.row_obs : st.row_obs + ns] = (n_o + (self._clear + pb.margins(n))).ravel()
        # dynamics right-hand side: f(x_k, u_k) - A_k x_k - B_k u_k (x_0 known: A_0 x_0 cancels)
        if u_nom is None:
            u_nom = u_red[st.u_of_stage]  # pb.expand(u_red)
        rhs = f_nom.copy()
        rhs[:, 2] -= B[:, 2, 0] * u_nom[:, 0]
        rhs[:, 3] -= B[:, 3, 1] * u_nom[:, 1]
        rhs[1:] -= np.einsum("kij,kj->ki", A[1:], x_nom[1:-1])
        m_dyn = st.n_dyn
        lo[:m_dyn] = hi[:m_dyn] = rhs.ravel()
        lo[st.row_rate] += pb.u_prev[0]
        hi[st.row_rate] += pb.u_prev[0]
        v0 = pb.x0[3]
        lo[self._row_v] = np.minimum(self.v_min, v0 + self._reach - 1e-9)
        hi[self._row_v] = np.maximum(w.v_max, v0 - self._reach + 1e-9)
        return self._tighten_inputs(pb, Pv, q, Av, lo, hi)
