"""One closed-loop navigation trial -> one record (and optionally its step table)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from smfbench.compiled import ensure_loaded, navigation_kernels
from smfbench.config import NavigationConfig
from smfbench.dispatch import direct
from smfbench.estimators import registry
from smfbench.estimators.factory import make_estimator
from smfbench.mpc.controllers import Controller
from smfbench.mpc.problem import MPCWeights
from smfbench.mpc.safety import make_safety_filter
from smfbench.mpc.sqp import SQPController
from smfbench.mpc.workspace import wall_discs
from smfbench.sets import estimate_set
from smfbench.sim import kernels as sim_kernels
from smfbench.sim import motion
from smfbench.sim.model import THETA, wrap_angle
from smfbench.sim.noise import adversarial_error, channel_model, draw_trial_noise
from smfbench.sim.planner import ReferencePath, segment_clearance
from smfbench.store.metrics import estimation_errors, halfwidths, rmse_summary, step_columns
from smfbench.studies.replan import Replanner

if TYPE_CHECKING:  # pandas is imported where used: a worker runs its trials without it
    import pandas as pd

    from smfbench.sim.scenes import GeneratedScene

OUTCOMES = ("collision", "out_of_bounds", "reached", "timeout")


def max_steps(cfg: NavigationConfig) -> int:
    """Number of control steps before a timeout."""
    return int(math.ceil(cfg.scene.max_time_s / cfg.model.dt - 1e-9))


_POSITION_OUTCOME = direct(sim_kernels, "position_outcome")  # the decider's (_decider)
_PLANT_STEP = direct(sim_kernels, "plant_step")  # step_one(x, u, dt, wheelbase) + w


def true_clearance(p: np.ndarray, obstacles: np.ndarray, r_vehicle: float) -> np.ndarray:
    """Clearance (K,) of the vehicle disc at positions p (K, 2) from the nearest obstacle, m."""
    if len(obstacles) == 0:
        return np.full(len(p), math.inf)
    d = np.linalg.norm(p[:, None, :] - obstacles[None, :, :2], axis=2) - obstacles[None, :, 2]
    return d.min(axis=1) - r_vehicle


def classify(positions: np.ndarray, cfg: NavigationConfig) -> tuple[str, int]:
    """Outcome of a true trajectory (K+1, 2) and the step it was decided at (first that applies).

    Every step is judged in order: a collision anywhere counts, even at the last step.
    """
    sc = cfg.scene
    obstacles = np.asarray(sc.obstacles, float).reshape(-1, 3)
    clear = true_clearance(positions, obstacles, sc.vehicle_radius)
    (x0, x1), (y0, y1) = sc.workspace
    outside = (
        (positions[:, 0] < x0)
        | (positions[:, 0] > x1)
        | (positions[:, 1] < y0)
        | (positions[:, 1] > y1)
    )
    reached = np.linalg.norm(positions - np.asarray(sc.goal), axis=1) <= sc.goal_tolerance
    for k in range(len(positions)):
        if clear[k] < 0.0:
            return "collision", k
        if outside[k]:
            return "out_of_bounds", k
        if reached[k]:
            return "reached", k
    return "timeout", len(positions) - 1


@dataclass
class EpisodeLog:
    """Arrays of one closed-loop run, step k = state after the update with measurement k."""

    true: list = field(default_factory=list)
    meas: list = field(default_factory=list)
    est: list = field(default_factory=list)
    shape: list = field(default_factory=list)
    u: list = field(default_factory=list)
    outlier: list = field(default_factory=list)
    inside: list = field(default_factory=list)
    hull: list = field(default_factory=list)  # (2, 4) interval hull of a set-based estimate
    est_ms: list = field(default_factory=list)
    build_ms: list = field(default_factory=list)
    solve_ms: list = field(default_factory=list)
    safety_ms: list = field(default_factory=list)  # the safety filter's time per step (if any)


def reference_path(cfg: NavigationConfig) -> ReferencePath:
    """The scenario's waypoints or the shortest path around the inflated obstacles."""
    from smfbench.errors import ConfigError
    from smfbench.sim.planner import shortest_path

    sc = cfg.scene
    if sc.waypoints:
        pts = np.vstack([sc.start[:2], np.asarray(sc.waypoints, float), sc.goal])
        return ReferencePath(pts)
    try:
        pts = shortest_path(
            np.asarray(sc.start[:2]),
            np.asarray(sc.goal),
            np.asarray(sc.obstacles, float).reshape(-1, 3),
            sc.vehicle_radius + sc.safety_margin,
            sc.workspace,
            sc.planner_resolution,
        )
    except ValueError as exc:
        raise ConfigError(f"scene: no reference path ({exc})") from None
    return ReferencePath(pts)


