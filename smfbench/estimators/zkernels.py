"""Compiled (numba) kernels of the zonotope algebra (smfbench/sets/zonotope.py) and of the
zonotopic SMF's measurement update (ZonotopeSMF.apply_measurement).

The numpy code's operations in its order, which for sums depends on the memory order numpy
gives an array: a row of a C-ordered array is summed pairwise (_pairwise_sum, numpy's
np.add.reduce), a row of an F-ordered one (what fancy indexing along axis 1, so compact and
reduce_order, return) column by column (_sequential_sum); np.argsort(kind="stable") is a stable
insertion sort. Only + - * / abs, sqrt, floor and libm's cos/sin (as Python's math) are
computed here, so on this machine the results are the numpy code's to the last bit
(tests/test_kernels.py). No fastmath, no parallel. Arguments are float64 C-contiguous arrays,
floats, ints and bools: one compiled signature per kernel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smfbench.estimators import kernels as ek
from smfbench.estimators.kernels import (
    _NJIT,
    _THETA,
    EMPTY,
    FALLBACK,
    INSIDE,
    NON_FINITE,
    OK,
    OUTSIDE,
    UNCHANGED,
    UNDECIDED,
    UPDATED,
)
from smfbench.sets.zonotope import _ZERO

_PW_BLOCKSIZE = 128  # numpy's pairwise-summation block
_EPS = float(np.finfo(np.float64).eps)  # lstsq's default rcond is _EPS * max(n, m)


@njit(**_NJIT)
def _block_sum(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's pairwise sum of a[lo : lo + n] for n <= 128: sequential below 8 terms, else 8
    accumulators, combined as a tree, then the rest added in order."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(**_NJIT)
def _pairwise_sum(a: np.ndarray, n: int) -> float:
    """numpy's pairwise sum of a[:n] (a (k,) contiguous), what np.add.reduce does along
    a contiguous axis: blocks of at most 128 terms, longer runs split in two halves (at a multiple
    of 8) and summed left + right. Written without recursion (an explicit stack of the halves:
    numba's cache and recursion do not mix well)."""
    lo = n - n  # 0, as an int64 rather than a literal: one signature for _block_sum
    if n <= _PW_BLOCKSIZE:
        return _block_sum(a, lo, n)
    depth = 64
    f_lo = np.empty(depth, np.int64)
    f_n = np.empty(depth, np.int64)
    f_n2 = np.empty(depth, np.int64)
    f_state = np.empty(depth, np.int64)  # 0: new, 1: left half pending, 2: right half pending
    f_left = np.empty(depth)
    top = 0
    f_lo[0], f_n[0], f_state[0] = lo, n, 0
    result = 0.0
    while True:
        if f_state[top] == 0 and f_n[top] > _PW_BLOCKSIZE:
            n2 = f_n[top] // 2
            n2 -= n2 % 8
            f_n2[top], f_state[top] = n2, 1
            top += 1
            f_lo[top], f_n[top], f_state[top] = f_lo[top - 1], n2, 0
            continue
        r = _block_sum(a, f_lo[top], f_n[top])
        top -= 1
        while top >= 0:  # hand r up: a left half starts its right half, a right half combines
            if f_state[top] == 1:
                f_left[top], f_state[top] = r, 2
                break
            r = f_left[top] + r
            top -= 1
        if top < 0:
            result = r
            break
        lo2, n2 = f_lo[top] + f_n2[top], f_n[top] - f_n2[top]
        top += 1
        f_lo[top], f_n[top], f_state[top] = lo2, n2, 0
    return result


@njit(**_NJIT)
def pairwise_sum(a: np.ndarray) -> float:
    """np.sum(a) of a (k,) contiguous, bit for bit (tests/test_kernels.py)."""
    return _pairwise_sum(a, a.shape[0])


@njit(**_NJIT)
def _row_abs_sums(G: np.ndarray, pairwise: bool) -> np.ndarray:
    """np.abs(G).sum(axis=1) of G (n, m): each row summed pairwise if numpy's G is C-ordered,
    else (an F-ordered G, as fancy indexing along axis 1 returns) the columns added in order."""
    n, m = G.shape
    out = np.empty(n)
    row = np.empty(m)
    for i in range(n):
        for j in range(m):
            row[j] = abs(G[i, j])
        if pairwise:
            out[i] = _pairwise_sum(row, m)
        else:
            out[i] = _sequential_sum(row)
    return out


@njit(**_NJIT)
def _sequential_sum(a: np.ndarray) -> float:
    """a[0] + a[1] + ... in order (0.0 if a is empty)."""
    res = 0.0
    for i in range(a.shape[0]):
        res = a[i] if i == 0 else res + a[i]
    return res


@njit(**_NJIT)
def _lt(a: float, b: float) -> bool:
    """numpy's sort order of floats: NaN last."""
    return a < b or (b != b and a == a)


@njit(**_NJIT)
def _stable_argsort(key: np.ndarray) -> np.ndarray:
    """np.argsort(key, kind="stable") (insertion sort: ties keep their order)."""
    m = key.shape[0]
    idx = np.arange(m)
    for i in range(1, m):
        j = i
        t = idx[i]
        while j > 0 and _lt(key[t], key[idx[j - 1]]):
            idx[j] = idx[j - 1]
            j -= 1
        idx[j] = t
    return idx


@njit(**_NJIT)
def _kept_columns(G: np.ndarray) -> tuple[np.ndarray, int]:
    """Which columns of G zonotope.compact keeps (largest |entry| above _ZERO), and how many."""
    n, m = G.shape
    keep = np.zeros(m, np.bool_)
    k = 0
    for j in range(m):
        big = 0.0
        for i in range(n):
            big = max(big, abs(G[i, j]))
        if big > _ZERO:
            keep[j] = True
            k += 1
    return keep, k


@njit(**_NJIT)
def _copy_kept(G: np.ndarray, keep: np.ndarray, out: np.ndarray) -> np.ndarray:
    """out (n, k), in whatever memory order it has, filled with G's kept columns in order."""
    c = 0
    for j in range(G.shape[1]):
        if keep[j]:
            for i in range(G.shape[0]):
                out[i, c] = G[i, j]
            c += 1
    return out


@njit(**_NJIT)
def _compact(G: np.ndarray) -> np.ndarray:
    """zonotope.compact: G without the columns whose largest |entry| is <= _ZERO."""
    n = G.shape[0]
    keep, k = _kept_columns(G)
    return _copy_kept(G, keep, np.empty((n, k)))


@njit(**_NJIT)
def _box_generators(half: np.ndarray) -> np.ndarray:
    """zonotope.from_box(0, half)'s generators: diag(|half|) without the zero widths."""
    n = half.shape[0]
    k = 0
    for i in range(n):
        if abs(half[i]) > _ZERO:
            k += 1
    G = np.zeros((n, k))
    c = 0
    for i in range(n):
        if abs(half[i]) > _ZERO:
            G[i, c] = abs(half[i])
            c += 1
    return G


@njit(**_NJIT)
def remainder_bound_box(c: np.ndarray, half: np.ndarray, dt: float) -> np.ndarray:
    """smfbench.sim.model.remainder_bound_box: rho (4,) over the box |x - c| <= half."""
    r_th, r_v = abs(half[2]), abs(half[3])
    v_max = abs(c[3]) + r_v
    rho_b = 0.5 * ek._hessian_norm_bound(v_max, dt) * (r_th * r_th + r_v * r_v)
    cos_sup, sin_sup = ek._sup_abs_cos_sin(c[2] - r_th, c[2] + r_th)
    rho = np.zeros(4)
    b0 = 0.5 * dt * (v_max * cos_sup * r_th * r_th + 2.0 * sin_sup * r_th * r_v)
    b1 = 0.5 * dt * (v_max * sin_sup * r_th * r_th + 2.0 * cos_sup * r_th * r_v)
    rho[0] = b0 if b0 < rho_b else rho_b  # Python's min(rho_b, b)
    rho[1] = b1 if b1 < rho_b else rho_b
    return rho


@njit(**_NJIT)
def reduce_girard(G: np.ndarray, limit: int) -> np.ndarray:
    """zonotope.reduce_order(c, G, order) with Girard's score, limit = max(floor(order n), n)."""
    n = G.shape[0]
    G = _compact(G)
    m = G.shape[1]
    if m <= limit:
        return G
    key = np.empty(m)  # -score: ||g||_1 - ||g||_inf, the column summed row by row
    for j in range(m):
        s = abs(G[0, j])
        big = abs(G[0, j])
        for i in range(1, n):
            s = s + abs(G[i, j])
            big = max(big, abs(G[i, j]))
        key[j] = -(s - big)
    idx = _stable_argsort(key)
    n_keep = limit - n
    nb = m - n_keep
    boxed = np.empty(nb)
    R = np.empty((n, n_keep + n))
    for c in range(n_keep):
        for i in range(n):
            R[i, c] = G[i, idx[c]]
    for i in range(n):
        for c in range(nb):
            boxed[c] = abs(G[i, idx[n_keep + c]])
        r = _sequential_sum(boxed)  # numpy's boxed is F-ordered: columns in order
        for c in range(n):
            R[c, n_keep + i] = r if c == i else 0.0
    return _compact(R)


# ----------------------------------------------------------------------------- ZonotopeSMF predict


@njit(**_NJIT)
def _product_first(F: np.ndarray, G: np.ndarray, width: int) -> np.ndarray:
    """A (n, width) array with F G (BLAS's dgemm, as numpy's matmul) in its first m columns,
    zeros in the others."""
    n, m = G.shape
    out = np.zeros((n, width))
    if m > 0:
        FG = F @ G
        for i in range(n):
            for j in range(m):
                out[i, j] = FG[i, j]
    return out


@njit(**_NJIT)
def zsmf_time_update(
    c: np.ndarray,
    G: np.ndarray,
    g_c_order: bool,
    u: np.ndarray,
    G_proc: np.ndarray,
    dt: float,
    wheelbase: float,
    tan_delta: float,
    reduce_above: float,
    limit: int,
) -> tuple[np.ndarray, np.ndarray, bool, int]:
    """ZonotopeSMF._time_update_numpy (additive process box, Girard's reduction): the centre
    f(c, u) (heading wrapped), the generators [F G, box(rho), G_proc], reduced when they number
    more than reduce_above, whether they were reduced, and a status: OK, FALLBACK (a non-finite
    input: the numpy code raises its own error) or NON_FINITE (the result: FloatingPointError).

    F G goes through BLAS's dgemm as numpy's matmul does (numba's binding to scipy's OpenBLAS;
    tests/test_kernels.py checks the bits against numpy's), the radius of G in numpy's order
    (g_c_order: numpy's G is C-ordered), F's cos, sin and tan and the centre's cos and sin from
    libm (math, as model.jacobian_x; numpy's cos and sin are libm's here), the centre's tangent
    numpy's (tan_delta = np.tan(u[0]), as model.step takes it)."""
    if not (ek._finite_vec(c) and ek._finite_mat(G) and ek._finite_vec(u)):
        return c.copy(), G.copy(), False, FALLBACK
    n, m = G.shape
    F = ek.jacobian_x(c, u, dt, wheelbase)
    rho = remainder_bound_box(c, _row_abs_sums(G, g_c_order), dt)
    G_rem = _box_generators(rho)
    mr, mp = G_rem.shape[1], G_proc.shape[1]
    out = _product_first(F, G, m + mr + mp)  # np.hstack([F @ G, G_rem, G_proc])
    for i in range(n):
        for j in range(mr):
            out[i, m + j] = G_rem[i, j]
        for j in range(mp):
            out[i, m + mr + j] = G_proc[i, j]
    reduced = out.shape[1] > reduce_above
    if reduced:
        out = reduce_girard(out, limit)
    c_new = ek.model_step(c, u, dt, wheelbase, tan_delta)
    c_new[_THETA] = ek.wrap(c_new[_THETA])
    if not (ek._finite_vec(c_new) and ek._finite_mat(out)):
        return c_new, out, reduced, NON_FINITE
    return c_new, out, reduced, OK


@njit(**_NJIT)
def zsmf_motion_time_update(
    c: np.ndarray,
    G: np.ndarray,
    g_c_order: bool,
    u: np.ndarray,
    b_eps: np.ndarray,
    dt: float,
    wheelbase: float,
    reduce_above: float,
    limit: int,
) -> tuple[np.ndarray, np.ndarray, bool, int]:
    """ZonotopeSMF._time_update_numpy under the motion model (motion.time_update_zonotope, then
    Girard's reduction past reduce_above generators): the centre, the generators, whether numpy's
    generators are C-ordered (its column mask returns F order, the speed floor's copy and hstack
    C order, the reduction F order), and a status (OK, FALLBACK: a non-finite input or the
    remainder's |delta| + b_delta >= pi/2, the numpy code's own error; NON_FINITE). F G by BLAS,
    the radii in numpy's order (g_c_order), the powers libm's, as zsmf_time_update."""
    if not (ek._finite_vec(c) and ek._finite_mat(G) and ek._finite_vec(u)):
        return c.copy(), G.copy(), g_c_order, FALLBACK
    n, m = G.shape
    F = ek.jacobian_x(c, u, dt, wheelbase)
    rho, ok = ek.motion_remainder_box(c, _row_abs_sums(G, g_c_order), u, b_eps, dt, wheelbase)
    if not ok:
        return c.copy(), G.copy(), g_c_order, FALLBACK
    J = ek.jacobian_eps(c, u, dt, wheelbase)
    full = _product_first(F, G, m + 5 + n)  # np.hstack([F @ G, F_eps diag(|b|), np.diag(rho)])
    for i in range(n):
        for j in range(5):
            full[i, m + j] = J[i, j] * abs(b_eps[j])
        full[i, m + 5 + i] = rho[i]
    keep = np.zeros(full.shape[1], np.bool_)  # G[:, np.any(G != 0.0, axis=0)]
    k = 0
    for j in range(full.shape[1]):
        for i in range(n):
            if full[i, j] != 0.0:
                keep[j] = True
        k += keep[j]
    out = np.empty((n, k))
    q = 0
    for j in range(full.shape[1]):
        if keep[j]:
            for i in range(n):
                out[i, q] = full[i, j]
            q += 1
    th, v = c[2], c[3]  # motion.nominal
    c_new = np.empty(n)
    c_new[0] = c[0] + dt * v * math.cos(th)
    c_new[1] = c[1] + dt * v * math.sin(th)
    c_new[2] = ek.wrap(th + dt * v * math.tan(u[0]) / wheelbase)
    c_new[3] = v + dt * u[1]
    r_v = _row_abs_sums(out, True)[3]  # motion.speed_floor_zonotope: np.abs(G[3]).sum()
    lo, hi = c_new[3] - r_v, c_new[3] + r_v
    c_order = False  # the column mask's F order
    if not lo >= 0.0:
        c_order = True  # G.copy(), then np.hstack: C order
        if hi <= 0.0:
            c_new[3] = 0.0
            out[3, :] = 0.0
        else:
            lam = hi / (hi - lo)
            mu = -lam * lo / 2.0
            c_new[3] = lam * c_new[3] + mu
            floored = np.zeros((n, k + 1))  # np.hstack([G, extra]), extra = mu e_v
            for i in range(n):
                for j in range(k):
                    floored[i, j] = lam * out[i, j] if i == 3 else out[i, j]
            floored[3, k] = mu
            out = floored
    if out.shape[1] > reduce_above:
        out = reduce_girard(out, limit)
        c_order = False  # reduce_order's F order
    if not (ek._finite_vec(c_new) and ek._finite_mat(out)):
        return c_new, out, c_order, NON_FINITE
    return c_new, out, c_order, OK


# ----------------------------------------------------------------------------- ZonotopeSMF update


@njit(**_NJIT)
def _hull_gain(G: np.ndarray, a: np.ndarray, sigma: float) -> np.ndarray:
    """zonotope._hull_gain: per row the weighted median of the breakpoints G_ij / a_j (weights
    |a_j|) and 0 (weight sigma): the stable argsort of the row, the running sum of the weights
    in that order, the first breakpoint where it reaches half the total."""
    n, m = G.shape
    k = 0
    for j in range(m):
        if abs(a[j]) > _ZERO:
            k += 1
    lam = np.zeros(n)
    if k == 0:
        return lam
    w = np.empty(k + 1)
    cols = np.empty(k, np.int64)
    c = 0
    for j in range(m):
        if abs(a[j]) > _ZERO:
            cols[c] = j
            w[c] = abs(a[j])
            c += 1
    w[k] = sigma
    t = np.zeros(k + 1)
    for i in range(n):
        for c in range(k):
            t[c] = G[i, cols[c]] / a[cols[c]]
        t[k] = 0.0
        order = _stable_argsort(t)
        cum = np.empty(k + 1)
        for c in range(k + 1):
            cum[c] = w[order[c]] if c == 0 else cum[c - 1] + w[order[c]]
        half = 0.5 * cum[k]
        first = 0  # np.argmax of the booleans: the first True, else 0
        for c in range(k + 1):
            if cum[c] >= half:
                first = c
                break
        lam[i] = t[order[first]]
    return lam


@njit(**_NJIT)
def strip_intersection_axis(
    c: np.ndarray, G: np.ndarray, i: int, y: float, sigma: float, tighten: bool
) -> tuple[np.ndarray, np.ndarray, int]:
    """zonotope.strip_intersection with h = e_i and the hull gain: the new (c, G) and UPDATED,
    (c, G) and UNCHANGED (a strip containing Z) or EMPTY (None): strip_update_axis's statuses."""
    n, m = G.shape
    a = np.empty(m)
    for j in range(m):
        a[j] = G[i, j] + 0.0  # h @ G (BLAS): G_ij, a zero as +0
    hc = c[i] + 0.0  # h @ c
    absa = np.empty(m)
    for j in range(m):
        absa[j] = abs(a[j])
    r = _pairwise_sum(absa, m)
    lo, hi = y - sigma, y + sigma
    if lo > hc + r or hi < hc - r:
        return c, G, EMPTY
    if lo <= hc - r and hi >= hc + r:
        return c, G, UNCHANGED
    if tighten:
        lo = lo if not (hc - r > lo) else hc - r  # Python's max(lo, hc - r)
        hi = hi if not (hc + r < hi) else hc + r  # min(hi, hc + r)
        y, sigma = 0.5 * (lo + hi), 0.5 * (hi - lo)
    lam = _hull_gain(G, a, sigma)
    G_new = np.empty((n, m + 1))
    for p in range(n):
        for j in range(m):
            G_new[p, j] = G[p, j] - lam[p] * a[j]
        G_new[p, m] = sigma * lam[p]
    c_new = np.empty(n)
    for p in range(n):
        c_new[p] = c[p] + lam[p] * (y - hc)
    return c_new, G_new, UPDATED


@njit(**_NJIT)
def zsmf_apply_measurement(
    c: np.ndarray,
    G: np.ndarray,
    g_c_order: bool,
    y: np.ndarray,
    skip: np.ndarray,
    b_meas: np.ndarray,
    tighten: bool,
    limit: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """ZonotopeSMF.apply_measurement (hull gain, Girard reduction): the centre (heading wrapped),
    the reduced generators, the rejected components in the numpy code's order and a status: OK,
    FALLBACK (a non-finite measurement or centre: the numpy code handles it) or NON_FINITE (the
    result: the caller raises). g_c_order: numpy's G is C-ordered (its radius sums the rows
    pairwise, else column by column)."""
    rejected = np.empty(4, np.int64)
    if not (ek._finite_vec(y) and ek._finite_vec(c)):
        return c.copy(), G.copy(), rejected[:0].copy(), FALLBACK
    r = _row_abs_sums(G, g_c_order)
    n_rej = 0
    accepted = np.empty(4, np.int64)
    n_acc = 0
    for i in range(4):
        if skip[i]:
            continue
        delta = y[i] - c[i]
        if i == _THETA:
            delta = ek.wrap(delta)
        if abs(delta) > b_meas[i] + r[i]:
            rejected[n_rej] = i
            n_rej += 1
        else:
            accepted[n_acc] = i
            n_acc += 1
    for q in range(n_acc):
        i = accepted[q]
        delta = y[i] - c[i]
        if i == _THETA:
            delta = ek.wrap(delta)
        c_new, G_new, status = strip_intersection_axis(c, G, i, c[i] + delta, b_meas[i], tighten)
        if status == EMPTY:
            rejected[n_rej] = i
            n_rej += 1
            continue
        c, G = c_new, G_new
    c = c.copy()
    c[_THETA] = ek.wrap(c[_THETA])
    G = reduce_girard(G, limit)
    status = OK if ek._finite_vec(c) and ek._finite_mat(G) else NON_FINITE
    return c, G, rejected[:n_rej].copy(), status


# ------------------------------------------------------------------ containment of the truth


@njit(**_NJIT)
def _least_norm_fits(G: np.ndarray, d: np.ndarray, tol: float) -> bool:
    """zonotope.contains' second fast path: numpy's lstsq (LAPACK's dgelsd, rcond eps max(n, m))
    gives xi with ||xi||_inf <= 1 + tol and G xi within tol of d (G xi by BLAS's dgemv, in G's
    memory order as numpy's matmul takes it)."""
    n, m = G.shape
    xi = np.linalg.lstsq(G, d, rcond=_EPS * max(n, m))[0]
    for j in range(m):
        if not abs(xi[j]) <= 1.0 + tol:
            return False
    Gx = np.dot(G, xi)
    for i in range(n):  # noqa: SIM110 (no generator in numba); np.allclose(atol=tol, rtol=0)
        if not abs(Gx[i] - d[i]) <= tol:
            return False
    return True


@njit(**_NJIT)
def zonotope_contains(
    c: np.ndarray, G: np.ndarray, c_order: bool, x: np.ndarray, tol: float
) -> int:
    """Zonotope.contains(x) of Z(c, G) up to its slow paths: OUTSIDE beyond the interval hull,
    INSIDE by the least-norm generator coordinates, else UNDECIDED (also for a non-finite
    input). G (n, m) is given C-contiguous with numpy's memory order in c_order (the hull's row
    sums and G xi follow it); the heading difference is wrapped as sets.base.offset does."""
    n, m = G.shape
    d = np.empty(n)
    for i in range(n):
        d[i] = x[i] - c[i]
    d[_THETA] = ek.wrap(d[_THETA])
    if not (ek._finite_vec(d) and ek._finite_mat(G)):
        return UNDECIDED
    r = _row_abs_sums(G, c_order)
    for i in range(n):
        if abs(d[i]) > r[i] * (1.0 + tol) + tol:
            return OUTSIDE
    if m == 0:
        for i in range(n):
            if not abs(d[i]) <= tol:
                return OUTSIDE
        return INSIDE
    if c_order:
        fits = _least_norm_fits(G, d, tol)
    else:
        fits = _least_norm_fits(np.asfortranarray(G), d, tol)
    return INSIDE if fits else UNDECIDED


@njit(**_NJIT)
def outer_ellipsoid(G: np.ndarray) -> np.ndarray:
    """zonotope.outer_ellipsoid(G) of G (n, m) (any memory order given C-contiguous: compact's
    copy is F-ordered either way): the trace-minimising shape (sum ||g||) sum g g' / ||g||, its
    sums as numpy's (the column norms along F's contiguous axis, their total pairwise) and the
    product by BLAS's dgemm in numpy's memory orders (an F-ordered factor times a C-ordered)."""
    n = G.shape[0]
    keep, k = _kept_columns(G)
    if k == 0:
        return np.zeros((n, n))
    Gc = _copy_kept(G, keep, np.empty((k, n)).T)  # compact(G): F-ordered
    norms = np.empty(k)
    for j in range(k):
        col = np.empty(n)
        for i in range(n):
            col[i] = Gc[i, j] * Gc[i, j]
        norms[j] = np.sqrt(_pairwise_sum(col, n))
    total = _pairwise_sum(norms, k)
    S = np.empty((k, n)).T  # float(norms.sum()) * (G / norms): F-ordered as G
    for j in range(k):
        for i in range(n):
            S[i, j] = total * (Gc[i, j] / norms[j])
    return np.dot(S, Gc.T)


@njit(**_NJIT)
def zonotope_hull(c: np.ndarray, G: np.ndarray, c_order: bool) -> np.ndarray:
    """zonotope.interval_hull of Z(c, G) as rows [lo, hi] (2, n): c -+ np.abs(G).sum(axis=1),
    the row sums in numpy's order for G's memory order (c_order; G given C-contiguous)."""
    n = c.shape[0]
    r = _row_abs_sums(G, c_order)
    out = np.empty((2, n))
    for i in range(n):
        out[0, i] = c[i] - r[i]
        out[1, i] = c[i] + r[i]
    return out
