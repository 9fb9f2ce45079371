"""Compiled (numba) kernels of the reference path: the horizon and the projection of a step,
and the planner's grid A* (astar: planner._astar's search, the same path).

Scalar loops over the 20 stages and the few segments instead of numpy calls on small arrays,
with the numpy code's operations in its order: np.clip as max-then-min (x > lo ? x : lo, then
x < hi ? x : hi), Python's min/max (the first argument unless the second is strictly
smaller/larger), sums of two terms from the first. Only + - * / sqrt and rint, so the results
are ReferencePath's numpy versions to the last bit (tests/test_speedups.py). No fastmath.
Arguments are float64 C-contiguous arrays, floats, an int and a bool: one signature per kernel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smfbench import array_boxing  # noqa: F401 - its boxer, before any kernel compiles

_NJIT = {"cache": True, "fastmath": False, "error_model": "numpy"}


@njit(**_NJIT)
def _segment(s_nodes: np.ndarray, s: float) -> int:
    """np.clip(np.searchsorted(s_nodes, s, side="right") - 1, 0, len(s_nodes) - 2)."""
    lo, hi = 0, s_nodes.shape[0]  # first index with s_nodes[i] > s, by bisection
    while lo < hi:
        mid = (lo + hi) // 2
        if s < s_nodes[mid]:
            hi = mid
        else:
            lo = mid + 1
    i = lo - 1
    if i < 0:
        i = 0
    if i > s_nodes.shape[0] - 2:
        i = s_nodes.shape[0] - 2
    return i


@njit(**_NJIT)
def path_horizon(
    points: np.ndarray,
    d: np.ndarray,
    seg: np.ndarray,
    s_nodes: np.ndarray,
    theta_seg: np.ndarray,
    length: float,
    s0: float,
    n: int,
    dt: float,
    v_ref: float,
    two_decel: float,
    theta0: float,
    has_theta0: bool,
) -> tuple[np.ndarray, bool]:
    """ReferencePath.horizon's states (n+1, 4) and False, or, when the segment headings need
    unwrapping (a jump >= pi between stages), the states with the raw headings and True."""
    out = np.empty((n + 1, 4))
    sk = s0 if not (s0 < 0.0) else 0.0  # min(max(s0, 0.0), length), Python's semantics
    sk = sk if not (length < sk) else length
    for k in range(n + 1):
        rest = length - sk
        rest = rest if not (rest < 0.0) else 0.0
        vk = math.sqrt(two_decel * rest)
        vk = v_ref if not (vk < v_ref) else vk
        out[k, 3] = vk
        out[k, 0] = sk  # the arc length, replaced by the position below
        if k < n:
            sn = sk + dt * vk
            sk = sn if not (length < sn) else length
    wrap = False
    for k in range(n + 1):
        s = out[k, 0]
        i = _segment(s_nodes, s)
        t = (s - s_nodes[i]) / seg[i]
        out[k, 0] = points[i, 0] + t * d[i, 0]
        out[k, 1] = points[i, 1] + t * d[i, 1]
        out[k, 2] = theta_seg[i]
        if k > 0 and abs(out[k, 2] - out[k - 1, 2]) >= math.pi:
            wrap = True
    if has_theta0 and not wrap:
        c = 2.0 * math.pi * np.rint((theta0 - out[0, 2]) / (2.0 * math.pi))
        for k in range(n + 1):
            out[k, 2] = out[k, 2] + c
    return out, wrap


@njit(**_NJIT)
def path_project(
    points: np.ndarray,
    d: np.ndarray,
    seg: np.ndarray,
    s_nodes: np.ndarray,
    length: float,
    q0: float,
    q1: float,
    lo: float,
    hi: float,
) -> float:
    """ReferencePath.project's arc length of the point closest to (q0, q1) in [lo, hi]."""
    best_s = 0.0
    best_d = math.inf
    found = False
    for j in range(seg.shape[0]):
        a, b = s_nodes[j], s_nodes[j + 1]
        if not (b >= lo and a <= hi):
            continue
        t = ((q0 - points[j, 0]) * d[j, 0] + (q1 - points[j, 1]) * d[j, 1]) / (seg[j] * seg[j])
        s = a + t * seg[j]
        s_lo = a if a >= lo else lo  # np.maximum(a, lo)
        s_hi = b if b <= hi else hi  # np.minimum(b, hi)
        s = s if s > s_lo else s_lo  # np.clip
        s = s if s < s_hi else s_hi
        # point(s) - q
        sc = s if s > 0.0 else 0.0
        sc = sc if sc < length else length
        i = _segment(s_nodes, sc)
        u = (sc - s_nodes[i]) / seg[i]
        ex = points[i, 0] + u * d[i, 0] - q0
        ey = points[i, 1] + u * d[i, 1] - q1
        dist = math.sqrt(ex * ex + ey * ey)
        if not found or dist < best_d:
            best_s, best_d, found = s, dist, True
    return best_s