def trial_scene(cfg: NavigationConfig, trial: int) -> tuple[NavigationConfig, ReferencePath, dict]:
    """Trial `trial`'s config on its drawn scene, its reference path and its stored scene row.

    The scene comes from its own child of the trial's seed: the same for every controller.
    """
    from smfbench.sim.scenes import generate

    return scene_setup(cfg, trial, generate(cfg.scene, cfg.seed, trial))


def scene_setup(
    cfg: NavigationConfig, trial: int, drawn: GeneratedScene
) -> tuple[NavigationConfig, ReferencePath, dict]:
    """trial_scene's result for the scene `drawn` of trial `trial` (generate's, for cfg.scene,
    cfg.seed and trial): new objects, nothing shared with `drawn`'s arrays."""
    from smfbench.sim.scenes import concrete, scene_row

    tcfg = cfg.model_copy(update={"scene": concrete(cfg.scene, drawn)})
    return tcfg, ReferencePath(drawn.path), scene_row(trial, drawn)


def run_episode(
    cfg: NavigationConfig,
    ctrl: Controller,
    trial: int,
    path: ReferencePath,
    keep_steps: bool = False,
    solver=None,
    probe=None,
    noise: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[dict, pd.DataFrame | None, EpisodeLog]:
    """Run one closed-loop trial of one controller; the noise is child `trial` of the seed.

    `noise` = (w (K, 4), e (K + 1, 4)), if given, is applied instead (a falsifier's candidate,
    studies/falsify.py): the process noise after step k is w[k], the error of measurement k
    e[k], whatever the configured family (an adversarial rule included).

    `probe(k, x, est, res, solver)`, if given, is called after each control step k with the
    true state x (4,) at k and the ControlResult res; it only reads (studies/diagnostics.py).
    With keep_steps and no probe, a StepProbe runs and its diagnostics join the step table.
    """
    ensure_loaded(navigation_kernels(cfg, [ctrl]))  # before the first timed step of this process
    sc, m = cfg.scene, cfg.model
    if keep_steps and probe is None:
        from smfbench.studies.diagnostics import StepProbe

        probe = StepProbe.for_config(cfg)
    K = max_steps(cfg)
    proc = channel_model(cfg.noise.process, cfg.model.dt)
    meas = channel_model(cfg.noise.measurement, cfg.model.dt)
    if noise is None:
        w_seq, e_seq = draw_trial_noise(proc, meas, cfg.seed, trial, K)
    else:
        w_seq, e_seq = noise
        if w_seq.shape != (K, 4) or e_seq.shape != (K + 1, 4):
            raise ValueError(
                f"noise: need w ({K}, 4) and e ({K + 1}, 4), got {w_seq.shape}, {e_seq.shape}"
            )
    w_seq = np.ascontiguousarray(w_seq, float)  # plant_step's rows: float64, C order
    obstacles = np.asarray(sc.obstacles, float).reshape(-1, 3)
    weights = MPCWeights.from_config(cfg)
    if solver is None:
        solver = make_solver(cfg, ctrl, weights, obstacles, proc, meas)
    if meas.kind == "adversarial" and noise is None:  # depends on the true state: not pre-drawn
        b_meas = meas.b

        def error(x: np.ndarray, k: int) -> np.ndarray:
            return adversarial_error(x, b_meas, obstacles)
    else:

        def error(x: np.ndarray, k: int) -> np.ndarray:
            return e_seq[k]

    x = np.array(sc.start, float)
    dt, wheelbase = float(m.dt), float(m.wheelbase)
    y = x + error(x, 0)
    smf, ukf = ctrl.smf or cfg.smf, ctrl.ukf or cfg.ukf
    est = make_estimator(ctrl.estimator, y, m, proc, meas, smf, ukf)
    log = EpisodeLog()
    sfilter = make_safety_filter(cfg, ctrl, proc)
    uncertainty = registry.uncertainty(ctrl.estimator)
    set_based = uncertainty == "set"
    u_prev = np.zeros(2)
    s_hint = 0.0
    positions = [x[:2].copy()]
    replanner = Replanner.for_config(cfg) if ctrl.replan else None
    ref_path = path  # the reference followed: the planned path, or a re-planned one
    decide = _decider(cfg)
    outcome, decided = None, None
    for k in range(K + 1):
        t0 = time.perf_counter()
        if k > 0:
            est.predict(u_prev)
            est.update(y)
        est_ms = 1e3 * (time.perf_counter() - t0)
        _log_state(log, x, y, est, set_based)
        if k > 0:
            outcome = decide(positions[-1])
            decided = None if outcome is None else len(positions) - 1
            if outcome is not None or k == K:
                log.est_ms.append(est_ms)
                break
        if replanner is not None and k > 0:
            reach = getattr(solver, "position_reach", lambda: None)()
            if reach is None:  # no tube: the set's current position reach
                reach = float(np.max(estimate_set(est, uncertainty, 1.0).support(np.eye(4)[:2])))
            new = replanner.update(ref_path, solver, est.center, reach, s_hint)
            if new is not ref_path:
                ref_path, s_hint = new, 0.0
        # ref_path.project(est.center[:2], s_hint), then its horizon on the estimate's heading
        s_hint, ref = ref_path.track(
            est.center[:2], s_hint, weights.N, m.dt, cfg.mpc.v_ref, cfg.mpc.decel, est.center[THETA]
        )
        ref = ref[1:]
        res = solver.control(
            est.center, est.shape, u_prev, ref, generators=getattr(est, "generators", None)
        )
        u = res.u
        if sfilter is not None:  # safety: backup (mpc/safety.py); none: today's loop unchanged
            u = sfilter.filter(estimate_set(est, uncertainty, cfg.safety.kappa_sigma), u, u_prev)
        if probe is not None:
            probe(k, x, est, res, solver)
        log.u.append(u)
        log.est_ms.append(est_ms)
        log.build_ms.append(res.build_ms)
        log.solve_ms.append(res.solve_ms)
        if proc.motion:  # the odometry noise eps of sim/motion.py, vanishing at rest
            x = motion.step(x, u, w_seq[k], m.dt, m.wheelbase)
        else:
            u_c = np.ascontiguousarray(u, float)  # plant_step reads float64 in C order
            x = _PLANT_STEP(x, u_c, float(np.tan(u_c[0])), w_seq[k], dt, wheelbase)
        y = x + error(x, k + 1)
        positions.append(x[:2].copy())
        u_prev = u
    if outcome is None:
        outcome, decided = "timeout", len(positions) - 1
    record = _record(cfg, ctrl, trial, outcome, decided, positions, path, log, solver, est)
    record.update(_safety_columns(sfilter))
    if replanner is not None:  # only a re-planning controller's records carry the column
        record["replans"] = replanner.count
    if sfilter is not None:
        log.safety_ms = list(sfilter.stats.ms)
    steps = _step_table(ctrl, trial, log, obstacles, sc.vehicle_radius) if keep_steps else None
    if steps is not None:
        override = np.zeros(len(steps), bool)  # step k: the input applied from k was the backup's
        if sfilter is not None:
            override[: len(sfilter.stats.override)] = sfilter.stats.override
        steps["override"] = override
        steps = _with_diagnostics(steps, probe.table(np.asarray(log.true)))
    return record, steps, log


def _safety_columns(sfilter) -> dict:
    """The safety filter's per-trial figures (zeros for a controller without one)."""
    if sfilter is None:
        return {
            "safety_overrides": 0,
            "safety_max_run": 0,
            "safety_uncertified": 0,
            "safety_lapse_step": None,
            "safety_ms_mean": 0.0,
        }
    st = sfilter.stats
    return {
        "safety_overrides": int(st.overrides),
        "safety_max_run": int(st.max_run),
        "safety_uncertified": int(st.uncertified),
        "safety_lapse_step": st.lapse_step,  # the input applied from this step was uncertified
        "safety_ms_mean": float(np.mean(st.ms)) if st.ms else 0.0,
    }


def make_solver(cfg, ctrl, weights, obstacles, proc, meas):
    """The controller's MPC solver for one episode (SQP-QP or the SLSQP reference). Under
    `motion` its open-loop margin propagation gets the additive box the eps reach at full speed
    (motion.equivalent_additive_bound; the margins are not part of any proof)."""
    b, cov = margin_noise(cfg, proc)
    if cfg.mpc.solver == "slsqp":
        from smfbench.mpc.slsqp import SLSQPController

        return SLSQPController(weights, ctrl, obstacles, cfg.mpc, b, cov)
    sc = cfg.scene
    walls = wall_discs(sc.workspace, sc.vehicle_radius) if ctrl.workspace_constraint else None
    return SQPController(weights, ctrl, obstacles, cfg.mpc, b, cov, meas.b, walls)


def margin_noise(cfg, proc) -> tuple[np.ndarray, np.ndarray]:
    """The process box (4,) and covariance (4, 4) the MPC's margin propagation is given."""
    if not proc.motion:
        return proc.b, proc.covariance()
    m = cfg.model
    b = motion.equivalent_additive_bound(
        proc.b, m.v_max, m.accel_max, m.delta_max, m.dt, m.wheelbase
    )
    return b, np.diag(b**2 / 3.0)


def _decider(cfg: NavigationConfig) -> Callable[[np.ndarray], str | None]:
    """classify() of the newest true position (2,) alone, or None to go on: its comparisons and
    its distances (sqrt(dx * dx + dy * dy), as np.linalg.norm) on floats (compiled:
    sim.kernels.position_outcome)."""
    sc = cfg.scene
    obstacles = np.ascontiguousarray(np.asarray(sc.obstacles, float).reshape(-1, 3))
    (x0, x1), (y0, y1) = sc.workspace
    bounds = np.array([x0, x1, y0, y1], float)
    goal = np.ascontiguousarray(np.asarray(sc.goal, float))
    r_vehicle, tol = float(sc.vehicle_radius), float(sc.goal_tolerance)
    outcomes = {
        0: None,
        sim_kernels.COLLISION: "collision",
        sim_kernels.OUT_OF_BOUNDS: "out_of_bounds",
        sim_kernels.REACHED: "reached",
    }

    def decide(p: np.ndarray) -> str | None:
        return outcomes[_POSITION_OUTCOME(p, obstacles, r_vehicle, bounds, goal, tol)]

    return decide


def _log_state(log: EpisodeLog, x, y, est, set_based: bool) -> None:
    log.true.append(x.copy())
    log.meas.append(y.copy())
    log.est.append(est.center.copy())
    log.shape.append(est.shape.copy())
    log.outlier.append(bool(est.last_outlier))
    if set_based:
        log.inside.append(bool(est.contains(x)))
    if hasattr(est, "interval_hull"):
        log.hull.append(np.asarray(est.interval_hull()))


def _deviation(path: ReferencePath, p: np.ndarray) -> np.ndarray:
    """Distance (K,) of each position from the reference polyline, m."""
    a, b = path.points[:-1], path.points[1:]
    d = segment_clearance(a, b, p)  # (m-1, K)
    return d.min(axis=0)


def _record(cfg, ctrl, trial, outcome, decided, positions, path, log, solver, est) -> dict:
    sc, m = cfg.scene, cfg.model
    p = np.asarray(positions)
    true = np.asarray(log.true)
    est_arr = np.asarray(log.est)
    u = np.asarray(log.u) if log.u else np.zeros((0, 2))
    obstacles = np.asarray(sc.obstacles, float).reshape(-1, 3)
    dev = _deviation(path, p)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)  # (K,) the lengths of the steps driven
    err = estimation_errors(true[1:], est_arr[1:]) if len(true) > 1 else np.zeros((1, 4))
    errs, _ = rmse_summary(err)  # the record keeps the RMSEs only
    solve = np.asarray(log.solve_ms) + np.asarray(log.build_ms) if log.solve_ms else np.zeros(1)
    rec = {
        "scenario": cfg.name,
        "noise": cfg.noise.measurement.type,
        "controller": ctrl.name,
        "trial": trial,
        "seed": cfg.seed,
        "outcome": outcome,
        "success": outcome == "reached",
        "steps": int(decided),
        "time_to_goal_s": float(decided * m.dt) if outcome == "reached" else None,
        "min_clearance_m": float(true_clearance(p, obstacles, sc.vehicle_radius).min()),
        "path_length_m": float(np.sum(seg)),
        "max_deviation_m": float(dev.max()),
        "mean_deviation_m": float(dev.mean()),
        **errs,
        "solve_ms_mean": float(np.mean(solve)),
        "solve_ms_p95": float(np.percentile(solve, 95)),
        "estimator_ms_mean": float(np.mean(log.est_ms)),
        "build_ms_mean": float(np.mean(log.build_ms)) if log.build_ms else 0.0,
        "qp_ms_mean": float(np.mean(log.solve_ms)) if log.solve_ms else 0.0,
        "qp_failures": int(solver.qp_failures),
        "outliers_rejected": int(est.outliers_rejected),
        "filter_resets": int(est.resets),
        "containment_rate": float(np.mean(log.inside)) if log.inside else None,
        **halfwidths(np.asarray(log.hull[1:]) if len(log.hull) > 1 else None),
    }
    rec.update(path_quality(u, true, p, seg, cfg, path))
    return rec


