"""The tube (mpc/tube.py): its rigorous first stage holds every truth the set allows under every
process noise in its box and every input (sampled, the set's vertices and the box's corners
included); the feedback stages are stable, grow no faster than open loop, and are held after j*."""

from __future__ import annotations

import itertools

import numpy as np

from smfbench.mpc import kernels as mk
from smfbench.mpc.tube import (
    InputRows,
    TubeGains,
    feedback_gain,
    hull_half_widths,
    position_reach,
    rate_reachable_box,
    reachable_speed_rows,
    tightened_input_box,
    tube_generators,
    tube_input_rows,
    tube_stage_generators,
)
from smfbench.sets import zonotope as zono
from smfbench.sim.model import step

DT, L, N = 0.1, 0.5, 20
B_W = np.array([0.01, 0.01, 0.005, 0.02])
B_E = np.array([0.1, 0.1, 0.05, 0.1])


def _linearisation(x0: np.ndarray, u: np.ndarray):
    u = np.ascontiguousarray(np.broadcast_to(u, (N, 2)), float)
    return mk.rollout_linearise(np.ascontiguousarray(x0, float), u, np.tan(u[:, 0]), DT, L)


def _tube(G0, x0, u, j_star=5):
    x_nom, A, B = _linearisation(x0, u)
    return tube_generators(
        np.ascontiguousarray(G0),
        x_nom,
        A,
        B,
        B_W,
        hull_half_widths(G0, B_E)[1],
        TubeGains(),
        j_star,
        16,
        DT,
    )


def test_the_first_stage_holds_every_truth_for_every_input_and_noise():
    rng = np.random.default_rng(7)
    for _ in range(20):
        c = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi), rng.uniform(0, 2)])
        G0 = rng.normal(scale=[[0.1], [0.1], [0.05], [0.1]], size=(4, 6))
        u_nom = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-1, 1)])
        pos, _ = _tube(G0, c, u_nom)
        G1 = zono.compact(pos[0])
        signs = np.array(list(itertools.product((-1.0, 1.0), repeat=G0.shape[1])))
        xi = np.vstack([signs, rng.uniform(-1, 1, (400, G0.shape[1]))])
        X = c + xi @ G0.T  # the set's vertices and points inside
        corners = np.array(list(itertools.product((-1.0, 1.0), repeat=4))) * B_W
        for u0 in (u_nom, np.array([rng.uniform(-0.5, 0.5), rng.uniform(-2, 2)])):
            plan = step(c, u0, DT, L)[:2]  # the QP's stage-1 position for input u0
            for W in (corners, rng.uniform(-B_W, B_W, (len(X), 4))):
                Xn = step(X, np.broadcast_to(u0, (len(X), 2)), DT, L)
                Xn = Xn[:, :2] + W[np.arange(len(X)) % len(W), :2]
                dist, _ = zono.point_distance_2d(zono.vertices_2d(np.zeros(2), G1), Xn - plan)
                assert dist.max() <= 1e-9


def test_the_feedback_error_dynamics_are_stable_at_every_speed():
    for v in np.linspace(0.0, 2.5, 11):
        for theta in np.linspace(-np.pi, np.pi, 9):
            _, A, B = _linearisation(np.array([0.0, 0.0, theta, v]), np.zeros(2))
            Acl = A[1] + B[1] @ feedback_gain(theta, TubeGains())
            assert np.abs(np.linalg.eigvals(Acl)).max() <= 1.0 + 1e-12


def test_the_tube_is_held_after_j_star_and_feedback_keeps_it_inside_the_open_loop_one():
    G0 = np.diag([0.1, 0.1, 0.05, 0.1])
    x0, u = np.array([0.0, 0.0, 0.3, 1.0]), np.array([0.0, 0.2])
    held, reach = _tube(G0, x0, u, j_star=5)
    assert np.array_equal(held[5:], np.broadcast_to(held[4], held[5:].shape))
    assert np.all(reach[0] == 0.0) and np.all(reach[5:] == reach[4])
    fed, _ = _tube(G0, x0, u, j_star=N)
    x_nom, A, B = _linearisation(x0, u)
    from smfbench.mpc.zkernels import propagate_generators

    free = propagate_generators(G0, True, x_nom, A, zono.from_box(np.zeros(4), B_W)[1], 16, DT)
    h = np.array([np.cos(0.3), np.sin(0.3)])  # along the heading: where the speed error goes
    along_fed = np.abs(np.einsum("i,kim->km", h, fed)).sum(axis=1)
    along_free = np.abs(np.einsum("i,kim->km", h, free)).sum(axis=1)
    assert np.isclose(along_fed[0], along_free[0])  # the same rigorous first stage
    assert along_fed[-1] < along_free[-1]


