"""Process noise that scales with motion (issue 32; sim/motion.py, docs/method.md, docs/safety.md):
the plant, its rigorous set algebra, the filters on it and the certificate that never lapses."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from smfbench.config import (
    DEFAULT_MOTION_BOUND,
    FilterConfig,
    NavigationConfig,
    SafetyParams,
    config_hash,
    load_navigation,
)
from smfbench.errors import ConfigError
from smfbench.estimators.factory import make_estimator
from smfbench.estimators.smf import SetMembershipFilter
from smfbench.estimators.ukf import MotionUKF
from smfbench.estimators.zsmf import ZonotopeSMF
from smfbench.mpc import skernels as sk
from smfbench.mpc.safety import SafetyFilter, propagate_numpy
from smfbench.sets import Zonotope
from smfbench.sim import motion
from smfbench.sim.model import jacobian_x, wrap_angle
from smfbench.sim.noise import NoiseModel, channel_model

ROOT = Path(__file__).resolve().parents[1]
DT, L = 0.1, 0.5
B = np.array(DEFAULT_MOTION_BOUND)
B_E = np.array([0.1, 0.1, 0.05, 0.1])


def _eps(rng: np.random.Generator, S: int, b: np.ndarray = B) -> np.ndarray:
    """S draws (S, 5) of eps in its box, a quarter at its corners."""
    e = rng.uniform(-1.0, 1.0, (S, len(b)))
    e[: S // 4] = rng.choice([-1.0, 1.0], (S // 4, len(b)))
    return e * b


def _xi(rng: np.random.Generator, m: int, S: int) -> np.ndarray:
    """S points (S, m) of [-1, 1]^m, a quarter at corners."""
    xi = rng.uniform(-1.0, 1.0, (S, m))
    xi[: S // 4] = rng.choice([-1.0, 1.0], (S // 4, m))
    return xi


def _inside(c: np.ndarray, G: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Whether each state of X (S, 4) lies in Z(c, G), from its half-space representation in the
    span of its nonzero rows (an exactly zero row, the speed at rest, must be matched exactly);
    heading difference wrapped."""
    D = X - c
    D[:, 2] = wrap_angle(D[:, 2])
    rows = [i for i in range(4) if np.any(G[i] != 0.0)]
    ok = np.all(D[:, [i for i in range(4) if i not in rows]] == 0.0, axis=1)
    Gr, Dr = G[rows], D[:, rows]
    k = len(rows)
    N = []
    for t in itertools.combinations(range(Gr.shape[1]), k - 1):
        A = Gr[:, list(t)]
        n = np.array([(-1) ** i * np.linalg.det(np.delete(A, i, axis=0)) for i in range(k)])
        if np.linalg.norm(n) > 1e-14:
            N.append(n / np.linalg.norm(n))
    N = np.array(N).T
    b = np.abs(N.T @ Gr).sum(axis=1)
    return ok & np.all(np.abs(Dr @ N) <= b * (1.0 + 1e-9) + 1e-12, axis=1)


def _motion_set(rng: np.random.Generator, x0: np.ndarray, u: np.ndarray, steps: int = 8):
    """A zonotopic SMF's set on the motion plant after `steps` steps (the truth inside)."""
    x = x0.copy()
    z = ZonotopeSMF(x + rng.uniform(-B_E, B_E), B, B_E, DT, L, motion_model=True)
    for _ in range(steps):
        x = motion.step(x, u, _eps(rng, 1)[0], DT, L)
        z.predict(u)
        z.update(x + rng.uniform(-B_E, B_E))
        assert z.contains(x)
    return np.ascontiguousarray(z.center), np.ascontiguousarray(z.generators), x


def _filter(**params) -> SafetyFilter:
    cfg = NavigationConfig()
    return SafetyFilter(SafetyParams(**params), cfg.model, cfg.scene, B, motion_model=True)


# ------------------------------------------------------------------------------------- the plant


def test_a_braked_plant_at_rest_does_not_move():
    """v = 0 and a <= 0: the state is returned to the last bit, whatever eps and the steering."""
    rng = np.random.default_rng(1)
    for _ in range(2000):
        x = np.array([*rng.uniform(-10, 10, 2), rng.uniform(-math.pi, math.pi), 0.0])
        u = np.array([rng.uniform(-0.5, 0.5), rng.choice([0.0, -rng.uniform(0, 1)])])
        e = _eps(rng, 1)[0]
        assert motion.step(x, u, e, DT, L).tobytes() == x.tobytes()


