"""Section steps: median and p95 per control step of each controller and backend, split into
its three parts (the QP solve: OSQP's update + solve; daqp's condensing + update + solve)."""

from __future__ import annotations

import numpy as np

from .common import (
    CONFIGS,
    RATIO_TARGET,
    counting,
    installed_direct_backends,
    median_p95,
    pct,
    target,
)


def run(episodes: int) -> dict:
    """Trials 0..episodes-1 of the mixed scene per controller and direct backend, 1 process."""
    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve_all
    from smfbench.mpc.problem import MPCWeights
    from smfbench.sim.noise import channel_model
    from smfbench.studies.episode import make_solver, reference_path, run_episode

    cfg0 = load_navigation(CONFIGS / "mixed.yaml")
    path = reference_path(cfg0)
    w = MPCWeights.from_config(cfg0)
    obstacles = np.asarray(cfg0.scene.obstacles, float)
    proc, meas = channel_model(cfg0.noise.process), channel_model(cfg0.noise.measurement)
    rows, targets = [], []
    for ctrl in resolve_all(cfg0):
        for backend in installed_direct_backends():
            mp = cfg0.mpc.model_copy(update={"qp_solver": backend})
            cfg = cfg0.model_copy(update={"mpc": mp})
            est, build, solve, iters, ratios = [], [], [], [], []
            for trial in range(episodes):
                solver = make_solver(cfg, ctrl, w, obstacles, proc, meas)
                counted = counting(solver)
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
            rows.append(
                {
                    "controller": ctrl.name,
                    "backend": backend,
                    "steps": len(total),
                    "estimator_ms": median_p95(est),
                    "build_ms": median_p95(build),
                    "solve_ms": median_p95(solve),
                    "step_ms": median_p95(total),
                    "iterations": [float(it.mean()), float(np.median(it)), pct(it, 95)],
                    "ratio": ratio,
                }
            )
            if backend == "osqp":
                targets.append(
                    target(
                        f"{ctrl.name}: (estimator + build + solve) / solve (steps)",
                        ratio,
                        RATIO_TARGET,
                    )
                )
    return {"episodes": episodes, "rows": rows, "targets": targets}