def test_outside_the_wall_discs_the_centre_keeps_inside_the_workspace():
    """Every point whose distance from each wall disc's centre is at least its radius plus
    r_vehicle (the QP's required distance without the safety margin) lies inside the
    workspace, and points 1 cm inside every edge pass (brute force on a grid)."""
    from smfbench.mpc.workspace import wall_discs

    ws, rv = ((-1.0, 11.0), (-1.0, 11.0)), 0.3
    walls = wall_discs(ws, rv)
    xs = np.linspace(-1.5, 11.5, 521)
    X, Y = np.meshgrid(xs, xs)
    P = np.stack([X.ravel(), Y.ravel()], axis=1)
    d = np.linalg.norm(P[:, None, :] - walls[None, :, :2], axis=2) - (walls[None, :, 2] + rv)
    outside = np.all(d >= 0.0, axis=1)
    inside = (P[:, 0] >= -1) & (P[:, 0] <= 11) & (P[:, 1] >= -1) & (P[:, 1] <= 11)
    assert not np.any(outside & ~inside)
    well_inside = (np.abs(P - 5.0) <= 5.99).all(axis=1)
    assert np.all(outside[well_inside])


def test_the_replanner_plans_again_after_being_blocked_for_its_patience():
    from types import SimpleNamespace

    from smfbench.config import NavigationConfig
    from smfbench.studies.replan import Replanner

    cfg = NavigationConfig()
    rp = Replanner.for_config(cfg)
    assert rp.patience == round(cfg.mpc.replan_after_s / cfg.model.dt)
    from smfbench.sim.planner import ReferencePath

    blocked = SimpleNamespace(last_sol=None, st=None)  # no QP solution: blocked
    moving = np.array([1.0, 1.0, 0.0, 0.5])
    obstacles = np.asarray(cfg.scene.obstacles, float).reshape(-1, 3)
    far = np.hypot(*(obstacles[:, :2] - moving[:2]).T) - obstacles[:, 2]
    assert far.min() > 1.5  # the path below passes no obstacle: only the patience re-plans
    path = ReferencePath(np.array([moving[:2], moving[:2] + [0.3, 0.0]]))
    for _ in range(rp.patience - 1):
        assert rp.update(path, blocked, moving, 0.2) is path
    new = rp.update(path, blocked, moving, 0.2)
    assert new is not path and rp.count == 1 and rp.stuck == 0
    assert np.allclose(new.point(0.0), moving[:2])  # planned from the estimate
    inside = np.array([*np.asarray(cfg.scene.obstacles[0][:2]), 0.0, 0.0])
    for _ in range(rp.patience):  # from inside an obstacle no path: the old one is kept
        kept = rp.update(new, blocked, inside, 0.2)
    assert kept is new and rp.count == 1


def _gap_scene():
    """A config whose only obstacle sits 0.55 m (edge) beside a straight reference."""
    from smfbench.config import NavigationConfig

    cfg = NavigationConfig()
    scene = cfg.scene.model_copy(update={"obstacles": [[5.0, 1.0, 0.45]]})
    return cfg.model_copy(update={"scene": scene})