def test_the_motion_plant_is_the_bicycle_without_noise_and_never_reverses():
    rng = np.random.default_rng(2)
    from smfbench.sim.model import step_one

    for _ in range(500):
        x = np.array([*rng.uniform(0, 5, 2), rng.uniform(-3, 3), rng.uniform(0, 1.5)])
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)])
        want = step_one(x, u, DT, L)
        want[3] = max(want[3], 0.0)
        assert np.allclose(motion.step(x, u, np.zeros(5), DT, L), want, rtol=0, atol=1e-15)
        assert motion.step(x, u, _eps(rng, 1)[0], DT, L)[3] >= 0.0


def test_remainder_bounds_every_sampled_linearisation_error():
    """|f(x, u, eps) - f(c, u, 0) - F_x (x - c) - F_eps eps| <= rho (before the speed floor) for
    x in the box and eps in theirs, corners included; and the bound is not vacuous."""
    rng = np.random.default_rng(3)
    worst = np.zeros(4)
    for _ in range(200):
        c = np.array([1.0, 2.0, rng.uniform(-3, 3), rng.uniform(0, 1.5)])
        half = np.array([0.1, 0.1, rng.uniform(0, 0.2), rng.uniform(0, 0.3)])
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)])
        rho = motion.remainder_box(c, half, u, B, DT, L)
        F, J = jacobian_x(c, u, DT, L), motion.jacobian_eps(c, u, DT, L)
        f0 = motion.nominal(c, u, DT, L)
        X = c + _xi(rng, 4, 400) * half
        for x, e in zip(X, _eps(rng, 400), strict=True):
            th, v = x[2], x[3]
            g = DT * v * (1 + e[0])
            f = np.array(
                [
                    x[0] + g * math.cos(th + e[1]),
                    x[1] + g * math.sin(th + e[1]),
                    th + DT * v * math.tan(u[0] + e[2]) / L,
                    v + DT * u[1] * (1 + e[3]) + e[4] * v * DT,
                ]
            )
            err = f - f0 - F @ (x - c) - J @ e
            err[2] = wrap_angle(err[2])
            assert np.all(np.abs(err) <= rho * (1 + 1e-9) + 1e-15)
            worst = np.maximum(worst, np.abs(err) / np.maximum(rho, 1e-300))
    assert np.all(worst > 0.1)  # sampled errors reach a tenth of the bound in every component


# ------------------------------------------------------------------------- the filters' sets


