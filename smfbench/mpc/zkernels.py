"""Compiled (numba) kernels of the open-loop and zonotopic MPC margins.

margins.zonotope_risk_terms (the zonotope clearances: vertices_2d and point_distance_2d per
stage, the areas), margins.propagate_zonotope_generators (remainder_bound_box, from_box,
reduce_order with Girard's score) and margins.propagate_smf_shapes (remainder_bound,
box_outer_shape, two trace sums per stage) as loops, with the numpy code's operations in its
order: a row of a C-ordered array summed pairwise as numpy does (_pairwise_sum), a row of an
F-ordered one (what compact's fancy indexing returns) and a column added in order, its stable
argsort as a stable insertion sort, the small products by BLAS (A_k @ G as numpy's gemm, or gemv
for one column), the arctan2 and the powers from numpy (its SIMD arctan2 and pow can differ from
libm's by an ulp); a non-finite result reruns the numpy code (its result, or its exception).
On this machine the results are the numpy code's to the last bit (tests/test_kernels.py). No
fastmath, no parallel. Arguments are float64 C-contiguous arrays, floats, ints and bools: one
compiled signature per kernel.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from numba import njit

from smfbench.dispatch import direct
from smfbench.estimators import kernels as ek
from smfbench.estimators.kernels import _NJIT
from smfbench.estimators.zkernels import (  # noqa: F401 (re-exported for the tests)
    _box_generators,
    _compact,
    _pairwise_sum,
    _row_abs_sums,
    _sequential_sum,
    _stable_argsort,
    reduce_girard,
    remainder_bound_box,
)
from smfbench.mpc import kernels as mk
from smfbench.mpc import margins
from smfbench.sets import zonotope as zono
from smfbench.sets.zonotope import _ZERO

# ----------------------------------------------------------------------------- zonotope clearance


@njit(**_NJIT)
def vertices_2d(G: np.ndarray, ang: np.ndarray) -> np.ndarray:
    """zonotope.vertices_2d(0, G) for G (2, m): the vertices (2m', 2) counter-clockwise (m' the
    nonzero generators; one vertex, the origin, if none). ang (m,) = np.arctan2(H[1], H[0]) of
    every column of G oriented into the upper half-plane (H), from numpy."""
    m = G.shape[1]
    keep = np.empty(m, np.int64)
    k = 0
    for j in range(m):
        if max(abs(G[0, j]), abs(G[1, j])) > _ZERO:
            keep[k] = j
            k += 1
    if k == 0:
        return np.zeros((1, 2))
    Hx = np.empty(k)
    Hy = np.empty(k)
    a = np.empty(k)
    for c in range(k):
        j = keep[c]
        g0, g1 = G[0, j], G[1, j]
        if g1 < 0 or (g1 == 0 and g0 < 0):
            g0, g1 = -g0, -g1
        Hx[c], Hy[c], a[c] = g0, g1, ang[j]
    order = _stable_argsort(a)
    Sx = np.empty(k)
    Sy = np.empty(k)
    for c in range(k):
        Sx[c], Sy[c] = Hx[order[c]], Hy[order[c]]
    # H.sum(axis=1) of numpy's H, F-ordered (compact's fancy indexing): columns added in order
    start0 = 0.0 - _sequential_sum(Sx)
    start1 = 0.0 - _sequential_sum(Sy)
    V = np.empty((2 * k, 2))
    V[0, 0], V[0, 1] = start0 + 0.0, start1 + 0.0
    cx = cy = 0.0
    for i in range(2 * k - 1):
        if i < k:
            sx, sy = 2.0 * Sx[i], 2.0 * Sy[i]
        else:
            sx, sy = -2.0 * Sx[i - k], -2.0 * Sy[i - k]
        if i == 0:
            cx, cy = sx, sy
        else:
            cx, cy = cx + sx, cy + sy
        V[i + 1, 0], V[i + 1, 1] = start0 + cx, start1 + cy
    return V


@njit(**_NJIT)
def _edges(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The polygon V's edges V[v+1] - V[v] (nv, 2) (the last closing it) and their squared
    lengths (nv,), never below 1e-300: what _clearance_edges reads for every point."""
    nv = V.shape[0]
    E = np.empty((nv, 2))
    L2 = np.empty(nv)
    for v in range(nv):
        w = v + 1 if v + 1 < nv else 0
        ab0, ab1 = V[w, 0] - V[v, 0], V[w, 1] - V[v, 1]
        E[v, 0], E[v, 1] = ab0, ab1
        L2[v] = max(ab0 * ab0 + ab1 * ab1, 1e-300)
    return E, L2


