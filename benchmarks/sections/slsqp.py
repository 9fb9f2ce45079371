"""Section slsqp: SQP-OSQP (1 and 3 iterations) against SLSQP on the same closed-loop steps
and warm starts (trial 0 of the mixed scene), time and the exact nonlinear cost."""

from __future__ import annotations

import time

import numpy as np

from .common import CONFIGS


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


def run(n_states: int) -> dict:
    """About n_states compared steps per controller and SQP iteration count."""
    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve_all
    from smfbench.mpc.problem import MPCWeights
    from smfbench.mpc.slsqp import SLSQPController
    from smfbench.sim.noise import channel_model
    from smfbench.studies.episode import make_solver, reference_path, run_episode

    cfg = load_navigation(CONFIGS / "mixed.yaml")
    path = reference_path(cfg)
    w = MPCWeights.from_config(cfg)
    obstacles = np.asarray(cfg.scene.obstacles, float)
    proc = channel_model(cfg.noise.process, cfg.model.dt)
    meas = channel_model(cfg.noise.measurement, cfg.model.dt)
    rows = []
    for ctrl in resolve_all(cfg):
        for iters in (1, 3):
            c = cfg.model_copy(update={"mpc": cfg.mpc.model_copy(update={"sqp_iterations": iters})})
            sq = make_solver(c, ctrl, w, obstacles, proc, meas)
            sl = SLSQPController(w, ctrl, obstacles, cfg.mpc, proc.b, proc.covariance())
            cmp = _Comparing(sq, sl, every=max(150 // n_states, 1))
            run_episode(c, ctrl, 0, path, solver=cmp)
            t_sqp, t_nlp, gaps = (np.asarray(v) for v in zip(*cmp.rows, strict=True))
            rows.append(
                {
                    "controller": ctrl.name,
                    "sqp_iterations": iters,
                    "sqp_median_ms": float(np.median(t_sqp)),
                    "slsqp_median_ms": float(np.median(t_nlp)),
                    "gap_median": float(np.median(gaps)),
                    "gap_p90": float(np.percentile(gaps, 90)),
                    "sqp_better_or_equal": int((gaps <= 1e-6).sum()),
                    "compared": len(gaps),
                }
            )
    return {
        "states": n_states,
        "slsqp_maxiter": cfg.mpc.slsqp_maxiter,
        "rows": rows,
        "targets": [],
    }