def test_the_replanner_plans_again_at_once_when_the_margin_outgrows_the_reference():
    """A reference 0.55 m from an obstacle's edge: room for r + safety (0.5 m) but not for a
    margin of 0.2 on top, so a margin of 0.2 re-plans at once (no patience), around it with
    the margin's room; a margin of 0.03 (within ROOM_GROWTH) does not; a re-plan is not asked
    again for the same margin."""
    from types import SimpleNamespace

    from smfbench.sim.planner import ReferencePath
    from smfbench.studies.replan import Replanner, too_close

    cfg = _gap_scene()
    obstacles = np.asarray(cfg.scene.obstacles, float)
    free = SimpleNamespace(last_sol=SimpleNamespace(found=True, z=np.zeros(4)), st=None)
    free.st = SimpleNamespace(s0=0, ns=4)  # no slack active: never blocked
    path = ReferencePath(np.array([[1.0, 0.0], [9.0, 0.0]]))
    at = np.array([1.0, 0.0, 0.0, 1.0])
    room = cfg.scene.vehicle_radius + cfg.scene.safety_margin
    assert too_close(path, 0.0, 8.0, obstacles, room + 0.2)
    assert not too_close(path, 0.0, 8.0, obstacles, room)
    assert not too_close(path, 0.0, 2.0, obstacles, room + 0.2)  # not within reach yet
    rp = Replanner.for_config(cfg)
    rp.ahead = 8.0
    assert rp.update(path, free, at, 0.03) is path and rp.count == 0
    new = rp.update(path, free, at, 0.2)
    assert new is not path and rp.count == 1
    s = np.linspace(0.0, new.length, 400)
    pts = new.point(s)
    edge = np.hypot(*(pts - obstacles[0, :2]).T) - obstacles[0, 2]
    # the new reference keeps the margin's room (up to the planner's grid resolution)
    assert edge.min() >= room + 0.2 - cfg.scene.planner_resolution
    assert rp.update(path, free, at, 0.2) is path and rp.count == 1  # asked once per margin


def test_the_tubes_position_reach_is_the_radius_of_its_widest_stage_up_to_the_sampling():
    """Brute force over every vertex (2^m sign vectors): the largest distance R of a stage's
    position zonotope from its centre satisfies R <= reach <= R / cos(pi / 32)."""
    import itertools
    import math
    from types import SimpleNamespace

    from smfbench.mpc.sqp import REACH_DIRECTIONS, SQPController

    rng = np.random.default_rng(4)
    for _ in range(20):
        pos = rng.normal(size=(5, 2, 6)) * rng.uniform(0.01, 0.5, size=(5, 1, 6))
        signs = np.array(list(itertools.product((-1.0, 1.0), repeat=6)))  # (64, 6)
        radius = np.hypot(*np.einsum("jkm,vm->jvk", pos, signs).transpose(2, 0, 1)).max()
        holder = SimpleNamespace(tube_position=pos)
        reach = SQPController.position_reach(holder)
        assert radius - 1e-12 <= reach <= radius / math.cos(math.pi / (2 * REACH_DIRECTIONS))


def test_the_stored_maps_tube_table_recounts_from_its_trials_and_causes():
    """REPORT.md's tube table of results/map_random against a recount from the stored trials
    and causes: one row per bounded cell (uniform, bias, drift, adversarial x 3 bounds), the
    tube controller against smf_zono_mpc, arrivals and unsafe outcomes counted by hand."""
    import pandas as pd

    from smfbench.analysis.map_frames import tube_frame
    from smfbench.store.loading import load_map

    from conftest import ROOT

    m = load_map(ROOT / "results" / "map_random")
    df = tube_frame(m)
    assert set(zip(df["tube"], df["base"], strict=True)) == {("smf_tube_mpc", "smf_zono_mpc")}
    assert sorted(set(df["x"])) == ["adversarial", "bias", "drift", "uniform"] and len(df) == 12
    for r in df.itertuples():
        (cell,) = [c for c in m.cells if c.x == r.x and c.y == r.y]
        t = cell.study.trials
        wide = t.pivot(index="trial", columns="controller", values="success").astype(bool)
        a, b = wide["smf_tube_mpc"], wide["smf_zono_mpc"]
        assert (r.tube_reached, r.base_reached) == (int(a.sum()), int(b.sum()))
        assert (r.tube_only, r.base_only) == (int((a & ~b).sum()), int((b & ~a).sum()))
        unsafe = t[t["outcome"].isin(["collision", "out_of_bounds"])]["controller"]
        assert r.tube_unsafe == int((unsafe == "smf_tube_mpc").sum())
        assert r.base_unsafe == int((unsafe == "smf_zono_mpc").sum())
        causes = pd.read_parquet(cell.study.path / "causes.parquet")
        own = causes[causes["controller"] == "smf_zono_mpc"]
        assert r.base_speed_underestimated == int((own["cause"] == "speed_underestimated").sum())