def path_quality(
    u: np.ndarray, true: np.ndarray, p: np.ndarray, seg: np.ndarray, cfg, path
) -> dict:
    """The paper's path-quality figures: steering saturation, cruise speed std, braking distance
    (p (K + 1, 2) the positions, seg (K,) the lengths of the steps between them)."""
    m, mp = cfg.model, cfg.mpc
    if len(u) == 0:
        return {"steer_saturation": 0.0, "cruise_speed_std": None, "brake_distance_m": None}
    sat = float(np.mean(np.abs(u[:, 0]) >= m.delta_max - 1e-6))
    v = true[: len(u), 3]
    # cruising: after first reaching 90% of v_ref, while the reference is not yet tapering
    taper_start = path.length - mp.v_ref**2 / (2.0 * mp.decel)
    s_along = np.cumsum(np.concatenate(([0.0], seg[: len(u) - 1])))  # to each of the len(u) steps
    reached_cruise = np.flatnonzero(v >= 0.9 * mp.v_ref)
    cruise_std = None
    if reached_cruise.size:
        mask = (np.arange(len(v)) >= reached_cruise[0]) & (s_along < taper_start)
        if mask.sum() >= 2:
            cruise_std = float(np.std(v[mask]))
    # braking: start of the last run of negative accelerations
    brake = None
    neg = u[:, 1] < 0.0
    if neg[-1]:
        start = len(neg) - 1
        while start > 0 and neg[start - 1]:
            start -= 1
        brake = float(np.linalg.norm(p[start] - np.asarray(cfg.scene.goal)))
    return {"steer_saturation": sat, "cruise_speed_std": cruise_std, "brake_distance_m": brake}


