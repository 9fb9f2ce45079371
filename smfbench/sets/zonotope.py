"""Zonotope algebra: Z(c, G) = {c + G xi : ||xi||_inf <= 1}, c (n,), G (n, m), and the
`Zonotope` a zonotopic SMF returns.

Every operation here returns an outer bound of the exact set (tested against brute force in
tests/test_zonotope.py). Sources (read, not copied): Kuehn 1998 (zonotopes are closed under linear
maps and Minkowski sums); Alamo, Bravo & Camacho 2005, "Guaranteed state estimation by zonotopes"
(the strip-intersection family); Le, Stoica, Alamo, Camacho & Dumur 2013, "Zonotopes: from
guaranteed state-estimation to control" (the F-/P-radius minimising member); Girard 2005 and
Combastel 2003 (order reduction by boxing the smallest generators).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from smfbench.sets.base import offset
from smfbench.sets.box import box_generators

_ZERO = 1e-15  # generators with every entry below this are dropped (they add nothing)


def from_box(center: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box |x - center| <= half (componentwise) as a zonotope (exact; zero widths dropped)."""
    return np.asarray(center, float).copy(), compact(box_generators(half))


def minkowski_sum(
    c1: np.ndarray, G1: np.ndarray, c2: np.ndarray, G2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Z1 (+) Z2 = Z(c1 + c2, [G1 G2]) (exact)."""
    return c1 + c2, np.hstack([G1, G2])


def linear_map(A: np.ndarray, c: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A Z = Z(A c, A G) (exact)."""
    return A @ c, A @ G


def radius(G: np.ndarray) -> np.ndarray:
    """Half-widths (n,) of the interval hull: sum_j |G_ij|."""
    return np.abs(G).sum(axis=1)


def interval_hull(c: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smallest box [lo, hi] (n,), (n,) containing Z (exact: it touches Z on every face)."""
    r = radius(G)
    return c - r, c + r


def support(c: np.ndarray, G: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Support function h_Z(l) = l'c + ||G' l||_1 for directions l (n,) or (k, n) (exact)."""
    d = np.asarray(direction, float)
    return d @ c + np.abs(d @ G).sum(axis=-1)


def compact(G: np.ndarray) -> np.ndarray:
    """G without its all-zero columns (the same set)."""
    keep = np.abs(G).max(axis=0) > _ZERO if G.size else np.zeros(0, bool)
    return G[:, keep]


def strip_gain(G: np.ndarray, h: np.ndarray, sigma: float) -> np.ndarray:
    """The F-radius minimising lambda (n,) of the strip family: G G' h / (h' G G' h + sigma^2).

    The generator matrix of the family, [(I - lambda h') G, sigma lambda], has a squared
    Frobenius norm quadratic in lambda; this is its minimiser (Le et al. 2013). For any weight
    W > 0 the W-weighted norm (the P-radius with a fixed P) has the same minimiser.
    """
    Gh = G.T @ h  # (m,)
    den = float(Gh @ Gh) + sigma * sigma
    if den <= 0.0:
        return np.zeros(len(h))
    return (G @ Gh) / den


def strip_gain_hull(G: np.ndarray, h: np.ndarray, sigma: float) -> np.ndarray:
    """The lambda (n,) of the strip family whose result has the smallest interval hull.

    Row i of the family's generators is [G_i - lambda_i a', sigma lambda_i] with a = G'h, so its
    half-width sum_j |G_ij - lambda_i a_j| + sigma |lambda_i| depends on lambda_i alone and is
    convex piecewise linear: a weighted median of the breakpoints G_ij / a_j (weights |a_j|) and 0
    (weight sigma) minimises it exactly. Every row at once: the tightest box the family offers.
    """
    return _hull_gain(G, G.T @ h, sigma)


def _hull_gain(G: np.ndarray, a: np.ndarray, sigma: float) -> np.ndarray:
    """strip_gain_hull given a = G'h (m,)."""
    nz = np.abs(a) > _ZERO
    if not nz.any():
        return np.zeros(G.shape[0])
    k = int(nz.sum())
    t = np.zeros((G.shape[0], k + 1))  # breakpoints G_ij / a_j and 0
    t[:, :k] = G[:, nz] / a[nz]
    w = np.empty(k + 1)  # the same weights for every row
    w[:k] = np.abs(a[nz])
    w[k] = sigma
    order = np.argsort(t, axis=1, kind="stable")
    cum = np.cumsum(w[order], axis=1)
    first = np.argmax(cum >= 0.5 * cum[:, -1:], axis=1)
    rows = np.arange(len(t))
    return t[rows, order[rows, first]]


def strip_intersection(
    c: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
    y: float,
    sigma: float,
    tighten: bool = True,
    lam: np.ndarray | None = None,
    gain: str = "hull",
) -> tuple[np.ndarray, np.ndarray] | None:
    """An outer bound of Z(c, G) intersected with the strip |y - h'x| <= sigma, or None if empty.

    Alamo et al. 2005: for any lambda (n,), Z ∩ S is inside
    Z(c + lambda (y - h'c), [(I - lambda h') G, sigma lambda]); lambda is the interval-hull
    minimiser (`gain="hull"`, strip_gain_hull, the default) or the F-radius minimiser
    (`gain="frad"`, strip_gain), unless given. With `tighten`, the strip is first cut to
    h'Z = [h'c -+ ||G'h||_1] (Z ∩ S is unchanged, so this is rigorous); a strip that contains
    Z returns Z unchanged. Zero columns are kept (reduce_order drops them).
    """
    a = h @ G  # (m,) the generators seen along h
    hc = float(h @ c)
    r = float(np.abs(a).sum())
    lo, hi = y - sigma, y + sigma
    if lo > hc + r or hi < hc - r:
        return None
    if lo <= hc - r and hi >= hc + r:
        return c.copy(), G.copy()
    if tighten:
        lo, hi = max(lo, hc - r), min(hi, hc + r)
        y, sigma = 0.5 * (lo + hi), 0.5 * (hi - lo)
    if lam is None:
        lam = _hull_gain(G, a, sigma) if gain == "hull" else strip_gain(G, h, sigma)
    G_new = np.empty((G.shape[0], G.shape[1] + 1))
    G_new[:, :-1] = G - lam[:, None] * a[None, :]
    G_new[:, -1] = sigma * lam
    return c + lam * (y - hc), G_new


def reduce_order(c: np.ndarray, G: np.ndarray, order: float, method: str = "girard") -> np.ndarray:
    """An outer bound with at most floor(order * n) generators (order >= 1): returns the new G.

    The generators with the smallest score are replaced by the interval hull of their sum, a
    diagonal box (n generators): Girard 2005 scores by ||g||_1 - ||g||_inf (what boxing costs),
    Combastel 2003 by ||g||_2. The centre is unchanged.
    """
    n = G.shape[0]
    G = compact(G)
    limit = max(int(math.floor(order * n + 1e-9)), n)
    m = G.shape[1]
    if m <= limit:
        return G
    if method == "girard":
        score = np.abs(G).sum(axis=0) - np.abs(G).max(axis=0)
    elif method == "combastel":
        score = np.sqrt((G * G).sum(axis=0))
    else:
        raise ValueError(f"unknown reduction method {method!r}")
    n_keep = limit - n
    idx = np.argsort(-score, kind="stable")
    kept, boxed = G[:, idx[:n_keep]], G[:, idx[n_keep:]]
    return compact(np.hstack([kept, np.diag(np.abs(boxed).sum(axis=1))]))


def contains(c: np.ndarray, G: np.ndarray, x: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether x (n,) lies in Z(c, G) (exact, up to tol in the generator coordinates).

    Fast paths: outside the interval hull is outside; a least-norm xi with ||xi||_inf <= 1 is
    inside. Otherwise, in 4-D with at most 24 generators of full rank, the half-space
    representation decides (_facet_test_4d); else the LP min t s.t. G xi = x - c,
    -t <= xi <= t (HiGHS): inside iff t* <= 1.
    """
    d = np.asarray(x, float) - c
    r = radius(G)
    if np.any(np.abs(d) > r * (1.0 + tol) + tol):
        return False
    m = G.shape[1]
    if m == 0:
        return bool(np.all(np.abs(d) <= tol))
    xi, *_ = np.linalg.lstsq(G, d, rcond=None)
    if np.all(np.abs(xi) <= 1.0 + tol) and np.allclose(G @ xi, d, atol=tol, rtol=0.0):
        return True
    if G.shape[0] == 4 and 4 <= m <= _FACET_MAX_GENERATORS:
        verdict = _facet_test_4d(G, d, tol)
        if verdict is not None:
            return verdict
    return generator_norm(G, d) <= 1.0 + tol


_FACET_MAX_GENERATORS = 24
_TRIPLES: dict[int, np.ndarray] = {}


def _facet_test_4d(G: np.ndarray, d: np.ndarray, tol: float) -> bool | None:
    """Exact containment of d in Z(0, G) (4-D, full rank) by its half-space representation.

    Every facet normal of a full-dimensional zonotope is orthogonal to 3 of its generators
    (Althoff, Stursberg & Buss 2010): with n the generalised cross product of each generator
    triple, Z = {x : |n'x| <= ||G'n||_1 for every triple}. None if G is not of full rank.
    """
    m = G.shape[1]
    if m not in _TRIPLES:
        _TRIPLES[m] = np.array(list(itertools.combinations(range(m), 3))).T
    i, j, k = _TRIPLES[m]
    a, b, e = G[:, i], G[:, j], G[:, k]  # (4, T)

    def det3(r0, r1, r2):
        return (
            a[r0] * (b[r1] * e[r2] - b[r2] * e[r1])
            - a[r1] * (b[r0] * e[r2] - b[r2] * e[r0])
            + a[r2] * (b[r0] * e[r1] - b[r1] * e[r0])
        )

    N = np.stack([det3(1, 2, 3), -det3(0, 2, 3), det3(0, 1, 3), -det3(0, 1, 2)])  # (4, T)
    norm = np.sqrt((N * N).sum(axis=0))
    scale = float(np.abs(G).max()) ** 3
    keep = norm > 1e-12 * scale
    if not keep.any():
        return None
    N = N[:, keep] / norm[keep]
    if np.linalg.matrix_rank(G) < 4:
        return None
    bound = np.abs(N.T @ G).sum(axis=1)
    return bool(np.all(np.abs(d @ N) <= bound * (1.0 + tol) + tol))


def generator_norm(G: np.ndarray, d: np.ndarray) -> float:
    """min ||xi||_inf over G xi = d (the zonotope gauge of d); inf if d is outside range(G)."""
    from scipy.optimize import linprog

    n, m = G.shape
    # variables [xi (m), t]; minimise t with xi - t <= 0, -xi - t <= 0, G xi = d
    cost = np.zeros(m + 1)
    cost[-1] = 1.0
    eye = np.eye(m)
    A_ub = np.block([[eye, -np.ones((m, 1))], [-eye, -np.ones((m, 1))]])
    b_ub = np.zeros(2 * m)
    A_eq = np.hstack([G, np.zeros((n, 1))])
    res = linprog(
        cost,
        A_ub=A_ub,
        b_ub=b_ub,
        A_eq=A_eq,
        b_eq=d,
        bounds=[(None, None)] * m + [(0, None)],
        method="highs",
    )
    return float(res.x[-1]) if res.status == 0 else math.inf


def outer_ellipsoid(G: np.ndarray) -> np.ndarray:
    """A shape P (n, n) with Z(c, G) inside E(c, P): the trace-minimising sum of the segments.

    Each segment [-g, g] lies in the degenerate ellipsoid E(0, g g'); their Minkowski sum lies in
    E(0, sum_j g_j g_j' / w_j) for weights w_j > 0 summing to 1 (MATH.md 2), and
    w_j = ||g_j|| / sum ||g|| minimises the trace: P = (sum ||g||) sum g_j g_j' / ||g_j||.
    """
    G = compact(G)
    n = G.shape[0]
    if G.shape[1] == 0:
        return np.zeros((n, n))
    norms = np.sqrt((G * G).sum(axis=0))
    return float(norms.sum()) * (G / norms) @ G.T


def area_2d(G: np.ndarray) -> float:
    """Area of a 2-D zonotope Z(c, G), G (2, m): 4 sum_{i<j} |det[g_i g_j]| (exact)."""
    if G.shape[1] < 2:
        return 0.0
    cross = np.abs(np.outer(G[0], G[1]) - np.outer(G[1], G[0]))
    return float(2.0 * cross.sum())  # the full matrix counts each pair twice


def vertices_2d(c: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Vertices (2m, 2) of a 2-D zonotope in counter-clockwise order (exact)."""
    G = compact(G)
    if G.shape[1] == 0:
        return np.asarray(c, float)[None, :].copy()
    # orient every generator into the upper half-plane, sort by angle
    flip = (G[1] < 0) | ((G[1] == 0) & (G[0] < 0))
    H = np.where(flip, -G, G)
    ang = np.arctan2(H[1], H[0])
    H = H[:, np.argsort(ang, kind="stable")]
    start = np.asarray(c, float) - H.sum(axis=1)  # the lowest (then leftmost) vertex
    steps = np.hstack([2.0 * H, -2.0 * H]).T  # (2m, 2)
    return start + np.vstack([np.zeros(2), np.cumsum(steps, axis=0)[:-1]])


def point_distance_2d(vertices: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance (M,) from points (M, 2) to the convex polygon (V, 2, counter-clockwise), and the
    nearest point (M, 2) on it; points inside get distance 0 and themselves (exact)."""
    V = len(vertices)
    points = np.asarray(points, float)
    if V == 1:
        near = np.broadcast_to(vertices[0], points.shape).copy()
        return np.linalg.norm(points - near, axis=1), near
    a = vertices
    b = np.roll(vertices, -1, axis=0)
    ab = b - a  # (V, 2)
    ap = points[:, None, :] - a[None, :, :]  # (M, V, 2)
    L2 = np.maximum((ab * ab).sum(axis=1), 1e-300)
    t = np.clip((ap * ab[None]).sum(axis=2) / L2[None], 0.0, 1.0)
    proj = a[None] + t[:, :, None] * ab[None]  # (M, V, 2)
    d2 = ((points[:, None, :] - proj) ** 2).sum(axis=2)
    k = np.argmin(d2, axis=1)
    rows = np.arange(len(points))
    dist = np.sqrt(d2[rows, k])
    near = proj[rows, k]
    cross = ab[None, :, 0] * ap[:, :, 1] - ab[None, :, 1] * ap[:, :, 0]  # >= 0 left of each edge
    inside = np.all(cross >= -1e-12, axis=1)
    dist = np.where(inside, 0.0, dist)
    near = np.where(inside[:, None], points, near)
    return dist, near


@dataclass(frozen=True, eq=False)
class Zonotope:
    """Z(center, generators); guaranteed when its estimator proves it holds the truth."""

    center: np.ndarray  # (n,)
    generators: np.ndarray  # (n, m)
    guaranteed: bool = True
    kind: ClassVar[str] = "zonotope"

    def support(self, n: np.ndarray) -> np.ndarray:
        return np.abs(np.asarray(n, float) @ self.generators).sum(axis=-1)

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        return interval_hull(self.center, self.generators)

    def outer_zonotopes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        c = np.ascontiguousarray(self.center, float).copy()
        return [(c, np.ascontiguousarray(self.generators, float))]

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool:
        return contains(np.zeros(len(self.center)), self.generators, offset(self.center, x), tol)
