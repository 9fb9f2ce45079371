"""Compiled (numba) per-step kernels of the SMF and the UKF (issue 10).

Each kernel is the numpy code it replaces, written out as loops over 4x4 matrices, with the same
floating-point operations in the same order: Cholesky, the triangular inverse and the small
products go through the same LAPACK/BLAS routines (numba's bindings to scipy's), the tangent of
the model comes from numpy (its SIMD tan can differ from libm's by an ulp). On this machine the
results are the numpy code's to the last bit (tests/test_kernels.py: closed-loop and filter
trials bit for bit; every kernel to 1e-12 against the numpy versions kept in smfbench and in
tests/reference_impl.py). No fastmath, no parallel: deterministic whatever --jobs.

The kernels take float64 C-contiguous arrays and float/int/bool scalars only (the callers
convert), so each compiles to exactly one signature: numba's on-disk cache then holds one entry
per kernel, and two processes compiling at once write the same files (each atomically, by
os.replace). smfbench/compiled.py compiles them all once.

A kernel that meets a case the numpy code handles by a slower route (a shape that is not
positive definite before a Minkowski sum, a non-finite input) returns a status and the caller
runs the numpy code instead, so the exceptions and fallbacks are exactly the old ones.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.np.linalg import _LAPACK, F_INT_nptype

from smfbench import array_boxing  # noqa: F401 - its boxer, before any kernel compiles

# numba's own bindings to the LAPACK scipy ships (what numba's np.linalg calls), resolved by
# symbol name so that the kernels stay cacheable: dpotrf and dgesv are the very routines that
# ellipsoid.cholesky_lower and the numpy code's dgesv call, so their results are bit for bit the
# numpy code's (and a shape is PD for a kernel exactly when it is for the numpy code).
_POTRF = _LAPACK().numba_xxpotrf(types.float64)
_GESV = _LAPACK().numba_xgesv(types.float64)
_KIND = ord("d")  # int globals are compile-time constants (a numpy scalar global is unpickled
_LOWER = ord("L")  # at every call); cast to the char LAPACK takes inside the kernels

OK = 0
FALLBACK = 1  # run the numpy code instead (it handles the case, or raises its own exception)
NON_FINITE = 2  # the shape became non-finite: the caller raises FloatingPointError
# a containment test's verdicts (ellipsoid_contains, zkernels.zonotope_contains)
INSIDE = 1
OUTSIDE = 0
UNDECIDED = -1  # the numpy test decides (its slow paths, its errors)

_ZERO_TRACE = 1e-32  # as smfbench.sets.ellipsoid
_ZERO_EIG = 1e-12
_QG_MAX = 1e12
_ROUND_PAD = 1e-14
_PD_FLOOR = 1e-12
_THETA = 2

_NJIT = {"cache": True, "nogil": False, "fastmath": False, "error_model": "numpy"}


def _has_glibc_powf64() -> bool:
    import ctypes
    import ctypes.util

    try:
        return hasattr(ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6"), "powf64")
    except OSError:
        return False


# A Python float's x ** 2 is libm's pow(x, 2.0), which is not always x * x (glibc's pow is
# within 1 ulp, not correctly rounded: 0.1% of random x differ here); numba and LLVM turn
# x ** 2 and pow(x, 2.0) into x * x. The kernels that restate Python-float arithmetic call glibc's
# pow under its other name, powf64, which LLVM does not rewrite (tests/test_kernels.py).
if _has_glibc_powf64():
    _POWF64 = types.ExternalFunction("powf64", types.float64(types.float64, types.float64))

    @njit(**_NJIT)
    def py_pow(x: float, y: float) -> float:
        """x ** y as CPython computes it for floats (libm's pow)."""
        return _POWF64(x, y)

else:  # pragma: no cover - not glibc: numba's pow (results may then differ by an ulp)

    @njit(**_NJIT)
    def py_pow(x: float, y: float) -> float:
        """x ** y as CPython computes it for floats (libm's pow)."""
        return math.pow(x, y)


# ----------------------------------------------------------------------------- small helpers


@njit(**_NJIT)
def wrap(a: float) -> float:
    """wrap_angle of one angle: pi - mod(pi - a, 2 pi), the floor modulo of np.mod."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


@njit(**_NJIT)
def cholesky(A: np.ndarray) -> tuple[np.ndarray, bool]:
    """Lower Cholesky factor of A (n, n) from its lower triangle (LAPACK dpotrf, as
    ellipsoid.cholesky_lower), and whether A is PD (the factor is meaningless if not)."""
    n = A.shape[0]
    F = np.zeros((n, n))  # C storage of the Fortran-ordered lower triangle: F[j, i] = A[i, j]
    for i in range(n):
        for j in range(i + 1):
            F[j, i] = A[i, j]
    info = _POTRF(np.int8(_KIND), np.int8(_LOWER), n, F.ctypes, n)
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            L[i, j] = F[j, i]
    return L, info == 0


@njit(**_NJIT)
def _is_pd(A: np.ndarray) -> bool:
    return cholesky(A)[1]


@njit(**_NJIT)
def _symmetrise(P: np.ndarray) -> np.ndarray:
    n = P.shape[0]
    S = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            S[i, j] = 0.5 * (P[i, j] + P[j, i])
    return S


@njit(**_NJIT)
def _finite_vec(a: np.ndarray) -> bool:
    """Whether every entry of a (n,) is finite (one function per rank: one signature each)."""
    for v in a:  # noqa: SIM110 (a loop that stops early; no generator in numba)
        if not math.isfinite(v):
            return False
    return True


@njit(**_NJIT)
def _finite_mat(a: np.ndarray) -> bool:
    """Whether every entry of a (n, m) is finite."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not math.isfinite(a[i, j]):
                return False
    return True


@njit(**_NJIT)
def _lower_inverse(L: np.ndarray) -> np.ndarray:
    """L^-1 (n, n) of a lower-triangular L with a positive diagonal, as dgesv(L, I) (the numpy
    code's np.linalg.inv(L), bit for bit)."""
    n = L.shape[0]
    F = np.empty((n, n))  # Fortran order of L
    X = np.zeros((n, n))  # Fortran order of I, overwritten by the solution
    for i in range(n):
        X[i, i] = 1.0
        for j in range(n):
            F[j, i] = L[i, j]
    ipiv = np.empty(n, F_INT_nptype)
    _GESV(np.int8(_KIND), n, n, F.ctypes, n, ipiv.ctypes, X.ctypes, n)
    return X.T.copy()


# ----------------------------------------------------------------------------- the model


@njit(**_NJIT)
def _hessian_norm_bound(v_max: float, dt: float) -> float:
    v_max = abs(v_max)
    if v_max <= math.sqrt(2.0):
        return 2.0 * dt / math.sqrt(4.0 - v_max * v_max)
    return dt * v_max


@njit(**_NJIT)
def _hits(lo: float, hi: float, offset: float) -> bool:
    k = math.ceil((lo - offset) / math.pi)
    return offset + k * math.pi <= hi


@njit(**_NJIT)
def _sup_abs_cos_sin(lo: float, hi: float) -> tuple[float, float]:
    if hi - lo >= math.pi:
        return 1.0, 1.0
    cos_sup = 1.0 if _hits(lo, hi, 0.0) else max(abs(math.cos(lo)), abs(math.cos(hi)))
    sin_sup = 1.0 if _hits(lo, hi, math.pi / 2) else max(abs(math.sin(lo)), abs(math.sin(hi)))
    return cos_sup, sin_sup


@njit(**_NJIT)
def remainder_bound(c: np.ndarray, P: np.ndarray, dt: float) -> np.ndarray:
    """smfbench.sim.model.remainder_bound: rho (4,), the tighter of bounds B and C."""
    a, b, d = P[2, 2], P[2, 3], P[3, 3]
    v_max = abs(c[3]) + math.sqrt(max(d, 0.0))
    lam_max = 0.5 * (a + d) + math.sqrt(0.25 * py_pow(a - d, 2.0) + b * b)
    rho_b = 0.5 * _hessian_norm_bound(v_max, dt) * lam_max
    half = math.sqrt(max(a, 0.0))
    th = c[2]
    cos_sup, sin_sup = _sup_abs_cos_sin(th - half, th + half)
    l00 = math.sqrt(max(a, 0.0))
    l10 = P[3, 2] / l00 if l00 > 0.0 else 0.0
    l11 = math.sqrt(max(d - l10 * l10, 0.0))
    rho = np.zeros(4)
    for i in range(2):
        if i == 0:
            ai, bi = dt * v_max * cos_sup, dt * sin_sup
        else:
            ai, bi = dt * v_max * sin_sup, dt * cos_sup
        best = 0.0
        for s in (1.0, -1.0):
            sb = s * bi
            m00 = l00 * (ai * l00 + sb * l10) + l10 * (sb * l00)
            m01 = l00 * (sb * l11)
            best = max(best, 0.5 * m00 + math.sqrt(0.25 * py_pow(m00, 2.0) + m01 * m01))
        rho[i] = min(rho_b, 0.5 * best)
    return rho


@njit(**_NJIT)
def jacobian_x(x: np.ndarray, u: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """smfbench.sim.model.jacobian_x: df/dx (4, 4)."""
    th, v = x[2], x[3]
    c, s = math.cos(th), math.sin(th)
    F = np.eye(4)
    F[0, 2] = -dt * v * s
    F[0, 3] = dt * c
    F[1, 2] = dt * v * c
    F[1, 3] = dt * s
    F[2, 3] = dt * math.tan(u[0]) / wheelbase
    return F


@njit(**_NJIT)
def model_step(
    x: np.ndarray, u: np.ndarray, dt: float, wheelbase: float, tan_delta: float
) -> np.ndarray:
    """smfbench.sim.model.step of one state (4,): the same operations (heading not wrapped);
    tan_delta = np.tan(u[0]) from the caller (numpy's SIMD tan can differ from libm's by an ulp)."""
    out = np.empty(4)
    px, py, th, v = x[0], x[1], x[2], x[3]
    out[0] = px + dt * v * math.cos(th)
    out[1] = py + dt * v * math.sin(th)
    out[2] = th + dt * v * tan_delta / wheelbase
    out[3] = v + dt * u[1]
    return out


# ----------------------------------------------------------------------------- Minkowski sums


@njit(**_NJIT)
def _volume_root(ls: np.ndarray, n_zero: int) -> float:
    """ellipsoid._volume_root: the root p > 0 of h(p) by bracketed, safeguarded Newton."""
    l_max = ls.max()
    lo = 1.0 / math.sqrt(l_max)
    h_lo = -float(n_zero)
    for li in ls:
        h_lo += (lo * lo * li - 1.0) / (1.0 + lo * li)
    if h_lo >= 0.0:
        return lo
    hi = 2.0 * lo
    while True:
        h_hi = -float(n_zero)
        for li in ls:
            h_hi += (hi * hi * li - 1.0) / (1.0 + hi * li)
        if h_hi > 0.0:
            break
        lo, hi = hi, 2.0 * hi
    p = 0.5 * (lo + hi)
    for _ in range(100):
        hp, dh = -float(n_zero), 0.0
        for li in ls:
            den = 1.0 + p * li
            hp += (p * p * li - 1.0) / den
            dh += li * (1.0 + 2.0 * p + p * p * li) / (den * den)
        if hp == 0.0:
            return p
        if hp < 0.0:
            lo = p
        else:
            hi = p
        p_new = p - hp / dh
        if abs(p_new - p) <= 4e-16 * p:
            return p_new
        if not lo < p_new < hi:
            p_new = 0.5 * (lo + hi)
        if hi - lo <= 4e-16 * hi:
            return p_new
        p = p_new
    return p


@njit(**_NJIT)
def _significant(lam: np.ndarray, l_max: float) -> np.ndarray:
    """The generalised eigenvalues above l_max * _ZERO_EIG, in order (the others count as zero
    in the volume weight's h)."""
    k = 0
    for v in lam:
        if v > l_max * _ZERO_EIG:
            k += 1
    ls = np.empty(k)
    k = 0
    for v in lam:
        if v > l_max * _ZERO_EIG:
            ls[k] = v
            k += 1
    return ls


@njit(**_NJIT)
def minkowski_sum_diag(P1: np.ndarray, d: np.ndarray, volume: bool) -> tuple[np.ndarray, int]:
    """ellipsoid.minkowski_sum_diag(P1 (n, n), d (n,)): the shape and OK, or FALLBACK where the
    numpy code calls the general minkowski_sum (P1 not PD, a zero generalised spectrum)."""
    n = P1.shape[0]
    t1 = 0.0
    for i in range(n):
        t1 += P1[i, i]
    t2 = d.sum()
    if not t2 > _ZERO_TRACE * max(t1, 0.0):
        return P1.copy(), OK
    if not t1 > _ZERO_TRACE * t2:
        return np.diag(d), OK
    if not volume:
        p = math.sqrt(t1 / t2)
    else:
        L, ok = cholesky(P1)
        if not ok:
            return P1.copy(), FALLBACK
        L_inv = _lower_inverse(L)
        m = 0
        for i in range(n):
            if d[i] > 0.0:
                m += 1
        B = np.empty((n, m))
        col = 0
        for j in range(n):
            if d[j] > 0.0:
                r = math.sqrt(d[j])
                for i in range(n):
                    B[i, col] = L_inv[i, j] * r
                col += 1
        G = B.T @ B  # BLAS, as in the numpy code: bit for bit its G
        lam = np.empty(m)
        if m == 1:
            lam[0] = G[0, 0]
        elif m == 2:
            ga, gb, gc = G[0, 0], G[0, 1], G[1, 1]
            mean = 0.5 * (ga + gc)
            rad = math.sqrt(0.25 * py_pow(ga - gc, 2.0) + gb * gb)
            lam[0] = max(mean - rad, 0.0)
            lam[1] = mean + rad
        else:
            ev = np.linalg.eigvalsh(G)
            for i in range(m):
                lam[i] = max(ev[i], 0.0)
        l_max = lam.max()
        if not l_max > 0.0:
            return P1.copy(), FALLBACK
        ls = _significant(lam, l_max)
        p = _volume_root(ls, n - ls.size)
    S = (1.0 + 1.0 / p) * P1
    for i in range(n):
        S[i, i] += (1.0 + p) * d[i]
    return _symmetrise(S), OK


@njit(**_NJIT)
def sanitise(P: np.ndarray) -> tuple[np.ndarray, int]:
    """smf._sanitise: symmetrised, PD by escalating jitter; NON_FINITE if not finite."""
    P = _symmetrise(P)
    if not _finite_mat(P):
        return P, NON_FINITE
    if _is_pd(P):
        return P, OK
    tr = P[0, 0] + P[1, 1] + P[2, 2] + P[3, 3]
    jitter = 1e-12 * max(tr / 4.0, 1e-12)
    for _ in range(7):
        P = P + jitter * np.eye(4)
        if _is_pd(P):
            return P, OK
        jitter *= 10.0
    return P + jitter * np.eye(4), OK


@njit(**_NJIT)
def smf_time_update(
    c: np.ndarray,
    P: np.ndarray,
    u: np.ndarray,
    dt: float,
    wheelbase: float,
    q_diag: np.ndarray,
    volume: bool,
    tan_delta: float,
) -> tuple[np.ndarray, np.ndarray, int]:
    """SetMembershipFilter.time_update: c- = f(c, u) (heading wrapped), P- = ((F P F') (+) D)
    (+) Q_box, sanitised; status OK, FALLBACK (run the numpy code) or NON_FINITE."""
    if not (_finite_vec(c) and _finite_mat(P) and _finite_vec(u)):
        return c.copy(), P.copy(), FALLBACK
    F = jacobian_x(c, u, dt, wheelbase)
    rho = remainder_bound(c, P, dt)
    P_lin = F @ P @ F.T
    nz = 0
    for v in rho:
        if v != 0.0:
            nz += 1
    D = nz * rho * rho
    P_new, status = minkowski_sum_diag(P_lin, D, volume)
    if status != OK:
        return c.copy(), P.copy(), status
    P_new, status = minkowski_sum_diag(P_new, q_diag, volume)
    if status != OK:
        return c.copy(), P.copy(), status
    c_new = model_step(c, u, dt, wheelbase, tan_delta)
    c_new[_THETA] = wrap(c_new[_THETA])
    P_out, status = sanitise(P_new)
    return c_new, P_out, status


# ----------------------------------------------------------------------------- motion noise


@njit(**_NJIT)
def _brentq(ls: np.ndarray, n_zero: int, a: float, b: float, xtol: float, rtol: float) -> tuple:
    """scipy.optimize.brentq (its C routine, maxiter 100) on ellipsoid.minkowski_weight's
    h(p) = sum (p^2 l - 1) / (1 + p l) - n_zero over ls (Python's sum: in order, from 0):
    (the root, whether it converged)."""
    xpre, xcur = a, b
    xblk, fblk, spre, scur = 0.0, 0.0, 0.0, 0.0
    fpre = _h(ls, n_zero, xpre)
    fcur = _h(ls, n_zero, xcur)
    if fpre == 0.0:
        return xpre, True
    if fcur == 0.0:
        return xcur, True
    if (fpre < 0.0) == (fcur < 0.0):
        return 0.0, False
    for _ in range(100):
        if fpre != 0.0 and fcur != 0.0 and (fpre < 0.0) != (fcur < 0.0):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur, True
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:  # interpolate
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:  # extrapolate
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                spre, scur = scur, stry  # a good short step
            else:
                spre, scur = sbis, sbis  # bisect
        else:
            spre, scur = sbis, sbis
        xpre, fpre = xcur, fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0 else -delta
        fcur = _h(ls, n_zero, xcur)
    return xcur, False


@njit(**_NJIT)
def _h(ls: np.ndarray, n_zero: int, p: float) -> float:
    """minkowski_weight's h(p), summed as Python sums the generator (in order, from 0)."""
    s = 0.0
    for li in ls:
        s += (p * p * li - 1.0) / (1.0 + p * li)
    return s - float(n_zero)


NO_WEIGHT = 3  # _volume_weight: where minkowski_weight raises ValueError


@njit(**_NJIT)
def _volume_weight(P1: np.ndarray, P2: np.ndarray) -> tuple[float, int]:
    """ellipsoid.minkowski_weight(P1, P2, "volume"): (p, OK); NO_WEIGHT where it raises
    ValueError (P1 not PD, a zero spectrum); FALLBACK where the numpy code would meet a case
    not restated here (a non-finite spectrum, Brent not converged: its RuntimeError)."""
    n = P1.shape[0]
    L, ok = cholesky(P1)
    if not ok:
        return 0.0, NO_WEIGHT
    L_inv = _lower_inverse(L)
    M = L_inv @ P2 @ L_inv.T  # BLAS, as numpy's matmul
    if not _finite_mat(M):
        return 0.0, FALLBACK
    ev = np.linalg.eigvalsh(M)
    lam = np.empty(n)
    for i in range(n):
        lam[i] = max(ev[i], 0.0)
    l_max = lam[n - 1]
    if not l_max > 0.0:
        return 0.0, NO_WEIGHT
    ls = _significant(lam, l_max)
    n_zero = n - ls.size
    lo = 1.0 / math.sqrt(l_max)
    if _h(ls, n_zero, lo) >= 0.0:
        return lo, OK
    hi = 2.0 * lo
    while _h(ls, n_zero, hi) <= 0.0:
        lo, hi = hi, 2.0 * hi
        if not math.isfinite(hi):
            return 0.0, FALLBACK
    p, converged = _brentq(ls, n_zero, lo, hi, lo * 1e-15, 8.9e-16)
    return p, (OK if converged else FALLBACK)


@njit(**_NJIT)
def minkowski_sum(P1: np.ndarray, P2: np.ndarray, volume: bool) -> tuple[np.ndarray, int]:
    """ellipsoid.minkowski_sum(P1, P2) (n, n): the shape and OK, or FALLBACK (the numpy code
    raises, or meets a case _volume_weight does not restate)."""
    n = P1.shape[0]
    t1, t2 = 0.0, 0.0
    for i in range(n):
        t1 += P1[i, i]
        t2 += P2[i, i]
    if not t2 > _ZERO_TRACE * (t1 if not t1 < 0.0 else 0.0):
        return P1.copy(), OK
    if not t1 > _ZERO_TRACE * t2:
        return P2.copy(), OK
    trace = not volume
    p = 0.0
    if volume:
        p, status = _volume_weight(P1, P2)
        if status == NO_WEIGHT:  # P1 singular: weight P2 against P1, else the trace weight
            q, status = _volume_weight(P2, P1)
            if status == OK:
                p = 1.0 / q
            elif status == NO_WEIGHT:
                trace = True
        if status == FALLBACK:
            return P1.copy(), FALLBACK
    if trace:
        if not (t1 > 0.0 and t2 > 0.0):
            return P1.copy(), FALLBACK
        p = math.sqrt(t1 / t2)
    S = (1.0 + 1.0 / p) * P1 + (1.0 + p) * P2
    return _symmetrise(S), OK


@njit(**_NJIT)
def motion_remainder_box(
    c: np.ndarray, half: np.ndarray, u: np.ndarray, b: np.ndarray, dt: float, wheelbase: float
) -> tuple[np.ndarray, bool]:
    """sim.motion.remainder_box with its Python-float operations (its ** 2 is libm's pow):
    rho (4,), and False where it raises (|delta| + b_delta >= pi/2)."""
    r_th, r_v = abs(half[2]), abs(half[3])
    b_s, b_psi, b_d, b_v = abs(b[0]), abs(b[1]), abs(b[2]), abs(b[4])
    V = abs(c[3]) + r_v
    S1 = 1.0 + b_s
    r_phi = r_th + b_psi
    C, S = _sup_abs_cos_sin(c[2] - r_phi, c[2] + r_phi)
    r_phi2 = py_pow(r_phi, 2.0)
    rho = np.zeros(4)
    rho[0] = (
        0.5
        * dt
        * (
            V * S1 * C * r_phi2
            + 2 * S1 * S * r_phi * r_v
            + 2 * V * S * r_phi * b_s
            + 2 * C * r_v * b_s
        )
    )
    rho[1] = (
        0.5
        * dt
        * (
            V * S1 * S * r_phi2
            + 2 * S1 * C * r_phi * r_v
            + 2 * V * C * r_phi * b_s
            + 2 * S * r_v * b_s
        )
    )
    d_sup = abs(u[0]) + b_d
    if d_sup >= 0.5 * math.pi:
        return rho, False
    sec2, tn = 1.0 / py_pow(math.cos(d_sup), 2.0), math.tan(d_sup)
    rho[2] = dt * sec2 / wheelbase * (r_v * b_d + V * tn * b_d * b_d)
    rho[3] = dt * r_v * b_v
    return rho, True


@njit(**_NJIT)
def jacobian_eps(c: np.ndarray, u: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """sim.motion.jacobian_eps: d f / d eps at (c, u, eps = 0) (4, 5), its ** 2 libm's pow."""
    th, v = c[2], c[3]
    cs, sn = math.cos(th), math.sin(th)
    J = np.zeros((4, 5))
    J[0, 0], J[0, 1] = dt * v * cs, -dt * v * sn
    J[1, 0], J[1, 1] = dt * v * sn, dt * v * cs
    J[2, 2] = dt * v / (py_pow(math.cos(u[0]), 2.0) * wheelbase)
    J[3, 3], J[3, 4] = dt * u[1], dt * v
    return J


@njit(**_NJIT)
def motion_noise_shape(
    c: np.ndarray, u: np.ndarray, b: np.ndarray, dt: float, wheelbase: float
) -> np.ndarray:
    """sim.motion.noise_shape: m M M' over the m nonzero columns M of F_eps diag(|b|) with its
    two speed columns merged (zeros (4, 4) if none)."""
    J = jacobian_eps(c, u, dt, wheelbase)
    G = np.empty((4, 5))
    for i in range(4):
        for j in range(5):
            G[i, j] = J[i, j] * abs(b[j])
    cols = np.zeros((4, 4))
    for j in range(3):
        cols[:, j] = G[:, j]
    cols[3, 3] = abs(G[3, 3]) + abs(G[3, 4])
    keep = 0  # the nonzero columns moved to the front, in order
    for j in range(4):
        if cols[0, j] != 0.0 or cols[1, j] != 0.0 or cols[2, j] != 0.0 or cols[3, j] != 0.0:
            cols[:, keep] = cols[:, j]
            keep += 1
    if keep == 0:
        return np.zeros((4, 4))
    M = cols[:, :keep].copy()
    return keep * (M @ M.T)  # BLAS, as numpy's matmul


@njit(**_NJIT)
def smf_motion_time_update(
    c: np.ndarray,
    P: np.ndarray,
    u: np.ndarray,
    b_eps: np.ndarray,
    dt: float,
    wheelbase: float,
    volume: bool,
) -> tuple[np.ndarray, np.ndarray, int]:
    """SetMembershipFilter._time_update_motion: ((F P F') (+) D) (+) Q_eps, the speed floor,
    sanitised; status OK, FALLBACK (run the numpy code: it handles the case or raises) or
    NON_FINITE."""
    if not (_finite_vec(c) and _finite_mat(P) and _finite_vec(u)):
        return c.copy(), P.copy(), FALLBACK
    F = jacobian_x(c, u, dt, wheelbase)
    half = np.zeros(4)
    for i in (2, 3):
        half[i] = math.sqrt(P[i, i] if not P[i, i] < 0.0 else 0.0)
    rho, ok = motion_remainder_box(c, half, u, b_eps, dt, wheelbase)
    if not ok:
        return c.copy(), P.copy(), FALLBACK
    nz = 0
    for v in rho:
        if v != 0.0:
            nz += 1
    P_new, status = minkowski_sum_diag(F @ P @ F.T, nz * rho * rho, volume)
    if status != OK:
        return c.copy(), P.copy(), status
    Q = motion_noise_shape(c, u, b_eps, dt, wheelbase)
    if not _all_zero(Q):
        P_new, status = minkowski_sum(P_new, Q, volume)
        if status != OK:
            return c.copy(), P.copy(), status
    th, v = c[2], c[3]  # motion.nominal
    c_new = np.empty(4)
    c_new[0] = c[0] + dt * v * math.cos(th)
    c_new[1] = c[1] + dt * v * math.sin(th)
    c_new[2] = wrap(th + dt * v * math.tan(u[0]) / wheelbase)
    c_new[3] = v + dt * u[1]
    P_new, status = sanitise(P_new)
    if status != OK:
        return c.copy(), P.copy(), status
    # motion.speed_floor_ellipsoid (Python's max(x, 0.0): x unless 0.0 > x)
    r_v = math.sqrt(P_new[3, 3] if not P_new[3, 3] < 0.0 else 0.0)
    lo, hi = c_new[3] - r_v, c_new[3] + r_v
    if not lo >= 0.0:
        seg = np.zeros(4)
        if hi <= 0.0:
            c_new[3] += -lo / 2.0
            seg[3] = py_pow(-lo / 2.0, 2.0)
        else:
            lam = hi / (hi - lo)
            mu = -lam * lo / 2.0
            c_new[3] = lam * c_new[3] + mu
            seg[3] = mu * mu
            D = (1.0, 1.0, 1.0, lam)
            scaled = np.empty((4, 4))  # P * np.outer(D, D)
            for i in range(4):
                for j in range(4):
                    scaled[i, j] = P_new[i, j] * (D[i] * D[j])
            P_new = scaled
        P_new, status = minkowski_sum_diag(P_new, seg, volume)
        if status != OK:
            return c.copy(), P.copy(), status
    P_out, status = sanitise(P_new)
    return c_new, P_out, status


@njit(**_NJIT)
def _all_zero(A: np.ndarray) -> bool:
    """np.all(A == 0.0) of a (n, m)."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if A[i, j] != 0.0:
                return False
    return True


# ----------------------------------------------------------------------------- strip updates


@njit(**_NJIT)
def _strip_weight(n: int, s: float, d: float) -> float:
    a2 = (n - 1) * s
    a1 = (2 * n - 1) * s + d - 1.0
    a0 = n * (s - d) - 1.0
    if a0 >= 0.0:
        return 0.0
    disc = math.sqrt(a1 * a1 - 4.0 * a2 * a0)
    if a1 >= 0.0:
        den = a1 + disc
        Q = -2.0 * a0 / den if den > 0.0 else _QG_MAX
    elif a2 > 0.0:
        Q = (disc - a1) / (2.0 * a2)
    else:
        Q = _QG_MAX
    return min(Q, _QG_MAX)


@njit(**_NJIT)
def ensure_pd(P: np.ndarray) -> np.ndarray:
    """ellipsoid._ensure_pd: symmetrised; eigenvalues raised if not numerically PD."""
    P = _symmetrise(P)
    if _is_pd(P):
        return P
    w, U = np.linalg.eigh(P)
    floor = max(w[-1] * _PD_FLOOR, 1e-300)
    n = P.shape[0]
    S = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            t = 0.0
            for k in range(n):
                t += U[i, k] * max(w[k], floor) * U[j, k]
            S[i, j] = t
    return _symmetrise(S)


UPDATED = 0
UNCHANGED = 1
EMPTY = 2


@njit(**_NJIT)
def strip_update_axis(
    c: np.ndarray, P: np.ndarray, i: int, y: float, sigma: float, tighten: bool
) -> tuple[np.ndarray, np.ndarray, int]:
    """ellipsoid.strip_update_axis (sigma >= 0): c (n,), P (n, n), UPDATED/UNCHANGED/EMPTY."""
    n = c.size
    Ph = P[:, i].copy()
    hc = c[i]
    g = max(P[i, i], 0.0)
    abs_hc = abs(hc)
    rg = math.sqrt(g)
    delta = y - hc
    if abs(delta) + rg <= sigma:
        return c.copy(), P.copy(), UNCHANGED
    pad = _ROUND_PAD * (abs(y) + abs_hc + sigma + rg)
    rg_out = rg + pad
    if abs(delta) > sigma + pad + rg_out:
        return c.copy(), P.copy(), EMPTY
    if tighten:
        lo = max(y - sigma - pad, hc - rg_out)
        hi = min(y + sigma + pad, hc + rg_out)
        delta = 0.5 * (lo + hi) - hc
        sigma = 0.5 * (hi - lo)
    else:
        sigma += pad
    s = sigma * sigma / g
    d = delta * delta / g
    Q = _strip_weight(n, s, d)
    if Q <= 0.0:
        return c.copy(), P.copy(), UNCHANGED
    beta = 0.0
    ok = False
    for _ in range(60):
        beta = (1.0 + Q * ((s - d) + 1.0) + Q * Q * s) / (1.0 + Q)
        if beta > 1e-300:
            ok = True
            break
        Q *= 0.5
    if not ok:
        return c.copy(), P.copy(), UNCHANGED
    k = Q / (g * (1.0 + Q))
    if not (math.isfinite(beta) and math.isfinite(k)):
        return c.copy(), P.copy(), UNCHANGED
    kd = k * delta
    c_new = np.empty(n)
    P_new = np.empty((n, n))
    for a in range(n):
        c_new[a] = c[a] + kd * Ph[a]
        for b in range(n):
            P_new[a, b] = beta * (P[a, b] - k * (Ph[a] * Ph[b]))
    return c_new, ensure_pd(P_new), UPDATED


@njit(**_NJIT)
def smf_sequential_update(
    c: np.ndarray,
    P: np.ndarray,
    y: np.ndarray,
    b_meas: np.ndarray,
    skip: np.ndarray,
    tighten: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """SetMembershipFilter.apply_measurement, sequential strips: the rejection test, one strip
    update per accepted component; returns c (heading wrapped), the sanitised P, the rejected
    components (an int array in the numpy code's order) and OK or NON_FINITE."""
    rejected = np.empty(4, np.int64)
    n_rej = 0
    accepted = np.empty(4, np.int64)
    n_acc = 0
    for i in range(4):
        if skip[i]:
            continue
        delta = y[i] - c[i]
        if i == _THETA:
            delta = wrap(delta)
        if abs(delta) > b_meas[i] + np.sqrt(P[i, i]):
            rejected[n_rej] = i
            n_rej += 1
        else:
            accepted[n_acc] = i
            n_acc += 1
    for a in range(n_acc):
        i = accepted[a]
        delta = y[i] - c[i]
        if i == _THETA:
            delta = wrap(delta)
        c_new, P_new, status = strip_update_axis(c, P, i, c[i] + delta, b_meas[i], tighten)
        if status == EMPTY:
            rejected[n_rej] = i
            n_rej += 1
            continue
        c, P = c_new, P_new
    c = c.copy()
    c[_THETA] = wrap(c[_THETA])
    P_out, status = sanitise(P)
    return c, P_out, rejected[:n_rej].copy(), status


# ----------------------------------------------------------------------------- UKF


@njit(**_NJIT)
def cholesky_jitter(A: np.ndarray) -> np.ndarray:
    """ukf.cholesky_jitter: lower factor with escalating jitter, else eigenvalue-clipped."""
    A = _symmetrise(A)
    L, ok = cholesky(A)
    if ok:
        return L
    n = A.shape[0]
    tr = 0.0
    for i in range(n):
        tr += A[i, i]
    base = 1e-12 * max(tr / n, 1e-300)
    for k in range(0, 6):
        L, ok = cholesky(A + base * 10.0**k * np.eye(n))
        if ok:
            return L
    w, V = np.linalg.eigh(A)
    out = np.empty((n, n))
    for j in range(n):
        r = math.sqrt(max(w[j], base))
        for i in range(n):
            out[i, j] = V[i, j] * r
    return out


@njit(**_NJIT)
def _sigma_points(x: np.ndarray, P: np.ndarray, scale: float) -> np.ndarray:
    L = cholesky_jitter(scale * P)
    n = x.size
    X = np.empty((2 * n + 1, n))
    X[0] = x
    for i in range(n):
        for j in range(n):
            X[1 + i, j] = x[j] + L[j, i]
            X[1 + n + i, j] = x[j] - L[j, i]
    return X


@njit(**_NJIT)
def _mean(Y: np.ndarray, Wm1: np.ndarray, a: int) -> np.ndarray:
    """Reference-point mean Y_0 + W_m,1.. @ wrap(Y_i - Y_0), heading a wrapped (a < 0: none);
    the weighted sum by BLAS, as in the numpy code."""
    n = Y.shape[1]
    d = np.empty((Y.shape[0] - 1, n))
    for i in range(1, Y.shape[0]):
        for j in range(n):
            v = Y[i, j] - Y[0, j]
            d[i - 1, j] = wrap(v) if j == a else v
    m = Y[0] + Wm1 @ d
    if a >= 0:
        m[a] = wrap(m[a])
    return m


@njit(**_NJIT)
def _residuals(Y: np.ndarray, m: np.ndarray, a: int) -> np.ndarray:
    r = np.empty_like(Y)
    for i in range(Y.shape[0]):
        for j in range(Y.shape[1]):
            v = Y[i, j] - m[j]
            r[i, j] = wrap(v) if j == a else v
    return r


@njit(**_NJIT)
def _weighted_cross(ra: np.ndarray, rb: np.ndarray, Wc: np.ndarray) -> np.ndarray:
    """(ra' * Wc) @ rb: (n, m), the product by BLAS as in the numpy code."""
    W = np.empty((ra.shape[1], ra.shape[0]))
    for i in range(ra.shape[1]):
        for k in range(ra.shape[0]):
            W[i, k] = ra[k, i] * Wc[k]
    return W @ rb


@njit(**_NJIT)
def ukf_predict(
    x: np.ndarray,
    P: np.ndarray,
    u: np.ndarray,
    Q: np.ndarray,
    Wm: np.ndarray,
    Wc: np.ndarray,
    scale: float,
    angle: int,
    dt: float,
    wheelbase: float,
    tan_delta: float,
) -> tuple[np.ndarray, np.ndarray]:
    """UnscentedKalmanFilter.predict with the bicycle model (tan_delta = np.tan(u[0])): mean
    (4,), covariance (4, 4)."""
    X = _sigma_points(x, P, scale)
    Y = np.empty_like(X)
    for i in range(X.shape[0]):
        Y[i] = model_step(X[i], u, dt, wheelbase, tan_delta)
    m = _mean(Y, Wm[1:], angle)
    r = _residuals(Y, m, angle)
    P_new = _weighted_cross(r, r, Wc) + Q
    return m, _symmetrise(P_new)


@njit(**_NJIT)
def motion_ukf_predict(
    x: np.ndarray,
    P: np.ndarray,
    u: np.ndarray,
    eps_cov: np.ndarray,
    floor: float,
    Wm: np.ndarray,
    Wc: np.ndarray,
    scale: float,
    angle: int,
    dt: float,
    wheelbase: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MotionUKF.predict: Q(x, u) = F_eps Cov(eps) F_eps' at the mean (symmetrised, a zero
    variance floored), then the sigma points through motion.step_many (the nominal plant,
    speed floored as np.maximum: +0.0 for -0.0): mean (4,), covariance (4, 4) and that Q."""
    J = jacobian_eps(x, u, dt, wheelbase)
    Q = _symmetrise(J @ eps_cov @ J.T)  # BLAS, as numpy's matmul
    n = Q.shape[0]
    for i in range(n):
        for j in range(n):  # Q + np.diag(np.where(np.diag(Q) > 0.0, 0.0, floor))
            Q[i, j] = Q[i, j] + (0.0 if i != j or Q[i, i] > 0.0 else floor)
    X = _sigma_points(x, P, scale)
    Y = np.empty_like(X)
    tn = math.tan(u[0])
    for i in range(X.shape[0]):
        dv = dt * X[i, 3]
        Y[i, 0] = X[i, 0] + dv * math.cos(X[i, 2])
        Y[i, 1] = X[i, 1] + dv * math.sin(X[i, 2])
        Y[i, 2] = X[i, 2] + dv * tn / wheelbase
        v = X[i, 3] + dt * u[1]
        Y[i, 3] = v if (v > 0.0 or v != v) else 0.0
    m = _mean(Y, Wm[1:], angle)
    r = _residuals(Y, m, angle)
    P_new = _weighted_cross(r, r, Wc) + Q
    return m, _symmetrise(P_new), Q


@njit(**_NJIT)
def ukf_update(
    x: np.ndarray,
    P: np.ndarray,
    y: np.ndarray,
    R: np.ndarray,
    Wm: np.ndarray,
    Wc: np.ndarray,
    scale: float,
    angle: int,
    gate: float,
    use_gate: bool,
) -> tuple[np.ndarray, np.ndarray, int]:
    """UnscentedKalmanFilter.update (y = x + e, gating optional): mean, covariance and the
    number of components the gate rejected (the state unchanged if it rejected all)."""
    n = x.size
    X = _sigma_points(x, P, scale)
    z_mean = _mean(X, Wm[1:], angle)
    rx = _residuals(X, x, angle)
    rz = _residuals(X, z_mean, angle)
    Pzz = _weighted_cross(rz, rz, Wc) + R
    Pxz = _weighted_cross(rx, rz, Wc)
    innov = y - z_mean
    if angle >= 0:
        innov[angle] = wrap(innov[angle])
    keep = np.ones(n, np.bool_)
    n_rej = 0
    if use_gate:
        for i in range(n):
            if not innov[i] ** 2 / Pzz[i, i] <= gate:
                keep[i] = False
                n_rej += 1
        if n_rej == n:
            return x.copy(), P.copy(), n_rej
    m = n - n_rej
    idx = np.empty(m, np.int64)
    k = 0
    for i in range(n):
        if keep[i]:
            idx[k] = i
            k += 1
    S = np.empty((m, m))
    C = np.empty((n, m))
    nu = np.empty(m)
    for a in range(m):
        nu[a] = innov[idx[a]]
        for b in range(m):
            S[a, b] = Pzz[idx[a], idx[b]]
        for i in range(n):
            C[i, a] = Pxz[i, idx[a]]
    # K = C S^-1 as the numpy code's _solve_right: solve(S', C')' in the same memory layout
    K = np.ascontiguousarray(np.linalg.solve(S.T.copy(), C.T.copy())).T
    x_new = x + K @ nu
    if angle >= 0:
        x_new[angle] = wrap(x_new[angle])
    P_new = P - K @ S @ K.T
    return x_new, _symmetrise(P_new), n_rej


# ----------------------------------------------------------------------------- containment


@njit(**_NJIT)
def ellipsoid_contains(c: np.ndarray, P: np.ndarray, x: np.ndarray, tol: float) -> int:
    """Ellipsoid.contains(x) of E(c, P): INSIDE if (x - c)' P^-1 (x - c) <= 1 + tol (the heading
    difference wrapped as sets.base.offset does; P^-1 (x - c) by LAPACK's dgesv as
    np.linalg.solve, the product by BLAS's ddot as numpy's matmul), else OUTSIDE; UNDECIDED for
    a non-finite input or a singular P (the numpy test then decides or raises)."""
    n = c.shape[0]
    d = np.empty(n)
    for i in range(n):
        d[i] = x[i] - c[i]
    d[_THETA] = wrap(d[_THETA])
    if not (_finite_vec(d) and _finite_mat(P)):
        return UNDECIDED
    F = np.empty((n, n))  # P in Fortran order, as numpy's solve hands it to dgesv
    for i in range(n):
        for j in range(n):
            F[j, i] = P[i, j]
    X = d.copy()
    ipiv = np.empty(n, F_INT_nptype)
    info = _GESV(np.int8(_KIND), n, 1, F.ctypes, n, ipiv.ctypes, X.ctypes, n)
    if info != 0:
        return UNDECIDED
    return INSIDE if np.dot(d, X) <= 1.0 + tol else OUTSIDE


@njit(**_NJIT)
def ellipsoid_hull(c: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Ellipsoid.interval_hull of E(c, P) as rows [lo, hi] (2, n): c -+ sqrt(max(diag P, 0))
    (np.maximum's rule: a NaN kept)."""
    n = c.shape[0]
    out = np.empty((2, n))
    for i in range(n):
        d = P[i, i]
        r = math.sqrt(d if (d >= 0.0 or math.isnan(d)) else 0.0)
        out[0, i] = c[i] - r
        out[1, i] = c[i] + r
    return out