@njit(**_NJIT)
def path_track(
    points: np.ndarray,
    d: np.ndarray,
    seg: np.ndarray,
    s_nodes: np.ndarray,
    theta_seg: np.ndarray,
    length: float,
    q0: float,
    q1: float,
    lo: float,
    hi: float,
    n: int,
    dt: float,
    v_ref: float,
    two_decel: float,
    theta0: float,
) -> tuple[float, np.ndarray, bool]:
    """ReferencePath.track: path_project of (q0, q1) in [lo, hi], then path_horizon from there
    with theta0: the arc length and path_horizon's two results."""
    s = path_project(points, d, seg, s_nodes, length, q0, q1, lo, hi)
    out, wrapped = path_horizon(
        points, d, seg, s_nodes, theta_seg, length, s, n, dt, v_ref, two_decel, theta0, True
    )
    return s, out, wrapped


_SQRT2 = math.sqrt(2.0)


@njit(**_NJIT)
def _before(f: float, g: float, i: int, f2: float, g2: float, i2: int) -> bool:
    """(f, g, i) < (f2, g2, i2), as Python compares the tuples."""
    return f < f2 or (f == f2 and (g < g2 or (g == g2 and i < i2)))


@njit(**_NJIT)
def astar(
    free: np.ndarray,
    h: np.ndarray,
    i0: int,
    i1: int,
    cols: int,
    start_ok: np.ndarray,
    goal_ok: np.ndarray,
) -> np.ndarray:
    """planner._astar over the flat cells (free: bool, h: the heuristic, in cells), its edge
    test given as start_ok (8,) (the move out of the start cell i0 is clear) and goal_ok (8,)
    (the move into the goal cell i1 from i1 - move is clear), moves in _astar's order. The
    cells of the path (int64), empty if there is none.

    The open cells are an indexed binary heap keyed (f, g, cell) as _astar's entries, one entry
    a cell, lowered in place when its g falls (_astar pushes a second entry instead, and skips
    the first when it comes up: it has a larger key, so it comes after the second and finds the
    cell closed). Keys are distinct, so the smallest open key is popped first whatever the
    heap's layout, and the cells close in _astar's order: the same path, the costs summed the
    same way, without the stale entries (about 40% of _astar's pops).
    """
    moves = np.array([1, -1, cols, -cols, cols + 1, cols - 1, -cols + 1, -cols - 1], np.int64)
    costs = np.array([1.0, 1.0, 1.0, 1.0, _SQRT2, _SQRT2, _SQRT2, _SQRT2])
    n = free.shape[0]
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    slot = np.full(n, -1, np.int64)  # an open cell's place in the heap
    heap_f = np.empty(n)  # the heap: f and cell by place (g is g[cell])
    heap_c = np.empty(n, np.int64)
    g[i0] = 0.0
    heap_f[0], heap_c[0], slot[i0] = h[i0], i0, 0
    size = 1
    while size > 0:
        i = heap_c[0]
        gi = g[i]
        slot[i] = -1
        size -= 1
        if size > 0:  # the last entry sifted down from the root
            f_last, c_last = heap_f[size], heap_c[size]
            g_last = g[c_last]
            p = 0
            while True:
                c = 2 * p + 1
                if c >= size:
                    break
                d = c + 1
                if d < size and _before(
                    heap_f[d], g[heap_c[d]], heap_c[d], heap_f[c], g[heap_c[c]], heap_c[c]
                ):
                    c = d
                if not _before(heap_f[c], g[heap_c[c]], heap_c[c], f_last, g_last, c_last):
                    break
                heap_f[p], heap_c[p] = heap_f[c], heap_c[c]
                slot[heap_c[p]] = p
                p = c
            heap_f[p], heap_c[p], slot[c_last] = f_last, c_last, p
        if i == i1:
            k = 1
            c = i
            while parent[c] >= 0:
                c = parent[c]
                k += 1
            path = np.empty(k, np.int64)
            c = i
            for m in range(k - 1, -1, -1):
                path[m] = c
                c = parent[c]
            return path
        closed[i] = True
        special = i == i0
        for k in range(8):
            j = i + moves[k]
            if not free[j] or closed[j]:
                continue
            if special:
                if not start_ok[k]:
                    continue
            elif j == i1 and not goal_ok[k]:
                continue
            gj = gi + costs[k]
            if gj < g[j]:
                g[j] = gj
                parent[j] = i
                fj = gj + h[j]
                q = slot[j]
                if q < 0:  # a new entry at the end; else the cell's entry, its key lowered
                    q = size
                    size += 1
                while q > 0:  # sifted up
                    p = (q - 1) // 2
                    if not _before(fj, gj, j, heap_f[p], g[heap_c[p]], heap_c[p]):
                        break
                    heap_f[q], heap_c[q] = heap_f[p], heap_c[p]
                    slot[heap_c[q]] = q
                    q = p
                heap_f[q], heap_c[q], slot[j] = fj, j, q
    return np.empty(0, np.int64)


