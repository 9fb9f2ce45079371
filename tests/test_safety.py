"""The predictive safety filter (smfbench/mpc/safety.py, skernels.py; docs/safety.md)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from smfbench.config import NavigationConfig, SafetyParams, config_hash
from smfbench.estimators.zsmf import ZonotopeSMF
from smfbench.mpc import skernels as sk
from smfbench.mpc.controllers import resolve
from smfbench.mpc.safety import (
    SafetyFilter,
    certify_numpy,
    propagate_numpy,
    slack_numpy,
)
from smfbench.sim.model import step_one, wrap_angle

ROOT = Path(__file__).resolve().parents[1]
DT, L = 0.1, 0.5
B_W = np.array([0.01, 0.01, 0.005, 0.02])
B_E = np.array([0.1, 0.1, 0.05, 0.1])


def _filtered_set(rng: np.random.Generator, x0: np.ndarray, steps: int = 8):
    """A zonotopic SMF's set after `steps` steps of bounded noise (the truth inside), the truth."""
    x = x0.copy()
    z = ZonotopeSMF(x + rng.uniform(-B_E, B_E), B_W, B_E, DT, L)
    u = np.array([0.05, 0.0])
    for _ in range(steps):
        x = step_one(x, u, DT, L) + rng.uniform(-B_W, B_W)
        z.predict(u)
        z.update(x + rng.uniform(-B_E, B_E))
        assert z.contains(x)
    return np.ascontiguousarray(z.center), np.ascontiguousarray(z.generators), x


