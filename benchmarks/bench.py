"""smfbench benchmarks (`make bench`): per-step timings, hot spots, study wall times, targets.

Usage: python benchmarks/bench.py [--section steps,hotspots,planner,slsqp,filter,studies,test]
       [--jobs J] [--episodes E] [--trials N]
Sections: steps (per-step breakdown per backend, solver iterations, the Python-around-the-solver
ratio), safety (time per control step of each safety-filtered controller against its unfiltered
self), hotspots
(each optimised function against its reference implementation in tests/reference_impl.py),
kernels (each compiled numba kernel against the numpy code it replaced, and its compile time), osqp
(OSQP settings and warm starts on the identical QP sequence of closed-loop episodes), backends
(every installed QP backend on recorded QP sequences: time, iterations, cost gap, violation),
planner (the scene's A* path), slsqp (SQP-OSQP vs SLSQP), filter (filter study), studies (the
full paper study, with osqp and with daqp), sweep (loky vs dask, long), test (`make test`
without CI, long), all.
Writes a markdown report to stdout and benchmarks/last_run.md, ending with every target that the
chosen sections measure and whether it is "met" or "not met". Timings are of this machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smfbench.config import load_filter, load_navigation  # noqa: E402
from smfbench.mpc.controllers import resolve_all  # noqa: E402
from smfbench.mpc.problem import MPCWeights  # noqa: E402
from smfbench.mpc.slsqp import SLSQPController  # noqa: E402
from smfbench.sim.noise import channel_model  # noqa: E402
from smfbench.studies.episode import make_solver, reference_path, run_episode  # noqa: E402
from smfbench.studies.filter_study import run_filter_study  # noqa: E402
from smfbench.studies.options import RunOptions  # noqa: E402
from smfbench.studies.runner import run_study  # noqa: E402

CONFIGS = ROOT / "configs"
ALL_SECTIONS = (
    "steps",
    "safety",
    "hotspots",
    "kernels",
    "osqp",
    "backends",
    "planner",
    "slsqp",
    "filter",
    "studies",
    "sweep",
    "test",
)
DEFAULT_SECTIONS = "steps,safety,hotspots,kernels,osqp,backends,planner,slsqp,filter,studies,test"

# the targets of issue 10 (and the planner's, moved here from test_planner)
RATIO_TARGET = 1.5  # (estimator + QP build + QP solve) / QP solve, median over trials
FILTER_RATIO_TARGET = 1.5  # SMF step / UKF step in the filter study
FULL_STUDY_TARGET_S = 60.0
FILTER_STUDY_TARGET_S = 6.0
TEST_TARGET_S = 180.0
PLANNER_TARGET_S = 0.2
DENSE_MEDIAN_MS = 0.1  # issue 21: the dense backend's solve on recorded QPs, per controller
DENSE_P95_MS = 0.25
SAFETY_RATIO_TARGET = 2.0  # time per control step, filtered / unfiltered (issue 19)


class Targets:
    """The targets measured so far: name, value, limit, met."""

    def __init__(self) -> None:
        self.rows: list[tuple[str, str, str, bool]] = []

    def add(self, name: str, value: float, limit: float, fmt: str = "{:.2f}") -> None:
        """Record one target `value <= limit`."""
        self.rows.append((name, fmt.format(value), fmt.format(limit), bool(value <= limit)))

    def lines(self) -> list[str]:
        """The targets as a markdown table."""
        out = ["## Targets", "", "| target | measured | limit | |", "|---|---|---|---|"]
        for name, v, lim, ok in self.rows:
            out.append(f"| {name} | {v} | <= {lim} | {'met' if ok else 'not met'} |")
        return [*out, ""]


def _pct(a, q):
    return float(np.percentile(np.asarray(a, float), q))


def _pair(a) -> str:
    return f"{_pct(a, 50):.3f} / {_pct(a, 95):.3f}"


def _counting(solver):
    """Wrap the solver's QP backend to record OSQP iterations per solve."""
    iters: list[int] = []
    backend = getattr(solver, "backend", None)
    if backend is not None:
        real = backend.solve

        def solve(*args, **kwargs):
            sol = real(*args, **kwargs)
            iters.append(int(sol.iterations))
            return sol

        backend.solve = solve
    return iters


def _installed_direct_backends() -> tuple[str, ...]:
    """osqp, and daqp when it is installed (the backends a study can run on directly)."""
    try:
        import daqp  # noqa: F401
    except ImportError:
        return ("osqp",)
    return ("osqp", "daqp")


