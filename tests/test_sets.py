"""The uncertainty sets (smfbench.sets) against brute force: support, interval hull, outer
zonotopes and containment of ellipsoids, zonotopes and boxes checked on sampled and enumerated
points of each set; the estimators return theirs."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from smfbench.config import NavigationConfig
from smfbench.estimators.factory import make_estimator
from smfbench.mpc.safety import estimate_sets
from smfbench.sets import Box, Ellipsoid, SetValued, UncertaintySet, Zonotope, estimate_set
from smfbench.sets import zonotope as zono
from smfbench.sim.noise import channel_model


# every set spans well under pi in heading, where a wrapped heading difference is the plain one
def _ellipsoid(rng) -> Ellipsoid:
    A = rng.normal(size=(4, 4))
    A[2] *= 0.2
    return Ellipsoid(rng.normal(size=4), A @ A.T + 0.01 * np.eye(4))


def _zonotope(rng, m: int = 6) -> Zonotope:
    G = rng.normal(size=(4, m))
    G[2] *= 0.2
    return Zonotope(rng.normal(size=4), G)


def _box(rng) -> Box:
    return Box(rng.normal(size=4), rng.uniform(0.0, 1.0, 4), guaranteed=True)


def _boundary(s, rng, k: int = 20000) -> np.ndarray:
    """Points (k, 4) of each set: on the ellipsoid's surface, at the zonotope's and box's vertices
    (every sign pattern) and on random points of their generators' cube."""
    if isinstance(s, Ellipsoid):
        z = rng.normal(size=(k, 4))
        z /= np.linalg.norm(z, axis=1)[:, None]
        return s.center + z @ np.linalg.cholesky(s.shape).T
    G = s.generators if isinstance(s, Zonotope) else np.diag(s.half)
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=G.shape[1])))
    inner = rng.uniform(-1.0, 1.0, (k, G.shape[1]))
    return s.center + np.vstack([signs, inner]) @ G.T


MAKERS = [_ellipsoid, _zonotope, _box]


@pytest.mark.parametrize("make", MAKERS)
def test_support_and_interval_hull_are_the_extremes_of_the_set(make):
    rng = np.random.default_rng(1)
    for _ in range(5):
        s = make(rng)
        X = _boundary(s, rng)
        dirs = rng.normal(size=(50, 4))
        reach = (X - s.center) @ dirs.T  # (k, 50)
        h = s.support(dirs)
        assert np.all(reach.max(axis=0) <= h + 1e-9)
        exact = not isinstance(s, Ellipsoid)  # vertices enumerated; surface only sampled
        assert np.allclose(reach.max(axis=0), h, rtol=1e-9 if exact else 2e-2)
        assert np.isclose(s.support(dirs[0]), h[0])
        lo, hi = s.interval_hull()
        assert np.all(lo - 1e-9 <= X) and np.all(hi + 1e-9 >= X)
        assert np.allclose(X.min(axis=0), lo, atol=1e-9 if exact else 2e-2 * np.ptp(X))
        assert np.allclose(X.max(axis=0), hi, atol=1e-9 if exact else 2e-2 * np.ptp(X))


@pytest.mark.parametrize("make", MAKERS)
def test_every_outer_zonotope_contains_the_set(make):
    rng = np.random.default_rng(2)
    for _ in range(3):
        s = make(rng)
        X = _boundary(s, rng, 400)
        zs = s.outer_zonotopes()
        assert zs and all(c.shape == (4,) and G.shape[0] == 4 for c, G in zs)
        for c, G in zs:
            assert all(zono.contains(c, G, x, 1e-7) for x in X)