COLLISION, OUT_OF_BOUNDS, REACHED = 1, 2, 3  # position_outcome's codes (0: none yet)


@njit(**_NJIT)
def position_outcome(
    p: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    bounds: np.ndarray,
    goal: np.ndarray,
    tol: float,
) -> int:
    """The outcome classify() gives one true position p (2,), as a code: COLLISION (the nearest
    obstacle's clearance sqrt(dx * dx + dy * dy) - r_o, the first smallest as Python's min
    takes it, minus r_vehicle below 0), OUT_OF_BOUNDS (outside bounds = [x0, x1, y0, y1]),
    REACHED (within tol of goal (2,)), else 0; obstacles (J, 3), J may be 0."""
    px, py = p[0], p[1]
    if obstacles.shape[0] > 0:
        nearest = 0.0
        for j in range(obstacles.shape[0]):
            dx, dy = px - obstacles[j, 0], py - obstacles[j, 1]
            d = math.sqrt(dx * dx + dy * dy) - obstacles[j, 2]
            if j == 0 or d < nearest:
                nearest = d
        if nearest - r_vehicle < 0.0:
            return COLLISION
    if px < bounds[0] or px > bounds[1] or py < bounds[2] or py > bounds[3]:
        return OUT_OF_BOUNDS
    gx, gy = px - goal[0], py - goal[1]
    if math.sqrt(gx * gx + gy * gy) <= tol:
        return REACHED
    return 0


@njit(**_NJIT)
def plant_step(
    x: np.ndarray, u: np.ndarray, tan_delta: float, w: np.ndarray, dt: float, wheelbase: float
) -> np.ndarray:
    """The episode's true state after one step, model.step_one(x, u, dt, wheelbase) + w, with
    its operations in its order: cos and sin from libm (numpy's float64 cos and sin are libm's
    here, as for mpc.kernels.rollout_linearise), tan_delta = np.tan(u[0]) from the caller
    (numpy's SIMD tan can differ from libm's by an ulp)."""
    th = x[2]
    dv = dt * x[3]
    out = np.empty(4)
    out[0] = (x[0] + dv * math.cos(th)) + w[0]
    out[1] = (x[1] + dv * math.sin(th)) + w[1]
    out[2] = (th + dv * tan_delta / wheelbase) + w[2]
    out[3] = (x[3] + dt * u[1]) + w[3]
    return out
