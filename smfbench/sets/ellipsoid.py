"""Ellipsoid algebra for the set-membership filter and the MPC risk term (MATH.md 1-4, 6), and
the `Ellipsoid` an ellipsoidal SMF returns.

Convention: E(c, P) = {x : (x - c)' P^-1 (x - c) <= 1}; a PSD P is read through its support
function rho(l) = l'c + sqrt(l'Pl). Every function is stateless and returns no NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np
from scipy.linalg.lapack import dgesv, dpotrf, dsyevd

from smfbench.dispatch import direct
from smfbench.sets import kernels
from smfbench.sets.base import offset
from smfbench.sets.box import box_generators

UPDATED = "updated"
UNCHANGED = "unchanged"
EMPTY = "empty"

_ZERO_TRACE = 1e-32  # tr P2 <= this * tr P1: sqrt ratio below half an ulp, P2 adds nothing
_ZERO_EIG = 1e-12  # generalised eigenvalues below this * the largest count as zero in h(p)
_QG_MAX = 1e12  # cap on q*g in the strip update: keeps 1/(1 + q g) far above rounding
_ROUND_PAD = 1e-14  # strip padding relative to |y| + |h|'|c| + sigma + sqrt(g): outward rounding
_PD_FLOOR = 1e-12  # smallest eigenvalue / largest one after a PD repair
_FUSE_SPAN = 12.0  # fuse_box searches log q over [log r_min - span, log r_max + span]
_FUSE_GRID = 13  # coarse grid points in log q before the bounded Brent search


class StripResult(NamedTuple):
    """Result of a measurement update: centre c (n,), shape P (n, n), status string."""

    c: np.ndarray
    P: np.ndarray
    status: str


class _EmptyIntersectionError(Exception):
    """Raised inside the fusion search when beta(q) <= 0 proves the intersection empty."""


def cholesky_lower(A: np.ndarray) -> np.ndarray | None:
    """Lower Cholesky factor of a symmetric A (n, n) from its lower triangle, None if not PD.

    LAPACK's dpotrf called directly: the factor np.linalg.cholesky returns, without its
    per-call overhead.
    """
    L, info = dpotrf(A, lower=1, clean=1, overwrite_a=0)
    return L if info == 0 else None


def _eye(n: int) -> np.ndarray:
    """A fresh identity (n, n) (dgesv may overwrite its right-hand side)."""
    return np.eye(n)


def box_outer_shape(b: np.ndarray) -> np.ndarray:
    """Shape (n, n) of the smallest centred ellipsoid containing the box [-b, b], b: (n,)."""
    b = np.asarray(b, dtype=float)
    m = int(np.count_nonzero(b))
    return np.diag(m * b * b)


def box_outer_diag(b: np.ndarray) -> np.ndarray:
    """Diagonal (n,) of box_outer_shape(b): m b_i^2, m the number of nonzero half-widths."""
    b = np.asarray(b, dtype=float)
    return np.count_nonzero(b) * b * b


def support(P: np.ndarray, l: np.ndarray) -> float:  # noqa: E741 (the direction is "l")
    """Support function sqrt(l' P l) of E(0, P), P: (n, n), l: (n,)."""
    v = np.asarray(l, dtype=float)
    return math.sqrt(max(float(v @ P @ v), 0.0))


def quad_form(c: np.ndarray, P: np.ndarray, x: np.ndarray) -> float | np.ndarray:
    """(x - c)' P^-1 (x - c) for x: (n,) -> float, or x: (k, n) -> (k,); P: (n, n) PD."""
    d = np.asarray(x, dtype=float) - np.asarray(c, dtype=float)
    if d.ndim == 1:
        return float(d @ np.linalg.solve(P, d))
    return np.einsum("ij,ji->i", d, np.linalg.solve(P, d.T))


def contains(c: np.ndarray, P: np.ndarray, x: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether x: (n,) (or every row of x: (k, n)) lies in E(c, P), P: (n, n) PD."""
    return bool(np.all(quad_form(c, P, x) <= 1.0 + tol))


def volume(P: np.ndarray) -> float:
    """Volume of E(0, P), P: (n, n): unit-ball volume times sqrt(det P) (0 if singular)."""
    n = P.shape[0]
    det = float(np.linalg.det(P))
    if not det > 0.0:
        return 0.0
    return math.pi ** (n / 2) / math.gamma(n / 2 + 1) * math.sqrt(det)


def area(P: np.ndarray) -> float:
    """Area pi * sqrt(det P) of the ellipse E(0, P), P: (2, 2)."""
    if P.shape != (2, 2):
        raise ValueError(f"area needs a (2, 2) shape matrix, got {P.shape}")
    return volume(P)


def _generalised_eigenvalues(P2: np.ndarray, P1: np.ndarray) -> np.ndarray:
    """Eigenvalues (n,) >= 0 of P2 v = l P1 v, P1 PD, P2 PSD (both (n, n))."""
    try:
        L = np.linalg.cholesky(P1)
    except np.linalg.LinAlgError as exc:
        raise ValueError("P1 must be positive definite") from exc
    L_inv = np.linalg.inv(L)
    return np.maximum(np.linalg.eigvalsh(L_inv @ P2 @ L_inv.T), 0.0)


def minkowski_weight(P1: np.ndarray, P2: np.ndarray, method: str = "volume") -> float:
    """Weight p > 0 of P_p = (1 + 1/p) P1 + (1 + p) P2, trace- or volume-optimal; P1, P2: (n, n)."""
    if method == "trace":
        t1, t2 = float(np.trace(P1)), float(np.trace(P2))
        if not (t1 > 0.0 and t2 > 0.0):
            raise ValueError("trace weight needs P1 and P2 with positive trace")
        return math.sqrt(t1 / t2)
    if method != "volume":
        raise ValueError(f"unknown Minkowski weight method {method!r} (use 'volume' or 'trace')")
    lam = _generalised_eigenvalues(P2, P1)
    l_max = float(lam[-1])
    if not l_max > 0.0:
        raise ValueError("volume weight needs a nonzero P2")
    ls = [float(v) for v in lam if v > l_max * _ZERO_EIG]
    n_zero = lam.size - len(ls)  # each (numerically) zero eigenvalue contributes -1 to h

    def h(p: float) -> float:
        return sum((p * p * li - 1.0) / (1.0 + p * li) for li in ls) - n_zero

    lo = 1.0 / math.sqrt(l_max)  # h(lo) <= 0: every term is <= 0 there
    if h(lo) >= 0.0:
        return lo
    hi = 2.0 * lo  # doubling ends by 2/sqrt(l_min) (every term >= 0 there) or, with zero
    while h(hi) <= 0.0:  # eigenvalues, once the positive terms (~ p each) outweigh them
        lo, hi = hi, 2.0 * hi
    from scipy.optimize import brentq  # here: scipy.optimize costs 0.15 s a process to import

    return float(brentq(h, lo, hi, xtol=lo * 1e-15, rtol=8.9e-16))


def minkowski_sum(P1: np.ndarray, P2: np.ndarray, method: str = "volume") -> np.ndarray:
    """Shape (n, n) of an outer bound of E(0, P1) (+) E(0, P2), P1, P2: (n, n) PSD."""
    P1 = np.asarray(P1, dtype=float)
    P2 = np.asarray(P2, dtype=float)
    if method not in ("volume", "trace"):
        raise ValueError(f"unknown Minkowski weight method {method!r} (use 'volume' or 'trace')")
    t1, t2 = float(np.trace(P1)), float(np.trace(P2))
    if not t2 > _ZERO_TRACE * max(t1, 0.0):
        return P1.copy()
    if not t1 > _ZERO_TRACE * t2:
        return P2.copy()
    if method == "volume":
        try:
            p = minkowski_weight(P1, P2, "volume")
        except ValueError:  # P1 singular: the sum is symmetric, so weight P2 against P1
            try:
                p = 1.0 / minkowski_weight(P2, P1, "volume")
            except ValueError:  # both singular: the trace weight is valid for any PSD pair
                p = minkowski_weight(P1, P2, "trace")
    else:
        p = minkowski_weight(P1, P2, "trace")
    S = (1.0 + 1.0 / p) * P1 + (1.0 + p) * P2
    return 0.5 * (S + S.T)


def _volume_root(ls: list[float], n_zero: int) -> float:
    """Root p > 0 of h(p) = sum (p^2 l - 1) / (1 + p l) - n_zero (MATH.md 2), l in ls all > 0.

    The bracket of minkowski_weight, then Newton safeguarded by bisection (h is increasing; the
    root is simple): the same root as its Brent search, in a handful of steps.
    """
    l_max = max(ls)

    def h(p: float) -> float:
        return sum((p * p * li - 1.0) / (1.0 + p * li) for li in ls) - n_zero

    lo = 1.0 / math.sqrt(l_max)
    h_lo = h(lo)
    if h_lo >= 0.0:
        return lo
    hi = 2.0 * lo
    while h(hi) <= 0.0:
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
        if abs(p_new - p) <= 4e-16 * p:  # Newton converged (quadratically)
            return p_new
        if not lo < p_new < hi:
            p_new = 0.5 * (lo + hi)
        if hi - lo <= 4e-16 * hi:
            return p_new
        p = p_new
    return p


def minkowski_sum_diag(P1: np.ndarray, d: np.ndarray, method: str = "volume") -> np.ndarray:
    """minkowski_sum(P1, diag(d)) for a diagonal PSD second operand d (n,) >= 0, in fewer steps.

    The nonzero generalised eigenvalues of (diag(d), P1) are those of the small matrix
    D_S^(1/2) (P1^-1)_SS D_S^(1/2) over the support S of d (closed form for |S| <= 2), and the
    volume-optimal weight is found by safeguarded Newton instead of Brent.
    """
    P1 = np.asarray(P1, dtype=float)
    d = np.asarray(d, dtype=float)
    if method not in ("volume", "trace"):
        raise ValueError(f"unknown Minkowski weight method {method!r} (use 'volume' or 'trace')")
    t1, t2 = float(P1.trace()), float(d.sum())
    if not t2 > _ZERO_TRACE * max(t1, 0.0):
        return P1.copy()
    if not t1 > _ZERO_TRACE * t2:
        return np.diag(d)
    n = P1.shape[0]
    if method == "trace":
        p = math.sqrt(t1 / t2)
    else:
        L = cholesky_lower(P1)
        if L is None:
            return minkowski_sum(P1, np.diag(d), method)
        S = np.flatnonzero(d > 0.0)
        L_inv = np.ascontiguousarray(dgesv(L, _eye(n))[2])  # np.linalg.inv(L), bit for bit
        # L^-1 D_S^(1/2); on full support without the column selection
        B = L_inv * np.sqrt(d) if len(S) == n else L_inv[:, S] * np.sqrt(d[S])
        G = B.T @ B
        if len(S) == 1:
            lam = [float(G[0, 0])]
        elif len(S) == 2:
            a, b, c = float(G[0, 0]), float(G[0, 1]), float(G[1, 1])
            mean, rad = 0.5 * (a + c), math.sqrt(0.25 * (a - c) ** 2 + b * b)
            lam = [max(mean - rad, 0.0), mean + rad]
        else:
            lam = np.maximum(dsyevd(G, compute_v=0, lower=1)[0], 0.0).tolist()  # = eigvalsh
        l_max = max(lam)
        if not l_max > 0.0:
            return minkowski_sum(P1, np.diag(d), method)
        ls = [v for v in lam if v > l_max * _ZERO_EIG]
        p = _volume_root(ls, n - len(ls))
    S = (1.0 + 1.0 / p) * P1
    S.flat[:: n + 1] += (1.0 + p) * d  # + diag((1 + p) d): the off-diagonal zeros add nothing
    return 0.5 * (S + S.T)


def strip_update_axis(
    c: np.ndarray, P: np.ndarray, i: int, y: float, sigma: float, tighten: bool = True
) -> StripResult:
    """strip_update(c, P, e_i, y, sigma, tighten) for the strip |y - x_i| <= sigma, in fewer steps.

    With h = e_i: P h = P[:, i], h'c = c_i, h'P h = P_ii, |h|'|c| = |c_i|; every other operation
    is strip_update's own, so the result is the same to the last bit.
    """
    c = np.asarray(c, dtype=float)
    P = np.asarray(P, dtype=float)
    y, sigma = float(y), float(sigma)
    if not sigma >= 0.0:
        raise ValueError(f"strip half-width must be >= 0, got {sigma}")
    Ph = P[:, i].copy()
    hc = float(c[i])
    g = max(float(P[i, i]), 0.0)
    return _strip_from(c, P, Ph, hc, g, abs(hc), y, sigma, tighten)


def _ensure_pd(P: np.ndarray) -> np.ndarray:
    """P (n, n) symmetrised; if not numerically PD, eigenvalues raised (an outer bound)."""
    P = 0.5 * (P + P.T)
    if cholesky_lower(P) is not None:
        return P
    w, U = np.linalg.eigh(P)
    floor = max(float(w[-1]) * _PD_FLOOR, 1e-300)
    P = (U * np.maximum(w, floor)) @ U.T
    return 0.5 * (P + P.T)


def _strip_weight(n: int, s: float, d: float) -> float:
    """Volume-optimal Q = q g of the strip family; s = sigma^2/g, d = delta^2/g (0: no update)."""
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
    else:  # log det decreases for every q: take the cap
        Q = _QG_MAX
    return min(Q, _QG_MAX)


def strip_update(
    c: np.ndarray,
    P: np.ndarray,
    h: np.ndarray,
    y: float,
    sigma: float,
    tighten: bool = True,
) -> StripResult:
    """Least-volume OBE outer bound of E(c, P) & {x : |y - h'x| <= sigma}; c, h: (n,), P: (n, n)."""
    c = np.asarray(c, dtype=float)
    P = np.asarray(P, dtype=float)
    h = np.asarray(h, dtype=float)
    y, sigma = float(y), float(sigma)
    if not sigma >= 0.0:
        raise ValueError(f"strip half-width must be >= 0, got {sigma}")
    Ph = P @ h
    hc = float(h @ c)
    g = max(float(h @ Ph), 0.0)
    return _strip_from(c, P, Ph, hc, g, float(np.abs(h) @ np.abs(c)), y, sigma, tighten)


def _strip_from(
    c: np.ndarray,
    P: np.ndarray,
    Ph: np.ndarray,
    hc: float,
    g: float,
    abs_hc: float,
    y: float,
    sigma: float,
    tighten: bool,
) -> StripResult:
    """The strip update given P h (n,), h'c, g = h'P h and |h|'|c| (shared by both entry points)."""
    rg = math.sqrt(g)
    delta = y - hc
    if abs(delta) + rg <= sigma:
        return StripResult(c.copy(), P.copy(), UNCHANGED)
    # outward rounding: widen the strip and h'E by the rounding error of delta, hc and rg
    pad = _ROUND_PAD * (abs(y) + abs_hc + sigma + rg)
    rg_out = rg + pad
    if abs(delta) > sigma + pad + rg_out:
        return StripResult(c.copy(), P.copy(), EMPTY)
    if tighten:  # [y - sigma, y + sigma] intersected with h'E = [hc - rg, hc + rg]
        lo = max(y - sigma - pad, hc - rg_out)
        hi = min(y + sigma + pad, hc + rg_out)
        delta = 0.5 * (lo + hi) - hc
        sigma = 0.5 * (hi - lo)
    else:
        sigma += pad
    s = sigma * sigma / g
    d = delta * delta / g
    Q = _strip_weight(c.size, s, d)
    if Q <= 0.0:
        return StripResult(c.copy(), P.copy(), UNCHANGED)
    for _ in range(60):  # beta > 0 in exact arithmetic; back off q if rounding says otherwise
        beta = (1.0 + Q * ((s - d) + 1.0) + Q * Q * s) / (1.0 + Q)
        if beta > 1e-300:
            break
        Q *= 0.5
    else:
        return StripResult(c.copy(), P.copy(), UNCHANGED)
    k = Q / (g * (1.0 + Q))
    if not (math.isfinite(beta) and math.isfinite(k)):
        return StripResult(c.copy(), P.copy(), UNCHANGED)
    c_new = c + (k * delta) * Ph
    P_new = beta * (P - k * (Ph[:, None] * Ph))  # np.outer's products
    return StripResult(c_new, _ensure_pd(P_new), UPDATED)


def fuse_box(c: np.ndarray, P: np.ndarray, y: np.ndarray, b: np.ndarray) -> StripResult:
    """Least-volume fusion of E(c, P) & E(y, box_outer_shape(b)); c, y, b: (n,), P: (n, n) PD."""
    c = np.asarray(c, dtype=float)
    P = np.asarray(P, dtype=float)
    y = np.asarray(y, dtype=float)
    b = np.asarray(b, dtype=float)
    if not np.all(b > 0.0):
        raise ValueError("fuse_box needs every box half-width b_i > 0")
    n = c.size
    delta = y - c
    if np.any(np.abs(delta) > b + np.sqrt(np.maximum(np.diag(P), 0.0))):
        return StripResult(c.copy(), P.copy(), EMPTY)  # a coordinate range misses the box
    try:
        L = np.linalg.cholesky(0.5 * (P + P.T))
    except np.linalg.LinAlgError as exc:
        raise ValueError("fuse_box needs a positive definite P") from exc
    B = np.linalg.solve(L, np.diag(np.sqrt(n) * b))  # L^-1 R^(1/2), R = n diag(b^2)
    r, V = np.linalg.eigh(B @ B.T)  # generalised eigenvalues of (R, P)
    r = np.maximum(r, float(r[-1]) * 1e-16)
    W = L @ V  # P = W W', R = W diag(r) W'
    dt = V.T @ np.linalg.solve(L, delta)
    rs = r.tolist()
    pairs = list(zip(rs, (dt * dt).tolist(), strict=True))

    def beta_of(q: float) -> float:  # 1 + q - q delta' (R + q P)^-1 delta
        return 1.0 + q - sum(q * di / (q + ri) for ri, di in pairs)

    def logdet_ratio(t: float) -> float:  # log det P+(q) - log det P, q = exp(t)
        q = math.exp(t)
        beta = beta_of(q)
        if beta <= 0.0:  # any point of both ellipsoids would give beta >= 0
            raise _EmptyIntersectionError
        return n * math.log(beta) - sum(math.log1p(q / ri) for ri in rs)

    t_lo = math.log(rs[0]) - _FUSE_SPAN
    t_hi = math.log(rs[-1]) + _FUSE_SPAN
    ts = np.linspace(t_lo, t_hi, _FUSE_GRID).tolist()
    try:
        fs = [logdet_ratio(t) for t in ts]
        i = int(np.argmin(fs))
        a, z = ts[max(i - 1, 0)], ts[min(i + 1, _FUSE_GRID - 1)]
        from scipy.optimize import minimize_scalar  # here, as brentq above

        res = minimize_scalar(
            logdet_ratio, bounds=(a, z), method="bounded", options={"xatol": 1e-4}
        )
    except _EmptyIntersectionError:
        return StripResult(c.copy(), P.copy(), EMPTY)
    t_best, f_best = (float(res.x), float(res.fun)) if res.fun < fs[i] else (ts[i], fs[i])
    if not f_best < -1e-12:
        return StripResult(c.copy(), P.copy(), UNCHANGED)
    q = math.exp(t_best)
    beta = beta_of(q)
    gain = q / (q + r)  # K = W diag(gain) W^-1
    c_new = c + W @ (gain * dt)
    P_new = (W * (beta * r / (q + r))) @ W.T
    return StripResult(c_new, _ensure_pd(P_new), UPDATED)


def _eig2(P: np.ndarray) -> tuple[float, float, float, float, float]:
    """Eigen-decomposition of a (2, 2) P: (a_major, a_minor, a_major - a_minor, cos, sin)."""
    p, r, s = float(P[0, 0]), 0.5 * (float(P[0, 1]) + float(P[1, 0])), float(P[1, 1])
    half_gap = math.hypot(0.5 * (p - s), r)
    a1 = 0.5 * (p + s) + half_gap
    if not a1 > 0.0:
        return 0.0, 0.0, 0.0, 1.0, 0.0
    a2 = max((p * s - r * r) / a1, a1 * 1e-300)
    ang = 0.5 * math.atan2(2.0 * r, p - s)
    return a1, a2, 2.0 * half_gap, math.cos(ang), math.sin(ang)


def point_ellipse_distance(o: np.ndarray, c: np.ndarray, P: np.ndarray) -> tuple[float, np.ndarray]:
    """Signed distance from o (2,) to the ellipse E(c, P), P: (2, 2), and its gradient (2,) in c.

    Positive outside (distance to the set), negative inside (minus the distance to the boundary).
    """
    dx, dy = float(o[0]) - float(c[0]), float(o[1]) - float(c[1])
    a1, a2, gap, cs, sn = _eig2(P)
    if a1 == 0.0:  # E is the point c
        dist = math.hypot(dx, dy)
        if dist == 0.0:
            return 0.0, np.zeros(2)
        return dist, np.array([-dx / dist, -dy / dist])
    d1 = cs * dx + sn * dy  # coordinates in the eigenbasis (major, minor)
    d2 = -sn * dx + cs * dy
    s1, s2 = math.sqrt(a1) * abs(d1), math.sqrt(a2) * abs(d2)
    if s2 == 0.0 and s1 <= gap:
        # hard case: on the major axis, inside, nearer to c than the evolute's cusp (Eberly)
        z1 = a1 * d1 / gap if gap > 0.0 else 0.0
        z2 = math.sqrt(max(a2 * (1.0 - z1 * z1 / a1), 0.0))
        e1, e2 = z1 - d1, z2  # x* - o in the eigenbasis
        dist = math.hypot(e1, e2)
        if dist == 0.0:
            return 0.0, np.array([-cs, -sn])
        g1, g2 = -e1 / dist, -e2 / dist  # gradient of -dist in c: -(x* - o)/dist
        return -dist, np.array([cs * g1 - sn * g2, sn * g1 + cs * g2])
    if s2 == 0.0:
        d2 = 0.0
    # secular equation in u = mu + a_minor > 0: phi(u) = (s1/(u + gap))^2 + (s2/u)^2 - 1
    hi = math.hypot(s1, s2)  # phi(hi) <= 0
    u = max(s2, s1 - gap, hi - gap)  # phi(u) >= 0, and u > 0
    for _ in range(100):  # Newton from the left: monotone for a convex decreasing phi
        v1, v2 = 1.0 / (u + gap), 1.0 / u
        t1, t2 = (s1 * v1) ** 2, (s2 * v2) ** 2
        phi = t1 + t2 - 1.0
        if phi <= 0.0:
            break
        u_new = u + phi / (2.0 * (t1 * v1 + t2 * v2))
        if u_new >= hi:
            u_new = 0.5 * (u + hi)
        if u_new <= u * (1.0 + 4e-16):
            break
        u = u_new
    w1, w2 = d1 / (u + gap), d2 / u  # x* - o = -mu U w, mu = u - a_minor
    wn = math.hypot(w1, w2)
    if wn == 0.0:  # underflow only: o sits at c of a huge ellipse
        return -math.sqrt(a2), np.array([sn, -cs])
    g1, g2 = -w1 / wn, -w2 / wn
    return (u - a2) * wn, np.array([cs * g1 - sn * g2, sn * g1 + cs * g2])


def ellipse_clearance(
    c: np.ndarray, P: np.ndarray, o: np.ndarray, r_obstacle: float, r_vehicle: float
) -> tuple[float, np.ndarray]:
    """Clearance s = dist(o, E(c, P)) - r_vehicle - r_obstacle and its gradient (2,) in c (2,)."""
    dist, grad = point_ellipse_distance(o, c, P)
    return dist - r_vehicle - r_obstacle, grad


def principal_parallelotope(P: np.ndarray) -> np.ndarray:
    """Generators (n, n) of a zonotope containing E(0, P): P's principal axes times sqrt(eig).

    E = {V diag(sqrt(lam)) z : ||z||_2 <= 1} lies in {V diag(sqrt(lam)) z : ||z||_inf <= 1}.
    """
    lam, V = np.linalg.eigh(0.5 * (P + P.T))
    return V * np.sqrt(np.maximum(lam, 0.0))[None, :]


# the compiled parallelotope without numba's type dispatch (dispatch.direct)
_OUTER_GENERATORS = direct(kernels, "outer_generators")


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """E(center, shape); guaranteed when its estimator proves it holds the truth."""

    center: np.ndarray  # (n,)
    shape: np.ndarray  # (n, n) positive semi-definite
    guaranteed: bool = True
    kind: ClassVar[str] = "ellipsoid"

    def half_widths(self) -> np.ndarray:
        """sqrt(diag P) (n,): the interval hull's half-widths (exact)."""
        return np.sqrt(np.maximum(np.diag(np.asarray(self.shape, float)), 0.0))

    def support(self, n: np.ndarray) -> np.ndarray:
        d = np.asarray(n, float)
        return np.sqrt(np.maximum(np.einsum("...i,ij,...j->...", d, self.shape, d), 0.0))

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        r = self.half_widths()
        return self.center - r, self.center + r

    def outer_zonotopes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The principal-axes parallelotope, then the interval hull (each contains E); both
        compiled for a finite shape (sets/kernels.py outer_generators, bit for bit
        principal_parallelotope and box_generators(half_widths()))."""
        c = np.ascontiguousarray(self.center, float).copy()
        P = np.asarray(self.shape, float)
        if P.ndim == 2 and P.shape[0] == P.shape[1]:
            finite, G, box = _OUTER_GENERATORS(np.ascontiguousarray(P))
            if finite:
                return [(c, G), (c, box)]
        G = principal_parallelotope(P)  # numpy's own error or result
        return [
            (c, np.ascontiguousarray(G)),
            (c, np.ascontiguousarray(box_generators(self.half_widths()))),
        ]

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool:
        n = len(self.center)
        return quad_form(np.zeros(n), self.shape, offset(self.center, x)) <= 1.0 + tol