def bench_steps(lines: list[str], targets: Targets, episodes: int) -> None:
    """Median and p95 per control step of each controller and backend, split into its three
    parts (the QP solve: OSQP's update + solve; daqp's condensing + update + solve)."""
    cfg0 = load_navigation(CONFIGS / "mixed.yaml")
    path = reference_path(cfg0)
    w = MPCWeights.from_config(cfg0)
    obstacles = np.asarray(cfg0.scene.obstacles, float)
    proc, meas = channel_model(cfg0.noise.process), channel_model(cfg0.noise.measurement)
    lines += [
        f"## Time per control step (mixed scene, trials 0-{episodes - 1}, 1 process)",
        "",
        "Ratio = (estimator + QP build + QP solve) / QP solve of each trial's per-step means, "
        "median over the trials (the Python around the QP solver against the solver itself).",
        "",
        "| controller | backend | steps | estimator median / p95 [ms] |"
        " QP build median / p95 [ms] | QP solve median / p95 [ms] |"
        " whole step median / p95 [ms] | solver iterations mean / median / p95 | ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for ctrl in resolve_all(cfg0):
        for backend in _installed_direct_backends():
            mp = cfg0.mpc.model_copy(update={"qp_solver": backend})
            cfg = cfg0.model_copy(update={"mpc": mp})
            est, build, solve, iters, ratios = [], [], [], [], []
            for trial in range(episodes):
                solver = make_solver(cfg, ctrl, w, obstacles, proc, meas)
                counted = _counting(solver)
                _, _, log = run_episode(cfg, ctrl, trial, path, solver=solver)
                n = len(log.solve_ms)
                e, b, s = (
                    np.asarray(v, float) for v in (log.est_ms[:n], log.build_ms, log.solve_ms)
                )
                est += e.tolist()
                build += b.tolist()
                solve += s.tolist()
                iters += counted
                ratios.append((e.mean() + b.mean() + s.mean()) / s.mean())
            total = np.asarray(est) + np.asarray(build) + np.asarray(solve)
            it = np.asarray(iters, float)
            ratio = float(np.median(ratios))
            lines.append(
                f"| {ctrl.name} | {backend} | {len(total)} | {_pair(est)} | {_pair(build)} | "
                f"{_pair(solve)} | **{_pct(total, 50):.3f}** / {_pct(total, 95):.3f} | "
                f"{it.mean():.1f} / {np.median(it):.0f} / {_pct(it, 95):.0f} | {ratio:.2f} |"
            )
            if backend == "osqp":
                targets.add(
                    f"{ctrl.name}: (estimator + build + solve) / solve (steps)", ratio, RATIO_TARGET
                )
    lines.append("")


def bench_safety(lines: list[str], targets: Targets, episodes: int) -> None:
    """Time per control step of each filtered controller against its unfiltered self."""
    for qp in ("osqp", "daqp"):  # the stored maps with filtered controllers solve with DAQP
        _bench_safety_qp(lines, targets, episodes, qp)


def _bench_safety_qp(lines: list[str], targets: Targets, episodes: int, qp: str) -> None:
    """bench_safety with one QP backend (mpc.qp_solver)."""
    from smfbench.studies.episode import trial_scene

    cfg = load_navigation(
        CONFIGS / "map_random.yaml", ["noise.measurement.type=bias", f"mpc.qp_solver={qp}"]
    )  # random scenes, bias x1: the cell where the filter overrides
    pairs = [
        ("smf_zono_mpc", "smf_zono_mpc_safe"),
        ("smf_mpc", "smf_mpc_safe"),
        ("ukf_mpc", "ukf_mpc_safe"),
    ]
    lines += [
        f"## Safety filter: time per control step (map_random scenes, bias x1, trials "
        f"0-{episodes - 1}, 1 process, QP by {qp})",
        "",
        "Whole step = estimator + QP build + QP solve (+ the safety filter: its certificates "
        "of the MPC input and, when overriding, of the backup input). Ratio = filtered median "
        "/ unfiltered median (different trajectories: the filter changes where the vehicle "
        "goes).",
        "",
        "| controller | steps | whole step median / p95 [ms] | filter median / p95 [ms] |"
        " ratio to unfiltered |",
        "|---|---|---|---|---|",
    ]
    from smfbench.mpc.controllers import resolve

    for plain, safe in pairs:
        medians = {}
        for name in (plain, safe):
            total, filt = [], []
            for trial in range(episodes):
                tcfg, tpath, _ = trial_scene(cfg, trial)
                _, _, log = run_episode(tcfg, resolve(name, tcfg), trial, tpath)
                n = len(log.solve_ms)
                parts = [np.asarray(v, float) for v in (log.est_ms[:n], log.build_ms, log.solve_ms)]
                step = parts[0] + parts[1] + parts[2]
                if log.safety_ms:
                    sf = np.asarray(log.safety_ms, float)
                    step = step + sf
                    filt += sf.tolist()
                total += step.tolist()
            medians[name] = _pct(total, 50)
            ratio = medians[name] / medians[plain]
            lines.append(
                f"| {name} | {len(total)} | **{_pct(total, 50):.3f}** / {_pct(total, 95):.3f} | "
                + (f"{_pair(filt)} | " if filt else "- | ")
                + (f"{ratio:.2f} |" if name == safe else "1 |")
            )
        targets.add(
            f"{safe}: time per control step / {plain}'s (safety, {qp})",
            medians[safe] / medians[plain],
            SAFETY_RATIO_TARGET,
        )
    lines.append("")


def _hotspot_cases():
    """(name, new function, reference function) on the inputs a control step gives them."""
    sys.path.insert(0, str(ROOT / "tests"))
    try:
        import reference_impl as ref
    except ImportError:
        return None
    from smfbench.estimators.smf import SetMembershipFilter
    from smfbench.mpc import margins
    from smfbench.mpc.problem import StepProblem
    from smfbench.sets import ellipsoid as ell
    from smfbench.sim.model import remainder_bound

    cfg = load_navigation(CONFIGS / "mixed.yaml")
    path = reference_path(cfg)
    w = MPCWeights.from_config(cfg)
    ctrl = resolve_all(cfg)[0]
    obs = np.asarray(cfg.scene.obstacles, float)
    rng = np.random.default_rng(0)
    x0 = np.array([2.0, 1.2, 0.6, 1.0])
    u_red = np.column_stack([rng.uniform(-0.2, 0.2, w.Nc), rng.uniform(-0.5, 0.5, w.Nc)])
    pb = StepProblem(w, ctrl, x0, np.zeros(2), np.zeros((w.N, 4)), obs, None)
    pts = pb.rollout(u_red)[1:, :2]
    P_pos = np.broadcast_to(np.diag([0.02, 0.01]) + 0.004, (w.N, 2, 2)).copy()
    P = np.diag([0.02, 0.02, 0.004, 0.01]) + 0.001
    F = np.eye(4)
    F[0, 2], F[1, 2], F[0, 3], F[1, 3] = -0.07, 0.07, 0.07, 0.07
    P_lin = F @ P @ F.T
    D = ell.box_outer_shape(remainder_bound(x0, P, w.dt))
    Qb = ell.box_outer_shape(np.array([0.01, 0.01, 0.005, 0.02]))
    y = x0 + np.array([0.05, -0.03, 0.01, 0.02])

    def smf_update(impl):
        def run():
            f = SetMembershipFilter(x0, [0.01, 0.01, 0.005, 0.02], [0.1, 0.1, 0.05, 0.1], 0.1, 0.5)
            f.shape = P.copy()
            if impl is None:
                f.update(y)
            else:
                impl(f, y)

        return run

    c = np.repeat(pts, len(obs), 0)
    o = np.tile(obs[:, :2], (w.N, 1))
    Pr = np.repeat(P_pos, len(obs), 0)
    rargs = (pts, P_pos, obs, w.r_vehicle, 1.0, 1.0, 0.05)
    hargs = (1.3, w.N, w.dt, cfg.mpc.v_ref, cfg.mpc.decel, 0.7)
    path_end = (path.length - 0.9, *hargs[1:])
    # the QP build of perf3 (against the perf2 versions): smf_mpc's step at the same plan
    from smfbench.mpc.sqp import SQPController, linearise

    proc = channel_model(cfg.noise.process)
    sq = SQPController(w, ctrl, obs, cfg.mpc, proc.b, proc.covariance())
    x_nom = pb.rollout(u_red)
    u_nom = pb.expand(u_red)
    A, B, f_nom = linearise(x_nom, u_nom, w.dt, w.wheelbase)
    pb.P_pos = sq.stage_shapes(P, x_nom, A)
    ref_k = np.column_stack([pts, np.zeros((w.N, 2))])
    aargs = (pb, x_nom, u_red, A, B, f_nom, ref_k)
    return [
        (
            "risk_terms (perf3 against perf2)",
            lambda: margins.risk_terms(*rargs),
            lambda: ref.risk_terms_perf2(*rargs),
        ),
        (
            "linearise (20 stages)",
            lambda: linearise(x_nom, u_nom, w.dt, w.wheelbase),
            lambda: ref.linearise(x_nom, u_nom, w.dt, w.wheelbase),
        ),
        (
            "SQPController._assemble, smf_mpc (perf3 against perf2)",
            lambda: sq._assemble_numpy(*aargs),
            lambda: ref.assemble_perf2(sq, *aargs),
        ),
        (
            "batch_ellipse_distance (100 points)",
            lambda: margins.batch_ellipse_distance(o, c, Pr),
            lambda: ref.batch_ellipse_distance(o, c, Pr),
        ),
        (
            "risk_terms (20 stages x 5 obstacles)",
            lambda: margins.risk_terms(*rargs),
            lambda: ref.risk_terms(*rargs),
        ),
        (
            "minkowski_sum volume, (F P F') + D (rank 2)",
            lambda: ell.minkowski_sum_diag(P_lin, np.diag(D)),
            lambda: ref.minkowski_sum(P_lin, D),
        ),
        (
            "minkowski_sum volume, P + Q_box (rank 4)",
            lambda: ell.minkowski_sum_diag(P_lin, np.diag(Qb)),
            lambda: ref.minkowski_sum(P_lin, Qb),
        ),
        (
            "ReferencePath.horizon (cruise)",
            lambda: path.horizon(*hargs),
            lambda: ref.horizon(path, *hargs),
        ),
        (
            "ReferencePath.horizon (tapering)",
            lambda: path.horizon(*path_end),
            lambda: ref.horizon(path, *path_end),
        ),
        ("StepProblem.rollout", lambda: pb.rollout(u_red), lambda: ref.rollout(pb, u_red)),
        (
            "remainder_bound",
            lambda: remainder_bound(x0, P, w.dt),
            lambda: ref.remainder_bound(x0, P, w.dt),
        ),
        ("SMF update (4 strips)", smf_update(None), smf_update(ref.smf_update)),
    ]


def _best_us(fn, reps: int) -> float:
    """Best of 5 mean times of `reps` calls, in microseconds (least disturbed by other load)."""
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t0) / reps)
    return 1e6 * best


