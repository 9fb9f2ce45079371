"""Process noise that scales with motion (DESIGN.md 14, docs/method.md): the bounded odometry
plant, its Jacobian in the noise, a rigorous Taylor remainder over the joint box of (x, eps), and
the rigorous image of a set under the brake's speed floor.

eps = (eps_s, eps_psi, eps_delta, eps_a, eps_v), |eps_i| <= b_i:

    p+     = p + dt v (1 + eps_s) (cos(theta + eps_psi), sin(theta + eps_psi))
    theta+ = theta + dt v tan(delta + eps_delta) / L
    v+     = max(v + dt a (1 + eps_a) + eps_v |v| dt, 0)

The floor at 0 is the brake that holds at standstill (a forward-only drive, model.v_min = 0):
braking cannot reverse the vehicle. At v = 0 with a <= 0 nothing moves, whatever eps is.
The set algebra below uses eps_v v dt for eps_v |v| dt: the two agree on every true state
(v >= 0), and a set only has to contain the true states.
"""

from __future__ import annotations

import math

import numpy as np

from smfbench.config import DEFAULT_MOTION_BOUND
from smfbench.sim.model import THETA, _sup_abs_cos_sin, wrap_angle

N_EPS = 5
EPS_NAMES = ("eps_s", "eps_psi", "eps_delta", "eps_a", "eps_v")
# DEFAULT_MOTION_BOUND (0.1, 0.1, 0.025, 0.2, 0.2): per step at the cruising speed 1 m/s, dt 0.1 s,
# dt v b_s = dt v b_psi = 0.01 m, dt v b_delta / L = 0.005 rad, dt v b_v = 0.02 m/s: today's
# additive bounds [0.01, 0.01, 0.005, 0.02] (docs/method.md); b_a = 0.2: a 20% actuator error
__all__ = ["DEFAULT_MOTION_BOUND", "EPS_NAMES", "N_EPS"]