def test_the_tube_frontier_joins_frontier_random_on_the_same_trials():
    """results/frontier_random_tube ran the tube presets on frontier_random's trials: the same
    scenes cell by cell, so the joint table ranks all ten controllers on paired trials; each
    controller's choice there is the one its own frontier makes (a choice does not depend on
    the other controllers), and the best per setting has the most held-out arrivals."""
    import pandas as pd

    from smfbench.analysis import map_frames as fr
    from smfbench.store import pairing
    from smfbench.store.loading import load_map, value_label

    from conftest import ROOT

    a = load_map(ROOT / "results" / "frontier_random")
    b = load_map(ROOT / "results" / "frontier_random_tube")
    assert pairing.same_trials(a, b) and not pairing.same_trials(b, a)
    cells = {(value_label(c.x), float(c.y)): c for c in a.cells}
    for c in b.cells:
        mine = cells[(value_label(c.x), float(c.y))]
        s_a, s_b = (pd.read_parquet(x.study.path / "scenes.parquet") for x in (mine, c))
        pd.testing.assert_frame_equal(s_a, s_b)
    joint = fr.at_budget(pairing.joined(a, b))
    for source in (a, b):
        own = fr.at_budget(source)
        cols = ["budget", "setting", "controller", "scale", "arrivals", "collisions"]
        got = joint[joint["controller"].isin(source.controllers)][cols]
        pd.testing.assert_frame_equal(
            got.sort_values(cols[:3]).reset_index(drop=True),
            own[cols].sort_values(cols[:3]).reset_index(drop=True),
            check_dtype=False,  # a controller with no scale chosen somewhere makes it float
        )
    for (_, _), g in joint.groupby(["budget", "setting"]):
        assert (
            g["arrival_rate"].max() == g[g["controller"] == g["best"].iloc[0]]["arrival_rate"].max()
        )


def test_the_guarantee_leaders_are_each_sides_most_arriving_set_based_choice():
    """guarantee_leaders on the joined frontier: per setting, each side's arrival rate is the
    largest among that side's with_guarantee rows, and the discordant counts recount from the
    stored held-out trials (odd indices) of the two chosen points."""
    from smfbench.analysis import map_frames as fr
    from smfbench.store import pairing
    from smfbench.store.loading import load_map

    from conftest import ROOT

    a = load_map(ROOT / "results" / "frontier_random")
    b = load_map(ROOT / "results" / "frontier_random_tube")
    m = pairing.joined(a, b)
    kept = fr.with_guarantee(m)
    kept = kept[(kept["budget"] == 0.01) & kept["scale"].notna()]
    df = fr.guarantee_leaders(m, 0.01, b.controllers, a.controllers)
    assert len(df) == 6
    trials = m.setting_trials()
    for r in df.itertuples():
        g = kept[kept["setting"] == r.setting]
        assert r.a_rate == g[g["controller"].isin(b.controllers)]["arrival_rate"].max()
        assert r.b_rate == g[g["controller"].isin(a.controllers)]["arrival_rate"].max()
        t = trials[(trials["setting"] == r.setting) & (trials["trial"] % 2 == 1)]
        win = {}
        for name, scale in ((r.a, r.a_scale), (r.b, r.b_scale)):
            s = t[(t["controller"] == name) & (t["scale"] == scale)]
            win[name] = s.set_index("trial")["success"].astype(bool)
        x, y = win[r.a], win[r.b]
        assert (r.a_only, r.b_only) == (int((x & ~y).sum()), int((y & ~x).sum()))


def test_the_compiled_error_box_and_input_box_equal_their_numpy_expressions_bit_for_bit():
    """hull_half_widths and tightened_input_box against the numpy they replace (pairwise row
    sums over 1-20 generators, reaches above and below the bound, NaN propagated)."""
    rng = np.random.default_rng(11)
    bound = np.array([0.5, 2.0])
    for m in (1, 3, 8, 9, 16, 20):
        for _ in range(20):
            G = rng.normal(scale=rng.choice([0.01, 0.1, 1.0]), size=(4, m))
            b = rng.uniform(0.0, 0.5, 4)
            hull, e_half = hull_half_widths(G, b)
            np.testing.assert_array_equal(hull, np.abs(G).sum(axis=1))
            np.testing.assert_array_equal(e_half, np.minimum(np.abs(G).sum(axis=1), b))
            assert hull[3] == np.abs(G[3]).sum()  # the speed's radius, as a row sum
    for Nc in (1, 2, 10):
        for _ in range(50):
            reach = rng.uniform(0.0, 2.5, (N, 2)) * rng.choice([0.1, 1.0])
            if rng.uniform() < 0.2:
                reach[rng.integers(N), rng.integers(2)] = np.nan
            r = reach[:Nc].copy()
            r[Nc - 1] = reach[Nc - 1 :].max(axis=0)
            expected = np.maximum(bound - r, 0.2 * bound).ravel()
            np.testing.assert_array_equal(tightened_input_box(reach, bound, 0.2, Nc), expected)
    G = rng.normal(size=(4, 5))
    G[2, 1] = np.nan
    assert np.isnan(hull_half_widths(G, np.full(4, 0.1))[1][2])