@njit(**_NJIT)
def _clearance(V: np.ndarray, d0: float, d1: float, out_g: np.ndarray, row: int) -> float:
    """margins.zonotope_clearance of one point: the distance from diff = o - c = (d0, d1) to the
    polygon V (zonotope.point_distance_2d), its gradient in c written to out_g[row]."""
    E, L2 = _edges(V)
    return _clearance_edges(V, E, L2, d0, d1, out_g, row)


@njit(**_NJIT)
def _clearance_edges(
    V: np.ndarray,
    E: np.ndarray,
    L2: np.ndarray,
    d0: float,
    d1: float,
    out_g: np.ndarray,
    row: int,
) -> float:
    """_clearance with V's edges and squared lengths given (_edges: computed once a polygon,
    the same arithmetic); the inside test stops at the first edge the point is outside of."""
    nv = V.shape[0]
    if nv == 1:
        e0, e1 = d0 - V[0, 0], d1 - V[0, 1]
        dist = math.sqrt(e0 * e0 + e1 * e1)
        n0, n1 = V[0, 0], V[0, 1]
    else:
        best = math.inf
        kbest = -1
        n0 = n1 = 0.0
        inside = True
        for v in range(nv):
            a0, a1 = V[v, 0], V[v, 1]
            ab0, ab1 = E[v, 0], E[v, 1]
            ap0, ap1 = d0 - a0, d1 - a1
            t = (ap0 * ab0 + ap1 * ab1) / L2[v]
            t = t if t > 0.0 else 0.0  # np.clip(t, 0, 1)
            t = t if t < 1.0 else 1.0
            p0, p1 = a0 + t * ab0, a1 + t * ab1
            e0, e1 = d0 - p0, d1 - p1
            d2 = e0 * e0 + e1 * e1
            if kbest < 0 or d2 < best:  # np.argmin: the first smallest
                best, kbest, n0, n1 = d2, v, p0, p1
            if inside and not ab0 * ap1 - ab1 * ap0 >= -1e-12:
                inside = False
        dist = math.sqrt(best)
        if inside:
            dist, n0, n1 = 0.0, d0, d1
    if dist > 0.0:
        den = max(dist, 1e-300)
        out_g[row, 0] = (n0 - d0) / den
        out_g[row, 1] = (n1 - d1) / den
    else:
        centre = max(math.sqrt(d0 * d0 + d1 * d1), 1e-12)
        out_g[row, 0] = -d0 / centre
        out_g[row, 1] = -d1 / centre
    return dist


@njit(**_NJIT)
def _same_stage(G_pos: np.ndarray, k: int) -> bool:
    """Whether stage k's generators equal stage k - 1's (a tube holds its last stages)."""
    for i in range(G_pos.shape[1]):
        for m in range(G_pos.shape[2]):
            if G_pos[k, i, m] != G_pos[k - 1, i, m]:
                return False
    return True


@njit(**_NJIT)
def held_stages(G_pos: np.ndarray) -> np.ndarray:
    """(N,) bool: whether stage k's generators equal stage k - 1's (stage 0: False)."""
    N = G_pos.shape[0]
    held = np.zeros(N, np.bool_)
    for k in range(1, N):
        held[k] = _same_stage(G_pos, k)
    return held


