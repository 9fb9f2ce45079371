"""Compiled (numba) kernels of the MPC step (issue 10): the risk term and the nominal rollout.

Loops over the 20 stages x 5 obstacles instead of numpy calls on 100-element arrays; the same
formulas as smfbench.mpc.margins.risk_terms / batch_ellipse_distance and smfbench.sim.model
.rollout (tests/test_kernels.py: 1e-12 against the numpy versions). No fastmath, no parallel.
Arguments are float64 C-contiguous arrays and floats: one compiled signature per kernel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_NJIT = {"cache": True, "fastmath": False, "error_model": "numpy"}
_NEWTON_ITERS = 40  # as margins._NEWTON_ITERS


@njit(**_NJIT)
def ellipse_distance(
    ox: float, oy: float, cx: float, cy: float, a: float, b: float, d: float
) -> tuple[float, float, float]:
    """margins.batch_ellipse_distance for one point o and ellipse E(c, [[a, b], [b, d]]):
    distance (0 inside) and its gradient in c (the centre distance's inside)."""
    mean = 0.5 * (a + d)
    rad = math.sqrt(0.25 * (a - d) ** 2 + b * b)
    l1 = max(mean + rad, 1e-18)
    l2 = max(mean - rad, 1e-18)
    ang = 0.5 * math.atan2(2.0 * b, a - d)
    cs, sn = math.cos(ang), math.sin(ang)
    dx, dy = ox - cx, oy - cy
    d1 = cs * dx + sn * dy
    d2 = cs * dy - sn * dx
    if not d1 * d1 / l1 + d2 * d2 / l2 > 1.0:
        centre = max(math.hypot(dx, dy), 1e-12)
        return 0.0, -dx / centre, -dy / centre
    T1, T2 = l1 * d1**2, l2 * d2**2
    m = max(math.sqrt(T1 + T2) - l1, 0.0)
    for _ in range(_NEWTON_ITERS):
        w1, w2 = 1.0 / (l1 + m), 1.0 / (l2 + m)
        s1, s2 = T1 * w1 * w1, T2 * w2 * w2
        S = s1 + s2
        step = S * (math.sqrt(S) - 1.0) / (s1 * w1 + s2 * w2)
        m = m + step
        if abs(step) <= 1e-13 * (1.0 + m):
            break
    w1, w2 = d1 / (l1 + m), d2 / (l2 + m)
    wn = math.hypot(w1, w2)
    return m * wn, (sn * w2 - cs * w1) / wn, -(sn * w1 + cs * w2) / wn


@njit(**_NJIT)
def risk_terms(
    points: np.ndarray,
    P_pos: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    weight: float,
    gamma: float,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """margins.risk_terms: value (N,), gradient (N, 2), PSD Hessian (N, 2, 2) per stage."""
    N, J = points.shape[0], obstacles.shape[0]
    val = np.zeros(N)
    grad = np.zeros((N, 2))
    hess = np.zeros((N, 2, 2))
    for k in range(N):
        a, b, d = P_pos[k, 0, 0], P_pos[k, 0, 1], P_pos[k, 1, 1]
        det = a * d - b * P_pos[k, 1, 0]
        K = weight * (math.pi * math.sqrt(max(det, 0.0))) ** gamma
        for j in range(J):
            dist, g0, g1 = ellipse_distance(
                obstacles[j, 0], obstacles[j, 1], points[k, 0], points[k, 1], a, b, d
            )
            s = dist - r_vehicle - obstacles[j, 2]
            s_clamp = max(s, -0.5 * eps)
            sc = s_clamp + eps
            ds = s - s_clamp
            d2 = 2.0 * K / sc**3
            d1 = -K / sc**2 + d2 * ds
            val[k] += K / sc + (-K / sc**2) * ds + 0.5 * d2 * ds * ds
            grad[k, 0] += d1 * g0
            grad[k, 1] += d1 * g1
            hess[k, 0, 0] += d2 * g0 * g0
            hess[k, 0, 1] += d2 * g0 * g1
            hess[k, 1, 0] += d2 * g1 * g0
            hess[k, 1, 1] += d2 * g1 * g1
    return val, grad, hess


@njit(**_NJIT)
def rollout_linearise(
    x0: np.ndarray, u: np.ndarray, dt: float, wheelbase: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """model.rollout then sqp.linearise: states x_0..x_K (K+1, 4), A_k (K, 4, 4), B_k (K, 4, 2)
    (f(x_k, u_k) is x_{k+1}). The rollout's operations are step()'s, in its order."""
    K = u.shape[0]
    x = np.empty((K + 1, 4))
    x[0] = x0
    A = np.zeros((K, 4, 4))
    B = np.zeros((K, 4, 2))
    for k in range(K):
        px, py, th, v = x[k, 0], x[k, 1], x[k, 2], x[k, 3]
        dv = dt * v
        c, s = math.cos(th), math.sin(th)
        x[k + 1, 0] = px + dv * c
        x[k + 1, 1] = py + dv * s
        x[k + 1, 2] = th + dv * math.tan(u[k, 0]) / wheelbase
        x[k + 1, 3] = v + dt * u[k, 1]
        for i in range(4):
            A[k, i, i] = 1.0
        A[k, 0, 2] = -dv * s
        A[k, 0, 3] = dt * c
        A[k, 1, 2] = dv * c
        A[k, 1, 3] = dt * s
        A[k, 2, 3] = dt * math.tan(u[k, 0]) / wheelbase
        B[k, 2, 0] = dv / (wheelbase * math.cos(u[k, 0]) ** 2)
        B[k, 3, 1] = dt
    return x, A, B


MARGIN_NONE = 0
MARGIN_SUPPORT = 1  # scale * sqrt(n' P_pos n): "support" (scale 1) and "sigma" (kappa_sigma)
MARGIN_CONSTANT = 2


@njit(**_NJIT)
def assemble(
    Pv_t: np.ndarray,
    q_t: np.ndarray,
    Av_t: np.ndarray,
    lo_t: np.ndarray,
    hi_t: np.ndarray,
    neg2Qs: np.ndarray,
    ref: np.ndarray,
    x_nom: np.ndarray,
    u_nom: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    P_pos: np.ndarray,
    obstacles: np.ndarray,
    clear: np.ndarray,
    u_prev: np.ndarray,
    Rd: np.ndarray,
    dyn_flat: np.ndarray,
    layout: np.ndarray,
    risk: bool,
    risk_args: np.ndarray,
    margin_mode: int,
    margin_value: float,
    speed: np.ndarray,
    reach: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """SQPController._assemble for ellipsoidal (or no) sets: Pv, q, Av, lo, hi in COO order.

    layout = [av_dyn start, av_b, av_n, row_obs, row_rate, m_dyn, row_v]; risk_args =
    [r_vehicle, weight, gamma, eps]; speed = [v0, v_min, v_max]; reach (N,) as in _templates.
    """
    N, J = ref.shape[0], obstacles.shape[0]
    ns = N * J
    av_dyn, av_b, av_n, row_obs, row_rate, row_v = (
        layout[0],
        layout[1],
        layout[2],
        layout[3],
        layout[4],
        layout[6],
    )
    Pv = Pv_t.copy()
    q = q_t.copy()
    qx = neg2Qs * ref
    if risk and J:
        _, g, H = risk_terms(
            x_nom[1:, :2].copy(),
            P_pos,
            obstacles,
            risk_args[0],
            risk_args[1],
            risk_args[2],
            risk_args[3],
        )
        for k in range(N):
            Pv[k] += H[k, 0, 0]
            Pv[N + k] += H[k, 0, 1]
            Pv[2 * N + k] += H[k, 1, 1]
            p0, p1 = x_nom[k + 1, 0], x_nom[k + 1, 1]
            qx[k, 0] += g[k, 0] - (H[k, 0, 0] * p0 + H[k, 0, 1] * p1)
            qx[k, 1] += g[k, 1] - (H[k, 1, 0] * p0 + H[k, 1, 1] * p1)
    for k in range(N):
        for i in range(4):
            q[4 * k + i] = qx[k, i]
    q[4 * N] = -2.0 * Rd[0] * u_prev[0]
    q[4 * N + 1] = -2.0 * Rd[1] * u_prev[1]
    # ---- constraints
    Av = Av_t.copy()
    n_e = dyn_flat.shape[0]
    for e in range(n_e):
        r, c = dyn_flat[e] // 4, dyn_flat[e] % 4
        for k in range(N - 1):
            Av[av_dyn + e * (N - 1) + k] = -A[k + 1, r, c]
    for k in range(N):
        Av[av_b + k] = -B[k, 2, 0]
        Av[av_b + N + k] = -B[k, 3, 1]
    lo, hi = lo_t.copy(), hi_t.copy()
    for k in range(N):
        px, py = x_nom[k + 1, 0], x_nom[k + 1, 1]
        p00, p11 = P_pos[k, 0, 0], P_pos[k, 1, 1]
        p01 = P_pos[k, 0, 1] + P_pos[k, 1, 0]
        for j in range(J):
            dx, dy = px - obstacles[j, 0], py - obstacles[j, 1]
            norm = math.sqrt(dx * dx + dy * dy)
            if norm > 1e-9:
                den = max(norm, 1e-12)
                nx, ny = dx / den, dy / den
            else:
                nx, ny = 1.0, 0.0
            kj = k * J + j
            Av[av_n + kj] = nx
            Av[av_n + ns + kj] = ny
            n_o = nx * obstacles[j, 0] + ny * obstacles[j, 1]
            if margin_mode == MARGIN_SUPPORT:
                quad = p00 * nx * nx + p01 * nx * ny + p11 * ny * ny
                m = margin_value * math.sqrt(max(quad, 0.0))
            elif margin_mode == MARGIN_CONSTANT:
                m = margin_value
            else:
                m = 0.0
            lo[row_obs + kj] = n_o + (clear[j] + m)
    # dynamics right-hand side: f(x_k, u_k) - A_k x_k - B_k u_k (x_0 known: A_0 x_0 cancels)
    for k in range(N):
        r0 = x_nom[k + 1, 0]
        r1 = x_nom[k + 1, 1]
        r2 = x_nom[k + 1, 2] - B[k, 2, 0] * u_nom[k, 0]
        r3 = x_nom[k + 1, 3] - B[k, 3, 1] * u_nom[k, 1]
        if k >= 1:
            xk = x_nom[k]
            r0 -= A[k, 0, 0] * xk[0] + A[k, 0, 1] * xk[1] + A[k, 0, 2] * xk[2] + A[k, 0, 3] * xk[3]
            r1 -= A[k, 1, 0] * xk[0] + A[k, 1, 1] * xk[1] + A[k, 1, 2] * xk[2] + A[k, 1, 3] * xk[3]
            r2 -= A[k, 2, 0] * xk[0] + A[k, 2, 1] * xk[1] + A[k, 2, 2] * xk[2] + A[k, 2, 3] * xk[3]
            r3 -= A[k, 3, 0] * xk[0] + A[k, 3, 1] * xk[1] + A[k, 3, 2] * xk[2] + A[k, 3, 3] * xk[3]
        lo[4 * k] = hi[4 * k] = r0
        lo[4 * k + 1] = hi[4 * k + 1] = r1
        lo[4 * k + 2] = hi[4 * k + 2] = r2
        lo[4 * k + 3] = hi[4 * k + 3] = r3
    lo[row_rate] += u_prev[0]
    hi[row_rate] += u_prev[0]
    v0, v_min, v_max = speed[0], speed[1], speed[2]
    for k in range(N):
        lo[row_v + k] = min(v_min, v0 + reach[k] - 1e-9)
        hi[row_v + k] = max(v_max, v0 - reach[k] + 1e-9)
    return Pv, q, Av, lo, hi
