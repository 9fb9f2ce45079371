"""SMF-MPC on zonotopes: margins, risk and propagation against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from smfbench.config import NavigationConfig
from smfbench.mpc.controllers import resolve_all
from smfbench.mpc.margins import (
    normals,
    propagate_zonotope_generators,
    zonotope_clearance,
    zonotope_risk_terms,
    zonotope_support_margins,
)
from smfbench.mpc.problem import MPCWeights
from smfbench.mpc.slsqp import SLSQPController
from smfbench.mpc.sqp import SQPController, linearise
from smfbench.sets import zonotope as zono
from smfbench.sim.model import step
from smfbench.sim.noise import channel_model
from smfbench.studies.episode import reference_path

CFG = NavigationConfig()
W = MPCWeights.from_config(CFG)
OBS = np.asarray(CFG.scene.obstacles, float)
PROC = channel_model(CFG.noise.process)
G_EST = np.array(
    [[0.06, 0.01, 0.0, 0.02, 0.0], [0.0, 0.05, 0.0, 0.01, 0.01], [0.0, 0.0, 0.04, 0.0, 0.0],
     [0.0, 0.0, 0.0, 0.0, 0.08]]
)  # fmt: skip


@pytest.mark.parametrize("seed", range(6))
def test_support_margins_equal_the_farthest_vertex_along_each_normal(seed):
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(3, 2, 6)) * 0.1
    n = rng.normal(size=(3, 4, 2))
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    m = zonotope_support_margins(G, n)
    for k in range(3):
        V = zono.vertices_2d(np.zeros(2), G[k])
        assert np.allclose(m[k], (n[k] @ V.T).max(axis=1), atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_clearance_gradient_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(2, 5)) * 0.2
    o = rng.normal(size=(20, 2)) * 2.0
    c = np.zeros((20, 2))
    d, g = zonotope_clearance(o, c, G)
    h = 1e-6
    for axis in range(2):
        e = np.zeros(2)
        e[axis] = h
        dp, _ = zonotope_clearance(o, c + e, G)
        dm, _ = zonotope_clearance(o, c - e, G)
        fd = (dp - dm) / (2 * h)
        out = d > 1e-3
        assert np.allclose(g[out, axis], fd[out], atol=1e-5)


def test_risk_terms_value_gradient_and_psd_hessian():
    p = np.array([[1.8, 2.2], [3.9, 3.6], [5.0, 6.2]])
    G = np.broadcast_to(G_EST[:2], (3, 2, 5)).copy()
    val, grad, hess = zonotope_risk_terms(p, G, OBS, 0.3, 1.0, 1.0, 0.05)
    h = 1e-6
    for axis in range(2):
        e = np.zeros(2)
        e[axis] = h
        vp, _, _ = zonotope_risk_terms(p + e, G, OBS, 0.3, 1.0, 1.0, 0.05)
        vm, _, _ = zonotope_risk_terms(p - e, G, OBS, 0.3, 1.0, 1.0, 0.05)
        assert np.allclose(grad[:, axis], (vp - vm) / (2 * h), rtol=1e-4, atol=1e-8)
    assert np.all(np.linalg.eigvalsh(hess) >= -1e-12)
    # V is the exact area of the position zonotope; d its exact clearance
    area = zono.area_2d(G_EST[:2])
    d, _ = zonotope_clearance(OBS[:, :2], np.repeat(p[:1], len(OBS), axis=0), G_EST[:2])
    s = d - 0.3 - OBS[:, 2]
    assert val[0] == pytest.approx(np.sum(area / (np.maximum(s, -0.025) + 0.05)))


def test_open_loop_generators_contain_sampled_trajectories():
    rng = np.random.default_rng(1)
    x0 = np.array([1.0, 1.0, 0.7, 0.8])
    u = np.tile([0.1, 0.2], (W.N, 1))
    x_nom = np.empty((W.N + 1, 4))
    x_nom[0] = x0
    for k in range(W.N):
        x_nom[k + 1] = step(x_nom[k], u[k], W.dt, W.wheelbase)
    A, _, _ = linearise(x_nom, u, W.dt, W.wheelbase)
    Gp = propagate_zonotope_generators(G_EST, x_nom, A, PROC.b, W.dt)
    assert Gp.shape[0] == W.N and Gp.shape[1] == 2
    xi = rng.choice([-1.0, 1.0], size=(200, G_EST.shape[1]))
    x = x0 + xi @ G_EST.T
    for k in range(W.N):
        w = rng.choice([-1.0, 1.0], size=x.shape) * PROC.b
        x = step(x, np.broadcast_to(u[k], (len(x), 2)), W.dt, W.wheelbase) + w
        assert all(zono.contains(x_nom[k + 1, :2], Gp[k], p[:2], 1e-7) for p in x[:20])


@pytest.mark.parametrize("solver", [SQPController, SLSQPController])
def test_zonotope_smf_mpc_plans_outside_its_support_margins(solver):
    smf = next(c for c in resolve_all(CFG) if c.name == "smf_mpc")
    ctrl = solver(W, smf, OBS, CFG.mpc, PROC.b, PROC.covariance())
    path = reference_path(CFG)
    x = np.array([2.0, 1.2, 0.6, 1.0])
    s = path.project(x[:2], 0.0)
    ref = path.horizon(s, W.N, W.dt, CFG.mpc.v_ref, CFG.mpc.decel, x[2])[1:]
    P = zono.outer_ellipsoid(G_EST)
    res = ctrl.control(x, P, np.zeros(2), ref, generators=G_EST)
    assert not res.qp_failed and res.problem.G_pos is not None
    pts = res.plan_x[1:, :2]
    n = normals(pts, OBS)
    need = res.problem.required_distance(n)
    dist = np.einsum("kjd,kjd->kj", n, pts[:, None, :] - OBS[None, :, :2])
    assert np.all(dist >= need - 0.02)  # half-planes hold up to the QP tolerance and slack
    margins = res.problem.margins(n)
    assert np.allclose(margins, zonotope_support_margins(res.problem.G_pos, n))
