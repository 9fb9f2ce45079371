"""Zonotope algebra against brute force: every operation an outer bound, exact ones exact."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

from smfbench.sets import zonotope as zono
from smfbench.sim.model import jacobian_x, remainder_bound_box, step

RNG_SEEDS = range(12)


def random_zonotope(rng, n=4, m=None):
    m = m if m is not None else int(rng.integers(n, 3 * n + 1))
    return rng.normal(size=n), rng.normal(size=(n, m)) * rng.uniform(0.1, 2.0, size=(1, m))


def sample_points(rng, c, G, k=400):
    """Points of Z: uniform xi, and corners xi in {-1, 1}^m (the extreme ones)."""
    m = G.shape[1]
    xi = np.vstack([rng.uniform(-1, 1, size=(k, m)), rng.choice([-1.0, 1.0], size=(k, m))])
    return c + xi @ G.T


def extreme_points(rng, c, G, k=60, strip=None):
    """Maximisers of random directions over Z (or Z ∩ strip) by LP: vertices of the exact set."""
    n, m = G.shape
    pts = []
    A_ub, b_ub = None, None
    if strip is not None:
        h, y, sigma = strip
        hG = h @ G
        A_ub = np.vstack([hG, -hG])
        b_ub = np.array([y + sigma - h @ c, -(y - sigma - h @ c)])
    for _ in range(k):
        ell = rng.normal(size=n)
        res = linprog(-(G.T @ ell), A_ub=A_ub, b_ub=b_ub, bounds=[(-1, 1)] * m, method="highs")
        if res.status == 0:
            pts.append(c + G @ res.x)
    return np.array(pts)


def all_in(c, G, pts, tol=1e-7):
    return all(zono.contains(c, G, p, tol) for p in pts)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_minkowski_sum_contains_every_sum_of_samples(seed):
    rng = np.random.default_rng(seed)
    c1, G1 = random_zonotope(rng)
    c2, G2 = random_zonotope(rng)
    c, G = zono.minkowski_sum(c1, G1, c2, G2)
    pts = sample_points(rng, c1, G1, 100) + sample_points(rng, c2, G2, 100)
    assert all_in(c, G, pts)
    # exact: the support functions add
    for ell in rng.normal(size=(20, 4)):
        assert zono.support(c, G, ell) == pytest.approx(
            zono.support(c1, G1, ell) + zono.support(c2, G2, ell), abs=1e-12
        )


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_linear_map_contains_every_mapped_sample(seed):
    rng = np.random.default_rng(seed)
    c, G = random_zonotope(rng)
    A = rng.normal(size=(4, 4))
    cA, GA = zono.linear_map(A, c, G)
    assert all_in(cA, GA, sample_points(rng, c, G, 200) @ A.T)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_interval_hull_contains_samples_and_touches_every_face(seed):
    rng = np.random.default_rng(seed)
    c, G = random_zonotope(rng)
    lo, hi = zono.interval_hull(c, G)
    pts = sample_points(rng, c, G)
    assert np.all(pts >= lo - 1e-12) and np.all(pts <= hi + 1e-12)
    for i in range(4):  # the corner xi = sign(G_i) reaches the upper face exactly
        assert (c + G @ np.sign(G[i]))[i] == pytest.approx(hi[i], abs=1e-12)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_support_function_equals_the_best_corner(seed):
    rng = np.random.default_rng(seed)
    c, G = random_zonotope(rng, n=4, m=8)
    corners = c + np.array(list(itertools.product([-1.0, 1.0], repeat=8))) @ G.T
    for ell in rng.normal(size=(20, 4)):
        assert zono.support(c, G, ell) == pytest.approx(np.max(corners @ ell), abs=1e-10)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_support_area_and_contains_match_the_2d_vertex_enumeration(seed):
    rng = np.random.default_rng(seed)
    c, G = random_zonotope(rng, n=2, m=int(rng.integers(1, 7)))
    V = zono.vertices_2d(c, G)
    corners = c + np.array(list(itertools.product([-1.0, 1.0], repeat=G.shape[1]))) @ G.T
    for ell in rng.normal(size=(30, 2)):
        assert zono.support(c, G, ell) == pytest.approx(np.max(V @ ell), abs=1e-10)
        assert np.max(V @ ell) == pytest.approx(np.max(corners @ ell), abs=1e-10)
    # shoelace area of the enumerated polygon (counter-clockwise: positive)
    x, y = V[:, 0], V[:, 1]
    shoelace = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert zono.area_2d(G) == pytest.approx(shoelace, rel=1e-10, abs=1e-12)
    # containment: the LP test agrees with the polygon test on points near the boundary
    pts = c + rng.normal(size=(200, 2)) * zono.radius(G)
    dist, _ = zono.point_distance_2d(V, pts)
    for p, d in zip(pts, dist, strict=True):
        if d > 1e-6:
            assert not zono.contains(c, G, p)
        elif d == 0.0:
            assert zono.contains(c, G, p, 1e-7)


def test_box_area_and_vertices_analytic():
    c, G = zono.from_box(np.array([1.0, 2.0]), np.array([0.5, 0.25]))
    assert zono.area_2d(G) == pytest.approx(0.5)  # 1.0 x 0.5
    V = zono.vertices_2d(c, G)
    corners = {(0.5, 1.75), (1.5, 1.75), (1.5, 2.25), (0.5, 2.25)}
    assert {tuple(np.round(v, 12)) for v in V} == corners


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_point_distance_2d_matches_a_dense_boundary(seed):
    rng = np.random.default_rng(seed)
    c, G = random_zonotope(rng, n=2, m=5)
    V = zono.vertices_2d(c, G)
    t = np.linspace(0.0, 1.0, 400, endpoint=False)
    ends = zip(V, np.roll(V, -1, axis=0), strict=True)
    boundary = np.vstack([a + t[:, None] * (b - a) for a, b in ends])
    pts = c + 3.0 * rng.normal(size=(50, 2)) * zono.radius(G)
    dist, near = zono.point_distance_2d(V, pts)
    for p, d, q in zip(pts, dist, near, strict=True):
        if d > 0.0:
            brute = np.min(np.linalg.norm(boundary - p, axis=1))
            assert d <= brute + 1e-12 and d >= brute - 0.01 * zono.radius(G).max()
            assert np.linalg.norm(q - p) == pytest.approx(d, abs=1e-12)
            assert zono.contains(c, G, q, 1e-7)  # the nearest point lies on Z


@pytest.mark.parametrize("seed", RNG_SEEDS)
@pytest.mark.parametrize("tighten", [True, False])
def test_strip_intersection_contains_the_exact_intersection(seed, tighten):
    rng = np.random.default_rng(seed)
    c, G = random_zonotope(rng)
    h = rng.normal(size=4) if seed % 2 else np.eye(4)[seed % 4]
    r = np.abs(G.T @ h).sum()
    sigma = rng.uniform(0.05, 0.8) * r
    y = h @ c + rng.uniform(-1.0, 1.0) * (r + sigma)
    res = zono.strip_intersection(c, G, h, y, sigma, tighten)
    exact = extreme_points(rng, c, G, 60, (h, y, sigma))
    if res is None:
        assert len(exact) == 0  # declared empty only when it is
        return
    pts = sample_points(rng, c, G, 2000)
    pts = pts[np.abs(y - pts @ h) <= sigma]
    assert all_in(*res, np.vstack([exact, pts]) if len(pts) else exact)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_every_member_of_the_strip_family_is_an_outer_bound(seed):
    rng = np.random.default_rng(seed)
    c, G = random_zonotope(rng)
    h = rng.normal(size=4)
    sigma = 0.3 * np.abs(G.T @ h).sum()
    y = h @ c + 0.5 * sigma
    exact = extreme_points(rng, c, G, 40, (h, y, sigma))
    for _ in range(3):
        res = zono.strip_intersection(c, G, h, y, sigma, False, lam=rng.normal(size=4))
        assert all_in(*res, exact)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_strip_gain_minimises_the_frobenius_radius(seed):
    rng = np.random.default_rng(seed)
    _, G = random_zonotope(rng)
    h, sigma = rng.normal(size=4), rng.uniform(0.1, 1.0)

    def frad(lam):
        M = np.hstack([G - np.outer(lam, h @ G), (sigma * lam)[:, None]])
        return np.sum(M * M)

    best = zono.strip_gain(G, h, sigma)
    for _ in range(50):
        assert frad(best) <= frad(best + 0.1 * rng.normal(size=4)) + 1e-12


def test_strip_that_misses_or_contains_the_set():
    c, G = zono.from_box(np.zeros(2), np.array([1.0, 1.0]))
    h = np.array([1.0, 0.0])
    assert zono.strip_intersection(c, G, h, 1.6, 0.5) is None  # [1.1, 2.1] misses [-1, 1]
    assert zono.strip_intersection(c, G, h, 1.4, 0.5) is not None  # [0.9, 1.9] cuts it
    same = zono.strip_intersection(c, G, h, 0.0, 2.0)  # contains Z: unchanged
    assert np.array_equal(same[0], c) and np.array_equal(same[1], G)


@pytest.mark.parametrize("seed", RNG_SEEDS)
@pytest.mark.parametrize("method", ["girard", "combastel"])
@pytest.mark.parametrize("order", [1, 2, 3.5])
def test_order_reduction_is_an_outer_bound(seed, method, order):
    rng = np.random.default_rng(seed)
    c, G = random_zonotope(rng, n=4, m=20)
    R = zono.reduce_order(c, G, order, method)
    assert R.shape[1] <= int(order * 4)
    for ell in rng.normal(size=(200, 4)):  # support-function dominance in every sampled direction
        assert zono.support(c, R, ell) >= zono.support(c, G, ell) - 1e-12
    assert all_in(c, R, extreme_points(rng, c, G, 30))


def test_reduction_keeps_a_small_zonotope_and_drops_zero_generators():
    G = np.array([[1.0, 0.0, 0.5], [0.0, 0.0, 0.5]])
    R = zono.reduce_order(np.zeros(2), G, 2)
    assert R.shape == (2, 2) and np.array_equal(R, G[:, [0, 2]])


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_contains_rejects_points_just_outside(seed):
    rng = np.random.default_rng(seed)
    c, G = random_zonotope(rng, n=4, m=7)
    for _ in range(20):
        ell = rng.normal(size=4)
        xi = np.sign(G.T @ ell)  # the support point in direction ell
        p = c + G @ xi
        assert zono.contains(c, G, p, 1e-7)
        assert not zono.contains(c, G, p + 1e-3 * ell / np.linalg.norm(ell))
        assert zono.generator_norm(G, p - c) == pytest.approx(1.0, abs=1e-7)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_outer_ellipsoid_contains_every_corner(seed):
    rng = np.random.default_rng(seed)
    c, G = random_zonotope(rng, n=4, m=9)
    P = zono.outer_ellipsoid(G)
    corners = np.array(list(itertools.product([-1.0, 1.0], repeat=9))) @ G.T
    q = np.einsum("ki,ij,kj->k", corners, np.linalg.inv(P), corners)
    assert q.max() <= 1.0 + 1e-9


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_box_remainder_bound_holds_on_samples(seed):
    rng = np.random.default_rng(seed)
    dt, L = 0.1, 0.5
    c = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi), rng.uniform(0.0, 2.0)])
    half = np.array([0.1, 0.1, rng.uniform(0.01, 0.8), rng.uniform(0.01, 0.6)])
    u = np.array([rng.uniform(-0.5, 0.5), 0.3])
    rho = remainder_bound_box(c, half, dt)
    F = jacobian_x(c, u, dt, L)
    x = c + rng.uniform(-1, 1, size=(3000, 4)) * half
    x[:500, 2:] = c[2:] + rng.choice([-1.0, 1.0], size=(500, 2)) * half[2:]  # box corners
    r = np.abs(step(x, np.broadcast_to(u, (len(x), 2)), dt, L) - step(c, u, dt, L) - (x - c) @ F.T)
    assert np.all(r <= rho + 1e-12)
    assert rho[2] == rho[3] == 0.0


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_facet_containment_agrees_with_the_lp_gauge(seed):
    rng = np.random.default_rng(seed)
    c, G = random_zonotope(rng, n=4, m=int(rng.integers(4, 17)))
    for _ in range(40):
        d = rng.normal(size=4) * zono.radius(G) * 0.7
        gauge = zono.generator_norm(G, d)
        verdict = zono._facet_test_4d(G, d, 1e-9)
        if abs(gauge - 1.0) > 1e-6:
            assert verdict == (gauge <= 1.0)