def bench_hotspots(lines: list[str]) -> None:
    """Each optimised hot spot against its reference (old) implementation, in one process."""
    cases = _hotspot_cases()
    lines += ["## Hot spots: new against the reference implementation (best of 5)", ""]
    if cases is None:
        lines += ["(tests/reference_impl.py not found: nothing to compare)", ""]
        return
    lines += ["| function | reference [us] | new [us] | speed-up |", "|---|---|---|---|"]
    for name, new, old in cases:
        t_old, t_new = _best_us(old, 200), _best_us(new, 200)
        lines.append(f"| {name} | {t_old:.1f} | {t_new:.1f} | {t_old / t_new:.1f}x |")
    lines.append("")


def _kernel_cases():
    """(name, compiled, numpy) per numba kernel, on one SMF-MPC step's data (mixed config)."""
    try:
        sys.path.insert(0, str(ROOT / "tests"))
        import reference_impl as ref
    except ImportError:
        return None
    from smfbench.estimators import kernels as ek
    from smfbench.estimators.smf import SetMembershipFilter, _sanitise
    from smfbench.estimators.ukf import UnscentedKalmanFilter, bicycle_fx
    from smfbench.mpc import kernels as mk
    from smfbench.mpc import margins
    from smfbench.mpc.problem import StepProblem
    from smfbench.mpc.sqp import SQPController, linearise
    from smfbench.sets import ellipsoid as ell
    from smfbench.sim.model import remainder_bound, rollout

    cfg = load_navigation(CONFIGS / "mixed.yaml")
    w = MPCWeights.from_config(cfg)
    ctrl = resolve_all(cfg)[0]
    obs = np.asarray(cfg.scene.obstacles, float)
    rng = np.random.default_rng(0)
    x0 = np.array([2.0, 1.2, 0.6, 1.0])
    u = np.array([0.1, 0.3])
    y = x0 + np.array([0.05, -0.03, 0.01, 0.02])
    P = np.diag([0.02, 0.02, 0.004, 0.01]) + 0.001
    smf = SetMembershipFilter(x0, [0.01, 0.01, 0.005, 0.02], [0.1, 0.1, 0.05, 0.1], 0.1, 0.5)
    proc = channel_model(cfg.noise.process)
    ukf = UnscentedKalmanFilter(
        x0, proc.covariance(), np.diag([0.1, 0.1, 0.05, 0.1]) ** 2 / 9, bicycle_fx(0.1, 0.5)
    )

    def on(f, fn, *args):
        def run():
            f.center, f.shape = x0.copy(), P.copy()
            fn(*args)

        return run

    F = np.eye(4)
    F[0, 2], F[1, 2], F[0, 3], F[1, 3] = -0.07, 0.07, 0.07, 0.07
    P_lin = F @ P @ F.T
    D = ell.box_outer_diag(remainder_bound(x0, P, w.dt))
    Qd = np.diag(ell.box_outer_shape(np.array([0.01, 0.01, 0.005, 0.02]))).copy()
    u_red = np.column_stack([rng.uniform(-0.2, 0.2, w.Nc), rng.uniform(-0.5, 0.5, w.Nc)])
    pb = StepProblem(w, ctrl, x0, np.zeros(2), np.zeros((w.N, 4)), obs, None)
    sq = SQPController(w, ctrl, obs, cfg.mpc, proc.b, proc.covariance())
    u_nom = pb.expand(u_red)
    x_nom = pb.rollout(u_red)
    A, B, f_nom = linearise(x_nom, u_nom, w.dt, w.wheelbase)
    pb.P_pos = sq.stage_shapes(P, x_nom, A)
    pts = x_nom[1:, :2].copy()
    rargs = (pts, pb.P_pos, obs, w.r_vehicle, 1.0, 1.0, 0.05)
    ref_k = np.column_stack([pts, np.zeros((w.N, 2))])
    aargs = (pb, x_nom, u_red, A, B, f_nom, ref_k)
    P_bad = P.copy()
    P_bad[3, 3] = -1e-6  # the jitter loop runs
    return [
        (
            "SMF time update",
            on(smf, smf.time_update, u),
            on(smf, ref.smf_time_update_perf3, smf, u),
        ),
        (
            "SMF measurement update (4 strips)",
            on(smf, smf.apply_measurement, y),
            on(smf, ref.smf_apply_measurement_perf3, smf, y),
        ),
        (
            "minkowski_sum_diag volume, (F P F') + D (rank 2)",
            lambda: ek.minkowski_sum_diag(P_lin, D, True),
            lambda: ell.minkowski_sum_diag(P_lin, D),
        ),
        (
            "minkowski_sum_diag volume, P + Q_box (rank 4)",
            lambda: ek.minkowski_sum_diag(P_lin, Qd, True),
            lambda: ell.minkowski_sum_diag(P_lin, Qd),
        ),
        ("_sanitise (PD)", lambda: ek.sanitise(P), lambda: _sanitise(P)),
        ("_sanitise (jitter)", lambda: ek.sanitise(P_bad), lambda: _sanitise(P_bad)),
        ("UKF predict", on(ukf, ukf.predict, u), on(ukf, ref.ukf_predict_perf3, ukf, u)),
        ("UKF update", on(ukf, ukf.update, y), on(ukf, ref.ukf_update_perf3, ukf, y)),
        (
            "risk_terms (20 stages x 5 obstacles)",
            lambda: mk.risk_terms(*rargs),
            lambda: margins.risk_terms(*rargs),
        ),
        (
            "rollout + linearise (20 stages)",
            lambda: mk.rollout_linearise(x0, u_nom, np.tan(u_nom[:, 0]), w.dt, w.wheelbase),
            lambda: linearise(rollout(x0, u_nom, w.dt, w.wheelbase), u_nom, w.dt, w.wheelbase),
        ),
        (
            "SQPController._assemble, smf_mpc (risk term included)",
            lambda: sq._assemble(*aargs),
            lambda: sq._assemble_numpy(*aargs),
        ),
    ]