def test_the_compiled_position_reach_equals_its_numpy_expression_bit_for_bit():
    """position_reach against the einsum it replaces (pairwise sums over 1-40 generators, zero
    stages, scales apart, held stages repeated as the tube holds them, copies that differ in
    the sign of a zero only, NaN propagated as numpy's max, in a held stage too)."""
    from smfbench.mpc.sqp import _REACH_NORMALS

    rng = np.random.default_rng(13)
    for _ in range(2000):
        n, m = int(rng.integers(1, 25)), int(rng.integers(1, 40))
        pos = rng.normal(size=(n, 2, m)) * rng.choice([1e-3, 1.0, 10.0])
        if rng.uniform() < 0.2:
            pos[rng.integers(n)] = 0.0
        if rng.uniform() < 0.5:  # stages from j* on hold the last one grown
            j = int(rng.integers(n))
            pos[j:] = pos[j]
            if rng.uniform() < 0.3:
                pos[j:, :, 0] = 0.0
                pos[-1, 0, 0] = -0.0
        support = np.abs(np.einsum("dk,jkm->jdm", _REACH_NORMALS, pos)).sum(axis=2)
        assert position_reach(pos, _REACH_NORMALS) == support.max()
    pos[0, 1, 0] = np.nan
    assert np.isnan(position_reach(pos, _REACH_NORMALS))
    held = np.repeat(rng.normal(size=(1, 2, 6)), 8, axis=0)
    held[5:, 1, 2] = np.nan  # a NaN in the held stages: never skipped as "the same"
    assert np.isnan(position_reach(held, _REACH_NORMALS))


def test_the_tube_input_rows_are_the_three_boxes_written_in_place():
    """tube_input_rows writes the box of tightened_input_box, made reachable by
    rate_reachable_box, into the input box rows, and reachable_speed_rows' bounds into the
    speed rows; every other row as it was."""
    rng = np.random.default_rng(17)
    bound, Nc, rate = np.array([0.5, 2.0]), 10, 0.05
    u_of_stage = np.minimum(np.arange(N), Nc - 1).astype(np.int64)
    rows = InputRows(bound, 0.2, rate, 1.5, DT, 7, 7 + 3 * Nc, Nc, u_of_stage)
    for _ in range(200):
        reach = rng.uniform(0.0, 2.5, (N, 2)) * rng.choice([0.1, 1.0])
        delta_prev, v0, v_lo = rng.uniform(-0.5, 0.5), rng.uniform(-1.5, 1.5), -0.3
        lo, hi = rng.normal(size=7 + 3 * Nc + N + 5), rng.normal(size=7 + 3 * Nc + N + 5)
        lo0, hi0 = lo.copy(), hi.copy()
        tube_input_rows(reach, delta_prev, v0, v_lo, lo, hi, rows)
        b = rate_reachable_box(tightened_input_box(reach, bound, 0.2, Nc), delta_prev, rate)
        s_lo, s_hi = reachable_speed_rows(b, u_of_stage, v0, v_lo, 1.5, DT)
        box, speed = slice(7, 7 + 2 * Nc), slice(7 + 3 * Nc, 7 + 3 * Nc + N)
        np.testing.assert_array_equal(lo[box], -b)
        np.testing.assert_array_equal(hi[box], b)
        np.testing.assert_array_equal(lo[speed], s_lo)
        np.testing.assert_array_equal(hi[speed], s_hi)
        rest = np.ones(lo.size, bool)
        rest[box] = rest[speed] = False
        np.testing.assert_array_equal(lo[rest], lo0[rest])
        np.testing.assert_array_equal(hi[rest], hi0[rest])


