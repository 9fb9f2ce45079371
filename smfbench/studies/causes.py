"""One cause per failed trial, from its diagnostics: fixed rules, first that applies wins.

The rules, their order and their tolerances are documented in docs/causes.md; each is a test
on the record of the steps at and before the step the outcome was decided (StepProbe).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from smfbench.sim.braking import can_stop
from smfbench.sim.planner import ReferencePath
from smfbench.studies.diagnostics import ERROR_TOL_M, SLACK_TOL_M, StepProbe

LOOKBACK_S = 2.0  # collision / out of bounds: the steps judged before the deciding step
QP_LOOKBACK_S = 1.0  # a QP failure this close before the outcome means the fallback acted
V_REST = 0.05  # m/s: at rest
V_CRAWL = 0.1  # m/s: mean true speed of a vehicle that stands or crawls
CRAWL_WINDOW_S = 5.0  # the last seconds of a timeout over which that mean is taken
NEAR_GOAL_M = 1.0  # a vehicle at rest this close to the goal stopped off it
PATH_STEP_M = 0.05  # spacing of the reference-path samples tested for a cut

COLLISION_CAUSES = (
    "qp_failure",
    "estimate_outside_margin",
    "speed_underestimated",
    "cannot_brake",
    "constraint_relaxed",
    "linearisation",
)
TIMEOUT_CAUSES = ("stopped_off_goal", "blocked", "estimate_reached", "qp_failure", "slow")
OUT_OF_BOUNDS_CAUSES = (
    "qp_failure",
    "speed_underestimated",
    "estimate_reached",
    "no_edge_constraint",
)
CAUSES = tuple(
    dict.fromkeys(
        COLLISION_CAUSES + TIMEOUT_CAUSES + OUT_OF_BOUNDS_CAUSES + ("other", "not_reproduced")
    )
)


@dataclass
class Cause:
    """Why one trial failed: the rule that applied, the step it points at, its key figures."""

    cause: str
    step: int  # the control step the rule found (the deciding step when none)
    figures: dict = field(default_factory=dict)


def _window(decided: int, seconds: float, dt: float) -> range:
    """Control steps decided-n .. decided-1: the last `seconds` before position `decided`."""
    n = max(1, int(math.ceil(seconds / dt - 1e-9)))
    return range(max(0, decided - n), decided)


def collision_cause(
    probe: StepProbe, true: np.ndarray, decided: int, cfg, delta_limits: tuple[float, float]
) -> Cause:
    """The cause of a collision at position `decided` of the true states true (K+1, 4)."""
    o, dt = probe.obstacles, probe.dt
    p = true[decided, :2]
    j = int(np.argmin(np.linalg.norm(p - o[:, :2], axis=1) - o[:, 2]))
    steps = probe.steps
    fig = {"obstacle": j}
    qp = [k for k in _window(decided, QP_LOOKBACK_S, dt) if steps[k].qp_failed]
    if qp:
        return Cause("qp_failure", qp[0], {**fig, "qp_failures": len(qp)})
    win = [k for k in _window(decided, LOOKBACK_S, dt) if steps[k].n1 is not None]
    excess = []
    for k in win:
        st = steps[k]
        err = -float((st.x_true[:2] - st.x_est[:2]) @ st.n1[j])
        excess.append((err - float(st.m1[j]), k, err, float(st.m1[j])))
    bad = [e for e in excess if e[0] > ERROR_TOL_M]
    if bad:
        worst = max(bad)
        return Cause(
            "estimate_outside_margin",
            worst[1],
            {**fig, "error_normal_m": worst[2], "margin_m": worst[3], "steps_exceeded": len(bad)},
        )
    creep = _creeping(steps, win, fig)
    if creep is not None:
        return creep
    need = [k for k in win if steps[k].s_max[j] > SLACK_TOL_M]
    if need:
        k0 = need[-1]
        while k0 > 0 and steps[k0 - 1].s_max is not None and steps[k0 - 1].s_max[j] > SLACK_TOL_M:
            k0 -= 1  # the first step of the run of plans needing a slack that led here
        st = steps[k0]
        delta_max, rate = delta_limits
        m = cfg.model
        stop = can_stop(
            st.x_true, st.u_prev[0], o, probe.r_vehicle, dt, m.wheelbase, m.accel_max,
            delta_max, rate,
        )  # fmt: skip
        slack = max(float(steps[k].s_max[j]) for k in need)
        fig = {**fig, "slack_max_m": slack, "first_slack_step": k0, "speed": float(st.x_true[3])}
        if not stop:
            return Cause("cannot_brake", k0, fig)
        return Cause("constraint_relaxed", k0, fig)
    lin = [k for k in win if steps[k].f_hat is not None and _model_gap(probe, steps[k], j) < 0]
    if lin:
        k = lin[0]
        return Cause(
            "linearisation", k, {**fig, "model_halfplane_m": _model_gap(probe, steps[k], j)}
        )
    return Cause("other", decided, fig)


def _creeping(steps, win, fig: dict) -> Cause | None:
    """speed_underestimated: in more than half of the window's steps the estimate stood
    (v_est < V_REST) while the truth moved (v_true >= V_REST)."""
    creep = [k for k in win if steps[k].x_est[3] < V_REST <= steps[k].x_true[3]]
    if len(creep) * 2 <= len(win):
        return None
    v_true = float(np.mean([steps[i].x_true[3] for i in creep]))
    v_est = float(np.mean([steps[i].x_est[3] for i in creep]))
    figures = {**fig, "steps_creeping": len(creep), "speed": v_true, "est_speed": v_est}
    return Cause("speed_underestimated", creep[0], figures)


def _estimate_at_goal(probe: StepProbe, tol: float) -> list[int]:
    """The steps at which the estimate was within the goal tolerance and the truth was not."""
    return [
        st.k
        for st in probe.steps
        if np.hypot(*(st.x_est[:2] - probe.goal)) <= tol < np.hypot(*(st.x_true[:2] - probe.goal))
    ]


def _model_gap(probe: StepProbe, st, j: int) -> float:
    """The model's successor of the estimate against stage 1's half-plane of obstacle j, m
    (negative: inside the tightened region), when the QP's own stage 1 kept it (else +inf)."""
    if st.s1[j] > SLACK_TOL_M:
        return math.inf
    o = probe.obstacles[j]
    base = o[2] + probe.r_vehicle + probe.safety_margin + st.m1[j]
    gap = float(st.n1[j] @ (st.f_hat[:2] - o[:2]) - base)
    return gap if gap < -SLACK_TOL_M else math.inf


