"""Predictive safety filter (DESIGN.md 10, docs/safety.md): a controller's input is applied only
when the backup manoeuvre from the state it leads to is certified safe for every state in the
estimate's set; otherwise a certified candidate input replaces it (steering or reversing away,
the widest slack while moving, the hold near rest), else the next input of the last certified
backup.

The backup (skernels.backup_inputs): full braking to nominal rest (near a threat: to the hold's
backing-away speed) with the steering returned towards 0 at the rate limit, then `rest_steps`
steps there. The certificate
(skernels.propagate_certify): the set through the candidate input and the backup with the
zonotopic SMF's rigorous time update, every position set clear of every obstacle and inside the
workspace. The set: the zonotope of the zonotopic SMF; for the ellipsoidal SMF the outer
parallelotope of its ellipsoid along its principal axes (both rigorous); for a UKF-based
controller a k-sigma box (R-MPC: its constant margin on position) -- a heuristic.

Under `noise.process.model: motion` (sim/motion.py, docs/safety.md) the plant's rest is
invariant: the backup brakes at -a_max until the propagated set is at rest (v = 0 on all of it),
which the certificate then covers for ever; the sets propagate the motion noise rigorously
(skernels._time_update_motion), and once the last backup is used up its rest is held (brake).
Before the first certificate from the set, a known start at rest and clear is the certificate.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from smfbench.config import ModelParams, SafetyParams, Scene
from smfbench.dispatch import direct
from smfbench.mpc import skernels as sk
from smfbench.sets import Box, UncertaintySet
from smfbench.sets import zonotope as zono
from smfbench.sim import motion
from smfbench.sim.model import THETA, jacobian_x, remainder_bound_box, step, wrap_angle

HOLD_PROBE_M = 0.1  # robust_target: how far the set is moved along its heading to compare gaps
# under the motion model every backup brakes at -a_max until its set is proven at rest (the
# target speed of skernels.backup_inputs at -inf: never reached, always full braking)
BRAKE_HOLD = -math.inf
# the per-step kernels without numba's type dispatch (dispatch.direct; every argument given, the
# defaults too: one signature each)
_CERTIFY_INPUTS = direct(sk, "certify_inputs")
_PROPAGATE_CERTIFY = direct(sk, "propagate_certify")
_FIRST_CERTIFIED = direct(sk, "first_certified")
_WIDEST_CERTIFIED = direct(sk, "widest_certified")
_ROBUST_TARGET = direct(sk, "robust_target")


def estimate_sets(
    found: UncertaintySet, margin: str, margin_constant: float | None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The sets (centre (4,), generators (4, m)) the certificate may start from, in turn: the
    estimate's outer zonotopes (sets.UncertaintySet), rigorous for a guaranteed set. A
    heuristic box with a constant margin (R-MPC) takes that margin on each position axis."""
    heuristic_box = isinstance(found, Box) and not found.guaranteed
    if margin == "constant" and margin_constant is not None and heuristic_box:
        found = found.with_position_half(margin_constant)
    return found.outer_zonotopes()


@dataclass
class SafetyStats:
    """What the filter did in one episode."""

    overrides: int = 0  # steps at which the controller's input was replaced
    max_run: int = 0  # the longest run of consecutive overrides
    uncertified: int = 0  # overrides with no certified backup left (the backup ran out)
    lapse_step: int | None = None  # the first control step with no certificate covering it
    run: int = 0
    ms: list = field(default_factory=list)  # the filter's time per control step, ms
    override: list = field(default_factory=list)  # per control step: whether it overrode