def bench_kernels(lines: list[str]) -> None:
    """Each compiled kernel against the numpy code it replaced, in one process."""
    t0 = time.perf_counter()
    cases = _kernel_cases()
    lines += ["## Compiled kernels against the numpy code (best of 5)", ""]
    if cases is None:
        lines += ["(tests/reference_impl.py not found: nothing to compare)", ""]
        return
    for _, new, old in cases:  # the first calls compile (or load numba's cache)
        new()
        old()
    lines += [f"First calls (compile or cache load): {time.perf_counter() - t0:.1f} s", ""]
    lines += ["| kernel | numpy [us] | compiled [us] | speed-up |", "|---|---|---|---|"]
    for name, new, old in cases:
        t_old, t_new = _best_us(old, 200), _best_us(new, 200)
        lines.append(f"| {name} | {t_old:.1f} | {t_new:.1f} | {t_old / t_new:.1f}x |")
    lines.append("")


OSQP_VARIANTS = {
    "current (check_termination 10, adaptive_rho_interval 50)": ({}, False),
    "shifted x, y warm start": ({}, True),
    "check_termination 5": ({"check_termination": 5}, False),
    "adaptive_rho_interval 25, check_termination 5": (
        {"adaptive_rho_interval": 25, "check_termination": 5},
        False,
    ),
    "adaptive_rho_interval 25, check_termination 5, shifted": (
        {"adaptive_rho_interval": 25, "check_termination": 5},
        True,
    ),
    "rho 0.5": ({"rho": 0.5}, False),
    "no adaptive rho": ({"adaptive_rho": False}, False),
}