def _facets(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-space representation {x : |N'x| <= b} of Z(0, G), G (4, m) of full rank: every facet
    normal is the generalised cross product of 3 generators (Althoff et al. 2010)."""
    cols = [G[:, list(t)] for t in itertools.combinations(range(G.shape[1]), 3)]
    N = []
    for A in cols:
        n = np.array([(-1) ** i * np.linalg.det(np.delete(A, i, axis=0)) for i in range(4)])
        if np.linalg.norm(n) > 1e-14:
            N.append(n / np.linalg.norm(n))
    N = np.array(N).T
    return N, np.abs(N.T @ G).sum(axis=1)


def _inside(c: np.ndarray, G: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Whether each state of X (S, 4) lies in Z(c, G) (heading difference wrapped)."""
    D = X - c
    D[:, 2] = wrap_angle(D[:, 2])
    N, b = _facets(G)
    return np.all(np.abs(D @ N) <= b * (1.0 + 1e-9) + 1e-12, axis=1)


def _samples(rng, m: int, S: int) -> np.ndarray:
    """S points xi (S, m) of [-1, 1]^m: a quarter at corners, the rest uniform."""
    xi = rng.uniform(-1.0, 1.0, (S, m))
    xi[: S // 4] = rng.choice([-1.0, 1.0], (S // 4, m))
    return xi


def test_backup_brakes_within_the_limits_and_holds_at_rest():
    rest = 4
    b = sk.backup_inputs(1.2, 0.4, sk.Backup(DT, 1.0, 0.1, rest, 60))
    # 12 braking steps (1.2 m/s at 1 m/s^2 in 0.1 s steps), then `rest` steps at rest
    assert len(b) == 12 + rest
    assert np.all(np.abs(b[:, 1]) <= 1.0 + 1e-12)
    steer = np.r_[0.4, b[:, 0]]
    assert np.all(np.abs(np.diff(steer)) <= 0.1 + 1e-12)
    assert np.allclose(b[:4, 0], [0.3, 0.2, 0.1, 0.0]) and np.all(b[4:, 0] == 0.0)
    v = 1.2 + DT * np.cumsum(b[:, 1])
    assert abs(v[11]) <= 1e-9 and np.all(np.abs(b[12:, 1]) <= 1e-8)
    # a negative nominal speed (the plant does not clamp v) is brought up to 0
    up = sk.backup_inputs(-0.05, 0.0, sk.Backup(DT, 1.0, 0.1, 0, 60))
    assert len(up) == 1 and up[0, 1] == pytest.approx(0.5)
    assert len(sk.backup_inputs(5.0, 0.0, sk.Backup(DT, 1.0, 0.1, 5, 7))) == 7  # the cap


@pytest.mark.parametrize(
    "v0, u", [(1.0, [0.1, -0.3]), (0.05, [0.1, 0.5]), (0.0, [0.1, 0.5]), (0.0, [-0.1, -1.0])]
)
def test_every_sampled_backup_trajectory_stays_in_the_propagated_sets(v0, u):
    """Truths sampled in the set (corners included) and process noise in its box (corners
    included), run through the candidate input and the backup on the plant: every state lies
    in the set propagated for its step. v0 = 0.05 and 0 put negative speeds in the set (the
    set's speed interval straddles 0) and exercise the steps at rest; a = -1 from rest is the
    hold's reversing candidate (the backup then brings the nominal speed up to 0)."""
    rng = np.random.default_rng(19)
    c, G, _ = _filtered_set(rng, np.array([2.0, 1.0, 0.6, v0]))
    u = np.array(u, float)
    sf = SafetyFilter(
        SafetyParams(rest_steps=6),
        NavigationConfig().model,
        NavigationConfig().scene,
        B_W,
    )
    inputs = np.vstack([u, sf.backup_after(c, u)])
    cs, gs = sk.propagate_sets(
        c, G, np.ascontiguousarray(inputs), sk.SetDynamics(B_W, DT, L, sf.limit)
    )
    S = 4000
    X = c + _samples(rng, G.shape[1], S) @ G.T
    assert _inside(c, G, X).all()
    if v0 < 0.5:
        assert (X[:, 3] < 0).any()  # the trap: negative speeds the set allows are sampled
    for j, uj in enumerate(inputs):
        W = _samples(rng, 4, S) * B_W
        X = np.array([step_one(x, uj, DT, L) for x in X]) + W
        assert _inside(cs[j], gs[j], X).all(), f"step {j + 1}: a sampled state left the set"


def test_compiled_certificate_matches_the_numpy_reference():
    rng = np.random.default_rng(7)
    scene = NavigationConfig().scene
    workspace = np.array([-1.0, 11.0, -1.0, 11.0])
    verdicts = []
    for _ in range(30):
        x0 = np.array(
            [rng.uniform(1, 8), rng.uniform(1, 8), rng.uniform(-3, 3), rng.uniform(0, 1.4)]
        )
        c, G, _ = _filtered_set(rng, x0, steps=int(rng.integers(1, 10)))
        u = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)])
        sf = SafetyFilter(SafetyParams(), NavigationConfig().model, scene, B_W)
        inputs = np.ascontiguousarray(np.vstack([u, sf.backup_after(c, u)]))
        cs, gs = sk.propagate_sets(c, G, inputs, sk.SetDynamics(B_W, DT, L, sf.limit))
        ref = propagate_numpy(c, G, inputs, B_W, DT, L, sf.limit)
        dirs = rng.normal(size=(64, 4))
        for j, (cr, Gr) in enumerate(ref):
            # the same set (the column order may differ where Girard's scores tie): the same
            # centre and support function in every direction
            assert np.allclose(cs[j], cr, rtol=0, atol=1e-12)
            h_kernel = np.abs(dirs @ gs[j]).sum(axis=1)
            h_numpy = np.abs(dirs @ Gr).sum(axis=1)
            assert np.allclose(h_kernel, h_numpy, rtol=0, atol=1e-12)
        # an obstacle placed near the braking path, so that both verdicts occur
        j = int(rng.integers(0, len(ref)))
        p = ref[j][0][:2] + rng.normal(0.0, 0.6, 2)
        obstacles = np.array([[p[0], p[1], rng.uniform(0.3, 0.7)]])
        got = sk.propagate_certify(
            c,
            G,
            inputs,
            sk.SetDynamics(B_W, DT, L, sf.limit),
            sk.Geometry(obstacles, 0.3, 0.0, workspace),
        )
        want = certify_numpy(ref, obstacles, 0.3, 0.0, workspace)
        assert got == want
        verdicts.append(got == sk.CERTIFIED)
        # the slacks the override ranks candidates by: the numpy reference's, and positive
        # exactly when certified
        first, rest = sk.propagate_slack(
            c,
            G,
            inputs,
            sk.SetDynamics(B_W, DT, L, sf.limit),
            sk.Geometry(obstacles, 0.3, 0.0, workspace),
        )
        want_first, want_rest = slack_numpy(ref, obstacles, 0.3, 0.0, workspace)
        assert first == pytest.approx(want_first, abs=1e-12)
        assert rest == pytest.approx(want_rest, abs=1e-12)
        assert (first > 0 and rest > 0) == (got == sk.CERTIFIED)
    assert 0 < sum(verdicts) < len(verdicts)


def _filter(**params) -> SafetyFilter:
    cfg = NavigationConfig()
    return SafetyFilter(SafetyParams(**params), cfg.model, cfg.scene, B_W)