def _chain_feasible(b: np.ndarray, delta_prev: float, rate: float) -> bool:
    """Whether some steering sequence keeps to the boxes b[0::2] and the rate limit (an LP)."""
    from scipy.optimize import linprog

    n = len(b) // 2
    A, ub = [], []
    for j in range(n):  # |d_j - d_{j-1}| <= rate, d_{-1} = delta_prev
        row = np.zeros(n)
        row[j] = 1.0
        if j:
            row[j - 1] = -1.0
        prev = 0.0 if j else delta_prev
        A += [row, -row]
        ub += [rate + prev, rate - prev]
    res = linprog(np.zeros(n), A_ub=np.array(A), b_ub=np.array(ub),
                  bounds=[(-h, h) for h in b[0::2]], method="highs")  # fmt: skip
    return res.status == 0


def test_the_steering_box_is_widened_only_where_the_rate_limit_cannot_reach_it():
    """rate_reachable_box against an LP: the widened boxes always admit a steering sequence,
    a box the limit could already reach is kept, and a widened one is the narrowest that
    does (1e-6 less and the LP has no solution)."""
    rng = np.random.default_rng(5)
    rate, widened = 0.1, 0
    for _ in range(300):
        Nc = int(rng.integers(1, 11))
        b = np.empty(2 * Nc)
        b[0::2] = rng.uniform(0.0, 0.5, Nc) * rng.choice([0.2, 1.0])
        b[1::2] = rng.uniform(0.2, 1.0, Nc)
        delta_prev = rng.uniform(-0.5, 0.5)
        out = rate_reachable_box(b, delta_prev, rate)
        assert _chain_feasible(out, delta_prev, rate)
        np.testing.assert_array_equal(out[1::2], b[1::2])
        if _chain_feasible(b, delta_prev, rate):
            continue
        grown = np.flatnonzero(out[0::2] > b[0::2])
        assert grown.size
        widened += 1
        for j in grown:
            tighter = out.copy()
            tighter[2 * j] -= 1e-6
            assert not _chain_feasible(tighter, delta_prev, rate)
    assert widened > 30


def test_the_speed_rows_follow_the_tightened_accelerations_and_stay_feasible():
    """reachable_speed_rows: with the whole acceleration bound it gives sqp's
    reachable_speed_bounds (to rounding); with tightened boxes a speed far outside [v_min,
    v_max] still has accelerations within the boxes that meet every row (an LP)."""
    from scipy.optimize import linprog

    from smfbench.config import NavigationConfig
    from smfbench.mpc.problem import MPCWeights
    from smfbench.mpc.sqp import reachable_speed_bounds

    w = MPCWeights.from_config(NavigationConfig())
    u_of_stage = np.minimum(np.arange(w.N), w.Nc - 1).astype(np.int64)
    full = np.tile([w.delta_max, w.accel_max], w.Nc)
    rng = np.random.default_rng(9)
    for v0 in rng.uniform(-3.0, 4.0, 50):
        lo, hi = reachable_speed_rows(full, u_of_stage, v0, w.v_min, w.v_max, w.dt)
        ref_lo, ref_hi = reachable_speed_bounds(v0, w)
        np.testing.assert_allclose(lo, ref_lo, rtol=0, atol=1e-12)
        np.testing.assert_allclose(hi, ref_hi, rtol=0, atol=1e-12)
        b = full.copy()
        b[1::2] = w.accel_max * rng.uniform(0.2, 1.0, w.Nc)
        lo, hi = reachable_speed_rows(b, u_of_stage, v0, w.v_min, w.v_max, w.dt)
        # v_{k+1} = v0 + dt sum_{i<=k} a_{u(i)}: rows lo_k <= v_{k+1} <= hi_k, |a_j| <= b_a(j)
        M = np.zeros((w.N, w.Nc))
        for k in range(w.N):
            for i in range(k + 1):
                M[k, u_of_stage[i]] += w.dt
        res = linprog(np.zeros(w.Nc), A_ub=np.vstack([M, -M]),
                      b_ub=np.concatenate([hi - v0, v0 - lo]),
                      bounds=[(-h, h) for h in b[1::2]], method="highs")  # fmt: skip
        assert res.status == 0, v0


