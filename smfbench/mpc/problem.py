"""One control step's MPC problem: data, rollout and exact nonlinear cost (SQP and SLSQP)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smfbench.mpc.controllers import Controller
from smfbench.mpc.kernels import risk_terms as kernel_risk_terms
from smfbench.mpc.margins import normals, support_margins, zonotope_support_margins
from smfbench.mpc.zkernels import zonotope_risk_terms  # compiled, bit for bit margins' own
from smfbench.sim.model import rollout, wrap_angle


@dataclass
class MPCWeights:
    """Cost weights and bounds of the MPC (from config.MPCParams and config.ModelParams)."""

    N: int
    Nc: int
    Q: np.ndarray  # (4,)
    R: np.ndarray  # (2,)
    Rd: np.ndarray  # (2,)
    terminal_factor: float
    slack_linear: float
    slack_quadratic: float
    dt: float
    wheelbase: float
    delta_max: float
    accel_max: float
    v_min: float
    v_max: float
    delta_rate_max: float
    r_vehicle: float
    safety_margin: float

    @classmethod
    def from_config(cls, cfg) -> MPCWeights:
        """From a NavigationConfig."""
        m, mp, sc = cfg.model, cfg.mpc, cfg.scene
        return cls(
            N=mp.horizon,
            Nc=mp.control_horizon,
            Q=np.array(mp.Q, float),
            R=np.array(mp.R, float),
            Rd=np.array(mp.Rd, float),
            terminal_factor=mp.terminal_factor,
            slack_linear=mp.slack_linear,
            slack_quadratic=mp.slack_quadratic,
            dt=m.dt,
            wheelbase=m.wheelbase,
            delta_max=m.delta_max,
            accel_max=m.accel_max,
            v_min=m.v_min,
            v_max=m.v_max,
            delta_rate_max=m.delta_rate_max,
            r_vehicle=sc.vehicle_radius,
            safety_margin=sc.safety_margin,
        )

    def stage_Q(self) -> np.ndarray:
        """State weights per stage k = 1..N (N, 4); the last is the terminal weight."""
        Qs = np.tile(self.Q, (self.N, 1))
        Qs[-1] = self.terminal_factor * self.Q
        return Qs


@dataclass
class StepProblem:
    """Everything one control step optimises over, frozen at the linearisation point."""

    w: MPCWeights
    ctrl: Controller
    x0: np.ndarray  # (4,) estimate the plan starts from
    u_prev: np.ndarray  # (2,) input applied at the previous step
    ref: np.ndarray  # (N, 4) reference for stages 1..N
    obstacles: np.ndarray  # (J, 3)
    P_pos: np.ndarray  # (N, 2, 2) position shapes per stage (the margins' and risk's sets)
    G_pos: np.ndarray | None = None  # (N, 2, m) zonotope position generators (zonotopic SMF)

    def expand(self, u_red: np.ndarray) -> np.ndarray:
        """Held inputs: (Nc, 2) -> (N, 2)."""
        idx = np.minimum(np.arange(self.w.N), self.w.Nc - 1)
        return u_red[idx]

    def rollout(self, u_red: np.ndarray) -> np.ndarray:
        """States x_0..x_N (N+1, 4) under the exact model."""
        return rollout(self.x0, self.expand(u_red), self.w.dt, self.w.wheelbase)

    def margins(self, n: np.ndarray) -> np.ndarray:
        """Controller margins m_kj (N, J) for unit normals n (N, J, 2)."""
        c = self.ctrl
        s = float(c.margin_scale)  # x * 1.0 is x: the default leaves every margin bit for bit
        if c.margin in ("support", "tube") and self.G_pos is not None:
            return s * zonotope_support_margins(self.G_pos, n)
        if c.margin == "support":
            return support_margins(self.P_pos, n, 1.0 * s)
        if c.margin == "sigma":
            return support_margins(self.P_pos, n, c.kappa_sigma * s)
        if c.margin == "constant":
            return np.full(n.shape[:2], float(c.margin_constant) * s)
        return np.zeros(n.shape[:2])

    def required_distance(self, n: np.ndarray) -> np.ndarray:
        """Centre distance each stage must keep from each obstacle centre (N, J)."""
        return (
            self.obstacles[None, :, 2] + self.w.r_vehicle + self.w.safety_margin + self.margins(n)
        )

    def cost(self, u_red: np.ndarray) -> float:
        """The exact nonlinear MPC cost of a plan, slacks at their optimum max(0, violation)."""
        w = self.w
        x = self.rollout(u_red)[1:]
        e = x - self.ref
        e[:, 2] = wrap_angle(e[:, 2])
        J = float(np.sum(w.stage_Q() * e * e))
        u = self.expand(u_red)
        J += float(np.sum(w.R * u * u))
        du = np.diff(np.vstack([self.u_prev, u_red]), axis=0)
        J += float(np.sum(w.Rd * du * du))
        if len(self.obstacles):
            p = x[:, :2]
            n = normals(p, self.obstacles)
            dist = np.linalg.norm(p[:, None, :] - self.obstacles[None, :, :2], axis=2)
            viol = np.maximum(self.required_distance(n) - dist, 0.0)
            J += float(np.sum(w.slack_linear * viol + w.slack_quadratic * viol * viol))
            if self.ctrl.risk:
                # the compiled risk terms (bit for bit margins.risk_terms and
                # margins.zonotope_risk_terms: tests/test_kernels.py)
                val, _, _ = (kernel_risk_terms if self.G_pos is None else zonotope_risk_terms)(
                    p,
                    self.P_pos if self.G_pos is None else self.G_pos,
                    self.obstacles,
                    w.r_vehicle,
                    self.ctrl.risk_weight,
                    self.ctrl.risk_gamma,
                    self.ctrl.risk_eps,
                )
                J += float(np.sum(val))
        return J