def step(x: np.ndarray, u: np.ndarray, eps: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """The motion plant's step x+ (4,) from x (4,), u (2,), eps (5,); heading not wrapped."""
    px, py, th, v = x.tolist()
    delta, a = u.tolist()
    e_s, e_psi, e_delta, e_a, e_v = eps.tolist()
    g = dt * v * (1.0 + e_s)
    v_raw = v + dt * a * (1.0 + e_a) + e_v * abs(v) * dt
    return np.array(
        [
            px + g * math.cos(th + e_psi),
            py + g * math.sin(th + e_psi),
            th + dt * v * math.tan(delta + e_delta) / wheelbase,
            max(v_raw, 0.0),
        ]
    )


def step_many(X: np.ndarray, u: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """The nominal motion step (eps = 0) of states X (k, 4) under one input u (2,): (k, 4)."""
    out = np.empty_like(X)
    dv = dt * X[:, 3]
    out[:, 0] = X[:, 0] + dv * np.cos(X[:, 2])
    out[:, 1] = X[:, 1] + dv * np.sin(X[:, 2])
    out[:, 2] = X[:, 2] + dv * math.tan(float(u[0])) / wheelbase
    out[:, 3] = np.maximum(X[:, 3] + dt * float(u[1]), 0.0)
    return out


def jacobian_eps(x: np.ndarray, u: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """d f / d eps at (x, u, eps = 0), before the speed floor: (4, 5)."""
    th, v = float(x[2]), float(x[3])
    c, s = math.cos(th), math.sin(th)
    J = np.zeros((4, N_EPS))
    J[0, 0], J[0, 1] = dt * v * c, -dt * v * s
    J[1, 0], J[1, 1] = dt * v * s, dt * v * c
    J[2, 2] = dt * v / (math.cos(float(u[0])) ** 2 * wheelbase)
    J[3, 3], J[3, 4] = dt * float(u[1]), dt * v
    return J


def remainder_box(
    c: np.ndarray, half: np.ndarray, u: np.ndarray, b: np.ndarray, dt: float, wheelbase: float
) -> np.ndarray:
    """rho (4,) bounding |f(x, u, eps) - f(c, u, 0) - F_x (x - c) - F_eps eps| (before the speed
    floor) over |x - c| <= half, |eps| <= b: the Lagrange remainder with interval Hessians.

    px = px + dt v (1 + s) cos(phi), phi = theta + psi in c_theta -+ (r_theta + b_psi):
    |R| <= dt/2 (V S1 C r_phi^2 + 2 S1 S r_phi r_v + 2 V S r_phi b_s + 2 C r_v b_s),
    V = |c_v| + r_v, S1 = 1 + b_s, C and S the sups of |cos| and |sin| (py: C and S swapped);
    theta+ = theta + dt v tan(delta + d) / L: |R| <= dt sec^2 / L (r_v b_d + V tan b_d^2) at
    |delta| + b_d; v+: |R| <= dt r_v b_v. Needs |delta| + b_delta < pi/2 (config checks it).
    """
    r_th, r_v = abs(float(half[2])), abs(float(half[3]))
    b_s, b_psi, b_d, _, b_v = (abs(float(t)) for t in b)
    V = abs(float(c[3])) + r_v
    S1 = 1.0 + b_s
    r_phi = r_th + b_psi
    C, S = _sup_abs_cos_sin(float(c[2]) - r_phi, float(c[2]) + r_phi)
    rho = np.zeros(4)
    rho[0] = (
        0.5
        * dt
        * (
            V * S1 * C * r_phi**2
            + 2 * S1 * S * r_phi * r_v
            + 2 * V * S * r_phi * b_s
            + 2 * C * r_v * b_s
        )
    )
    rho[1] = (
        0.5
        * dt
        * (
            V * S1 * S * r_phi**2
            + 2 * S1 * C * r_phi * r_v
            + 2 * V * C * r_phi * b_s
            + 2 * S * r_v * b_s
        )
    )
    d_sup = abs(float(u[0])) + b_d
    if d_sup >= 0.5 * math.pi:
        raise ValueError("|delta| + b_delta must stay below pi/2")
    sec2, tn = 1.0 / math.cos(d_sup) ** 2, math.tan(d_sup)
    rho[2] = dt * sec2 / wheelbase * (r_v * b_d + V * tn * b_d * b_d)
    rho[3] = dt * r_v * b_v
    return rho


def speed_floor_zonotope(c: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A zonotope containing {(p, theta, max(v, 0)) : x in Z(c, G)}: unchanged if v >= 0 on Z;
    v = 0 exactly if v <= 0 on Z; else the ReLU relaxation of DeepZ (Singh et al., NeurIPS 2018):
    max(v, 0) in lam v + mu -+ mu, lam = hi / (hi - lo), mu = -lam lo / 2."""
    r_v = float(np.abs(G[3]).sum())
    lo, hi = float(c[3]) - r_v, float(c[3]) + r_v
    if lo >= 0.0:
        return c, G
    c, G = c.copy(), G.copy()
    if hi <= 0.0:
        c[3] = 0.0
        G[3] = 0.0
        return c, G
    lam = hi / (hi - lo)
    mu = -lam * lo / 2.0
    c[3] = lam * c[3] + mu
    G[3] = lam * G[3]
    extra = np.zeros((4, 1))
    extra[3, 0] = mu
    return c, np.hstack([G, extra])


def speed_floor_ellipsoid(c: np.ndarray, P: np.ndarray, minkowski: str = "volume"):
    """An ellipsoid (c (4,), P (4, 4)) containing {(p, theta, max(v, 0)) : x in E(c, P)}:
    straddling 0, the DeepZ map of speed_floor_zonotope (scale the v row by lam, add the
    segment mu e_v); wholly below 0, the shift v + [0, -lo] (keeps P definite)."""
    from smfbench.sets import ellipsoid as ell

    r_v = math.sqrt(max(float(P[3, 3]), 0.0))
    lo, hi = float(c[3]) - r_v, float(c[3]) + r_v
    if lo >= 0.0:
        return c, P
    c = c.copy()
    seg = np.zeros(4)
    if hi <= 0.0:
        c[3] += -lo / 2.0
        seg[3] = (-lo / 2.0) ** 2
        return c, ell.minkowski_sum_diag(P, seg, minkowski)
    lam = hi / (hi - lo)
    mu = -lam * lo / 2.0
    D = np.array([1.0, 1.0, 1.0, lam])
    c[3] = lam * c[3] + mu
    seg[3] = mu * mu
    return c, ell.minkowski_sum_diag(P * np.outer(D, D), seg, minkowski)


def noise_generators(
    c: np.ndarray, u: np.ndarray, b: np.ndarray, dt: float, wheelbase: float
) -> np.ndarray:
    """The generators (4, 5) F_eps diag(b) of the linearised noise at (c, u)."""
    return jacobian_eps(c, u, dt, wheelbase) * np.abs(np.asarray(b, float))[None, :]


def noise_shape(c: np.ndarray, u: np.ndarray, b: np.ndarray, dt: float, wheelbase: float):
    """An ellipsoid shape (4, 4) containing the zonotope of noise_generators: its two speed
    generators merged (both lie along v), m G G' over its m nonzero columns."""
    G = noise_generators(c, u, b, dt, wheelbase)
    cols = [G[:, 0], G[:, 1], G[:, 2], np.array([0.0, 0.0, 0.0, abs(G[3, 3]) + abs(G[3, 4])])]
    cols = [g for g in cols if np.any(g != 0.0)]
    if not cols:
        return np.zeros((4, 4))
    M = np.stack(cols, axis=1)
    return len(cols) * (M @ M.T)


def time_update_zonotope(
    c: np.ndarray, G: np.ndarray, u: np.ndarray, b: np.ndarray, dt: float, wheelbase: float
) -> tuple[np.ndarray, np.ndarray]:
    """Z+ containing the motion plant's image of Z(c, G) under u for every |eps| <= b (no order
    reduction): f(c) + F_x (Z - c) + F_eps box(b) + box(rho), then the speed floor."""
    from smfbench.sim.model import jacobian_x

    F = jacobian_x(c, u, dt, wheelbase)
    half = np.abs(G).sum(axis=1)
    rho = remainder_box(c, half, u, b, dt, wheelbase)
    G_new = np.hstack([F @ G, noise_generators(c, u, b, dt, wheelbase), np.diag(rho)])
    G_new = G_new[:, np.any(G_new != 0.0, axis=0)]
    c_new = nominal(c, u, dt, wheelbase)
    return speed_floor_zonotope(c_new, G_new)


def nominal(c: np.ndarray, u: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """f(c, u, 0) before the speed floor, heading wrapped: the centre of the time update."""
    th, v = float(c[2]), float(c[3])
    out = np.array(
        [
            c[0] + dt * v * math.cos(th),
            c[1] + dt * v * math.sin(th),
            th + dt * v * math.tan(float(u[0])) / wheelbase,
            v + dt * float(u[1]),
        ]
    )
    out[THETA] = wrap_angle(out[THETA])
    return out


def equivalent_additive_bound(
    b: np.ndarray, v_max: float, accel_max: float, delta_max: float, dt: float, wheelbase: float
) -> np.ndarray:
    """The per-step additive box (4,) the motion noise reaches at v_max, a_max and delta_max
    (linearised): what the MPC's open-loop margin propagation is given under `motion`."""
    b_s, b_psi, b_d, b_a, b_v = (abs(float(t)) for t in b)
    pos = dt * v_max * math.hypot(b_s, b_psi)
    return np.array(
        [
            pos,
            pos,
            dt * v_max * b_d / (math.cos(delta_max) ** 2 * wheelbase),
            dt * (accel_max * b_a + v_max * b_v),
        ]
    )


def ukf_process_covariance(
    x: np.ndarray, u: np.ndarray, eps_cov: np.ndarray, dt: float, wheelbase: float
) -> np.ndarray:
    """Q(x, u) (4, 4) = F_eps Cov(eps) F_eps' at (x, u): the state-dependent covariance."""
    J = jacobian_eps(x, u, dt, wheelbase)
    Q = J @ eps_cov @ J.T
    return 0.5 * (Q + Q.T)
