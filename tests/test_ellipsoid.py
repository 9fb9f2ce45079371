"""Tests of smfbench.sets.ellipsoid against an independent truth: brute force, sampling."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from smfbench.sets import ellipsoid as ell

TOL = 1e-9  # containment slack on the quadratic form


# ---------------------------------------------------------------- helpers


def rand_pd(rng: np.random.Generator, n: int, log_spread: float = 2.0) -> np.ndarray:
    """Random PD (n, n) with eigenvalues 10^U(-log_spread/2, log_spread/2) in a random basis."""
    U, _ = np.linalg.qr(rng.normal(size=(n, n)))
    w = 10.0 ** rng.uniform(-log_spread / 2, log_spread / 2, n)
    P = (U * w) @ U.T
    return 0.5 * (P + P.T)


def sqrt_psd(P: np.ndarray) -> np.ndarray:
    """Symmetric square root (n, n) of a PSD P."""
    w, U = np.linalg.eigh(P)
    return (U * np.sqrt(np.maximum(w, 0.0))) @ U.T


def unit_sphere(rng: np.random.Generator, k: int, n: int) -> np.ndarray:
    """k uniform points (k, n) on the unit sphere."""
    u = rng.normal(size=(k, n))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def unit_ball(rng: np.random.Generator, k: int, n: int) -> np.ndarray:
    """k uniform points (k, n) in the unit ball."""
    return unit_sphere(rng, k, n) * rng.uniform(size=(k, 1)) ** (1.0 / n)


def rot2(angle: float) -> np.ndarray:
    """2-D rotation matrix (2, 2)."""
    return np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])


def ellipse2(angle: float, a_major: float, a_minor: float) -> np.ndarray:
    """(2, 2) shape with eigenvalues a_major, a_minor, major axis at `angle`."""
    U = rot2(angle)
    P = (U * np.array([a_major, a_minor])) @ U.T
    return 0.5 * (P + P.T)


def brute_curve_distance(o: np.ndarray, curve, k: int = 10_000):
    """(raw, refined) min distance from o (2,) to a closed curve t -> (2, m) over k samples."""

    def dist(t):
        return np.linalg.norm(curve(np.atleast_1d(t)) - o[:, None], axis=0)

    t = np.linspace(0.0, 2 * math.pi, k, endpoint=False)
    dd = dist(t)
    i = int(np.argmin(dd))
    step = t[1] - t[0]
    res = minimize_scalar(  # in the offset s from t_i: bounded Brent's tolerance is relative in x
        lambda s: float(dist(t[i] + s)[0]),
        bounds=(-2 * step, 2 * step),
        method="bounded",
        options={"xatol": 1e-16},
    )
    return float(dd[i]), min(float(res.fun), float(dd[i]))


def brute_boundary_distance(o: np.ndarray, c: np.ndarray, P: np.ndarray, k: int = 10_000):
    """(raw, refined) min distance from o (2,) to the boundary of E(c, P) over k points."""
    L = np.linalg.cholesky(P)
    return brute_curve_distance(o, lambda t: c[:, None] + L @ np.vstack([np.cos(t), np.sin(t)]), k)


def strip_face_points(rng, c, P, h, y, sigma, k):
    """Points (m, n) of the faces h'x = y +- sigma inside E(c, P), on and within the rim."""
    g = float(h @ P @ h)
    Ph = P @ h
    out = []
    for t in (y - sigma, y + sigma):
        off = t - h @ c
        if off * off >= g:
            continue
        cf = c + off / g * Ph
        Pf = (1.0 - off * off / g) * (P - np.outer(Ph, Ph) / g)
        S = sqrt_psd(Pf)
        out.append(cf + unit_sphere(rng, k, c.size) @ S)
        out.append(cf + unit_ball(rng, k, c.size) @ S)
    return np.vstack(out) if out else np.empty((0, c.size))


