"""Per-controller obstacle margins and the SMF-MPC risk term, vectorised over stages x obstacles."""

from __future__ import annotations

import math

import numpy as np

from smfbench.sets import zonotope as zono
from smfbench.sets.ellipsoid import box_outer_shape
from smfbench.sim.model import remainder_bound, remainder_bound_box

_NEWTON_ITERS = 40
_FALLBACK_NORMAL = np.array([1.0, 0.0])


def sym2_eig(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decomposition of symmetric 2x2 matrices P (M, 2, 2): values (M, 2), axes (M, 2, 2)."""
    a, b, d = P[:, 0, 0], P[:, 0, 1], P[:, 1, 1]
    mean = 0.5 * (a + d)
    rad = np.sqrt(0.25 * (a - d) ** 2 + b * b)
    lam = np.stack([mean + rad, mean - rad], axis=1)
    ang = 0.5 * np.arctan2(2.0 * b, a - d)  # direction of the major axis
    c, s = np.cos(ang), np.sin(ang)
    U = np.stack([np.stack([c, -s], axis=1), np.stack([s, c], axis=1)], axis=1)  # columns = axes
    return np.maximum(lam, 1e-18), U


def batch_ellipse_distance(
    o: np.ndarray, c: np.ndarray, P: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance (M,) from points o (M, 2) to ellipses E(c, P) and its gradient w.r.t. c (M, 2).

    Outside points: the secular equation (MATH.md 4) sum a_i d_i^2 / (a_i + mu)^2 = S(mu) = 1
    solved by Newton on 1/sqrt(S(mu)) - 1, which is increasing and concave (Cauchy-Schwarz), so
    Newton from below never overshoots; it starts at the lower bound sqrt(sum a_i d_i^2) - a_max
    of the root, where it is nearly linear: one to three iterations. Points inside get distance 0
    and the gradient of the centre distance (the risk term clamps them anyway).
    """
    a, b, d = P[:, 0, 0], P[:, 0, 1], P[:, 1, 1]
    mean = 0.5 * (a + d)
    rad = np.sqrt(0.25 * (a - d) ** 2 + b * b)
    l1 = np.maximum(mean + rad, 1e-18)  # major
    l2 = np.maximum(mean - rad, 1e-18)  # minor
    ang = 0.5 * np.arctan2(2.0 * b, a - d)  # direction of the major axis
    cs, sn = np.cos(ang), np.sin(ang)
    dx, dy = o[:, 0] - c[:, 0], o[:, 1] - c[:, 1]
    d1 = cs * dx + sn * dy  # U' (o - c)
    d2 = cs * dy - sn * dx
    outside = d1 * d1 / l1 + d2 * d2 / l2 > 1.0
    mu = np.zeros(len(o))
    idx = outside.nonzero()[0]
    every = idx.size == len(o)  # the common case: no point inside its ellipse, no selection
    if idx.size:
        L1, L2 = (l1, l2) if every else (l1[idx], l2[idx])
        T1, T2 = (L1 * d1**2, L2 * d2**2) if every else (L1 * d1[idx] ** 2, L2 * d2[idx] ** 2)
        m = np.maximum(np.sqrt(T1 + T2) - L1, 0.0)  # S(m) >= 1: at or below the root
        for _ in range(_NEWTON_ITERS):
            w1, w2 = 1.0 / (L1 + m), 1.0 / (L2 + m)
            s1, s2 = T1 * w1 * w1, T2 * w2 * w2
            S = s1 + s2
            step = S * (np.sqrt(S) - 1.0) / (s1 * w1 + s2 * w2)
            m = m + step
            if (np.abs(step) <= 1e-13 * (1.0 + m)).all():
                break
        mu[idx] = m
    w1, w2 = d1 / (l1 + mu), d2 / (l2 + mu)  # x* - o = -mu U w
    wn = np.hypot(w1, w2)
    g = np.empty((len(o), 2))
    if every:  # np.where below would pick its first branch everywhere
        g[:, 0] = (sn * w2 - cs * w1) / wn
        g[:, 1] = -(sn * w1 + cs * w2) / wn
        return mu * wn, g
    dist = np.where(outside, mu * wn, 0.0)
    wn_safe = np.where(outside, wn, 1.0)
    centre = np.where(outside, 1.0, np.maximum(np.hypot(dx, dy), 1e-12))
    g[:, 0] = np.where(outside, (sn * w2 - cs * w1) / wn_safe, -dx / centre)
    g[:, 1] = np.where(outside, -(sn * w1 + cs * w2) / wn_safe, -dy / centre)
    return dist, g


def normals(points: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """Unit vectors (N, J, 2) from each obstacle centre to each planned position (N, 2)."""
    d = points[:, None, :] - obstacles[None, :, :2]
    norm = np.sqrt(d[:, :, :1] * d[:, :, :1] + d[:, :, 1:] * d[:, :, 1:])
    return np.where(norm > 1e-9, d / np.maximum(norm, 1e-12), _FALLBACK_NORMAL)


def propagate_smf_shapes(
    P0: np.ndarray, x_nom: np.ndarray, A: np.ndarray, process_bound: np.ndarray, dt: float
) -> np.ndarray:
    """Open-loop SMF time update of the shape along the plan: P_1..P_N (N, 4, 4).

    Trace-minimising Minkowski sums (closed form) keep it fast; each one is a valid outer bound.
    """
    Q = box_outer_shape(process_bound)
    N = len(A)
    out = np.empty((N, 4, 4))
    P = P0
    for k in range(N):
        P1 = A[k] @ P @ A[k].T
        rho = remainder_bound(x_nom[k], P, dt)
        P = _trace_sum(_trace_sum(P1, box_outer_shape(rho)), Q)
        out[k] = P
    return out


def propagate_covariance(P0: np.ndarray, A: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Open-loop linearised covariance propagation along the plan: P_1..P_N (N, 4, 4)."""
    N = len(A)
    out = np.empty((N, 4, 4))
    P = P0
    for k in range(N):
        P = A[k] @ P @ A[k].T + Q
        out[k] = P
    return out


def _trace_sum(P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    t1, t2 = np.trace(P1), np.trace(P2)
    if t2 <= 0.0:
        return P1
    if t1 <= 0.0:
        return P2
    p = math.sqrt(t1 / t2)
    return (1.0 + 1.0 / p) * P1 + (1.0 + p) * P2


def support_margins(P_pos: np.ndarray, n: np.ndarray, scale: float) -> np.ndarray:
    """scale * sqrt(n' P_pos,k n) for stages k and obstacles j: P_pos (N, 2, 2), n (N, J, 2)."""
    nx, ny = n[:, :, 0], n[:, :, 1]
    p00, p11 = P_pos[:, 0, 0, None], P_pos[:, 1, 1, None]
    p01 = P_pos[:, 0, 1, None] + P_pos[:, 1, 0, None]
    quad = p00 * nx * nx + p01 * nx * ny + p11 * ny * ny
    return scale * np.sqrt(np.maximum(quad, 0.0))


def risk_terms(
    points: np.ndarray,
    P_pos: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    weight: float,
    gamma: float,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Convexified risk w V^gamma / (d + eps) at the plan (MATH.md 6).

    Returns per stage the value (N,), gradient (N, 2) and PSD Hessian (N, 2, 2) in the position;
    d is the exact ellipse-to-obstacle clearance; below -eps / 2 phi continues as its quadratic
    expansion (MATH.md 6, problem 9); V is the frozen ellipse area.
    """
    N, J = len(points), len(obstacles)
    det = P_pos[:, 0, 0] * P_pos[:, 1, 1] - P_pos[:, 0, 1] * P_pos[:, 1, 0]
    V = math.pi * np.sqrt(np.maximum(det, 0.0))  # (N,)
    K = weight * V**gamma
    c = np.repeat(points, J, axis=0)
    o = np.broadcast_to(obstacles[:, :2], (N, J, 2)).reshape(N * J, 2)  # np.tile, cheaper
    dist, g = batch_ellipse_distance(o, c, np.repeat(P_pos, J, axis=0))
    s = (dist.reshape(N, J) - r_vehicle - obstacles[:, 2]).ravel()
    s_clamp = np.maximum(s, -0.5 * eps)
    sc = s_clamp + eps
    Kr = np.repeat(K, J)
    # below the clamp, phi continues as its second-order expansion: convex, decreasing, C2
    ds = s - s_clamp  # <= 0, nonzero only below the clamp
    d2 = 2.0 * Kr / sc**3
    d1 = -Kr / sc**2 + d2 * ds
    val = Kr / sc + (-Kr / sc**2) * ds + 0.5 * d2 * ds * ds
    grad = (d1[:, None] * g).reshape(N, J, 2).sum(axis=1)
    hess = (d2[:, None, None] * g[:, :, None] * g[:, None, :]).reshape(N, J, 2, 2).sum(axis=1)
    return val.reshape(N, J).sum(axis=1), grad, hess


# ---- zonotopic SMF sets: G_pos (N, 2, m) position generators per stage (zero columns allowed)


def zonotope_support_margins(G_pos: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Support-function margins ||G_pos,k' n_kj||_1 (N, J) for unit normals n (N, J, 2)."""
    return np.abs(np.einsum("kjd,kdm->kjm", n, G_pos)).sum(axis=2)


def zonotope_clearance(
    o: np.ndarray, c: np.ndarray, G: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact distance (M,) from points o (M, 2) to the 2-D zonotopes c + Z(0, G) (c (M, 2), G
    (2, m) shared) and its gradient w.r.t. c (M, 2): (x* - o) / dist, x* the nearest point
    (Danskin; MATH.md 4). Points inside get distance 0 and the gradient of the centre distance."""
    V = zono.vertices_2d(np.zeros(2), G)
    diff = o - c
    dist, near = zono.point_distance_2d(V, diff)
    g_out = (near - diff) / np.maximum(dist, 1e-300)[:, None]
    centre_dist = np.linalg.norm(diff, axis=1)
    g_in = -diff / np.maximum(centre_dist, 1e-12)[:, None]
    return dist, np.where((dist > 0.0)[:, None], g_out, g_in)


def zonotope_risk_terms(
    points: np.ndarray,
    G_pos: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    weight: float,
    gamma: float,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The risk term of risk_terms on zonotopes: V the exact area of the stage's position
    zonotope (4 sum_{i<j} |det[g_i g_j]|), d the exact zonotope-to-obstacle clearance
    dist(o, Z_pos) - r_vehicle - r_o; same clamp and PSD convexification (MATH.md 6)."""
    N, J = len(points), len(obstacles)
    frozen = bool(np.all(G_pos == G_pos[:1]))
    V = np.array([zono.area_2d(G_pos[0 if frozen else k]) for k in range(N)])
    K = weight * V**gamma
    dist = np.empty(N * J)
    g = np.empty((N * J, 2))
    c = np.repeat(points, J, axis=0)
    o = np.broadcast_to(obstacles[:, :2], (N, J, 2)).reshape(N * J, 2)  # np.tile, cheaper
    if frozen:
        dist, g = zonotope_clearance(o, c, G_pos[0])
    else:
        for k in range(N):
            rows = slice(k * J, (k + 1) * J)
            dist[rows], g[rows] = zonotope_clearance(o[rows], c[rows], G_pos[k])
    s = (dist.reshape(N, J) - r_vehicle - obstacles[:, 2]).ravel()
    s_clamp = np.maximum(s, -0.5 * eps)
    sc = s_clamp + eps
    Kr = np.repeat(K, J)
    ds = s - s_clamp  # <= 0, nonzero only below the clamp
    d2 = 2.0 * Kr / sc**3
    d1 = -Kr / sc**2 + d2 * ds
    val = Kr / sc + (-Kr / sc**2) * ds + 0.5 * d2 * ds * ds
    grad = (d1[:, None] * g).reshape(N, J, 2).sum(axis=1)
    hess = (d2[:, None, None] * g[:, :, None] * g[:, None, :]).reshape(N, J, 2, 2).sum(axis=1)
    return val.reshape(N, J).sum(axis=1), grad, hess


def propagate_zonotope_generators(
    G0: np.ndarray, x_nom: np.ndarray, A: np.ndarray, process_bound: np.ndarray, dt: float
) -> np.ndarray:
    """Open-loop zonotopic SMF time update along the plan: position generators (N, 2, m).

    G_{k+1} = reduce([A_k G_k, box(rho_k), box(b_w)]) to G0's generator count (Girard), rho_k the
    box remainder bound over the interval hull; columns padded with zeros to a common m.
    """
    n_gen = max(G0.shape[1], 4)
    _, G_w = zono.from_box(np.zeros(4), process_bound)
    out = []
    G = G0
    for k in range(len(A)):
        rho = remainder_bound_box(x_nom[k], zono.radius(G), dt)
        _, G_r = zono.from_box(np.zeros(4), rho)
        G = zono.reduce_order(x_nom[k], np.hstack([A[k] @ G, G_r, G_w]), n_gen / 4.0)
        out.append(G[:2])
    m = max(g.shape[1] for g in out)
    pos = np.zeros((len(out), 2, m))
    for k, g in enumerate(out):
        pos[k, :, : g.shape[1]] = g
    return pos
