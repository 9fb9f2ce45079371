"""Section kernels: each compiled numba kernel against the numpy code it replaced, on one
SMF-MPC step's data (mixed config), in one process, and the first calls' compile time."""

from __future__ import annotations

import time

import numpy as np

from .common import CONFIGS, best_us, reference_impl


def run() -> dict:
    """The first calls (compile or cache load), then best of 5 of 200 calls each."""
    t0 = time.perf_counter()
    cases = _kernel_cases()
    if cases is None:
        return {"rows": None, "targets": []}
    for _, new, old in cases:  # the first calls compile (or load numba's cache)
        new()
        old()
    first_s = time.perf_counter() - t0
    rows = []
    for name, new, old in cases:
        t_old, t_new = best_us(old, 200), best_us(new, 200)
        rows.append({"kernel": name, "numpy_us": t_old, "compiled_us": t_new})
    return {"first_calls_s": first_s, "rows": rows, "targets": []}


def _kernel_cases():
    """(name, compiled, numpy) per numba kernel, on one SMF-MPC step's data (mixed config)."""
    ref = reference_impl()
    if ref is None:
        return None
    from smfbench.config import load_navigation
    from smfbench.estimators import kernels as ek
    from smfbench.estimators.smf import SetMembershipFilter, _sanitise
    from smfbench.estimators.ukf import UnscentedKalmanFilter, bicycle_fx
    from smfbench.mpc import kernels as mk
    from smfbench.mpc import margins
    from smfbench.mpc.controllers import resolve_all
    from smfbench.mpc.problem import MPCWeights, StepProblem
    from smfbench.mpc.sqp import SQPController, linearise
    from smfbench.sets import ellipsoid as ell
    from smfbench.sim.model import remainder_bound, rollout
    from smfbench.sim.noise import channel_model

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