def bench_osqp(lines: list[str], episodes: int) -> None:
    """OSQP settings and warm starts, each a shadow backend fed the identical QP sequence.

    The closed loop runs with the configured backend; every QP it solves is also solved by one
    OSQPBackend per variant (its own state and warm start, the same eps), so iterations compare
    on the same problems. CPU time (update + solve) is process time, less disturbed by load.
    """
    from smfbench.mpc.qp import OSQPBackend

    cfg = load_navigation(CONFIGS / "mixed.yaml")
    mp = cfg.mpc
    path = reference_path(cfg)
    w = MPCWeights.from_config(cfg)
    obstacles = np.asarray(cfg.scene.obstacles, float)
    proc, meas = channel_model(cfg.noise.process), channel_model(cfg.noise.measurement)
    ctrls = resolve_all(cfg)
    stats = {v: {c.name: ([], [], [0], []) for c in ctrls} for v in OSQP_VARIANTS}
    for ctrl in ctrls:
        for trial in range(episodes):
            solver = make_solver(cfg, ctrl, w, obstacles, proc, meas)
            shadows = {
                v: OSQPBackend(mp.eps_abs, mp.eps_rel, mp.max_iter, shift, **settings)
                for v, (settings, shift) in OSQP_VARIANTS.items()
            }
            real = solver.backend.solve

            def solve(st, *args, real=real, shadows=shadows, name=ctrl.name):
                out = real(st, *args)
                for v, be in shadows.items():
                    t0 = time.process_time()
                    sol = be.solve(st, *args)
                    its, cpu, fails, du = stats[v][name]
                    cpu.append(1e3 * (time.process_time() - t0))
                    its.append(sol.iterations)
                    fails[0] += not sol.found
                    if sol.found and out.found:
                        du.append(np.max(np.abs(sol.z[st.u0 : st.s0] - out.z[st.u0 : st.s0])))
                return out

            solver.backend.solve = solve
            run_episode(cfg, ctrl, trial, path, solver=solver)
    lines += [
        f"## OSQP settings on the identical QP sequence (mixed, trials 0-{episodes - 1}, "
        f"eps {mp.eps_abs:g})",
        "",
        "Per solve: iterations mean / median / p95, CPU ms (update + solve), failed solves, "
        "median of max |u - u_current| over the plan.",
        "",
        "| variant | " + " | ".join(c.name for c in ctrls) + " |",
        "|---|" + "---|" * len(ctrls),
    ]
    for v, per in stats.items():
        cells = []
        for c in ctrls:
            its, cpu, fails, du = per[c.name]
            it = np.asarray(its, float)
            cells.append(
                f"{it.mean():.1f} / {np.median(it):.0f} / {_pct(it, 95):.0f}, "
                f"{np.mean(cpu):.3f} ms, {fails[0]} failed, du {np.median(du) if du else 0:.0e}"
            )
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    lines.append("")


def record_qps(cfg, episodes: int) -> dict[str, list[list[tuple]]]:
    """The QP sequences of closed-loop episodes (trials 0..episodes-1 of each controller, OSQP
    in the loop): per controller, per episode, every (structure, Pv, q, Av, lo, hi) in order."""
    cfg = cfg.model_copy(update={"mpc": cfg.mpc.model_copy(update={"qp_solver": "osqp"})})
    path = reference_path(cfg)
    w = MPCWeights.from_config(cfg)
    obstacles = np.asarray(cfg.scene.obstacles, float)
    proc, meas = channel_model(cfg.noise.process), channel_model(cfg.noise.measurement)
    out: dict[str, list[list[tuple]]] = {}
    for ctrl in resolve_all(cfg):
        out[ctrl.name] = []
        for trial in range(episodes):
            solver = make_solver(cfg, ctrl, w, obstacles, proc, meas)
            seq: list[tuple] = []
            real = solver.backend.solve

            def solve(st, *args, real=real, seq=seq):
                seq.append((st, *(np.array(a, copy=True) for a in args)))
                return real(st, *args)

            solver.backend.solve = solve
            run_episode(cfg, ctrl, trial, path, solver=solver)
            out[ctrl.name].append(seq)
    return out


def qp_backends(mp) -> dict:
    """Every installed backend by name: a factory of a fresh one (one per episode, as a study
    builds them): osqp and daqp direct, the other qpsolvers solvers through QpsolversBackend."""
    import qpsolvers

    from smfbench.mpc.backends import make_backend

    names = ["osqp"]
    try:
        import daqp  # noqa: F401

        names.append("daqp")
    except ImportError:
        pass
    names += sorted(set(qpsolvers.available_solvers) - {"osqp", "daqp"})
    return {n: (lambda n=n: make_backend(n, mp.eps_abs, mp.eps_rel, mp.max_iter)) for n in names}


def _qp_cost_violation(st, z, Pv, q, Av, lo, hi) -> tuple[float, float]:
    """The sparse QP's cost 1/2 z'Pz + q'z and its largest bound violation at z."""
    P = st.P.csc(Pv)
    Pz = P @ z + P.T @ z - P.diagonal() * z  # P stored upper-triangular
    Az = st.A.csc(Av) @ z
    viol = max(float(np.max(lo - Az)), float(np.max(Az - hi)), 0.0)
    return 0.5 * float(z @ Pz) + float(q @ z), viol