class SafetyFilter:
    """The predictive safety filter of one episode (its state: the last certified backup)."""

    def __init__(
        self,
        params: SafetyParams,
        model: ModelParams,
        scene: Scene,
        process_bound: np.ndarray,
        margin: str = "support",
        margin_constant: float | None = None,
        motion_model: bool = False,
        start: np.ndarray | None = None,
    ) -> None:
        self.p = params
        # process_bound: the additive box (4,), or under the motion model the eps box (5,):
        # the kernels propagate the motion model's noise for a bound of that length
        self.motion_model = motion_model
        if len(process_bound) != (sk.MOTION_EPS if motion_model else 4):
            raise ValueError("process_bound: 4 additive bounds, or 5 eps bounds under motion")
        self.rest_proven = False  # motion: a certificate ended at rest, which holds for ever
        self.m = model
        self.margin, self.margin_constant = margin, margin_constant
        self.obstacles = np.ascontiguousarray(np.asarray(scene.obstacles, float).reshape(-1, 3))
        self._obstacle_list = [tuple(o) for o in self.obstacles.tolist()]
        self.r_vehicle = float(scene.vehicle_radius)
        (x0, x1), (y0, y1) = scene.workspace
        self.workspace = np.array([x0, x1, y0, y1], float)
        self._workspace_list = [float(v) for v in self.workspace]
        self.b_w = np.ascontiguousarray(np.asarray(process_bound, float))
        self.limit = max(int(math.floor(params.order * 4 + 1e-9)), 4)
        # the certificate kernels' arguments (skernels), grouped once per episode
        self.dynamics = sk.SetDynamics(
            self.b_w, float(model.dt), float(model.wheelbase), self.limit
        )
        self.braking = sk.Backup(
            float(model.dt),
            float(model.accel_max),
            float(model.delta_rate_max),
            int(params.rest_steps),
            int(params.max_backup_steps),
        )
        self.backup = np.zeros((0, 2))  # the remaining inputs of the last certified backup
        self.stats = SafetyStats()
        # motion: a start at rest, clear of every obstacle and inside the workspace, is the first
        # certificate (the brake holds it for ever), until one from the estimate's set is found
        if motion_model and start is not None:
            self.rest_proven = self.start_at_rest_is_safe(np.asarray(start, float))

    @property
    def geometry(self) -> sk.Geometry:
        """What the certificate's sets must keep clear of (skernels.Geometry)."""
        return sk.Geometry(self.obstacles, self.r_vehicle, float(self.p.margin_m), self.workspace)

    def start_at_rest_is_safe(self, x0: np.ndarray) -> bool:
        """Whether the known start x0 (4,) is at rest (v = 0) with the vehicle disc clear of every
        obstacle by more than margin_m and inside the workspace: under the motion model braking
        keeps it there exactly (sim/motion.py), so no state the vehicle can be in ever collides."""
        if float(x0[3]) != 0.0:
            return False
        px, py = float(x0[0]), float(x0[1])
        x_lo, x_hi, y_lo, y_hi = self._workspace_list
        if not (x_lo <= px <= x_hi and y_lo <= py <= y_hi):
            return False
        need = self.r_vehicle + self.p.margin_m
        return all(math.hypot(px - ox, py - oy) - r > need for ox, oy, r in self._obstacle_list)

    def backup_after(self, c: np.ndarray, u: np.ndarray, v_target: float = 0.0) -> np.ndarray:
        """The backup's inputs (M, 2) after applying u (2,) from the nominal state c (4,), to
        the nominal speed v_target (0: rest)."""
        return self._inputs(c, u, v_target)[1:]

    def _inputs(self, c: np.ndarray, u: np.ndarray, v_target: float) -> np.ndarray:
        """u (2,), then its backup to v_target from the nominal state c (4,): (1 + M, 2)
        (skernels.certify_inputs: the backup from the nominal speed c_3 + dt u_1)."""
        return _CERTIFY_INPUTS(
            np.ascontiguousarray(u, float), float(c[3]), self.braking, float(v_target)
        )

    def certify(
        self, c: np.ndarray, G: np.ndarray, u: np.ndarray, v_end: float = 0.0
    ) -> tuple[bool, np.ndarray]:
        """Whether u (2,) then its backup (to the nominal speed v_end) is safe from Z(c, G); and
        that backup (M, 2)."""
        inputs = self._inputs(c, u, v_end)  # the backup: a view of its rows after u
        verdict = _PROPAGATE_CERTIFY(c, G, inputs, self.dynamics, self.geometry)
        return verdict == sk.CERTIFIED, inputs[1:]

    def certify_any(
        self, sets: list[tuple[np.ndarray, np.ndarray]], u: np.ndarray, v_end: float = 0.0
    ) -> tuple[bool, np.ndarray]:
        """certify from the first of several outer sets of the estimate that passes."""
        backup = None
        for c, G in sets:
            ok, backup = self.certify(c, G, u, v_end)
            if ok:
                return True, backup
        return False, backup

    def candidates(self, c: np.ndarray, u_prev: np.ndarray) -> list[np.ndarray]:
        """The override's candidate inputs (2,) from the centre c, the braking one first.

        First the brake: steering towards 0 from u_prev at the rate limit, a = clip(-v_hat/dt).
        With `choice: widest` also: steering towards 0, held -rate or +rate (within |delta| <=
        delta_max) x accelerations -a_max, -a_max/2, 0, a_max/2, a_max whose nominal next speed
        lies in [-reverse_speed, v_max]: reversing away and steering away are among them.
        """
        m = self.m
        d0 = float(u_prev[0])
        towards = d0 - (d0 if abs(d0) <= m.delta_rate_max else math.copysign(m.delta_rate_max, d0))
        v = float(c[3])
        brake = min(max(-v / m.dt, -m.accel_max), m.accel_max)
        out = [np.array([towards, brake])]
        if self.p.choice == "brake":
            return out
        steer = [towards]
        for d in (d0 - m.delta_rate_max, d0 + m.delta_rate_max):
            d = min(max(d, -m.delta_max), m.delta_max)
            if all(d != s for s in steer):
                steer.append(d)
        for d in steer:
            for f in (-1.0, -0.5, 0.0, 0.5, 1.0):
                a = f * m.accel_max
                v1 = v + m.dt * a
                if -self.p.reverse_speed <= v1 <= m.v_max and not (d == towards and a == brake):
                    out.append(np.array([d, a]))
        return out

    def robust_target(self, c: np.ndarray, G: np.ndarray) -> float:
        """The hold's nominal speed. With an obstacle or workspace edge near the set (the gap
        of its interval hull below r_vehicle + hold_range_m): -r_v if moving the hull back along
        the heading by HOLD_PROBE_M widens its smallest gap more than moving it forward, else
        +r_v (r_v the set's speed radius, at most reverse_speed): no state of the set moves the
        other way. With none near: 0 (nominal rest). Gaps from the set, not its centre: a biased
        centre (the adversarial error) would name another threat. Compiled
        (skernels.robust_target; tests/reference_impl.py robust_target is the Python oracle)."""
        return _ROBUST_TARGET(
            np.ascontiguousarray(c, float),
            np.ascontiguousarray(G, float),
            self.obstacles,
            self.workspace,
            self.r_vehicle + self.p.hold_range_m,
            HOLD_PROBE_M,
            float(self.p.hold_retreat),
            float(self.p.reverse_speed),
        )

    def _search(self, kernel, sets: list[tuple[np.ndarray, np.ndarray]], cands: np.ndarray, *extra):
        """Run a compiled candidate search (skernels.first_certified / widest_certified) over
        the candidates (K, 2) and the outer sets (they share the centre and the shape)."""
        c = sets[0][0]
        Gs = np.ascontiguousarray(np.stack([G for _, G in sets]))
        cands = np.ascontiguousarray(cands, dtype=float)
        return kernel(c, Gs, cands, self.dynamics, self.geometry, self.braking, *extra)

    def targets(self, sets: list[tuple[np.ndarray, np.ndarray]]) -> tuple[float, float]:
        """Once per step: (the hold's speed, robust_target; the speed every backup ends at: the
        hold's near a threat with `hold_backup: target`, else 0, rest). `choice: brake`: (0, 0).
        Under the motion model (0, BRAKE_HOLD): rest is safe for ever, no backing away needed."""
        if self.motion_model:
            return 0.0, BRAKE_HOLD
        if self.p.choice != "widest":
            return 0.0, 0.0
        target = self.robust_target(*sets[0])
        return target, (target if self.p.hold_backup == "target" else 0.0)

    def hold(
        self,
        sets: list[tuple[np.ndarray, np.ndarray]],
        cands: np.ndarray,
        target: float,
        v_end: float,
    ) -> tuple[bool, np.ndarray, np.ndarray | None]:
        """The override near rest: (certified, input, backup). The candidates in order of
        preference (steering towards 0 first, then the nominal next speed nearest the hold's
        target, robust_target); the first certified from any outer set, its backup ending at
        v_end; with none, uncertified, the candidate whose tube is least violated (the largest
        slack after R_1, `uncertified: widest`) or the most preferred (`preferred`)."""
        c0 = sets[0][0]
        dt = self.m.dt
        cands = np.asarray(cands, dtype=float)

        def preference(i: int) -> tuple:
            steer_moved = i > 0 and cands[i][0] != cands[0][0]
            return (steer_moved, abs(c0[3] + dt * cands[i][1] - target), i)

        ordered = cands[sorted(range(len(cands)), key=preference)]
        i, _ = self._search(_FIRST_CERTIFIED, sets, ordered, v_end)
        if i < 0:
            if self.p.uncertified == "widest":
                j, _ = self._search(_WIDEST_CERTIFIED, sets, cands, v_end, False)
                return False, cands[max(j, 0)], None
            return False, ordered[0], None
        return True, ordered[i], self.backup_after(c0, ordered[i], v_end)

    def override(
        self,
        sets: list[tuple[np.ndarray, np.ndarray]],
        cands: np.ndarray,
        target: float,
        v_end: float,
    ) -> tuple[bool, np.ndarray, np.ndarray | None]:
        """The input replacing an uncertified one: (certified, input, backup); cands are the
        candidates (self.candidates, as a (K, 2) array), target is the hold's speed
        (robust_target), v_end the speed the backups end at (SafetyFilter.targets).

        `choice: brake`: the braking candidate. `choice: widest`: while the set admits rest
        (|v_hat| <= its speed radius), the hold; otherwise, among the candidates and the outer
        sets (each a proof on its own), a certified one with the largest slack of the sets after
        R_1 (skernels.widest_certified; the first of equals: ties go to the brake); with none
        certified, the hold's choice.
        """
        c0, G0 = sets[0]
        if self.p.choice == "brake":
            ok, backup = self.certify_any(sets, cands[0])
            return ok, cands[0], backup
        if abs(c0[3]) <= np.abs(G0[3]).sum():
            return self.hold(sets, cands, target, v_end)
        i, _ = self._search(_WIDEST_CERTIFIED, sets, cands, v_end, True)
        if i < 0:
            return self.hold(sets, cands, target, v_end)
        return True, cands[i], self.backup_after(c0, cands[i], v_end)

    def filter(self, found: UncertaintySet, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The input to apply (2,): u if certified, else a backup input (docs/safety.md), for
        the estimate's set `found` (sets.estimate_set).

        Overriding, the filter tries in turn: a candidate input with a fresh certificate
        (self.override); then the next input of the last certified backup (certified by it);
        with neither, the override's input, uncertified (counted: a lapse).
        """
        t0 = time.perf_counter()
        sets = estimate_sets(found, self.margin, self.margin_constant)
        st = self.stats
        target, v_end = self.targets(sets)
        ok, backup = self.certify_any(sets, u, v_end)
        if ok:
            self.backup = backup
            self.rest_proven = self.motion_model
            applied, overrode = u, False
        else:
            overrode = True
            cands = np.array(self.candidates(sets[0][0], u_prev))
            renewed, fresh, backup = self.override(sets, cands, target, v_end)
            if renewed:
                self.backup, applied = backup, fresh
                self.rest_proven = self.motion_model
            elif len(self.backup):
                applied, self.backup = self.backup[0].copy(), self.backup[1:]
            elif self.rest_proven:  # motion: the last backup's rest, held (still certified)
                applied = cands[0].copy()
                applied[1] = -self.m.accel_max
            else:
                if st.lapse_step is None:
                    st.lapse_step = len(st.override)
                st.uncertified += 1
                applied = fresh
        st.override.append(overrode)
        st.run = st.run + 1 if overrode else 0
        st.overrides += int(overrode)
        st.max_run = max(st.max_run, st.run)
        st.ms.append(1e3 * (time.perf_counter() - t0))
        return applied


def make_safety_filter(cfg, ctrl, process) -> SafetyFilter | None:
    """The controller's safety filter for one episode (process: the process channel's
    sim.noise.NoiseModel, additive or motion), or None for `safety: none`."""
    if ctrl.safety == "none":
        return None
    return SafetyFilter(
        cfg.safety,
        cfg.model,
        cfg.scene,
        process.b,
        ctrl.margin,
        ctrl.margin_constant,
        motion_model=process.motion,
        start=np.asarray(cfg.scene.start, float),
    )


# ----------------------------------------------------------------------- numpy references (tests)


def propagate_numpy(
    c: np.ndarray,
    G: np.ndarray,
    inputs: np.ndarray,
    b_w: np.ndarray,
    dt: float,
    L: float,
    limit: int,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """skernels.propagate_sets in numpy (zonotope.py's algebra): the sets R_1..R_M (under the
    motion model, b_w its 5 eps bounds: sim.motion.time_update_zonotope)."""
    out = []
    if len(b_w) == sk.MOTION_EPS:
        for u in inputs:
            c, G = motion.time_update_zonotope(c, G, u, b_w, dt, L)
            G = zono.reduce_order(c, G, limit / 4.0)
            out.append((c.copy(), G.copy()))
        return out
    _, G_w = zono.from_box(np.zeros(4), b_w)
    for u in inputs:
        F = jacobian_x(c, u, dt, L)
        rho = remainder_bound_box(c, zono.radius(G), dt)
        _, G_r = zono.from_box(np.zeros(4), rho)
        G = zono.reduce_order(c, np.hstack([F @ G, G_r, G_w]), limit / 4.0)
        c = step(c, u, dt, L)
        c[THETA] = wrap_angle(c[THETA])
        out.append((c.copy(), G.copy()))
    return out


def certify_numpy(
    sets: list[tuple[np.ndarray, np.ndarray]],
    obstacles: np.ndarray,
    r_vehicle: float,
    margin: float,
    workspace: np.ndarray,
) -> int:
    """skernels.propagate_certify's verdict on given sets, in numpy (zonotope.py's clearance)."""
    for j, (c, G) in enumerate(sets):
        lo, hi = zono.interval_hull(c[:2], G[:2])
        if lo[0] < workspace[0] or hi[0] > workspace[1]:
            return j
        if lo[1] < workspace[2] or hi[1] > workspace[3]:
            return j
        if len(obstacles):
            V = zono.vertices_2d(c[:2], G[:2])
            dist, _ = zono.point_distance_2d(V, obstacles[:, :2])
            if np.any(~(dist > obstacles[:, 2] + r_vehicle + margin)):
                return j
    return sk.CERTIFIED


def slack_numpy(
    sets: list[tuple[np.ndarray, np.ndarray]],
    obstacles: np.ndarray,
    r_vehicle: float,
    margin: float,
    workspace: np.ndarray,
) -> tuple[float, float]:
    """skernels.propagate_slack on given sets, in numpy: (R_1's slack, the smallest later one)."""
    values = []
    for c, G in sets:
        lo, hi = zono.interval_hull(c[:2], G[:2])
        s = min(
            lo[0] - workspace[0], workspace[1] - hi[0], lo[1] - workspace[2], workspace[3] - hi[1]
        )
        if len(obstacles):
            V = zono.vertices_2d(c[:2], G[:2])
            dist, _ = zono.point_distance_2d(V, obstacles[:, :2])
            s = min(s, float(np.min(dist - (obstacles[:, 2] + r_vehicle + margin))))
        values.append(float(s))
    return values[0], min(values[1:], default=math.inf)