def test_override_candidates_respect_the_input_limits():
    rng = np.random.default_rng(11)
    m = NavigationConfig().model
    sf = _filter()
    for _ in range(200):
        c = np.array([2.0, 2.0, rng.uniform(-3, 3), rng.uniform(-0.5, 1.5)])
        u_prev = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)])
        cands = sf.candidates(c, u_prev)
        brake = cands[0]  # first: the braking input of the old override
        assert brake[1] == pytest.approx(min(max(-c[3] / DT, -1.0), 1.0), abs=1e-15)
        assert abs(brake[0]) <= abs(u_prev[0]) and abs(brake[0] - u_prev[0]) <= 0.1 + 1e-15
        for d, a in cands:
            assert abs(d) <= m.delta_max + 1e-15 and abs(d - u_prev[0]) <= m.delta_rate_max + 1e-12
            assert abs(a) <= m.accel_max + 1e-15
        for _, a in cands[1:]:
            assert -0.5 - 1e-12 <= c[3] + DT * a <= m.v_max + 1e-12  # reverse_speed
        assert len({(float(d), float(a)) for d, a in cands}) == len(cands)
    assert len(_filter(choice="brake").candidates(c, u_prev)) == 1
    # reversing is a candidate from rest, not with reverse_speed 0
    rest = np.array([2.0, 2.0, 0.0, 0.0])
    assert min(a for _, a in sf.candidates(rest, np.zeros(2))) < 0
    assert min(a for _, a in _filter(reverse_speed=0.0).candidates(rest, np.zeros(2))) >= 0


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_hold_brings_every_state_of_the_set_to_rest_towards_the_obstacle(side):
    """A set at rest (speed interval [-r_v, r_v]) with an obstacle ahead (side +1) or behind:
    the hold's input moves no sampled state of the set towards it (its next speed is <= 0
    ahead, >= 0 behind: before process noise), where the old braking override leaves states
    of the set creeping towards it."""
    rng = np.random.default_rng(5)
    cfg = NavigationConfig()
    theta = 0.7
    c = np.array([3.0, 3.0, theta, 0.0])
    G = np.diag([0.1, 0.1, 0.05, 0.09])
    o = c[:2] + side * 1.2 * np.array([math.cos(theta), math.sin(theta)])
    scene = cfg.scene.model_copy(update={"obstacles": [[o[0], o[1], 0.5]]})
    sf = SafetyFilter(SafetyParams(), cfg.model, scene, B_W)
    assert sf.robust_target(c, G) == pytest.approx(-side * (0.09 + 0.1))  # r_v + hold_retreat
    cands = sf.candidates(c, np.zeros(2))
    target, v_end = sf.targets([(c, G)])
    ok, u, _ = sf.hold([(c, G)], cands, target, v_end)
    assert ok
    X = c + _samples(rng, 4, 4000) @ G.T
    v_next = np.array([step_one(x, u, DT, L)[3] for x in X])
    assert np.all(side * v_next <= 1e-12)
    brake = sf.candidates(c, np.zeros(2))[0]
    v_brake = np.array([step_one(x, brake, DT, L)[3] for x in X])
    assert np.any(side * v_brake > 0.05)


def test_safety_block_counts_in_the_hash_only_behind_the_filter():
    cfg = NavigationConfig()
    explicit = NavigationConfig(safety=SafetyParams(**SafetyParams().model_dump()))
    assert config_hash(cfg) == config_hash(explicit)
    # without a filtered controller the block changes nothing, so it does not count
    assert config_hash(NavigationConfig(safety=SafetyParams(rest_steps=9))) == config_hash(cfg)
    safe = NavigationConfig(controllers=["smf_mpc", "smf_zono_mpc_safe"])
    for changed in (dict(rest_steps=9), dict(choice="brake"), dict(reverse_speed=0.0)):
        other = safe.model_copy(update={"safety": SafetyParams(**changed)})
        assert config_hash(other) != config_hash(safe)
    spec = NavigationConfig(controllers=[{"name": "mine", "preset": "smf_mpc", "safety": "backup"}])
    brake = spec.model_copy(update={"safety": SafetyParams(choice="brake")})
    assert config_hash(brake) != config_hash(spec)
    assert resolve("smf_mpc", cfg).safety == "none"
    assert resolve("smf_zono_mpc_safe", cfg).safety == "backup"