def bench_backends(lines: list[str], targets: Targets, episodes: int) -> None:
    """Every installed QP backend on the identical recorded QP sequences of the mixed study.

    The sequences are recorded with OSQP in the loop; each backend then solves each episode's
    sequence in order with its own fresh state (its warm or hot starts as in a study), the
    backends taking turns episode by episode in one process (interleaved QP by QP, each would
    run on caches the others had just filled) so that load drifts hit them alike. Time per
    solve is the CPU (process) time of the backend's solve() (for daqp: condensing, DAQP's
    update and solve, the states and slacks recovered), less disturbed by other processes than
    wall time (given too); the cost gap is (J - J_osqp) / max(1, |J_osqp|) on the sparse QP.
    """
    cfg = load_navigation(CONFIGS / "mixed.yaml")
    seqs = record_qps(cfg, episodes)
    makers = qp_backends(cfg.mpc)
    n_qp = sum(len(s) for per in seqs.values() for s in per)
    lines += [
        f"## QP backends on the recorded QP sequences (mixed, trials 0-{episodes - 1}, "
        f"{n_qp} QPs, 1 process)",
        "",
        "Per solve: CPU ms median / p95 of the backend's whole solve (daqp: condensing included;"
        " of it, DAQP's own update + solve), wall ms of the whole solve, iterations median / "
        "p95, relative cost gap to OSQP median / max (negative: lower cost), largest "
        "constraint violation, failed solves.",
        "",
        "| controller | backend | QPs | solve CPU median / p95 [ms] | DAQP part CPU [ms] |"
        " solve wall median / p95 [ms] | iterations median / p95 | cost gap median / max |"
        " max violation | failed |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, per in seqs.items():
        res = {
            b: {"ms": [], "wall": [], "dq": [], "it": [], "J": [], "viol": [], "fail": 0}
            for b in makers
        }
        for seq in per:
            for b, mk in makers.items():
                be, r, zs = mk(), res[b], []
                if hasattr(be, "cpu_clock"):
                    be.cpu_clock = True  # DAQP's own part timed in CPU time
                for st, *args in seq:  # solves only: the costs after, not to stir the caches
                    c0 = time.process_time()
                    sol = be.solve(st, *args)
                    r["ms"].append(1e3 * (time.process_time() - c0))
                    r["wall"].append(sol.solve_ms)
                    r["it"].append(sol.iterations)
                    if hasattr(be, "last_solver_cpu_ms"):
                        r["dq"].append(be.last_solver_cpu_ms)
                    zs.append(sol.z if sol.found else None)
                for (st, *args), z in zip(seq, zs, strict=True):
                    J, v = _qp_cost_violation(st, z, *args) if z is not None else (np.nan, np.nan)
                    r["fail"] += z is None
                    r["J"].append(J)
                    r["viol"].append(v)
        J0 = np.asarray(res["osqp"]["J"], float)
        for b, r in res.items():
            gap = (np.asarray(r["J"], float) - J0) / np.maximum(1.0, np.abs(J0))
            ok = np.isfinite(gap)
            dq = f"{_pair(r['dq'])}" if r["dq"] else "-"
            lines.append(
                f"| {name} | {b} | {len(r['ms'])} | {_pair(r['ms'])} | {dq} | {_pair(r['wall'])} | "
                f"{_pct(r['it'], 50):.0f} / {_pct(r['it'], 95):.0f} | "
                f"{np.median(gap[ok]):.1e} / {np.max(gap[ok]):.1e} | "
                f"{np.nanmax(r['viol']):.1e} | {r['fail']} |"
            )
            if b == "daqp":
                targets.add(
                    f"{name}: daqp solve CPU median [ms] (backends)",
                    _pct(r["ms"], 50),
                    DENSE_MEDIAN_MS,
                    "{:.3f}",
                )
                targets.add(
                    f"{name}: daqp solve CPU p95 [ms] (backends)",
                    _pct(r["ms"], 95),
                    DENSE_P95_MS,
                    "{:.3f}",
                )
    lines.append("")


def bench_planner(lines: list[str], targets: Targets) -> None:
    """Wall time of the scene's shortest path (A* on a 0.05 m grid plus shortcuts), best of 3."""
    from smfbench.sim.planner import shortest_path

    cfg = load_navigation(CONFIGS / "mixed.yaml")
    sc = cfg.scene
    args = (
        np.asarray(sc.start[:2]),
        np.asarray(sc.goal),
        np.asarray(sc.obstacles, float),
        sc.vehicle_radius + sc.safety_margin,
        sc.workspace,
        sc.planner_resolution,
    )
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        shortest_path(*args)
        best = min(best, time.perf_counter() - t0)
    lines += [
        "## Planner",
        "",
        f"Shortest path of the mixed scene at {sc.planner_resolution} m: **{best:.3f} s** "
        "(best of 3).",
        "",
    ]
    targets.add("scene path planned [s]", best, PLANNER_TARGET_S, "{:.3f}")


class _Comparing:
    """Wraps the closed-loop SQP controller; at chosen steps also solves the same problem by SLSQP
    from the same warm start (the previous plan shifted), timing both and comparing costs."""

    def __init__(self, sq, sl, every: int) -> None:
        self.sq, self.sl, self.every, self.k = sq, sl, every, 0
        self.rows: list[tuple[float, float, float]] = []

    def __getattr__(self, name):
        return getattr(self.sq, name)

    def control(self, x, P, u_prev, ref, generators=None):
        compare = self.k % self.every == 0
        self.k += 1
        if compare:
            self.sl.u_plan = None if self.sq.u_plan is None else self.sq.u_plan.copy()
        t0 = time.perf_counter()
        res = self.sq.control(x, P, u_prev, ref, generators)
        t_sqp = 1e3 * (time.perf_counter() - t0)
        if compare and not res.qp_failed:
            t0 = time.perf_counter()
            res2 = self.sl.control(x, P, u_prev, ref, generators)
            t_nlp = 1e3 * (time.perf_counter() - t0)
            j1, j2 = res.problem.cost(self.sq.u_plan), res2.problem.cost(self.sl.u_plan)
            self.rows.append((t_sqp, t_nlp, (j1 - j2) / max(abs(j2), 1e-9)))
        return res


def bench_slsqp(lines: list[str], n_states: int) -> None:
    """SQP-OSQP (1 and 3 iterations) vs SLSQP on the same closed-loop steps and warm starts."""
    cfg = load_navigation(CONFIGS / "mixed.yaml")
    path = reference_path(cfg)
    w = MPCWeights.from_config(cfg)
    obstacles = np.asarray(cfg.scene.obstacles, float)
    proc = channel_model(cfg.noise.process, cfg.model.dt)
    meas = channel_model(cfg.noise.measurement, cfg.model.dt)
    lines += [
        f"## SQP-OSQP vs SLSQP (maxiter {cfg.mpc.slsqp_maxiter}) on the same closed-loop "
        f"steps (~{n_states} per controller, trial 0 of mixed)",
        "",
        "Cost gap = (J_sqp - J_slsqp) / J_slsqp of the exact nonlinear MPC cost; negative: "
        "SQP found the lower cost.",
        "",
        "| controller | SQP iters | SQP median [ms] | SLSQP median [ms] | speed-up |"
        " cost gap median | cost gap p90 | SQP better or equal |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for ctrl in resolve_all(cfg):
        for iters in (1, 3):
            c = cfg.model_copy(update={"mpc": cfg.mpc.model_copy(update={"sqp_iterations": iters})})
            sq = make_solver(c, ctrl, w, obstacles, proc, meas)
            sl = SLSQPController(w, ctrl, obstacles, cfg.mpc, proc.b, proc.covariance())
            cmp = _Comparing(sq, sl, every=max(150 // n_states, 1))
            run_episode(c, ctrl, 0, path, solver=cmp)
            t_sqp, t_nlp, gaps = (np.asarray(v) for v in zip(*cmp.rows, strict=True))
            lines.append(
                f"| {ctrl.name} | {iters} | {np.median(t_sqp):.2f} | {np.median(t_nlp):.1f} | "
                f"{np.median(t_nlp) / np.median(t_sqp):.0f}x | {100 * np.median(gaps):+.2f}% | "
                f"{100 * np.percentile(gaps, 90):+.2f}% | {int((gaps <= 1e-6).sum())}/{len(gaps)} |"
            )
    lines.append("")


def bench_filter(lines: list[str], targets: Targets, jobs: int) -> None:
    """Wall time of the filter study and time per SMF / UKF step."""
    cfg = load_filter(CONFIGS / "filter.yaml")
    out = Path(tempfile.mkdtemp())
    t0 = time.perf_counter()
    summary = run_filter_study(cfg, out, RunOptions(jobs=jobs, progress=False))
    wall = time.perf_counter() - t0
    shutil.rmtree(out)
    per = summary.groupby("filter")["step_us_mean"].mean()
    ratio = float(per["smf"] / per["ukf"])
    lines += [
        "## Filter study",
        "",
        f"`smfbench filter configs/filter.yaml` ({cfg.trials} trials x "
        f"{len(cfg.noise_types)} noises x 2 filters x {cfg.steps} steps, {jobs} jobs): "
        f"**{wall:.1f} s** wall; per step: SMF {per['smf']:.0f} us, UKF {per['ukf']:.0f} us "
        f"(predict + update), ratio SMF / UKF **{ratio:.2f}**.",
        "",
    ]
    n_steps = cfg.trials * len(cfg.noise_types) * cfg.steps  # per filter
    smf_s, ukf_s = (1e-6 * n_steps * float(per[f]) for f in ("smf", "ukf"))
    other = max(jobs * wall - smf_s - ukf_s, 0.0)
    at_target = (ukf_s * (1.0 + FILTER_RATIO_TARGET) + other) / jobs
    lines += [
        f"Core-seconds ({jobs} jobs x {wall:.1f} s = {jobs * wall:.0f}): SMF {smf_s:.1f}, UKF "
        f"{ukf_s:.1f}, other (noise, simulation, metrics, workers) {other:.1f}. With the SMF at "
        f"{FILTER_RATIO_TARGET}x the UKF (the ratio target) and the UKF as it is, the study "
        f"would take **{at_target:.1f} s** (target {FILTER_STUDY_TARGET_S:.0f} s).",
        "",
    ]
    targets.add("filter study: SMF step / UKF step", ratio, FILTER_RATIO_TARGET)
    if jobs == 2:
        targets.add("filter study wall on 2 jobs [s]", wall, FILTER_STUDY_TARGET_S, "{:.1f}")


def bench_studies(lines: list[str], targets: Targets, jobs: int, trials: int | None) -> None:
    """Wall time of the full paper study (3 configs x 3 controllers x trials), OSQP's and, when
    daqp is installed, daqp's after it (the per-step means and the budget: OSQP's)."""
    for backend in _installed_direct_backends():
        _bench_study(lines, targets, jobs, trials, backend)


def _bench_study(
    lines: list[str], targets: Targets, jobs: int, trials: int | None, backend: str
) -> None:
    lines += [
        f"## Navigation studies (mpc.qp_solver {backend})",
        "",
        "| config | trials | jobs | wall [s] | trials/s |",
        "|---|---|---|---|---|",
    ]
    total = 0.0
    mixed = None
    tables = []
    for name in ("gaussian", "uniform", "mixed"):
        sets = [f"mpc.qp_solver={backend}", *([f"trials={trials}"] if trials else [])]
        cfg = load_navigation(CONFIGS / f"{name}.yaml", sets)
        out = Path(tempfile.mkdtemp())
        t0 = time.perf_counter()
        run_study(cfg, out, RunOptions(jobs=jobs, progress=False))
        wall = time.perf_counter() - t0
        tables.append(pd.read_parquet(out / "trials.parquet"))
        if name == "mixed":
            mixed = tables[-1]
        shutil.rmtree(out)
        total += wall
        lines.append(f"| {name} | {cfg.trials} | {jobs} | {wall:.1f} | {cfg.trials / wall:.2f} |")
    lines += [
        "",
        f"Full study (3 configs x 3 controllers, {backend}): **{total:.1f} s** on {jobs} jobs.",
        "",
    ]
    if backend != "osqp":
        return
    lines += study_budget(pd.concat(tables, ignore_index=True), total, jobs)
    if mixed is not None:
        lines += [
            "Per-step means of the mixed study (medians over trials, ms):",
            "",
            "| controller | estimator | QP build | QP solve | ratio |",
            "|---|---|---|---|---|",
        ]
        for ctrl, g in mixed.groupby("controller", sort=True):
            e, b, s = (g[c].median() for c in ("estimator_ms_mean", "build_ms_mean", "qp_ms_mean"))
            r = float(
                (
                    (g["estimator_ms_mean"] + g["build_ms_mean"] + g["qp_ms_mean"])
                    / g["qp_ms_mean"]
                ).median()
            )
            lines.append(f"| {ctrl} | {e:.3f} | {b:.3f} | {s:.3f} | {r:.2f} |")
            targets.add(
                f"{ctrl}: (estimator + build + solve) / solve (mixed study)", r, RATIO_TARGET
            )
        lines.append("")
    if jobs == 2 and not trials:
        targets.add("full study wall on 2 jobs [s]", total, FULL_STUDY_TARGET_S, "{:.1f}")


def study_budget(trials: pd.DataFrame, wall: float, jobs: int) -> list[str]:
    """Where the full study's core-seconds go, and the wall time the ratio target would allow.

    Each trial row holds per-step means and its step count: their products are the seconds
    spent in OSQP (update + solve) and in the estimator + QP build; the rest of jobs x wall
    (simulation, planner, logging, worker start) is "other". At the ratio target r the estimator
    + build cost (r - 1) x the solve, so the study cannot take less than
    (r x solve + other) / jobs unless OSQP's own time or "other" shrinks.
    """
    n = trials["steps"].fillna(0)
    solve = float((trials["qp_ms_mean"] * n).sum()) / 1e3
    around = float(((trials["estimator_ms_mean"] + trials["build_ms_mean"]) * n).sum()) / 1e3
    other = max(jobs * wall - solve - around, 0.0)
    at_target = (RATIO_TARGET * solve + other) / jobs
    return [
        f"Core-seconds of the full study ({jobs} jobs x {wall:.1f} s = {jobs * wall:.0f}): "
        f"OSQP update + solve {solve:.0f}, estimator + QP build {around:.0f}, other "
        f"(simulation, planner, logging, workers) {other:.0f}. With estimator + build at "
        f"{RATIO_TARGET - 1:.1f}x the solve (the ratio target) the study would take "
        f"**{at_target:.0f} s**; with estimator + build free, {(solve + other) / jobs:.0f} s "
        f"(target {FULL_STUDY_TARGET_S:.0f} s).",
        "",
    ]


def bench_sweep(lines: list[str], jobs: int, trials: int) -> None:
    """A sweep of `trials` trials in all, with loky and a LocalCluster; main-process peak RSS."""
    from smfbench.studies.distributed import dask_client
    from smfbench.studies.grid import run_sweep

    probs = [0.0, 0.02, 0.05, 0.1, 0.2]
    per_point = max(trials // len(probs), 1)
    lines += [
        f"## Sweep of {per_point * len(probs)} trials (outlier_prob = {probs}, smf_mpc "
        "and ukf_mpc)",
        "",
        "| backend | wall [s] | main-process peak RSS [MiB] |",
        "|---|---|---|",
    ]
    for backend in ("loky", "dask"):
        out = Path(tempfile.mkdtemp())
        extra = ["controllers=[smf_mpc,ukf_mpc]"]
        t0 = time.perf_counter()
        items = ["noise.measurement.outlier_prob=" + ",".join(map(str, probs))]
        if backend == "dask":
            with dask_client(None, jobs):
                run_sweep(
                    CONFIGS / "mixed.yaml",
                    items,
                    out,
                    RunOptions(
                        jobs=jobs,
                        trials=per_point,
                        resume=False,
                        backend="dask",
                        progress=False,
                        overrides=extra,
                    ),
                )
        else:
            run_sweep(
                CONFIGS / "mixed.yaml",
                items,
                out,
                RunOptions(
                    jobs=jobs,
                    trials=per_point,
                    resume=False,
                    backend="loky",
                    progress=False,
                    overrides=extra,
                ),
            )
        wall = time.perf_counter() - t0
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        shutil.rmtree(out)
        lines.append(f"| {backend} | {wall:.1f} | {rss:.0f} |")
    lines.append("")


def bench_test(lines: list[str], targets: Targets) -> None:
    """Wall time of `make test` as a newcomer runs it: no CI variable, full trial counts."""
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "SMFBENCH_TEST_TRIALS")}
    t0 = time.perf_counter()
    proc = subprocess.run(
        ["make", "--no-print-directory", "test"], cwd=ROOT, env=env, capture_output=True, text=True
    )
    wall = time.perf_counter() - t0
    tail = (proc.stdout.strip().splitlines() or ["(no output)"])[-1]
    lines += [
        "## make test (no CI variable)",
        "",
        f"**{wall:.1f} s** wall, exit code {proc.returncode}; last line: `{tail}`",
        "",
    ]
    targets.add("make test without CI [s]", wall, TEST_TARGET_S, "{:.0f}")


def speed_probe() -> float:
    """Seconds of a fixed job (matmuls and a Python loop), best of 3. This VM's speed drifts
    (one session measured the same code up to 1.6x slower for minutes): compare timings from runs
    whose probes agree."""
    a = np.random.default_rng(0).random((300, 300))
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(200):
            a @ a
        s = 0
        for i in range(3_000_000):
            s += i
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    """Run the chosen sections and write the report."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--section", default=DEFAULT_SECTIONS, help=f"comma list of {ALL_SECTIONS}")
    ap.add_argument("--trials", type=int, default=None, help="trials per navigation study")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--episodes", type=int, default=5, help="trials per controller in `steps`")
    ap.add_argument("--states", type=int, default=15)
    ap.add_argument("--sweep-trials", type=int, default=2000)
    args = ap.parse_args()
    sections = ALL_SECTIONS if args.section == "all" else tuple(args.section.split(","))
    unknown = sorted(set(sections) - set(ALL_SECTIONS))
    if unknown:
        sys.exit(f"bench.py: --section: unknown {', '.join(unknown)} (choose from {ALL_SECTIONS})")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [
        "# smfbench benchmarks",
        "",
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M')}, load average at "
        f"start {load:.2f}, machine-speed probe {speed_probe():.2f} s",
        "",
    ]
    targets = Targets()
    if "steps" in sections:
        bench_steps(lines, targets, args.episodes)
    if "safety" in sections:
        bench_safety(lines, targets, args.episodes)
    if "kernels" in sections:
        bench_kernels(lines)
    if "hotspots" in sections:
        bench_hotspots(lines)
    if "osqp" in sections:
        bench_osqp(lines, min(args.episodes, 3))
    if "backends" in sections:
        bench_backends(lines, targets, min(args.episodes, 5))
    if "planner" in sections:
        bench_planner(lines, targets)
    if "slsqp" in sections:
        bench_slsqp(lines, args.states)
    if "filter" in sections:
        bench_filter(lines, targets, args.jobs)
    if "studies" in sections:
        bench_studies(lines, targets, args.jobs, args.trials)
    if "sweep" in sections:
        bench_sweep(lines, args.jobs, args.sweep_trials)
    if "test" in sections:
        bench_test(lines, targets)
    lines += targets.lines()
    text = "\n".join(lines) + "\n"
    print(text)
    (ROOT / "benchmarks" / "last_run.md").write_text(text)


if __name__ == "__main__":
    main()