def test_a_tube_plan_exists_when_reversing_fast_with_the_steering_at_its_limit(monkeypatch):
    """The falsifier's counterexample (results/falsify_random_tube, bound 0.1): reversing below
    the speed floor with the steering at its bound, the tube's tightened boxes left the QP no
    solution, and the stale plan's last input (reversing harder) was held until the vehicle
    left the workspace. With the boxes made reachable the QP solves; without, it does not."""
    from smfbench.config import NavigationConfig
    from smfbench.mpc import fused
    from smfbench.mpc import tube as tube_module
    from smfbench.mpc.controllers import resolve
    from smfbench.mpc.problem import MPCWeights
    from smfbench.mpc.sqp import SQPController

    cfg = NavigationConfig()
    w = MPCWeights.from_config(cfg)
    obs = np.asarray(cfg.scene.obstacles, float)
    x_hat = np.array([5.0, 0.0, 0.0, -0.8])
    G = np.diag([0.05, 0.05, 0.2, 0.05])  # a wide heading: the feedback's reach is large
    u_prev = np.array([w.delta_max, 0.0])
    ref = np.column_stack(
        [np.linspace(5.1, 7.0, w.N), np.zeros(w.N), np.zeros(w.N), np.full(w.N, 0.5)]
    )

    def plan():
        ctrl = resolve("smf_tube_mpc", cfg)
        sq = SQPController(w, ctrl, obs, cfg.mpc, B_W, np.diag(B_W**2), B_E)
        return sq.control(x_hat, G @ G.T, u_prev, ref, G)

    assert not plan().qp_failed

    def old_rules(reach, delta_prev, v0, v_lo, lo, hi, rows):
        """The rows before the fix: the tightened box as it is, the speed rows relaxed by the
        whole acceleration bound."""
        b = tightened_input_box(reach, rows.bound, rows.keep, rows.Nc)
        lo[rows.row_ubox : rows.row_ubox + b.size], hi[rows.row_ubox : rows.row_ubox + b.size] = (
            -b,
            b,
        )
        full = np.tile(rows.bound, rows.Nc)
        s_lo, s_hi = reachable_speed_rows(full, rows.u_of_stage, v0, v_lo, rows.v_max, rows.dt)
        speed = slice(rows.row_speed, rows.row_speed + s_lo.size)
        lo[speed], hi[speed] = s_lo, s_hi

    monkeypatch.setattr(tube_module, "tube_input_rows", old_rules)
    # the rows are the tube's Python call site's: the one-call build (mpc/fused.py) compiles
    # tube_input_rows in, so the old rules go through the kernels one by one
    monkeypatch.setattr(fused, "ENABLED", False)
    assert plan().qp_failed


def test_the_stage_generators_are_the_hull_the_tube_and_the_speed_floor_bit_for_bit():
    """tube_stage_generators (the control step's one call) against hull_half_widths, then
    tube_generators with E's half-widths, then Python's min(v_min, -(r_v + eps)): equal to the
    bit, with the floor on either side of v_min and a NaN speed half-width."""
    rng = np.random.default_rng(12)
    for i in range(60):
        c = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi), rng.uniform(-1, 2)])
        G0 = rng.normal(scale=[[0.1], [0.1], [0.05], [rng.uniform(0.01, 1)]], size=(4, 6))
        if i == 0:
            G0[3, 0] = np.nan
        x_nom, A, B = _linearisation(c, np.array([rng.uniform(-0.4, 0.4), rng.uniform(-1, 1)]))
        v_min, eps, j_star = float(rng.uniform(-1, 0)), 0.01, int(rng.integers(1, N))
        args = (x_nom, A, B, B_W)
        pos, reach, floor = tube_stage_generators(
            G0, B_E, *args, TubeGains(), j_star, 16, DT, v_min, eps
        )
        hull, e_half = hull_half_widths(G0, B_E)
        pos0, reach0 = tube_generators(G0, *args, e_half, TubeGains(), j_star, 16, DT)
        assert pos.tobytes() == pos0.tobytes() and reach.tobytes() == reach0.tobytes()
        want = min(v_min, -(float(hull[3]) + eps))
        assert np.array(floor).tobytes() == np.array(want).tobytes()