def timeout_cause(probe: StepProbe, true: np.ndarray, path: ReferencePath, cfg) -> Cause:
    """The cause of a timeout: the true states true (K+1, 4) ran out of time."""
    dt = probe.dt
    end = len(true) - 1
    v_end = float(true[end, 3])
    goal_d = float(np.hypot(*(true[end, :2] - probe.goal)))
    win = _window(end, CRAWL_WINDOW_S, dt)
    v_mean = float(np.mean(true[win.start : end + 1, 3]))
    fig = {"speed": v_end, "goal_distance_m": goal_d, "mean_speed": v_mean}
    if v_end < V_REST and goal_d <= NEAR_GOAL_M:
        return Cause("stopped_off_goal", end, fig)
    if v_mean < V_CRAWL:
        cut = path_cut(probe, true[end, :2], path)
        if cut is not None:
            return Cause("blocked", end, {**fig, "obstacle": cut[0], "cut_depth_m": cut[1]})
    steps = probe.steps
    tol = float(cfg.scene.goal_tolerance)
    at_goal = _estimate_at_goal(probe, tol)
    if at_goal:
        return Cause(
            "estimate_reached", at_goal[0], {**fig, "steps_estimate_at_goal": len(at_goal)}
        )
    qp = [k for k in win if k < len(steps) and steps[k].qp_failed]
    if v_mean < V_CRAWL and len(qp) * 2 >= len(win):
        return Cause("qp_failure", qp[0], {**fig, "qp_failures": len(qp)})
    if v_end >= V_REST:
        return Cause("slow", end, fig)
    return Cause("other", end, fig)


def path_cut(probe: StepProbe, p: np.ndarray, path: ReferencePath) -> tuple[int, float] | None:
    """(obstacle, depth m) where the reference path ahead of p (2,) enters an obstacle's
    tightened disc (r_obs + r_vehicle + safety + its last margin), or None when it is clear."""
    margins = next((st.m1 for st in reversed(probe.steps) if st.m1 is not None), None)
    o = probe.obstacles
    if margins is None or len(o) == 0:
        return None
    s0 = path.project(np.asarray(p, float))
    pts = _path_points(path, s0)
    d = np.linalg.norm(pts[:, None, :] - o[None, :, :2], axis=2)
    depth = (o[:, 2] + probe.r_vehicle + probe.safety_margin + margins)[None, :] - d
    i, j = np.unravel_index(np.argmax(depth), depth.shape)
    return (int(j), float(depth[i, j])) if depth[i, j] > 0.0 else None


def _path_points(path: ReferencePath, s0: float) -> np.ndarray:
    """Points of the polyline from arc length s0 to its end, PATH_STEP_M apart (M, 2)."""
    pts = np.asarray(path.points, float)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.r_[0.0, np.cumsum(seg)]
    s = np.append(np.arange(s0, cum[-1], PATH_STEP_M), cum[-1])
    return np.column_stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])])


def out_of_bounds_cause(probe: StepProbe, decided: int, goal_tolerance: float) -> Cause:
    """The cause of leaving the workspace at position `decided`."""
    qp = [k for k in _window(decided, QP_LOOKBACK_S, probe.dt) if probe.steps[k].qp_failed]
    if qp:
        return Cause("qp_failure", qp[0], {"qp_failures": len(qp)})
    creep = _creeping(probe.steps, _window(decided, LOOKBACK_S, probe.dt), {})
    if creep is not None:
        return creep
    at_goal = _estimate_at_goal(probe, goal_tolerance)
    if at_goal:
        return Cause("estimate_reached", at_goal[0], {"steps_estimate_at_goal": len(at_goal)})
    return Cause("no_edge_constraint", decided)


def trial_cause(
    outcome: str, decided: int, probe: StepProbe, true: np.ndarray, path: ReferencePath, cfg
) -> Cause | None:
    """The cause of one trial's failure (None for a trial that reached its goal)."""
    true = np.asarray(true, float)
    if outcome == "reached":
        return None
    if outcome == "collision":
        limits = (cfg.model.delta_max, cfg.model.delta_rate_max)
        return collision_cause(probe, true, decided, cfg, limits)
    if outcome == "timeout":
        return timeout_cause(probe, true, path, cfg)
    if outcome == "out_of_bounds":
        return out_of_bounds_cause(probe, decided, float(cfg.scene.goal_tolerance))
    return Cause("other", decided)