def _map_random_cell(family: str, scale: int) -> NavigationConfig:
    """The config a stored map_random cell was run with (its meta.json: the map's --set too)."""
    import json

    b = ",".join(f"{v:g}" for v in (0.1 * scale, 0.1 * scale, 0.05 * scale, 0.1 * scale))
    cell = ROOT / "results" / "map_random" / f"type={family},bound=[{b}]"
    meta = json.loads((cell / "meta.json").read_text())
    return NavigationConfig.model_validate(meta["config"])


@pytest.mark.parametrize("plain_name", ["smf_mpc", "smf_zono_mpc"])
def test_filter_turns_a_stored_collision_into_a_safe_trial(plain_name):
    """results/map_random: smf_mpc collides in drift x2, trial 10 (and so does smf_zono_mpc on
    the same trial); behind the filter the same controller on the same scene and noise does
    not."""
    import pandas as pd

    from smfbench.studies.episode import run_episode, trial_scene

    family, scale, trial = "drift", 2, 10
    cell = ROOT / "results" / "map_random" / f"type={family},bound=[0.2,0.2,0.1,0.2]"
    stored = pd.read_parquet(cell / "trials.parquet")
    row = stored[(stored.controller == "smf_mpc") & (stored.trial == trial)].iloc[0]
    assert row.outcome == "collision"
    cfg = _map_random_cell(family, scale)
    tcfg, path, _ = trial_scene(cfg, trial)
    plain, _, _ = run_episode(tcfg, resolve(plain_name, tcfg), trial, path)
    assert plain["outcome"] == "collision" and plain["safety_overrides"] == 0
    safe_ctrl = resolve(f"{plain_name}_safe", tcfg)
    safe, steps, _ = run_episode(tcfg, safe_ctrl, trial, path, keep_steps=True)
    assert safe["outcome"] != "collision" and safe["min_clearance_m"] >= 0.0
    assert safe["safety_overrides"] > 0
    assert int(steps["override"].sum()) == safe["safety_overrides"]
    assert safe["safety_max_run"] <= safe["safety_overrides"]


def test_safety_none_reproduces_the_stored_trial():
    """A controller without the filter reproduces the stored trial (to smfbench check's
    tolerance: the stored map_random differs from today's main in the 12th digit already)."""
    import pandas as pd

    from smfbench.studies.check import DEFAULT_ATOL, DEFAULT_RTOL
    from smfbench.studies.episode import run_episode, trial_scene

    cell = ROOT / "results" / "map_random" / "type=uniform,bound=[0.1,0.1,0.05,0.1]"
    stored = pd.read_parquet(cell / "trials.parquet")
    cfg = _map_random_cell("uniform", 1)
    tcfg, path, _ = trial_scene(cfg, 0)
    rec, _, _ = run_episode(tcfg, resolve("smf_mpc", tcfg), 0, path)
    row = stored[(stored.controller == "smf_mpc") & (stored.trial == 0)].iloc[0]
    assert rec["outcome"] == row["outcome"] and rec["steps"] == row["steps"]
    for col in ("min_clearance_m", "path_length_m", "rmse_pos", "max_deviation_m"):
        assert math.isclose(rec[col], row[col], rel_tol=DEFAULT_RTOL, abs_tol=DEFAULT_ATOL)
    assert rec["safety_overrides"] == 0 and rec["safety_lapse_step"] is None