@njit(**_NJIT)
def zonotope_clearances(
    points: np.ndarray, G_pos: np.ndarray, ang: np.ndarray, obstacles: np.ndarray, held: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The clearances of margins.zonotope_risk_terms before the radii: distance (N*J,) from each
    obstacle centre o_j to points_k + Z(0, G_pos,k) and its gradient in points_k (N*J, 2),
    stage-major; held (N,): held_stages(G_pos), a held stage reusing the vertices before it;
    ang (F, m): fresh_angles(G_pos, held), a row per stage not held, in stage order."""
    N, J = points.shape[0], obstacles.shape[0]
    dist = np.empty(N * J)
    g = np.empty((N * J, 2))
    V = vertices_2d(G_pos[0], ang[0])
    E, L2 = _edges(V)
    row = 0  # ang's row of the last stage not held
    for k in range(N):
        if k > 0 and not held[k]:  # a held stage: the vertices before it
            row += 1
            V = vertices_2d(G_pos[k], ang[row])
            E, L2 = _edges(V)
        for j in range(J):
            kj = k * J + j
            d0, d1 = obstacles[j, 0] - points[k, 0], obstacles[j, 1] - points[k, 1]
            dist[kj] = _clearance_edges(V, E, L2, d0, d1, g, kj)
    return dist, g


@njit(**_NJIT)
def area_2d(G: np.ndarray) -> float:
    """zonotope.area_2d of G (2, m): 2 sum_ij |G_0i G_1j - G_1i G_0j| (numpy's pairwise sum)."""
    m = G.shape[1]
    if m < 2:
        return 0.0
    cross = np.empty(m * m)
    for i in range(m):
        for j in range(m):
            cross[i * m + j] = abs(G[0, i] * G[1, j] - G[1, i] * G[0, j])
    return 2.0 * _pairwise_sum(cross, m * m)


@njit(**_NJIT)
def zonotope_areas(G_pos: np.ndarray, held: np.ndarray) -> np.ndarray:
    """The areas (N,) of the stages' position zonotopes (held (N,): held_stages(G_pos), a held
    stage taking the area before it)."""
    N = G_pos.shape[0]
    V = np.empty(N)
    V[0] = area_2d(G_pos[0])
    for k in range(1, N):
        V[k] = V[k - 1] if held[k] else area_2d(G_pos[k])
    return V


@njit(**_NJIT)
def upper_halves(G: np.ndarray, held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The generators (N, 2, m) of the stages not held (held (N,), stage 0 never), each column
    turned into the upper half-plane as vertices_2d does: their x and y (F, m), stage order."""
    N, m = G.shape[0], G.shape[2]
    F = 1
    for k in range(1, N):
        if not held[k]:
            F += 1
    H0 = np.empty((F, m))
    H1 = np.empty((F, m))
    row = 0
    for k in range(N):
        if k > 0 and held[k]:
            continue
        for j in range(m):
            g0, g1 = G[k, 0, j], G[k, 1, j]
            if g1 < 0 or (g1 == 0 and g0 < 0):  # np.where(flip, -g, g): -g exactly
                g0, g1 = -g0, -g1
            H0[row, j], H1[row, j] = g0, g1
        row += 1
    return H0, H1


# zonotope_risk_prepare's kernels without numba's type dispatch (dispatch.direct)
_HELD_STAGES = direct(sys.modules[__name__], "held_stages")
_ZONOTOPE_CLEARANCES = direct(sys.modules[__name__], "zonotope_clearances")
_ZONOTOPE_AREAS = direct(sys.modules[__name__], "zonotope_areas")
_UPPER_HALVES = direct(sys.modules[__name__], "upper_halves")


def fresh_angles(G: np.ndarray, held: np.ndarray) -> np.ndarray:
    """np.arctan2(H[1], H[0]) (F, m) of upper_halves(G, held): the angles zonotope_clearances
    reads, one row per stage not held (numpy's arctan2, not compiled: see the docstring)."""
    H0, H1 = _UPPER_HALVES(G, held)
    return np.arctan2(H1, H0)


def zonotope_risk_prepare(
    points: np.ndarray,
    G_pos: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    weight: float,
    gamma: float,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """kernels.risk_finish's inputs for zonotopic sets (as kernels.risk_prepare's for ellipses):
    the clearances and gradients (compiled), K = w V^gamma and sc3 (numpy's power)."""
    G = np.ascontiguousarray(G_pos, float)
    held = _HELD_STAGES(G)
    ang = fresh_angles(G, held)  # only the stages not held: the vertices the kernels build
    obs = np.ascontiguousarray(obstacles, float)
    dist, g = _ZONOTOPE_CLEARANCES(np.ascontiguousarray(points, float), G, ang, obs, held)
    K = weight * _ZONOTOPE_AREAS(G, held) ** gamma  # numpy's power
    return dist, g, K, mk.clamped_cubes(dist, obs, r_vehicle, eps)


def zonotope_risk_terms(
    points: np.ndarray,
    G_pos: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    weight: float,
    gamma: float,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """margins.zonotope_risk_terms through the kernels (the same arguments and results)."""
    dist, g, K, sc3 = zonotope_risk_prepare(points, G_pos, obstacles, r_vehicle, weight, gamma, eps)
    obs = np.ascontiguousarray(obstacles, float)
    val, grad, hess = mk.risk_finish(dist, g, K, sc3, obs, float(r_vehicle), float(eps))
    if not (np.isfinite(val).all() and np.isfinite(hess).all()):  # non-finite sets: as before
        return margins.zonotope_risk_terms(points, G_pos, obstacles, r_vehicle, weight, gamma, eps)
    return val, grad, hess


# ----------------------------------------------------------------------------- propagation


@njit(**_NJIT)
def _map(A: np.ndarray, G: np.ndarray) -> np.ndarray:
    """A @ G (n, m) as numpy's matmul: BLAS gemm, gemv for one column, nothing for none."""
    m = G.shape[1]
    if m == 0:
        return np.zeros((A.shape[0], 0))
    if m == 1:
        return (A @ G[:, 0].copy()).reshape(A.shape[0], 1)
    return A @ G


@njit(**_NJIT)
def propagate_generators(
    G0: np.ndarray,
    g0_c_order: bool,
    x_nom: np.ndarray,
    A: np.ndarray,
    G_w: np.ndarray,
    limit: int,
    dt: float,
) -> np.ndarray:
    """margins.propagate_zonotope_generators: position generators (N, 2, m), zero-padded;
    G_w the process box's generators, limit the reduction's generator count; g0_c_order: the
    caller's G0 is C-ordered (numpy then sums its rows pairwise; the later G are F-ordered)."""
    N = A.shape[0]
    n = G0.shape[0]
    G = G0
    out = []
    m_max = 0
    for k in range(N):
        rho = remainder_bound_box(x_nom[k], _row_abs_sums(G, g0_c_order and k == 0), dt)
        G_r = _box_generators(rho)
        AG = _map(A[k], G)
        ma, mr, mw = AG.shape[1], G_r.shape[1], G_w.shape[1]
        M = np.empty((n, ma + mr + mw))
        M[:, :ma] = AG
        M[:, ma : ma + mr] = G_r
        M[:, ma + mr :] = G_w
        G = reduce_girard(M, limit)
        out.append(G[:2].copy())
        m_max = max(m_max, G.shape[1])
    pos = np.zeros((N, 2, m_max))
    for k in range(N):
        pos[k, :, : out[k].shape[1]] = out[k]
    return pos


@njit(**_NJIT)
def _trace_sum(P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """margins._trace_sum: the trace-minimising Minkowski sum (P1 or P2 if the other is 0)."""
    n = P1.shape[0]
    t1 = 0.0
    t2 = 0.0
    for i in range(n):
        t1 += P1[i, i]
        t2 += P2[i, i]
    if t2 <= 0.0:
        return P1
    if t1 <= 0.0:
        return P2
    p = math.sqrt(t1 / t2)
    a, b = 1.0 + 1.0 / p, 1.0 + p
    S = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            S[i, j] = a * P1[i, j] + b * P2[i, j]
    return S


@njit(**_NJIT)
def _box_outer_shape(b: np.ndarray) -> np.ndarray:
    """ellipsoid.box_outer_shape: diag(m b b), m the number of nonzero half-widths."""
    n = b.shape[0]
    m = 0
    for i in range(n):
        if b[i] != 0.0:
            m += 1
    Q = np.zeros((n, n))
    for i in range(n):
        Q[i, i] = m * b[i] * b[i]
    return Q


@njit(**_NJIT)
def propagate_shapes(
    P0: np.ndarray, x_nom: np.ndarray, A: np.ndarray, process_bound: np.ndarray, dt: float
) -> np.ndarray:
    """margins.propagate_smf_shapes: P_1..P_N (N, 4, 4), A_k P A_k' by BLAS as numpy's @."""
    Q = _box_outer_shape(process_bound)
    N = A.shape[0]
    out = np.empty((N, 4, 4))
    P = P0
    for k in range(N):
        Ak = A[k]
        P1 = Ak @ P @ Ak.T
        rho = ek.remainder_bound(x_nom[k], P, dt)
        P = _trace_sum(_trace_sum(P1, _box_outer_shape(rho)), Q)
        out[k] = P
    return out


def propagate_zonotope_generators(
    G0: np.ndarray, x_nom: np.ndarray, A: np.ndarray, process_bound: np.ndarray, dt: float
) -> np.ndarray:
    """margins.propagate_zonotope_generators through the kernel (the same arguments and
    results); a G0 that is not C-contiguous float64 takes the numpy code (whose matmul would not
    call BLAS at the first stage)."""
    G0 = np.asarray(G0)
    c_order = bool(G0.flags.c_contiguous)
    if not (G0.dtype == np.float64 and G0.ndim == 2 and (c_order or G0.flags.f_contiguous)):
        return margins.propagate_zonotope_generators(G0, x_nom, A, process_bound, dt)
    n_gen = max(G0.shape[1], 4)
    limit = max(int(math.floor(n_gen / 4.0 * 4 + 1e-9)), 4)  # reduce_order's, order n_gen / 4
    _, G_w = zono.from_box(np.zeros(4), process_bound)
    pos = propagate_generators(
        np.ascontiguousarray(G0),
        c_order,
        np.ascontiguousarray(x_nom, float),
        np.ascontiguousarray(A, float),
        np.ascontiguousarray(G_w, float),
        limit,
        float(dt),
    )
    if not np.isfinite(pos).all():  # the numpy code's result (or exception), as before
        return margins.propagate_zonotope_generators(G0, x_nom, A, process_bound, dt)
    return pos


def propagate_smf_shapes(
    P0: np.ndarray, x_nom: np.ndarray, A: np.ndarray, process_bound: np.ndarray, dt: float
) -> np.ndarray:
    """margins.propagate_smf_shapes through the kernel (the same arguments and results); a P0
    that is not C-contiguous float64 takes the numpy code."""
    if not (P0.dtype == np.float64 and P0.shape == (4, 4) and P0.flags.c_contiguous):
        return margins.propagate_smf_shapes(P0, x_nom, A, process_bound, dt)
    out = propagate_shapes(
        P0,
        np.ascontiguousarray(x_nom, float),
        np.ascontiguousarray(A, float),
        np.ascontiguousarray(process_bound, float),
        float(dt),
    )
    if not np.isfinite(out).all():  # remainder_bound's OverflowError, NaN: as before
        return margins.propagate_smf_shapes(P0, x_nom, A, process_bound, dt)
    return out