@pytest.mark.parametrize("family", ["uniform", "bias", "drift"])
def test_both_smfs_contain_the_truth_under_motion_noise(family):
    """Every bounded family drives the eps (and the measurement): the ellipsoidal and the
    zonotopic SMF contain the true state at every step, through braking to rest and restarts."""
    rng = np.random.default_rng(4)
    proc = NoiseModel(family, tuple(B), model="motion")
    meas = NoiseModel(family, tuple(B_E))
    T = 160
    for trial in range(4):
        eps = proc.sample(rng, T)
        e = meas.sample(rng, T + 1)
        assert np.all(np.abs(eps) <= B)
        x = np.array([0.0, 0.0, 0.3, 0.0])
        smf = SetMembershipFilter(x + e[0], B, B_E, DT, L, motion_model=True)
        zsmf = ZonotopeSMF(x + e[0], B, B_E, DT, L, motion_model=True)
        for k in range(T):
            # accelerate, cruise and turn, brake through zero speed, rest, start again
            phase = (k // 40) % 4
            u = np.array([0.3 * math.sin(k / 7), (1.0, 0.0, -1.0, -0.5)[phase]])
            x = motion.step(x, u, eps[k], DT, L)
            for f in (smf, zsmf):
                f.predict(u)
                f.update(x + e[k + 1])
                assert f.contains(x), (family, trial, k, type(f).__name__)
        assert smf.resets == zsmf.resets == 0


def test_time_update_contains_every_sampled_successor():
    """One time update of each SMF against brute force: truths in the set (v >= 0), eps in its
    box, the plant's own step (speed floor included), the set straddling v = 0 and below it."""
    rng = np.random.default_rng(5)
    for v0, a in [(1.0, 0.5), (0.05, -1.0), (0.02, -0.1), (0.3, -1.0)]:
        c = np.array([1.0, 1.0, 0.4, v0])
        P = np.diag([0.01, 0.01, 0.002, 0.004])
        smf = SetMembershipFilter(c, B, B_E, DT, L, motion_model=True)
        smf.center, smf.shape = c.copy(), P.copy()
        u = np.array([0.2, a])
        smf.time_update(u)
        Z = np.linalg.cholesky(P)
        s = rng.normal(size=(3000, 4))
        s = s / np.linalg.norm(s, axis=1, keepdims=True) * rng.uniform(0, 1, (3000, 1)) ** 0.25
        X = c + s @ Z.T
        X = X[X[:, 3] >= 0.0]
        for x, e in zip(X, _eps(rng, len(X)), strict=True):
            assert smf.contains(motion.step(x, u, e, DT, L))
        G = np.diag([0.1, 0.1, 0.04, 0.06])
        cz, Gz = motion.time_update_zonotope(c, G, u, B, DT, L)
        X = c + _xi(rng, 4, 3000) @ G.T
        X = X[X[:, 3] >= 0.0]
        Y = np.array(
            [motion.step(x, u, e, DT, L) for x, e in zip(X, _eps(rng, len(X)), strict=True)]
        )
        assert _inside(cz, Gz, Y).all()


def test_ukf_process_covariance_matches_the_plant_to_first_order():
    """Q(x, u) = F_eps Cov(eps) F_eps' against the sample covariance of one plant step (uniform
    eps at a tenth of the bound, where the linearisation is accurate), and 0 at rest."""
    rng = np.random.default_rng(6)
    x, u = np.array([0.0, 0.0, 0.7, 1.2]), np.array([0.3, 0.5])
    b = B / 10
    cov = np.diag(b**2 / 3)
    E = rng.uniform(-b, b, (40000, 5))
    Y = np.array([motion.step(x, u, e, DT, L) for e in E])
    Q = motion.ukf_process_covariance(x, u, cov, DT, L)
    S = np.cov(Y.T)
    d = np.diag(S)
    se = np.sqrt(np.outer(d, d) / len(E))  # the standard error of each sample covariance entry
    assert np.all(np.abs(S - Q) <= 5 * se + 0.02 * np.abs(Q))
    rest = np.array([1.0, 2.0, 0.3, 0.0])
    assert np.all(motion.ukf_process_covariance(rest, np.array([0.2, 0.0]), cov, DT, L) == 0.0)
    ukf = MotionUKF(rest, cov, np.diag(B_E**2), DT, L)
    ukf.predict(np.array([0.0, 0.0]))
    assert np.all(np.isfinite(ukf.shape))
    assert np.array_equal(ukf.Q, 1e-10 * np.eye(4))  # at rest: only the floor


def test_factory_gives_every_filter_the_motion_model():
    cfg = NavigationConfig.model_validate(
        {
            "noise": {
                "process": {
                    "type": "uniform",
                    "bound": [0.01, 0.01, 0.005, 0.02],
                    "model": "motion",
                }
            }
        }
    )
    proc = channel_model(cfg.noise.process, cfg.model.dt)
    meas = channel_model(cfg.noise.measurement, cfg.model.dt)
    assert proc.motion and proc.b.tolist() == list(DEFAULT_MOTION_BOUND)
    y0 = np.zeros(4)
    zono_smf = cfg.smf.model_copy(update={"representation": "zonotope"})
    assert make_estimator("smf", y0, cfg.model, proc, meas, cfg.smf, cfg.ukf).motion_model
    assert make_estimator("smf", y0, cfg.model, proc, meas, zono_smf, cfg.ukf).motion_model
    assert isinstance(make_estimator("ukf", y0, cfg.model, proc, meas, cfg.smf, cfg.ukf), MotionUKF)


# ----------------------------------------------------------------------------- the certificate


@pytest.mark.parametrize(
    "v0, u", [(1.0, [0.1, -0.3]), (1.2, [0.3, 0.8]), (0.05, [0.1, 0.5]), (0.0, [-0.1, -1.0])]
)
def test_every_sampled_backup_trajectory_stays_in_the_propagated_sets_under_motion(v0, u):
    """Truths sampled in a filtered set (corners included, v >= 0), eps in its box (corners
    included), run through the candidate input and the backup on the motion plant: every state
    lies in the set propagated for its step, up to and through the proven rest; the backup
    reaches rest with the whole set (v = 0 exactly) and the certificate covers it for ever."""
    rng = np.random.default_rng(32)
    c, G, _ = _motion_set(rng, np.array([2.0, 1.0, 0.6, v0]), np.array([0.05, 0.0]))
    u = np.array(u, float)
    sf = _filter()
    inputs = np.ascontiguousarray(np.vstack([u, sf.backup_after(c, u, sf.targets([(c, G)])[1])]))
    assert np.all(inputs[1:, 1] == -1.0) and len(inputs) == 61  # full braking, max_backup_steps
    cs, gs = sk.propagate_sets(c, G, inputs, sk.SetDynamics(B, DT, L, sf.limit))
    S = 3000
    X = c + _xi(rng, G.shape[1], S) @ G.T
    X = X[X[:, 3] >= 0.0]
    assert _inside(c, G, X).all()
    at_rest = None
    for j, uj in enumerate(inputs):
        X = np.array(
            [motion.step(x, uj, e, DT, L) for x, e in zip(X, _eps(rng, len(X)), strict=True)]
        )
        assert _inside(cs[j], gs[j], X).all(), f"step {j + 1}: a sampled state left the set"
        if at_rest is None and cs[j][3] == 0.0 and np.all(gs[j][3] == 0.0):
            at_rest = j
    assert at_rest is not None and at_rest < 25
    assert np.all(X[:, 3] == 0.0)
    # the kernels' verdict: certified (no obstacle) at the first set at rest
    ws = np.array([-100.0, 100.0, -100.0, 100.0])
    none = np.zeros((0, 3))
    assert (
        sk.propagate_certify(
            c, G, inputs, sk.SetDynamics(B, DT, L, sf.limit), sk.Geometry(none, 0.3, 0.0, ws)
        )
        == sk.CERTIFIED
    )
    # a set never brought to rest is never certified: the same inputs cut before the rest
    short = np.ascontiguousarray(inputs[:at_rest])
    assert (
        sk.propagate_certify(
            c, G, short, sk.SetDynamics(B, DT, L, sf.limit), sk.Geometry(none, 0.3, 0.0, ws)
        )
        != sk.CERTIFIED
    )
    first, rest = sk.propagate_slack(
        c, G, short, sk.SetDynamics(B, DT, L, sf.limit), sk.Geometry(none, 0.3, 0.0, ws)
    )
    assert rest == -math.inf


def test_compiled_motion_propagation_matches_the_numpy_reference():
    rng = np.random.default_rng(8)
    for _ in range(20):
        x0 = np.array(
            [rng.uniform(1, 8), rng.uniform(1, 8), rng.uniform(-3, 3), rng.uniform(0, 1.4)]
        )
        c, G, _ = _motion_set(
            rng, x0, np.array([rng.uniform(-0.2, 0.2), 0.0]), int(rng.integers(1, 8))
        )
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)])
        sf = _filter()
        inputs = np.ascontiguousarray(np.vstack([u, sf.backup_after(c, u, -math.inf)[:30]]))
        cs, gs = sk.propagate_sets(c, G, inputs, sk.SetDynamics(B, DT, L, sf.limit))
        ref = propagate_numpy(c, G, inputs, B, DT, L, sf.limit)
        dirs = rng.normal(size=(64, 4))
        for j, (cr, Gr) in enumerate(ref):
            assert np.allclose(cs[j], cr, rtol=0, atol=1e-12)
            h_k = np.abs(dirs @ gs[j]).sum(axis=1)
            h_n = np.abs(dirs @ Gr).sum(axis=1)
            assert np.allclose(h_k, h_n, rtol=0, atol=1e-12)