@pytest.mark.parametrize("make", MAKERS)
def test_contains_agrees_with_scaling_the_set(make):
    """Points of the set are in it; the same points pushed 1% outwards from the centre, where
    they leave the set (on its boundary), are not; a heading 2 pi off is the same heading."""
    rng = np.random.default_rng(3)
    s = make(rng)
    X = _boundary(s, rng, 300)
    assert all(s.contains(x) for x in X)
    turned = X.copy()
    turned[:, 2] += 2.0 * math.pi
    assert all(s.contains(x) for x in turned[:50])
    lo, hi = s.interval_hull()
    on_hull = (np.isclose(X, lo, atol=1e-12) | np.isclose(X, hi, atol=1e-12)).any(axis=1)
    if isinstance(s, Ellipsoid):
        on_hull[:] = True  # every sampled point is on the surface
    out = s.center + 1.01 * (X[on_hull] - s.center)
    out = out[np.abs(out[:, 2] - s.center[2]) < math.pi]  # no heading wraps back inside
    assert len(out) and not any(s.contains(x) for x in out)


def test_a_box_without_widths_is_the_point_and_the_k_sigma_box_scales_the_deviation():
    P = np.diag([4.0, 1.0, 0.25, 0.0])
    b = Box.k_sigma(np.zeros(4), P, 2.0)
    assert not b.guaranteed and np.array_equal(b.half, [4.0, 2.0, 1.0, 0.0])
    assert b.with_position_half(0.5).half.tolist() == [0.5, 0.5, 1.0, 0.0]
    assert b.contains(np.array([4.0, -2.0, 1.0, 0.0])) and not b.contains(np.array([0, 0, 0, 1e-3]))


def _estimators():
    cfg = NavigationConfig()
    proc, meas = channel_model(cfg.noise.process), channel_model(cfg.noise.measurement)
    y0 = np.asarray(cfg.scene.start, float)
    zono_smf = cfg.smf.model_copy(update={"representation": "zonotope"})
    return {
        "ellipsoid": make_estimator("smf", y0, cfg.model, proc, meas, cfg.smf, cfg.ukf),
        "zonotope": make_estimator("smf", y0, cfg.model, proc, meas, zono_smf, cfg.ukf),
        "box": make_estimator("ukf", y0, cfg.model, proc, meas, cfg.smf, cfg.ukf),
    }


def test_the_built_in_estimators_return_their_sets():
    for kind, est in _estimators().items():
        est.predict(np.array([0.1, 0.5]))
        est.update(np.asarray(est.center) + 0.01)
        assert isinstance(est, SetValued)
        s = est.uncertainty_set(2.0)
        assert isinstance(s, UncertaintySet) and s.kind == kind
        assert s.guaranteed == (kind != "box")
        assert np.array_equal(s.center, est.center)
        if kind != "box":  # the set estimator's own containment and hull are the set's
            lo, hi = est.interval_hull()
            assert np.array_equal(lo, s.interval_hull()[0]) and np.array_equal(
                hi, s.interval_hull()[1]
            )


def test_an_estimator_without_its_own_set_gets_the_one_its_uncertainty_declares():
    class Plain:
        center, shape = np.zeros(4), np.diag([1.0, 4.0, 0.01, 0.04])

    e = estimate_set(Plain(), "set", 2.0)
    assert isinstance(e, Ellipsoid) and e.guaranteed
    b = estimate_set(Plain(), "covariance", 2.0)
    assert isinstance(b, Box) and not b.guaranteed and np.allclose(b.half, [2.0, 4.0, 0.2, 0.4])


def test_the_certificate_starts_from_the_sets_own_zonotopes():
    """A guaranteed box keeps its own widths under a constant margin; a heuristic one (R-MPC's
    k-sigma box) takes the constant on each position axis."""
    rng = np.random.default_rng(4)
    for s in (_ellipsoid(rng), _zonotope(rng), _box(rng)):
        got = estimate_sets(s, "support", None)
        assert all(
            np.array_equal(c, c2) and np.array_equal(G, G2)
            for (c, G), (c2, G2) in zip(got, s.outer_zonotopes(), strict=True)
        )
    own = _box(rng)
    assert np.array_equal(estimate_sets(own, "constant", 0.3)[0][1], np.diag(own.half))
    heuristic = Box(own.center, own.half)
    G = estimate_sets(heuristic, "constant", 0.3)[0][1]
    assert np.array_equal(np.diag(G), [0.3, 0.3, *own.half[2:]])
