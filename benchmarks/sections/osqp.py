"""Section osqp: OSQP settings and warm starts on the identical QP sequence of closed-loop
episodes of the mixed scene."""

from __future__ import annotations

import time

import numpy as np

from .common import CONFIGS, pct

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


def run(episodes: int) -> dict:
    """OSQP settings and warm starts, each a shadow backend fed the identical QP sequence.

    The closed loop runs with the configured backend; every QP it solves is also solved by one
    OSQPBackend per variant (its own state and warm start, the same eps), so iterations compare
    on the same problems. CPU time (update + solve) is process time, less disturbed by load.
    """
    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve_all
    from smfbench.mpc.problem import MPCWeights
    from smfbench.mpc.qp import OSQPBackend
    from smfbench.sim.noise import channel_model
    from smfbench.studies.episode import make_solver, reference_path, run_episode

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
    table = {}
    for v, per in stats.items():
        table[v] = {}
        for c in ctrls:
            its, cpu, fails, du = per[c.name]
            it = np.asarray(its, float)
            table[v][c.name] = {
                "iterations": [float(it.mean()), float(np.median(it)), pct(it, 95)],
                "cpu_ms": float(np.mean(cpu)),
                "failed": int(fails[0]),
                "du": float(np.median(du)) if du else 0.0,
            }
    return {
        "episodes": episodes,
        "eps_abs": mp.eps_abs,
        "controllers": [c.name for c in ctrls],
        "variants": table,
        "targets": [],
    }