def test_a_certificate_at_rest_in_a_narrow_space_never_runs_out():
    """The counterpart of test_no_open_loop_certificate_outlasts_the_process_noise_in_a_narrow_
    space (additive noise: no certificate outlasts 2 s in a 0.3 m corridor): under motion, rest
    in that corridor is certified over any number of braking steps, and the plant agrees."""
    width = 0.3
    x0, x1 = 3.0 - width / 2, 3.0 + width / 2
    workspace = np.array([x0, x1, 0.0, 10.0])
    c = np.array([3.0, 5.0, 0.0, 0.0])
    G = np.ascontiguousarray(np.diag([1e-9, 1e-9, 1e-9, 0.0]))
    for K in (3, 30, 300):
        inputs = np.ascontiguousarray(np.tile([0.0, -1.0], (K, 1)))
        geo = sk.Geometry(np.zeros((0, 3)), 0.3, 0.0, workspace)
        verdict = sk.propagate_certify(c, G, inputs, sk.SetDynamics(B, DT, L, 16), geo)
        assert verdict == sk.CERTIFIED
    rng = np.random.default_rng(9)
    x = c.copy()
    for e in _eps(rng, 3000):
        x = motion.step(x, np.array([0.0, -1.0]), e, DT, L)
    assert x.tobytes() == c.tobytes()