def _with_diagnostics(steps: pd.DataFrame, diag: pd.DataFrame) -> pd.DataFrame:
    """The step table with the probe's columns it lacks (by step; the last row, which has no
    control step, left empty: nullable booleans and integers)."""
    new = [c for c in diag.columns if c not in steps.columns]
    if diag.empty or not new:
        return steps
    out = steps.merge(diag[["step", *new]], on="step", how="left")
    for c in new:
        if diag[c].dtype == bool:
            out[c] = out[c].astype("boolean")
        elif diag[c].dtype.kind == "i":
            out[c] = out[c].astype("Int64")
    return out


def _step_table(ctrl, trial, log: EpisodeLog, obstacles, r_vehicle) -> pd.DataFrame:
    true = np.asarray(log.true)
    K1 = len(true)
    data = {"controller": ctrl.name, "trial": trial, "step": np.arange(K1)}
    hulls = np.asarray(log.hull) if log.hull else None
    data.update(step_columns(true, log.meas, log.est, log.shape, log.u, hulls))
    data["outlier"] = np.asarray(log.outlier, bool)
    data["inside"] = np.asarray(log.inside, bool) if log.inside else np.zeros(K1, bool)
    data["clearance_m"] = true_clearance(true[:, :2], obstacles, r_vehicle)
    data["est_theta"] = wrap_angle(data["est_theta"])
    import pandas as pd

    return pd.DataFrame(data)