def test_compiled_candidate_searches_match_a_plain_loop():
    """skernels.first_certified / widest_certified (early stops included) choose what a loop
    over SafetyFilter.certify and the full propagate_slack chooses."""
    rng = np.random.default_rng(23)
    cfg = NavigationConfig()
    workspace = np.array([-1.0, 11.0, -1.0, 11.0])
    found = {"brake certified": 0, "widest is not the brake": 0, "none certified": 0}
    for _ in range(40):
        x0 = np.array([rng.uniform(2, 8), rng.uniform(2, 8), rng.uniform(-3, 3), rng.uniform(0, 1)])
        c, G, _ = _filtered_set(rng, x0, steps=int(rng.integers(1, 8)))
        ahead = c[:2] + rng.uniform(0.6, 1.6) * np.array([math.cos(c[2]), math.sin(c[2])])
        p = ahead + rng.normal(0.0, 0.3, 2)
        scene = cfg.scene.model_copy(update={"obstacles": [[p[0], p[1], rng.uniform(0.3, 0.6)]]})
        sf = SafetyFilter(SafetyParams(), cfg.model, scene, B_W)
        sets = [(c, G)]
        cands = np.array(sf.candidates(c, np.array([rng.uniform(-0.5, 0.5), 0.0])))
        i, _ = sf._search(sk.first_certified, sets, cands)
        want = next((k for k, u in enumerate(cands) if sf.certify(c, G, u)[0]), -1)
        assert i == want
        best, best_rest = -1, -math.inf
        least, least_rest = -1, -math.inf  # certified or not: the least violated tube
        for k, u in enumerate(cands):
            inputs = np.ascontiguousarray(np.vstack([u, sf.backup_after(c, u)]))
            first, rest = sk.propagate_slack(
                c,
                G,
                inputs,
                sk.SetDynamics(B_W, DT, L, sf.limit),
                sk.Geometry(sf.obstacles, 0.3, 0.0, workspace),
            )
            if first > 0 and rest > 0 and rest > best_rest:
                best, best_rest = k, rest
            if rest > least_rest:
                least, least_rest = k, rest
        assert sf._search(sk.widest_certified, sets, cands) == (best, best_rest)
        assert sf._search(sk.widest_certified, sets, cands, 0.0, False) == (least, least_rest)
        if want < 0:  # none certified: the hold applies the least violated one, uncertified
            ok, u, backup = sf.hold(sets, list(cands), 0.0, 0.0)
            assert least >= 0 and not ok and backup is None and np.array_equal(u, cands[least])
        found["brake certified"] += want == 0
        found["widest is not the brake"] += best > 0
        found["none certified"] += want < 0
    assert all(found.values()), found


def test_no_open_loop_certificate_outlasts_the_process_noise_in_a_narrow_space():
    """Trap 1 in numbers (docs/safety.md): the position process noise is additive and feeds
    nothing back, so under any fixed input sequence the truths driven by w = (+-b_x, 0, 0, 0)
    at every step lie exactly k b_x either side of the noiseless one along x. In a workspace
    of free width w along x one of them has left it by step K = ceil(w / (2 b_x)) + 1, whatever
    the inputs and even from a known state: no sound open-loop certificate is that long.
    Checked by brute force on the plant for random input sequences within the limits (a
    witness leaves), against propagate_certify (it refuses every one), and the rest of a few
    steps is certified (the certificate is not vacuous)."""
    rng = np.random.default_rng(23)
    m = NavigationConfig().model
    width = 0.3
    x0, x1 = 3.0 - width / 2, 3.0 + width / 2
    workspace = np.array([x0, x1, 0.0, 10.0])
    no_obstacles = np.zeros((0, 3))
    c = np.array([3.0, 5.0, 0.0, 0.0])  # at rest, heading along x
    G = np.diag([1e-9, 1e-9, 1e-9, 1e-9])  # a known state
    K = math.ceil(width / (2 * B_W[0])) + 1
    limit = 16

    def verdict(inputs: np.ndarray) -> int:
        return sk.propagate_certify(
            c,
            G,
            np.ascontiguousarray(inputs),
            sk.SetDynamics(B_W, DT, L, limit),
            sk.Geometry(no_obstacles, 0.3, 0.0, workspace),
        )

    def certified(inputs: np.ndarray) -> bool:
        return verdict(inputs) == sk.CERTIFIED

    def a_witness_leaves(inputs: np.ndarray) -> bool:
        for sign in (1.0, -1.0):
            x = c.copy()
            for u in inputs:
                x = step_one(x, u, DT, L) + np.array([sign * B_W[0], 0.0, 0.0, 0.0])
                if not x0 <= x[0] <= x1:
                    return True
        return False

    sequences = [np.zeros((K, 2))]  # rest
    for _ in range(200):
        steer = np.clip(
            np.cumsum(rng.uniform(-1, 1, K) * m.delta_rate_max), -m.delta_max, m.delta_max
        )
        accel = rng.uniform(-m.accel_max, m.accel_max, K) * rng.choice([0.0, 0.1, 1.0])
        sequences.append(np.column_stack([steer, accel]))
    for inputs in sequences:
        assert a_witness_leaves(inputs)
        assert not certified(inputs)
    assert certified(np.zeros((3, 2)))  # 3 steps at rest fit
    # at rest the certificate is tight: the witness pushed by +b_x and +b_v at every step
    # (x_k = k b_x + dt b_v k (k - 1) / 2) leaves at the step the certificate first refuses
    x, leaves = c.copy(), 0
    while x0 <= x[0] <= x1:
        x = step_one(x, np.zeros(2), DT, L) + np.array([B_W[0], 0.0, 0.0, B_W[3]])
        leaves += 1
    assert verdict(np.zeros((K, 2))) + 1 == leaves < K