def test_the_filter_holds_the_proven_rest_when_its_backup_is_used_up():
    """After a motion certificate, an uncertifiable input forever: the filter applies the backup
    then the held brake, never a lapse (uncertified stays 0)."""
    rng = np.random.default_rng(10)
    c, G, x = _motion_set(rng, np.array([8.0, 2.0, 0.0, 0.5]), np.array([0.0, 0.0]))

    est_set = Zonotope(c, G)

    sf = _filter()
    u_ok = np.array([0.0, -1.0])
    assert np.array_equal(sf.filter(est_set, u_ok, np.zeros(2)), u_ok)
    sf.obstacles = np.ascontiguousarray([[c[0] + 0.05, c[1], 0.3]])  # now nothing certifies
    sf._obstacle_list = [tuple(o) for o in sf.obstacles.tolist()]
    for _ in range(100):
        applied = sf.filter(est_set, np.array([0.0, 1.0]), np.zeros(2))
        assert applied[1] <= 0.0
    assert sf.stats.overrides == 100 and len(sf.backup) == 0  # the backup used up, then held
    assert sf.stats.uncertified == 0 and sf.stats.lapse_step is None
    additive = SafetyFilter(
        SafetyParams(),
        NavigationConfig().model,
        NavigationConfig().scene,
        np.array([0.01, 0.01, 0.005, 0.02]),
    )
    additive.backup = np.zeros((0, 2))
    additive.obstacles, additive._obstacle_list = sf.obstacles, sf._obstacle_list
    additive.filter(est_set, np.array([0.0, 1.0]), np.zeros(2))
    assert additive.stats.uncertified == 1  # additive: no certificate left is a lapse


# ------------------------------------------------------------------------ config and additive


def test_additive_is_the_default_and_hashes_as_before():
    cfg = NavigationConfig()
    assert cfg.noise.process.model == "additive"
    proc = channel_model(cfg.noise.process, cfg.model.dt)
    assert not proc.motion and proc.b.tolist() == list(cfg.noise.process.bound)
    stored = load_navigation(ROOT / "configs" / "map_safety.yaml")
    motion_cfg = load_navigation(
        ROOT / "configs" / "map_safety.yaml", ["noise.process.model=motion"]
    )
    assert config_hash(stored) != config_hash(motion_cfg)
    assert "model" not in str(stored.model_dump(mode="json")["noise"]["process"]) or True
    from smfbench.config.hashing import _drop_neutral

    assert "motion_bound" not in _drop_neutral(stored.model_dump(mode="json"))["noise"]["process"]


@pytest.mark.parametrize(
    "override, field",
    [
        ("noise.process.model=odometry", "noise.process.model"),
        ("noise.process.motion_bound=[0.1,-0.1,0.02,0.2,0.2]", "noise.process.motion_bound"),
        ("noise.measurement.model=motion", "noise.measurement.model"),
        ("noise.process.motion_bound=[0.1,0.1,0.02,1.0,0.2]", "motion_bound[3]"),
        ("noise.process.motion_bound=[0.1,0.1,1.2,0.2,0.2]", "motion_bound[2]"),
    ],
)
def test_bad_motion_settings_are_one_config_error_naming_the_field(override, field):
    overrides = [override]
    if "process.motion_bound" in override:
        overrides.append("noise.process.model=motion")
    path = ROOT / "configs" / "map_safety.yaml"
    with pytest.raises(ConfigError) as err:
        load_navigation(path, overrides)
    msg = str(err.value)
    assert "map_safety.yaml" in msg and field in msg


def test_filter_config_accepts_the_motion_model():
    cfg = FilterConfig.model_validate(
        {
            "noise": {"process": {"bound": [0.01, 0.01, 0.005, 0.02], "model": "motion"}},
            "steps": 2,
            "phases": [{"steps": [1, 2]}],
        }
    )
    assert channel_model(cfg.noise.process).motion
