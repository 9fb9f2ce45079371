"""Per-step failure diagnostics of one closed-loop run: what the MPC asked for, what it got.

A StepProbe is handed to run_episode as its `probe`; it only reads the controller's state (the
last linearisation point and QP solution, the step's problem and margins) and the estimator's,
so the run is bit for bit the run without it. `table()` joins what it saw with the true states
of the log. Column meanings: docs/causes.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from smfbench.mpc.margins import normals
from smfbench.sim.model import step_one

SLACK_TOL_M = 1e-3  # a slack above this is a planned violation (OSQP's eps_abs is 1e-4)
ERROR_TOL_M = 1e-9  # the error along n exceeds the margin by more than rounding


@dataclass
class _Step:
    k: int
    x_true: np.ndarray  # (4,) true state at k
    x_est: np.ndarray  # (4,) estimate the plan starts from
    u: np.ndarray  # (2,) applied input
    u_prev: np.ndarray  # (2,) the input applied before (its steering bounds the rate)
    qp_failed: bool
    status: str
    iterations: int
    fallback: str  # "none" | "shifted_plan" | "brake"
    n1: np.ndarray | None = None  # (J, 2) stage-1 normals of the half-planes
    m1: np.ndarray | None = None  # (J,) stage-1 margins along them
    s1: np.ndarray | None = None  # (J,) stage-1 slacks (zeros on a failure)
    s_max: np.ndarray | None = None  # (J,) largest slack over the horizon per obstacle
    f_hat: np.ndarray | None = None  # (4,) the model's successor of the estimate under u


@dataclass
class StepProbe:
    """Collects the diagnostics of each control step (see run_episode's `probe`)."""

    obstacles: np.ndarray  # (J, 3)
    r_vehicle: float
    safety_margin: float
    goal: np.ndarray  # (2,)
    dt: float
    wheelbase: float
    steps: list[_Step] = field(default_factory=list)
    _u_prev: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @classmethod
    def for_config(cls, cfg) -> StepProbe:
        """A probe for one trial's (concrete) config."""
        sc, m = cfg.scene, cfg.model
        return cls(
            np.asarray(sc.obstacles, float).reshape(-1, 3),
            float(sc.vehicle_radius),
            float(sc.safety_margin),
            np.asarray(sc.goal, float),
            float(m.dt),
            float(m.wheelbase),
        )

    def __call__(self, k: int, x: np.ndarray, est, res, solver) -> None:
        sol = getattr(solver, "last_sol", None)
        x_nom = getattr(solver, "last_x_nom", None)
        fallback = "none"
        if res.qp_failed:
            fallback = "shifted_plan" if getattr(solver, "u_plan", None) is not None else "brake"
        x_est = np.asarray(est.center, float).copy()
        step = _Step(
            k,
            np.asarray(x, float).copy(),
            x_est,
            np.asarray(res.u, float).copy(),
            self._u_prev,
            bool(res.qp_failed),
            "" if sol is None else str(sol.status),
            0 if sol is None else int(sol.iterations),
            fallback,
        )
        self._u_prev = step.u
        J = len(self.obstacles)
        if J and res.problem is not None and x_nom is not None:
            n = normals(np.asarray(x_nom)[1:, :2], self.obstacles)  # (N, J, 2)
            m = res.problem.margins(n)  # (N, J)
            N = n.shape[0]
            if res.qp_failed or sol is None or sol.z is None:
                s = np.zeros((N, J))
            else:
                st = solver.st
                s = np.asarray(sol.z[st.s0 : st.s0 + st.ns]).reshape(N, -1)[:, :J]  # walls last
                s = np.maximum(s, 0.0)
            step.n1, step.m1, step.s1, step.s_max = n[0].copy(), m[0].copy(), s[0], s.max(axis=0)
            step.f_hat = step_one(x_est, step.u, self.dt, self.wheelbase)
        self.steps.append(step)

    def table(self, true: np.ndarray):
        """Per control step k: the diagnostics with the true next position p_{k+1} of `true`.

        true (K+1, 4) are the true states of the log (row k+1 follows the input of step k).
        The obstacle of a row is the one nearest the true next position.
        """
        import pandas as pd

        true = np.asarray(true, float)
        o, rv, sm = self.obstacles, self.r_vehicle, self.safety_margin
        rows = []
        for st in self.steps:
            nxt = true[st.k + 1] if st.k + 1 < len(true) else st.x_true
            row = {
                "step": st.k,
                "true_px": st.x_true[0],
                "true_py": st.x_true[1],
                "true_theta": st.x_true[2],
                "true_v": st.x_true[3],
                "est_px": st.x_est[0],
                "est_py": st.x_est[1],
                "est_v": st.x_est[3],
                "u_delta": st.u[0],
                "u_a": st.u[1],
                "u_delta_prev": st.u_prev[0],
                "goal_distance_m": float(np.hypot(*(st.x_true[:2] - self.goal))),
                "qp_failed": st.qp_failed,
                "qp_status": st.status,
                "qp_iterations": st.iterations,
                "fallback": st.fallback,
            }
            if st.n1 is not None:
                d_next = np.linalg.norm(nxt[:2] - o[:, :2], axis=1) - o[:, 2]
                j = int(np.argmin(d_next))
                oj = o[j, :2]
                base = o[j, 2] + rv
                n1 = st.n1[j]
                err = st.x_true[:2] - st.x_est[:2]
                row.update(
                    {
                        "obstacle": j,
                        "slack_stage1_m": float(st.s1[j]),
                        "slack_horizon_m": float(st.s_max[j]),
                        "slack_max_m": float(st.s_max.max()),
                        "slack_obstacle": int(np.argmax(st.s_max)),
                        "margin_m": float(st.m1[j]),
                        # > 0: the truth lies nearer the obstacle than the estimate, along n
                        "error_normal_m": float(-(err @ n1)),
                        "required_clearance_m": float(sm + st.m1[j]),
                        "next_halfplane_clearance_m": float(n1 @ (nxt[:2] - oj) - base),
                        "next_clearance_m": float(np.linalg.norm(nxt[:2] - oj) - base),
                        # the model's own successor of the estimate against the half-plane
                        "model_halfplane_m": float(n1 @ (st.f_hat[:2] - oj) - base - sm - st.m1[j]),
                    }
                )
                row["margin_exceeded"] = row["error_normal_m"] > row["margin_m"] + ERROR_TOL_M
            rows.append(row)
        return pd.DataFrame(rows)

    def margins_at(self, k: int) -> np.ndarray | None:
        """The stage-1 margins (J,) of control step k, if it had a plan."""
        return self.steps[k].m1 if k < len(self.steps) else None