def strip_samples(rng, c, P, h, y, sigma, k=3000):
    """Points of E(c, P) within |y - h'x| <= sigma: rejection samples, rim and face points."""
    L = np.linalg.cholesky(P)
    inner = c + unit_ball(rng, k, c.size) @ L.T
    rim = c + unit_sphere(rng, k, c.size) @ L.T
    pts = np.vstack([inner, rim])
    pts = pts[np.abs(y - pts @ h) <= sigma]
    return np.vstack([pts, strip_face_points(rng, c, P, h, y, sigma, k // 3)])


def strip_case(rng, n=4):
    """A random E(c, P) and a strip (h, y, sigma) that cuts it."""
    P = rand_pd(rng, n, log_spread=3.0)
    c = rng.normal(size=n)
    h = np.eye(n)[rng.integers(n)] if rng.uniform() < 0.5 else rng.normal(size=n)
    rg = math.sqrt(h @ P @ h)
    sigma = rg * 10.0 ** rng.uniform(-2.0, 0.3)
    y = h @ c + rng.uniform(-1.0, 1.0) * (sigma + rg)
    return c, P, h, y, sigma


def tightened(c, P, h, y, sigma):
    """The strip (y, sigma) intersected with h'E(c, P)."""
    rg = math.sqrt(h @ P @ h)
    lo, hi = max(y - sigma, h @ c - rg), min(y + sigma, h @ c + rg)
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


def assert_pd(P: np.ndarray) -> None:
    assert np.all(np.isfinite(P))
    assert np.array_equal(P, P.T)
    assert np.linalg.eigvalsh(P)[0] > 0.0


# ---------------------------------------------------------------- box


def test_box_outer_shape_has_every_corner_on_its_boundary():
    b = np.array([0.1, 0.2, 0.05, 0.3])
    D = ell.box_outer_shape(b)
    corners = np.array(list(itertools.product([-1, 1], repeat=4))) * b
    q = ell.quad_form(np.zeros(4), D, corners)
    np.testing.assert_allclose(q, 1.0, rtol=0, atol=1e-12)
    inside = (np.random.default_rng(1).uniform(-1, 1, (2000, 4))) * b
    assert ell.quad_form(np.zeros(4), D, inside).max() <= 1.0


def test_box_outer_shape_counts_only_nonzero_half_widths():
    D = ell.box_outer_shape(np.array([0.1, 0.2, 0.0, 0.0]))
    np.testing.assert_allclose(D, np.diag([2 * 0.01, 2 * 0.04, 0.0, 0.0]))
    corners = np.array(list(itertools.product([-1, 1], repeat=2))) * np.array([0.1, 0.2])
    np.testing.assert_allclose(ell.quad_form(np.zeros(2), D[:2, :2], corners), 1.0, atol=1e-12)
    assert not np.any(ell.box_outer_shape(np.zeros(3)))


def test_diag_b_squared_misses_the_box_corners():
    b = np.array([0.1, 0.2, 0.05, 0.3])
    corners = np.array(list(itertools.product([-1, 1], repeat=4))) * b
    q = ell.quad_form(np.zeros(4), np.diag(b**2), corners)
    np.testing.assert_allclose(q, 4.0)  # the inscribed ellipsoid: corners at m = 4, not 1


# ---------------------------------------------------------------- Minkowski sum


def minkowski_pairs(rng, P1, P2, k=2000):
    """Points x1 + x2 of E(0, P1) + E(0, P2): support-point pairs and random interior pairs."""
    ls = unit_sphere(rng, k, P1.shape[0])
    s1 = np.sqrt(np.einsum("ij,jk,ik->i", ls, P1, ls))
    s2 = np.sqrt(np.einsum("ij,jk,ik->i", ls, P2, ls))
    keep = s2 > 1e-12
    x1 = (ls @ P1) / s1[:, None]
    x2 = np.zeros_like(x1)
    x2[keep] = (ls[keep] @ P2) / s2[keep, None]
    support_pairs = x1 + x2  # on the boundary of the exact sum
    n = P1.shape[0]
    inner = unit_ball(rng, k, n) @ sqrt_psd(P1) + unit_ball(rng, k, n) @ sqrt_psd(P2)
    return np.vstack([support_pairs, inner])


@pytest.mark.parametrize("method", ["volume", "trace"])
@pytest.mark.parametrize("rank2", [False, True])
def test_minkowski_sum_contains_boundary_and_interior_pairs(method, rank2):
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(40):
        P1 = rand_pd(rng, 4, log_spread=3.0)
        if rank2:
            P2 = ell.box_outer_shape(np.r_[10.0 ** rng.uniform(-2, 0, 2), 0.0, 0.0])
        else:
            P2 = rand_pd(rng, 4, log_spread=3.0)
        S = ell.minkowski_sum(P1, P2, method)
        assert_pd(S)
        q = ell.quad_form(np.zeros(4), S, minkowski_pairs(rng, P1, P2))
        worst = max(worst, q.max())
    assert worst <= 1.0 + TOL
    assert worst > 0.9  # the support pairs really probe the boundary


def test_minkowski_sum_contains_box_corners_plus_ellipsoid_boundary():
    rng = np.random.default_rng(3)
    rho = np.array([0.3, 0.1, 0.0, 0.0])
    corners = np.array([[sx, sy, 0, 0] for sx in (-1, 1) for sy in (-1, 1)]) * rho
    for method in ("volume", "trace"):
        P1 = rand_pd(rng, 4)
        S = ell.minkowski_sum(P1, ell.box_outer_shape(rho), method)
        rim = unit_sphere(rng, 3000, 4) @ np.linalg.cholesky(P1).T
        pts = (rim[:, None, :] + corners[None, :, :]).reshape(-1, 4)
        assert ell.quad_form(np.zeros(4), S, pts).max() <= 1.0 + TOL


def test_minkowski_trace_weight_minimises_trace_on_a_grid():
    rng = np.random.default_rng(4)
    for _ in range(10):
        P1, P2 = rand_pd(rng, 4, 3.0), rand_pd(rng, 4, 3.0)
        p = ell.minkowski_weight(P1, P2, "trace")
        grid = p * np.logspace(-3, 3, 40_001)
        tr = (1 + 1 / grid) * np.trace(P1) + (1 + grid) * np.trace(P2)
        assert np.trace(ell.minkowski_sum(P1, P2, "trace")) <= tr.min() * (1 + 1e-12)


@pytest.mark.parametrize("rank2", [False, True])
def test_minkowski_volume_weight_minimises_log_det_on_a_grid(rank2):
    rng = np.random.default_rng(5)
    for _ in range(10):
        P1 = rand_pd(rng, 4, 3.0)
        P2 = ell.box_outer_shape(np.r_[rng.uniform(0.1, 1, 2), 0, 0]) if rank2 else rand_pd(rng, 4)
        p = ell.minkowski_weight(P1, P2, "volume")
        grid = p * np.logspace(-2, 2, 40_001)
        stack = (1 + 1 / grid)[:, None, None] * P1 + (1 + grid)[:, None, None] * P2
        best = np.linalg.slogdet(stack)[1].min()
        assert np.linalg.slogdet(ell.minkowski_sum(P1, P2))[1] <= best + 1e-12


def test_minkowski_volume_weight_agrees_with_halder_fixed_point():
    rng = np.random.default_rng(6)
    for _ in range(20):
        P1, P2 = rand_pd(rng, 4, 2.0), rand_pd(rng, 4, 2.0)
        lam = sla.eigh(P2, P1, eigvals_only=True)
        p = math.sqrt(np.trace(P1) / np.trace(P2))
        for _ in range(10_000):
            p_new = math.sqrt(np.sum(1 / (1 + p * lam)) / np.sum(lam / (1 + p * lam)))
            if abs(p_new - p) <= 1e-15 * p:
                break
            p = p_new
        assert ell.minkowski_weight(P1, P2) == pytest.approx(p, rel=1e-8)


def test_minkowski_sum_returns_a_copy_of_the_other_operand_when_one_is_zero():
    P = rand_pd(np.random.default_rng(7), 4)
    Z = np.zeros((4, 4))
    for method in ("volume", "trace"):
        for S in (ell.minkowski_sum(P, Z, method), ell.minkowski_sum(Z, P, method)):
            np.testing.assert_array_equal(S, P)
            assert S is not P
    np.testing.assert_array_equal(ell.minkowski_sum(Z, Z), Z)


def test_minkowski_sum_handles_a_singular_first_operand():
    rng = np.random.default_rng(8)
    P1 = ell.box_outer_shape(np.array([0.2, 0.1, 0.0, 0.0]))
    P2 = rand_pd(rng, 4)
    for method in ("volume", "trace"):
        S = ell.minkowski_sum(P1, P2, method)
        assert_pd(S)
        assert ell.quad_form(np.zeros(4), S, minkowski_pairs(rng, P2, P1)).max() <= 1.0 + TOL
    both_singular = ell.minkowski_sum(P1, np.diag([0.0, 0.0, 1.0, 2.0]))  # trace fallback
    assert np.all(np.isfinite(both_singular))
    assert np.linalg.eigvalsh(both_singular)[0] > 0.0


def test_minkowski_weight_rejects_unknown_method_and_singular_first_operand():
    P = np.eye(3)
    with pytest.raises(ValueError, match="unknown"):
        ell.minkowski_weight(P, P, "median")
    with pytest.raises(ValueError, match="unknown"):
        ell.minkowski_sum(P, P, "median")
    with pytest.raises(ValueError, match="positive definite"):
        ell.minkowski_weight(np.diag([1.0, 0.0, 1.0]), P)


@settings(max_examples=60, deadline=None)
@given(
    a=st.lists(st.floats(-3, 3), min_size=9, max_size=9),
    b=st.lists(st.floats(-3, 3), min_size=9, max_size=9),
    eps=st.floats(1e-4, 1.0),
    method=st.sampled_from(["volume", "trace"]),
)
def test_minkowski_sum_support_dominates_for_random_pd_pairs(a, b, eps, method):
    A, B = np.reshape(a, (3, 3)), np.reshape(b, (3, 3))
    P1, P2 = A @ A.T + eps * np.eye(3), B @ B.T + eps * np.eye(3)
    S = ell.minkowski_sum(P1, P2, method)
    for v in unit_sphere(np.random.default_rng(9), 200, 3):
        assert ell.support(S, v) >= (ell.support(P1, v) + ell.support(P2, v)) * (1 - 1e-12)


# ---------------------------------------------------------------- strip update


@pytest.mark.parametrize("tighten", [False, True])
def test_strip_update_contains_every_sample_of_the_intersection(tighten):
    rng = np.random.default_rng(10)
    worst, updated = 0.0, 0
    for _ in range(150):
        c, P, h, y, sigma = strip_case(rng)
        res = ell.strip_update(c, P, h, y, sigma, tighten=tighten)
        pts = strip_samples(rng, c, P, h, y, sigma)
        assert ell.quad_form(c, P, pts).max() <= 1.0 + 1e-12  # the samples lie in E
        if res.status == ell.UPDATED:
            updated += 1
            assert_pd(res.P)
            assert ell.volume(res.P) < ell.volume(P)
        else:
            assert res.status == ell.UNCHANGED
        if len(pts):
            worst = max(worst, ell.quad_form(res.c, res.P, pts).max())
    assert worst <= 1.0 + TOL
    assert updated > 100


@pytest.mark.parametrize("tighten", [False, True])
def test_strip_update_volume_optimal_against_a_q_grid(tighten):
    rng = np.random.default_rng(11)
    n = 4
    for _ in range(25):
        c, P, h, y, sigma = strip_case(rng)
        res = ell.strip_update(c, P, h, y, sigma, tighten=tighten)
        if tighten:
            y, sigma = tightened(c, P, h, y, sigma)
        g, delta, Ph = h @ P @ h, y - h @ c, P @ h
        q = np.r_[0.0, np.logspace(-7, 9, 20_000)] / g
        k = q / (1 + q * g)
        beta = 1 + q * sigma**2 - q * delta**2 / (1 + q * g)
        ok = beta > 0
        stack = beta[ok, None, None] * (P - k[ok, None, None] * np.outer(Ph, Ph))
        best = np.linalg.slogdet(stack)[1].min()
        assert np.linalg.slogdet(res.P)[1] <= best + 1e-9 * n


def test_strip_update_reports_empty_when_the_strip_misses():
    rng = np.random.default_rng(12)
    c, P = rng.normal(size=4), rand_pd(rng, 4)
    h = rng.normal(size=4)
    rg = math.sqrt(h @ P @ h)
    for sign in (-1.0, 1.0):
        for tighten in (False, True):
            res = ell.strip_update(c, P, h, h @ c + sign * (0.3 + rg) * (1 + 1e-9), 0.3, tighten)
            assert res.status == ell.EMPTY
            np.testing.assert_array_equal(res.c, c)
            np.testing.assert_array_equal(res.P, P)


def test_strip_update_leaves_e_unchanged_when_the_strip_contains_it():
    rng = np.random.default_rng(13)
    c, P = rng.normal(size=4), rand_pd(rng, 4)
    h = np.eye(4)[1]
    rg = math.sqrt(P[1, 1])
    res = ell.strip_update(c, P, h, c[1] + 0.2, rg + 0.2)
    assert res.status == ell.UNCHANGED
    np.testing.assert_array_equal(res.P, P)
    np.testing.assert_array_equal(res.c, c)
    # a shallow cut: no member of the family is smaller (a0 >= 0)
    shallow = ell.strip_update(c, P, h, c[1] + 0.02 * rg, rg, tighten=False)
    assert shallow.status == ell.UNCHANGED


@pytest.mark.parametrize("tighten", [False, True])
def test_strip_update_stays_positive_definite_in_degenerate_cases(tighten):
    rng = np.random.default_rng(14)
    for _ in range(30):
        c, P = rng.normal(size=4), rand_pd(rng, 4, 4.0)
        h = rng.normal(size=4)
        rg = math.sqrt(h @ P @ h)
        cases = [
            (h @ c + 0.1 * rg + rg, 0.1 * rg),  # touching at a single point
            (h @ c + (0.1 * rg + rg) * (1 - 1e-12), 0.1 * rg),  # nearly touching
            (h @ c + 0.3 * rg, 1e-9 * rg),  # a very thin strip
            (h @ c + 0.3 * rg, 0.0),  # a hyperplane
            (h @ c, 1e-300),
        ]
        for i, (y, sigma) in enumerate(cases):
            res = ell.strip_update(c, P, h, y, sigma, tighten)
            if res.status == ell.EMPTY:  # rounding may put the touching strip just outside
                assert i == 0
                continue
            assert_pd(res.P)
            assert np.all(np.isfinite(res.c))
            # a tangent cap's width sqrt(thickness * radius) is fixed only to sqrt(eps) * scale
            # when its thickness is fixed to eps * scale: allow that much absolute slack
            pts = strip_face_points(rng, c, P, h, y, sigma, 50)
            slack = (3e-8 * math.sqrt(np.linalg.eigvalsh(P)[-1])) ** 2 * np.eye(4)
            if len(pts):
                assert ell.quad_form(res.c, res.P + slack, pts).max() <= 1.0 + TOL


def test_strip_update_of_a_flat_ellipsoid_returns_a_pd_outer_bound():
    rng = np.random.default_rng(26)
    c, P = np.zeros(4), np.diag([1.0, 2.0, 0.5, 0.0])  # flat in x4
    h = np.array([1.0, 0.5, 0.0, 0.0])
    res = ell.strip_update(c, P, h, 0.8, 0.3)
    assert res.status == ell.UPDATED
    assert_pd(res.P)
    flat = unit_ball(rng, 20_000, 3) * np.sqrt([1.0, 2.0, 0.5])
    pts = np.c_[flat, np.zeros(len(flat))]
    pts = pts[np.abs(0.8 - pts @ h) <= 0.3]
    assert ell.quad_form(res.c, res.P, pts).max() <= 1.0 + TOL


def test_strip_update_handles_a_direction_without_extent():
    c, P = np.zeros(3), np.diag([1.0, 1.0, 0.0])
    h = np.array([0.0, 0.0, 1.0])  # h'Ph = 0: h'x = h'c on all of E
    assert ell.strip_update(c, P, h, 0.5, 0.4).status == ell.EMPTY
    assert ell.strip_update(c, P, h, 0.3, 0.4).status == ell.UNCHANGED
    with pytest.raises(ValueError):
        ell.strip_update(c, P, h, 0.3, -0.1)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), tighten=st.booleans())
def test_strip_update_contains_face_points_for_random_cases(seed, tighten):
    rng = np.random.default_rng(seed)
    c, P, h, y, sigma = strip_case(rng)
    res = ell.strip_update(c, P, h, y, sigma, tighten)
    pts = strip_face_points(rng, c, P, h, y, sigma, 300)
    if len(pts):
        assert ell.quad_form(res.c, res.P, pts).max() <= 1.0 + TOL


# ---------------------------------------------------------------- fusion with the box


def box_samples(rng, c, P, y, b, k=20_000):
    """Points of E(c, P) within the box |x - y| <= b: rejection, faces, corners, rim."""
    n = c.size
    box = y + rng.uniform(-1, 1, (k, n)) * b
    faces = y + rng.uniform(-1, 1, (k, n)) * b
    idx = rng.integers(n, size=k)
    faces[np.arange(k), idx] = y[idx] + np.sign(rng.uniform(-1, 1, k)) * b[idx]
    corners = y + np.array(list(itertools.product([-1, 1], repeat=n))) * b
    rim = c + unit_sphere(rng, k, n) @ np.linalg.cholesky(P).T
    rim = rim[np.all(np.abs(rim - y) <= b, axis=1)]
    pts = np.vstack([box, faces, corners])
    return np.vstack([pts[ell.quad_form(c, P, pts) <= 1.0], rim])


def fuse_case(rng):
    n = 4
    P = rand_pd(rng, n, 2.0) * 0.05
    c = rng.normal(size=n) * 0.1
    b = 10.0 ** rng.uniform(-1.3, -0.5, n)
    y = c + rng.uniform(-1, 1, n) * 0.8 * (b + np.sqrt(np.diag(P)))
    return c, P, y, b


def test_fuse_box_contains_every_sample_of_the_intersection():
    rng = np.random.default_rng(15)
    worst, counts = 0.0, {}
    for _ in range(60):
        c, P, y, b = fuse_case(rng)
        res = ell.fuse_box(c, P, y, b)
        counts[res.status] = counts.get(res.status, 0) + 1
        pts = box_samples(rng, c, P, y, b)
        if res.status == ell.EMPTY:
            assert len(pts) == 0
            continue
        assert_pd(res.P)
        if len(pts):
            worst = max(worst, ell.quad_form(res.c, res.P, pts).max())
    assert worst <= 1.0 + TOL
    assert counts.get(ell.UPDATED, 0) > 30


def test_fuse_box_volume_optimal_against_a_q_grid():
    rng = np.random.default_rng(16)
    for _ in range(10):
        c, P, y, b = fuse_case(rng)
        res = ell.fuse_box(c, P, y, b)
        if res.status != ell.UPDATED:
            continue
        R = ell.box_outer_shape(b)
        delta = y - c
        best = np.inf
        for q in np.logspace(-8, 8, 4001):  # Schweppe form, straight from MATH.md 3
            M = P + R / q
            K = P @ np.linalg.inv(M)
            beta = 1 + q - q * delta @ np.linalg.solve(R + q * P, delta)
            if beta > 0:
                best = min(best, np.linalg.slogdet(beta * (P - K @ P))[1])
        assert np.linalg.slogdet(res.P)[1] <= best + 1e-6


def test_fuse_box_reports_empty_for_disjoint_sets_and_unchanged_for_a_huge_box():
    c, P = np.zeros(4), 0.01 * np.eye(4)  # ball of radius 0.1
    b = np.full(4, 0.05)  # E(y, R) is a ball of radius 0.1 around y
    far = ell.fuse_box(c, P, np.array([1.0, 0, 0, 0]), b)  # a coordinate range misses
    assert far.status == ell.EMPTY
    # every coordinate range overlaps, but the two balls are 0.205 > 0.2 apart
    diag = ell.fuse_box(c, P, np.array([0.145, 0.145, 0, 0]), b)
    assert diag.status == ell.EMPTY
    np.testing.assert_array_equal(diag.P, P)
    huge = ell.fuse_box(c, P, np.full(4, 0.01), np.full(4, 100.0))
    assert huge.status == ell.UNCHANGED
    np.testing.assert_array_equal(huge.P, P)
    with pytest.raises(ValueError):
        ell.fuse_box(c, P, np.zeros(4), np.array([0.1, 0.1, 0.0, 0.1]))


# ---------------------------------------------------------------- distance to an ellipse


def distance_cases(rng, k):
    """k ellipses (c, P, scale) with axis ratios up to 1e3 and a point o for each."""
    cases = []
    for i in range(k):
        a1 = 10.0 ** rng.uniform(-1, 1)
        ratio = 10.0 ** rng.uniform(0, 3) if i % 3 else 10.0**3
        angle = 0.0 if i % 5 == 0 else rng.uniform(0, math.pi)
        P = ellipse2(angle, a1, a1 / ratio**2)
        c = rng.normal(size=2)
        U = rot2(angle)
        kind = i % 6
        r = math.sqrt(a1)
        if kind == 0:  # anywhere, mostly outside
            o = c + rng.normal(size=2) * 2 * r
        elif kind == 1:  # on the major axis
            o = c + U[:, 0] * rng.uniform(-2, 2) * r
        elif kind == 2:  # on the minor axis
            o = c + U[:, 1] * rng.uniform(-2, 2) * r / ratio
        elif kind == 3:  # near the boundary
            t = rng.uniform(0, 2 * math.pi)
            rim = np.array([r * math.cos(t), r / ratio * math.sin(t)])
            o = c + U @ rim * (1 + rng.normal() * 1e-3)
        elif kind == 4:  # inside
            o = c + U @ (unit_ball(rng, 1, 2)[0] * np.array([r, r / ratio]))
        else:  # far away
            o = c + unit_sphere(rng, 1, 2)[0] * 50 * r
        cases.append((o, c, P, r))
    return cases


def test_point_ellipse_distance_matches_brute_force_over_boundary_points():
    rng = np.random.default_rng(17)
    worst = 0.0
    for o, c, P, r in distance_cases(rng, 600):
        dist, grad = ell.point_ellipse_distance(o, c, P)
        raw, refined = brute_boundary_distance(o, c, P)
        inside = ell.quad_form(c, P, o) <= 1.0
        assert math.isfinite(dist)
        assert np.linalg.norm(grad) == pytest.approx(1.0, abs=1e-12)
        if inside:
            assert dist <= 0.0
            assert -dist <= raw + 1e-12 * r
            worst = max(worst, abs(-dist - refined) / r)
        else:
            assert dist >= 0.0
            assert dist <= raw + 1e-12 * r
            worst = max(worst, abs(dist - refined) / r)
    assert worst <= 1e-9


def test_point_ellipse_distance_interior_hard_case_on_the_major_axis():
    rng = np.random.default_rng(18)
    for _ in range(50):
        a1, a2 = 4.0, 4.0 / 10.0 ** rng.uniform(0.1, 2)
        angle = rng.uniform(0, math.pi) if rng.uniform() < 0.7 else 0.0
        P, U, c = ellipse2(angle, a1, a2), rot2(angle), rng.normal(size=2)
        cusp = (a1 - a2) / math.sqrt(a1)
        for frac in (0.0, 0.3, 0.99, 1.01, 1.5):
            x1 = frac * cusp if frac * cusp < math.sqrt(a1) else 0.5 * math.sqrt(a1)
            o = c + U[:, 0] * x1
            dist, _ = ell.point_ellipse_distance(o, c, P)
            _, refined = brute_boundary_distance(o, c, P)
            assert dist == pytest.approx(-refined, abs=1e-9)
            if frac < 1.0:  # Eberly's closed form for the hard case
                z1 = a1 * x1 / (a1 - a2)
                z2 = math.sqrt(a2 * (1 - z1**2 / a1))
                assert dist == pytest.approx(-math.hypot(z1 - x1, z2), abs=1e-12)
    centre, _ = ell.point_ellipse_distance(np.zeros(2), np.zeros(2), np.diag([4.0, 1.0]))
    assert centre == pytest.approx(-1.0)
    circle, _ = ell.point_ellipse_distance(np.zeros(2), np.zeros(2), np.eye(2) * 4.0)
    assert circle == pytest.approx(-2.0)


def test_point_ellipse_distance_gradient_matches_finite_differences():
    rng = np.random.default_rng(19)
    checked = 0
    for o, c, P, r in distance_cases(rng, 300):
        base, grad = ell.point_ellipse_distance(o, c, P)
        if abs(base) < 1e-3 * r:
            continue  # the signed distance has a kink-free but steep neighbourhood here
        a_minor = np.linalg.eigvalsh(P)[0]
        h = 1e-6 * math.sqrt(a_minor)
        fd = np.zeros(2)
        for j in range(2):
            e = np.zeros(2)
            e[j] = h
            fd[j] = (
                ell.point_ellipse_distance(o, c + e, P)[0]
                - ell.point_ellipse_distance(o, c - e, P)[0]
            ) / (2 * h)
        if base < 0:  # inside: skip points near the (nondifferentiable) medial axis
            w, U = np.linalg.eigh(P)
            if abs((U.T @ (o - c))[0]) < 1e-2 * math.sqrt(w[0]):
                continue
        np.testing.assert_allclose(grad, fd, atol=1e-5)
        checked += 1
    assert checked > 200


def test_point_ellipse_distance_of_a_degenerate_ellipse_is_finite():
    d0, g0 = ell.point_ellipse_distance(np.array([3.0, 4.0]), np.zeros(2), np.zeros((2, 2)))
    assert d0 == pytest.approx(5.0)
    np.testing.assert_allclose(g0, [-0.6, -0.8])
    seg, _ = ell.point_ellipse_distance(np.array([0.0, 2.0]), np.zeros(2), np.diag([1.0, 0.0]))
    assert seg == pytest.approx(2.0)
    end, _ = ell.point_ellipse_distance(np.array([3.0, 0.0]), np.zeros(2), np.diag([1.0, 0.0]))
    assert end == pytest.approx(2.0)


def test_point_ellipse_distance_is_at_least_the_cheap_bound():
    rng = np.random.default_rng(20)
    for o, c, P, _ in distance_cases(rng, 300):
        dist, _ = ell.point_ellipse_distance(o, c, P)
        assert dist >= np.linalg.norm(o - c) - math.sqrt(np.linalg.eigvalsh(P)[-1]) - 1e-12


def test_ellipse_clearance_matches_the_offset_curve():
    rng = np.random.default_rng(21)
    for _ in range(100):
        a1 = 10.0 ** rng.uniform(-1, 0.5)
        P = ellipse2(rng.uniform(0, math.pi), a1, a1 / 10.0 ** rng.uniform(0, 4))
        c = rng.normal(size=2)
        r_v, r_o = rng.uniform(0.1, 0.5), rng.uniform(0.1, 1.0)
        o = c + unit_sphere(rng, 1, 2)[0] * (math.sqrt(a1) + r_v + r_o) * rng.uniform(1.05, 3)
        s, grad = ell.ellipse_clearance(c, P, o, r_o, r_v)
        # the offset curve: boundary points moved out by r_v + r_o along the outward normal
        L = np.linalg.cholesky(P)

        def offset_curve(t, L=L, c=c, P=P, r=r_v + r_o):
            z = L @ np.vstack([np.cos(t), np.sin(t)])
            normal = np.linalg.solve(P, z)
            return c[:, None] + z + r * normal / np.linalg.norm(normal, axis=0)

        raw, brute = brute_curve_distance(o, offset_curve, 20_000)
        assert s <= raw + 1e-12
        assert s == pytest.approx(brute, abs=1e-9)
        np.testing.assert_allclose(grad, ell.point_ellipse_distance(o, c, P)[1])


# ---------------------------------------------------------------- volume, containment, support


def test_volume_matches_analytic_areas_and_volumes():
    rng = np.random.default_rng(22)
    U2, U3 = rot2(0.7), np.linalg.qr(rng.normal(size=(3, 3)))[0]
    P2 = (U2 * np.array([4.0, 0.25])) @ U2.T
    P3 = (U3 * np.array([4.0, 1.0, 0.09])) @ U3.T
    assert ell.area(P2) == pytest.approx(math.pi * 2.0 * 0.5)
    assert ell.volume(P2) == pytest.approx(math.pi * 2.0 * 0.5)
    assert ell.volume(P3) == pytest.approx(4 / 3 * math.pi * 2.0 * 1.0 * 0.3)
    assert ell.volume(np.array([[9.0]])) == pytest.approx(6.0)
    assert ell.volume(np.diag([1.0, 0.0, 1.0])) == 0.0
    with pytest.raises(ValueError):
        ell.area(P3)


def test_volume_matches_monte_carlo_in_four_dimensions():
    rng = np.random.default_rng(23)
    P = rand_pd(rng, 4, 1.0)
    half = np.sqrt(np.diag(P))  # the bounding box of E(0, P)
    k = 400_000
    x = rng.uniform(-1, 1, (k, 4)) * half
    frac = np.mean(ell.quad_form(np.zeros(4), P, x) <= 1.0)
    est = frac * np.prod(2 * half)
    se = math.sqrt(frac * (1 - frac) / k) * np.prod(2 * half)
    assert abs(est - ell.volume(P)) <= 4 * se


def test_quad_form_and_contains_accept_one_point_or_many():
    rng = np.random.default_rng(24)
    c, P = rng.normal(size=3), rand_pd(rng, 3)
    x = rng.normal(size=(50, 3))
    q = ell.quad_form(c, P, x)
    assert q.shape == (50,)
    brute = np.array([(xi - c) @ np.linalg.inv(P) @ (xi - c) for xi in x])
    np.testing.assert_allclose(q, brute, rtol=1e-10)
    assert isinstance(ell.quad_form(c, P, x[0]), float)
    for xi, qi in zip(x, q, strict=True):
        assert ell.contains(c, P, xi) == (qi <= 1 + 1e-9)
    assert ell.contains(c, P, c + np.linalg.cholesky(P) @ np.array([1.0, 0, 0]))  # on the rim


def test_support_equals_the_largest_projection_of_boundary_points():
    rng = np.random.default_rng(25)
    P = rand_pd(rng, 3)
    rim = unit_sphere(rng, 200_000, 3) @ np.linalg.cholesky(P).T
    for v in unit_sphere(rng, 20, 3):
        s = ell.support(P, v)
        proj = (rim @ v).max()
        assert proj <= s + 1e-12
        assert proj >= s * (1 - 1e-3)
    assert ell.support(np.diag([1.0, 0.0]), np.array([0.0, 1.0])) == 0.0
