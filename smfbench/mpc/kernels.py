"""Compiled (numba) kernels of the MPC step (issue 10): risk term, rollout and QP assembly.

Loops over the 20 stages x 5 obstacles instead of numpy calls on 100-element arrays, with the
numpy code's operations in its order (its einsum's two accumulators, its sums from the first
term, its Newton loop stopping when every point has converged); the powers and the arctan2 come
from numpy (risk_prepare, major_angles), the tangent too, so that on this machine the results
are smfbench.mpc.margins.risk_terms / batch_ellipse_distance, smfbench.sim.model.rollout,
sqp.linearise and SQPController._assemble_numpy to the last bit (tests/test_kernels.py).
No fastmath, no parallel. Arguments are float64 C-contiguous arrays and scalars (assemble's in
four named tuples): one compiled signature per kernel.
"""

from __future__ import annotations

import math
import sys
from typing import NamedTuple

import numpy as np
from numba import njit

from smfbench.dispatch import direct
from smfbench.estimators import kernels as ek
from smfbench.estimators.kernels import _NJIT
from smfbench.estimators.zkernels import _pairwise_sum

_NEWTON_ITERS = 40  # as margins._NEWTON_ITERS


@njit(**_NJIT)
def ellipse_distances(
    points: np.ndarray, c: np.ndarray, P: np.ndarray, ang: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """margins.batch_ellipse_distance from each of the J points (J, 2) to each of the N
    ellipses E(c_k, P_k) (c (N, 2), P (N, 2, 2)), ellipse-major (pair k J + j), as
    margins.risk_terms calls it: distance (N*J,) and its gradient in c (N*J, 2). An ellipse's
    axes and angle are worked out once for its J points (the same operations on the same
    numbers as for each pair). The Newton loop runs on every outside pair until all have
    converged, as the vectorised numpy loop does (the same iterates, bit for bit). ang (N,) =
    0.5 * np.arctan2(2 P_01, P_00 - P_11) from the caller: numpy's SIMD arctan2 can differ from
    libm's by an ulp."""
    N, J = c.shape[0], points.shape[0]
    M = N * J
    l1 = np.empty(N)
    l2 = np.empty(N)
    cs = np.empty(N)
    sn = np.empty(N)
    for k in range(N):
        a, b, d = P[k, 0, 0], P[k, 0, 1], P[k, 1, 1]
        mean = 0.5 * (a + d)
        rad = math.sqrt(0.25 * (a - d) ** 2 + b * b)
        l1[k] = max(mean + rad, 1e-18)
        l2[k] = max(mean - rad, 1e-18)
        cs[k], sn[k] = math.cos(ang[k]), math.sin(ang[k])
    d1 = np.empty(M)
    d2 = np.empty(M)
    dx = np.empty(M)
    dy = np.empty(M)
    out = np.zeros(M, np.bool_)
    mu = np.zeros(M)
    T1 = np.empty(M)
    T2 = np.empty(M)
    for k in range(N):
        for j in range(J):
            p = k * J + j
            dx[p], dy[p] = points[j, 0] - c[k, 0], points[j, 1] - c[k, 1]
            d1[p] = cs[k] * dx[p] + sn[k] * dy[p]
            d2[p] = cs[k] * dy[p] - sn[k] * dx[p]
            out[p] = d1[p] * d1[p] / l1[k] + d2[p] * d2[p] / l2[k] > 1.0
            T1[p] = l1[k] * d1[p] ** 2
            T2[p] = l2[k] * d2[p] ** 2
            if out[p]:
                mu[p] = max(math.sqrt(T1[p] + T2[p]) - l1[k], 0.0)
    for _ in range(_NEWTON_ITERS):
        done = True
        for p in range(M):
            if not out[p]:
                continue
            k = p // J
            m = mu[p]
            w1, w2 = 1.0 / (l1[k] + m), 1.0 / (l2[k] + m)
            s1, s2 = T1[p] * w1 * w1, T2[p] * w2 * w2
            S = s1 + s2
            step = S * (math.sqrt(S) - 1.0) / (s1 * w1 + s2 * w2)
            m = m + step
            mu[p] = m
            if not abs(step) <= 1e-13 * (1.0 + m):
                done = False
        if done:
            break
    dist = np.zeros(M)
    g = np.empty((M, 2))
    for p in range(M):
        k = p // J
        if out[p]:
            w1, w2 = d1[p] / (l1[k] + mu[p]), d2[p] / (l2[k] + mu[p])
            wn = math.hypot(w1, w2)
            dist[p] = mu[p] * wn
            g[p, 0] = (sn[k] * w2 - cs[k] * w1) / wn
            g[p, 1] = -(sn[k] * w1 + cs[k] * w2) / wn
        else:
            centre = max(math.hypot(dx[p], dy[p]), 1e-12)
            g[p, 0] = -dx[p] / centre
            g[p, 1] = -dy[p] / centre
    return dist, g


@njit(**_NJIT)
def risk_geometry(P_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the risk term needs of the stages' position ellipses P_pos (N, 2, 2) before numpy's
    arctan2 and power: the major-axis angle's arguments 2 P_01 and P_00 - P_11 (N,) each, and
    the areas pi sqrt(max(det P, 0)) (N,) (np.maximum's rule: NaN kept, -0.0 made 0.0)."""
    N = P_pos.shape[0]
    y = np.empty(N)
    x = np.empty(N)
    area = np.empty(N)
    for k in range(N):
        a, b, c, d = P_pos[k, 0, 0], P_pos[k, 0, 1], P_pos[k, 1, 0], P_pos[k, 1, 1]
        y[k] = 2.0 * b
        x[k] = a - d
        det = a * d - b * c
        area[k] = math.pi * math.sqrt(det if (det > 0.0 or det != det) else 0.0)
    return y, x, area


@njit(**_NJIT)
def risk_clearances(
    points: np.ndarray,
    P_pos: np.ndarray,
    atan_pos: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The risk term's clearances before the radii: distance (N*J,) from each obstacle centre
    to each stage's ellipse E(points_k, P_pos,k) and its gradient (N*J, 2), stage-major, and
    clamped_bases of the distances (N*J,); atan_pos (N,) is numpy's arctan2 of risk_geometry's
    arguments (the major-axis angle is half of it)."""
    half = np.empty(points.shape[0])
    for k in range(points.shape[0]):
        half[k] = 0.5 * atan_pos[k]
    dist, g = ellipse_distances(obstacles[:, :2], points, P_pos, half)
    return dist, g, clamped_bases(dist, obstacles, r_vehicle, eps)


@njit(**_NJIT)
def risk_finish(
    dist: np.ndarray,
    g: np.ndarray,
    K: np.ndarray,
    sc3: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """margins.risk_terms from the distances: value (N,), gradient (N, 2), Hessian (N, 2, 2);
    K (N,) = w V^gamma and sc3 (N*J,) = (s_clamp + eps)^3 from numpy's power (which can differ
    from libm's pow by an ulp). Gradient and Hessian bit for bit; the value to rounding (numpy
    sums it pairwise)."""
    J = obstacles.shape[0]
    N = K.shape[0]
    val = np.zeros(N)
    grad = np.zeros((N, 2))
    hess = np.zeros((N, 2, 2))
    for k in range(N):
        Kk = K[k]
        for j in range(J):
            kj = k * J + j
            s = dist[kj] - r_vehicle - obstacles[j, 2]
            s_clamp = max(s, -0.5 * eps)
            sc = s_clamp + eps
            ds = s - s_clamp
            d2 = 2.0 * Kk / sc3[kj]
            d1 = -Kk / sc**2 + d2 * ds
            g0, g1 = g[kj, 0], g[kj, 1]
            val[k] += Kk / sc + (-Kk / sc**2) * ds + 0.5 * d2 * ds * ds
            if j == 0:  # numpy's sum over the obstacles starts from the first term
                grad[k, 0], grad[k, 1] = d1 * g0, d1 * g1
                hess[k, 0, 0], hess[k, 0, 1] = d2 * g0 * g0, d2 * g0 * g1
                hess[k, 1, 0], hess[k, 1, 1] = d2 * g1 * g0, d2 * g1 * g1
            else:
                grad[k, 0] += d1 * g0
                grad[k, 1] += d1 * g1
                hess[k, 0, 0] += d2 * g0 * g0
                hess[k, 0, 1] += d2 * g0 * g1
                hess[k, 1, 0] += d2 * g1 * g0
                hess[k, 1, 1] += d2 * g1 * g1
    return val, grad, hess


@njit(**_NJIT)
def rollout_linearise(
    x0: np.ndarray, u: np.ndarray, tan_u: np.ndarray, dt: float, wheelbase: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """model.rollout then sqp.linearise: states x_0..x_K (K+1, 4), A_k (K, 4, 4), B_k (K, 4, 2)
    (f(x_k, u_k) is x_{k+1}). The rollout's operations are step()'s, in its order; tan_u (K,) =
    np.tan(u[:, 0]) from the caller (numpy's SIMD tan can differ from libm's by an ulp)."""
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
        x[k + 1, 2] = th + dv * tan_u[k] / wheelbase
        x[k + 1, 3] = v + dt * u[k, 1]
        for i in range(4):
            A[k, i, i] = 1.0
        A[k, 0, 2] = -dv * s
        A[k, 0, 3] = dt * c
        A[k, 1, 2] = dv * c
        A[k, 1, 3] = dt * s
        A[k, 2, 3] = dt * tan_u[k] / wheelbase
        B[k, 2, 0] = dv / (wheelbase * math.cos(u[k, 0]) ** 2)
        B[k, 3, 1] = dt
    return x, A, B


@njit(**_NJIT)
def reference_about(ref: np.ndarray, x_nom: np.ndarray) -> np.ndarray:
    """SQPController.control's reference (N, 4) about the nominal plan x_nom (N + 1, 4): ref with
    each heading moved to within pi of the plan's, x_nom[k + 1, 2] + wrap_angle(ref[k, 2] -
    x_nom[k + 1, 2]) (the same operations per stage as numpy's on the column)."""
    out = ref.copy()
    for k in range(ref.shape[0]):
        out[k, 2] = x_nom[k + 1, 2] + ek.wrap(ref[k, 2] - x_nom[k + 1, 2])
    return out


@njit(**_NJIT)
def plan_from_solution(
    z: np.ndarray, x_hat: np.ndarray, u0: int, Nc: int, N: int
) -> tuple[np.ndarray, np.ndarray]:
    """The QP solution's inputs (Nc, 2) = z[u0 : u0 + 2 Nc] and planned states (N + 1, 4):
    x_hat then z[: 4 N] by stage (copies: SQPController.control's reshape and concatenate)."""
    u_red = np.empty((Nc, 2))
    for j in range(Nc):
        u_red[j, 0], u_red[j, 1] = z[u0 + 2 * j], z[u0 + 2 * j + 1]
    plan = np.empty((N + 1, 4))
    for i in range(4):
        plan[0, i] = x_hat[i]
    for k in range(N):
        for i in range(4):
            plan[k + 1, i] = z[4 * k + i]
    return u_red, plan


@njit(**_NJIT)
def _py_max(a: float, b: float) -> float:
    """Python's max(a, b) of floats: b only if b > a (a NaN a, the first of equal zeros kept)."""
    return b if b > a else a


@njit(**_NJIT)
def _py_min(a: float, b: float) -> float:
    """Python's min(a, b) of floats: b only if b < a."""
    return b if b < a else a


@njit(**_NJIT)
def project_input(
    delta: float,
    a: float,
    delta_prev: float,
    delta_max: float,
    rate_max: float,
    accel_max: float,
) -> np.ndarray:
    """sqp.project_input's clip (2,): the steering onto its bound and rate bound about
    delta_prev, the acceleration onto its bound, with Python's min and max."""
    lo = _py_max(-delta_max, delta_prev - rate_max)
    hi = _py_min(delta_max, delta_prev + rate_max)
    out = np.empty(2)
    out[0] = _py_min(_py_max(delta, lo), hi)
    out[1] = _py_min(_py_max(a, -accel_max), accel_max)
    return out


@njit(**_NJIT)
def _row_dot(A: np.ndarray, k: int, i: int, x: np.ndarray) -> float:
    """sum_j A[k, i, j] x[k, j] in the order of np.einsum("kij,kj->ki") (two accumulators)."""
    t0, t1 = A[k, i, 0] * x[k, 0], A[k, i, 1] * x[k, 1]
    t2, t3 = A[k, i, 2] * x[k, 2], A[k, i, 3] * x[k, 3]
    return (t0 + t2) + (t1 + t3)


MARGIN_NONE = 0
MARGIN_SUPPORT = 1  # scale * sqrt(n' P_pos n): "support" (scale 1) and "sigma" (kappa_sigma)
MARGIN_CONSTANT = 2
MARGIN_ZONOTOPE = 3  # scale * ||G_pos,k' n||_1: "support" on a zonotopic SMF's sets (G_pos given)


class QPTemplate(NamedTuple):
    """A controller's fixed QP values (SQPController._templates) and where the changing ones go.

    Pv, q, Av, lo, hi: the value templates in COO order; neg2q (N, 4) = -2 Q per stage; Rd (2,);
    dyn_flat: the dynamics entries in A_k.ravel(); layout = [av_dyn start, av_b, av_n, row_obs,
    row_rate, m_dyn, row_v]; reach (N,) as in _templates; obstacles (J, 3); clear (J,) the
    required distances without margins.
    """

    Pv: np.ndarray
    q: np.ndarray
    Av: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    neg2q: np.ndarray
    Rd: np.ndarray
    dyn_flat: np.ndarray
    layout: np.ndarray
    reach: np.ndarray
    obstacles: np.ndarray
    clear: np.ndarray


class Linearisation(NamedTuple):
    """One SQP iteration's point: ref (N, 4), x_nom (N + 1, 4), u_nom (N, 2), A (N, 4, 4),
    B (N, 4, 2), u_prev (2,) and speed = [v0, v_min, v_max]."""

    ref: np.ndarray
    x_nom: np.ndarray
    u_nom: np.ndarray
    A: np.ndarray
    B: np.ndarray
    u_prev: np.ndarray
    speed: np.ndarray


class MarginInputs(NamedTuple):
    """The margin rule (MARGIN_*) and its value, the position shapes P_pos (N, 2, 2) and for
    MARGIN_ZONOTOPE the zonotope position generators G_pos (N, 2, m) (else unused)."""

    mode: int
    value: float
    P_pos: np.ndarray
    G_pos: np.ndarray


class RiskInputs(NamedTuple):
    """The risk term: whether it is on, risk_prepare's (or zkernels.zonotope_risk_prepare's)
    distances, gradients, K and sc3, and args = [r_vehicle, eps]."""

    on: bool
    dist: np.ndarray
    grad: np.ndarray
    K: np.ndarray
    sc3: np.ndarray
    args: np.ndarray


@njit(**_NJIT)
def _row_normal_margin(
    px: float,
    py: float,
    ox: float,
    oy: float,
    mode: int,
    value: float,
    p00: float,
    p01: float,
    p11: float,
) -> tuple[float, float, float, float]:
    """An obstacle row's normal (nx, ny) at the plan's position (px, py) from the obstacle's
    centre (ox, oy), n . o, and its margin for the rules of scalars (MARGIN_SUPPORT, with
    p01 = P01 + P10; MARGIN_CONSTANT; else 0: the zonotope's support is the caller's loop)."""
    dx, dy = px - ox, py - oy
    norm = math.sqrt(dx * dx + dy * dy)
    if norm > 1e-9:
        den = max(norm, 1e-12)
        nx, ny = dx / den, dy / den
    else:
        nx, ny = 1.0, 0.0
    n_o = nx * ox + ny * oy
    if mode == MARGIN_SUPPORT:
        quad = p00 * nx * nx + p01 * nx * ny + p11 * ny * ny
        return nx, ny, n_o, value * math.sqrt(max(quad, 0.0))
    if mode == MARGIN_CONSTANT:
        return nx, ny, n_o, value
    return nx, ny, n_o, 0.0


@njit(**_NJIT)
def rows_hold(
    x_nom: np.ndarray,
    plan: np.ndarray,
    obstacles: np.ndarray,
    clear: np.ndarray,
    margin: MarginInputs,
) -> bool:
    """Whether the planned states plan (N + 1, 4), planned about x_nom, keep every stage's row
    of every obstacle without slack: n . plan[k + 1, :2] >= the row's lower bound, each row as
    assemble writes it (normal at x_nom[k + 1, :2], margin along it; test_workspace_walls.py
    compares the two). Rows a QP was not given that hold at its optimum are inactive there, so
    that optimum is also the optimum of the QP with them (mpc/workspace.py)."""
    margin_mode, margin_value, P_pos, G_pos = margin
    mg = G_pos.shape[2]
    buf = np.empty(mg)
    for k in range(plan.shape[0] - 1):
        px, py = x_nom[k + 1, 0], x_nom[k + 1, 1]
        p00, p11 = P_pos[k, 0, 0], P_pos[k, 1, 1]
        p01 = P_pos[k, 0, 1] + P_pos[k, 1, 0]
        for j in range(obstacles.shape[0]):
            ox, oy = obstacles[j, 0], obstacles[j, 1]
            nx, ny, n_o, m = _row_normal_margin(
                px, py, ox, oy, margin_mode, margin_value, p00, p01, p11
            )
            if margin_mode == MARGIN_ZONOTOPE:
                for gi in range(mg):
                    buf[gi] = abs(nx * G_pos[k, 0, gi] + ny * G_pos[k, 1, gi])
                m = margin_value * _pairwise_sum(buf, mg)
            if not nx * plan[k + 1, 0] + ny * plan[k + 1, 1] >= n_o + (clear[j] + m):
                return False
    return True


@njit(**_NJIT)
def assemble(
    tpl: QPTemplate, lin: Linearisation, margin: MarginInputs, rk: RiskInputs
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """SQPController._assemble: Pv, q, Av, lo, hi in COO order.

    The zonotope support margin as margins.zonotope_support_margins (the einsum's two products
    added, the absolute values summed pairwise as numpy's sum).
    """
    Pv_t, q_t, Av_t, lo_t, hi_t, neg2Qs, Rd, dyn_flat, layout, reach, obstacles, clear = tpl
    ref, x_nom, u_nom, A, B, u_prev, speed = lin
    margin_mode, margin_value, P_pos, G_pos = margin
    risk, risk_dist, risk_grad, risk_K, risk_sc3, risk_args = rk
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
    if risk and J:  # the risk term's obstacles come first (walls, mpc/workspace.py, after)
        J_risk = risk_dist.shape[0] // N
        _, g, H = risk_finish(
            risk_dist, risk_grad, risk_K, risk_sc3, obstacles[:J_risk], risk_args[0], risk_args[1]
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
    mg = G_pos.shape[2]
    buf = np.empty(mg)
    for k in range(N):
        px, py = x_nom[k + 1, 0], x_nom[k + 1, 1]
        p00, p11 = P_pos[k, 0, 0], P_pos[k, 1, 1]
        p01 = P_pos[k, 0, 1] + P_pos[k, 1, 0]
        for j in range(J):
            ox, oy = obstacles[j, 0], obstacles[j, 1]
            nx, ny, n_o, m = _row_normal_margin(
                px, py, ox, oy, margin_mode, margin_value, p00, p01, p11
            )
            kj = k * J + j
            Av[av_n + kj] = nx
            Av[av_n + ns + kj] = ny
            if margin_mode == MARGIN_ZONOTOPE:
                for gi in range(mg):
                    buf[gi] = abs(nx * G_pos[k, 0, gi] + ny * G_pos[k, 1, gi])
                m = margin_value * _pairwise_sum(buf, mg)
            lo[row_obs + kj] = n_o + (clear[j] + m)
    # dynamics right-hand side: f(x_k, u_k) - A_k x_k - B_k u_k (x_0 known: A_0 x_0 cancels)
    for k in range(N):
        r0 = x_nom[k + 1, 0]
        r1 = x_nom[k + 1, 1]
        r2 = x_nom[k + 1, 2] - B[k, 2, 0] * u_nom[k, 0]
        r3 = x_nom[k + 1, 3] - B[k, 3, 1] * u_nom[k, 1]
        if k >= 1:  # A_k x_k summed as numpy's einsum does: (t0 + t2) + (t1 + t3)
            r0 -= _row_dot(A, k, 0, x_nom)
            r1 -= _row_dot(A, k, 1, x_nom)
            r2 -= _row_dot(A, k, 2, x_nom)
            r3 -= _row_dot(A, k, 3, x_nom)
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


@njit(**_NJIT)
def clamped_bases(
    dist: np.ndarray, obstacles: np.ndarray, r_vehicle: float, eps: float
) -> np.ndarray:
    """max(s, -eps/2) + eps (N*J,) of the clearances s = dist - r_vehicle - r_o (stage-major,
    J obstacles): np.maximum(s, -0.5 * eps) + eps, NaN propagated as np.maximum does."""
    J = obstacles.shape[0]
    floor = -0.5 * eps
    out = np.empty(dist.shape[0])
    for kj in range(dist.shape[0]):
        s = dist[kj] - r_vehicle - obstacles[kj % J, 2]
        out[kj] = (s if (s >= floor or s != s) else floor) + eps
    return out


@njit(**_NJIT)
def all_finite(dist: np.ndarray, g: np.ndarray, K: np.ndarray, sc3: np.ndarray) -> bool:
    """Whether every value of the risk inputs (risk_prepare's four arrays) is finite."""
    for a in (dist, K, sc3):
        for v in a:
            if not np.isfinite(v):
                return False
    for i in range(g.shape[0]):
        for j in range(g.shape[1]):
            if not np.isfinite(g[i, j]):
                return False
    return True


_RISK_GEOMETRY = direct(sys.modules[__name__], "risk_geometry")  # risk_prepare's calls
_RISK_CLEARANCES = direct(sys.modules[__name__], "risk_clearances")
_CLAMPED_BASES = direct(sys.modules[__name__], "clamped_bases")


def major_angles(P: np.ndarray) -> np.ndarray:
    """Major-axis angles (M,) of the ellipses P (M, 2, 2) by numpy's arctan2 (not compiled: the
    kernels take them from here so that they equal batch_ellipse_distance's to the bit)."""
    return 0.5 * np.arctan2(2.0 * P[:, 0, 1], P[:, 0, 0] - P[:, 1, 1])


def risk_prepare(
    points: np.ndarray,
    P_pos: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    weight: float,
    gamma: float,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """risk_finish's inputs: distances and gradients (compiled), K = w V^gamma and sc3 (numpy's
    power and arctan2, so that the risk term equals margins.risk_terms to the bit)."""
    y, x, area = _RISK_GEOMETRY(P_pos)
    dist, g, bases = _RISK_CLEARANCES(
        points, P_pos, np.arctan2(y, x), obstacles, float(r_vehicle), float(eps)
    )
    return dist, g, weight * area**gamma, bases**3  # numpy's arctan2 and powers


def clamped_cubes(
    dist: np.ndarray, obstacles: np.ndarray, r_vehicle: float, eps: float
) -> np.ndarray:
    """risk_finish's sc3 (N*J,): (max(s, -eps/2) + eps)^3 of the clearances s = dist - r_vehicle
    - r_o, with numpy's power (as margins.risk_terms computes it)."""
    return _CLAMPED_BASES(dist, obstacles, float(r_vehicle), float(eps)) ** 3  # numpy's power


def risk_terms(
    points: np.ndarray,
    P_pos: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    weight: float,
    gamma: float,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """margins.risk_terms through the kernels (the same arguments and results)."""
    dist, g, K, sc3 = risk_prepare(points, P_pos, obstacles, r_vehicle, weight, gamma, eps)
    return risk_finish(dist, g, K, sc3, obstacles, float(r_vehicle), float(eps))
