"""Tests of smfbench.sim.planner: A* paths against geometry, ReferencePath against brute force."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from smfbench.sim import planner
from smfbench.sim.planner import ReferencePath, segment_clearance, shortest_path

SCENE_OBSTACLES = np.array(
    [(2.5, 2.9, 0.5), (4.6, 4.1, 0.5), (5.5, 7.0, 0.6), (7.8, 7.2, 0.5), (9.0, 9.5, 0.4)]
)
SCENE_WORKSPACE = ((-1.0, 11.0), (-1.0, 11.0))
SCENE_INFLATE = 0.3 + 0.2  # vehicle radius + safety margin, m


def polyline_length(p: np.ndarray) -> float:
    """Total length of a polyline (m, 2), m."""
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def dense_min_clearance(p: np.ndarray, obstacles: np.ndarray, inflate: float) -> float:
    """Smallest ||q - o_j|| - (r_j + inflate) over 400 samples q per segment of p (m, 2), m."""
    t = np.linspace(0.0, 1.0, 400)[:, None, None]
    q = (p[:-1] + t * (p[1:] - p[:-1])).reshape(-1, 2)
    d = np.linalg.norm(q[:, None, :] - obstacles[None, :, :2], axis=-1)
    return float(np.min(d - obstacles[:, 2] - inflate))


def tangent_arc_tangent_length(s: np.ndarray, g: np.ndarray, o: np.ndarray, rad: float) -> float:
    """Shortest path length from s to g around one disc (o, rad) that blocks the straight line."""
    vs, vg = s - o, g - o
    ds, dg = np.linalg.norm(vs), np.linalg.norm(vg)
    angle = math.acos(float(vs @ vg) / (ds * dg))
    arc = angle - math.acos(rad / ds) - math.acos(rad / dg)
    assert arc > 0.0, "the disc must block the straight segment for this formula"
    return math.sqrt(ds**2 - rad**2) + math.sqrt(dg**2 - rad**2) + rad * arc


@pytest.mark.parametrize(
    ("centre", "r", "inflate"),
    [
        ((5.0, 0.3), 1.0, 0.5),
        ((5.0, 0.0), 1.2, 0.3),
        ((3.0, -0.6), 0.8, 0.5),
        ((6.5, 0.2), 2.0, 0.0),
    ],
)
def test_one_circle_path_is_within_a_few_percent_of_the_tangent_arc_path(
    centre: tuple[float, float], r: float, inflate: float
) -> None:
    s, g = np.array([0.0, 0.0]), np.array([10.0, 0.0])
    obs = np.array([[*centre, r]])
    path = shortest_path(s, g, obs, inflate, ((-1.0, 11.0), (-5.0, 5.0)))
    exact = tangent_arc_tangent_length(s, g, np.array(centre), r + inflate)
    length = polyline_length(path)
    assert exact * (1 - 1e-12) <= length <= 1.02 * exact, (length, exact)


def test_clear_straight_segment_is_returned_as_is() -> None:
    obs = np.array([[5.0, 3.0, 1.0]])
    path = shortest_path([0.0, 0.0], [10.0, 0.0], obs, 0.5, ((-1.0, 11.0), (-5.0, 5.0)))
    np.testing.assert_array_equal(path, [[0.0, 0.0], [10.0, 0.0]])


def test_scene_path_keeps_clearance_and_ends_exactly_at_start_and_goal() -> None:
    start, goal = np.array([0.0, 0.0]), np.array([10.0, 10.0])
    path = shortest_path(start, goal, SCENE_OBSTACLES, SCENE_INFLATE, SCENE_WORKSPACE)
    assert path.ndim == 2 and path.shape[1] == 2 and np.isfinite(path).all()
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_array_equal(path[-1], goal)
    assert dense_min_clearance(path, SCENE_OBSTACLES, SCENE_INFLATE) >= -1e-12
    exact = segment_clearance(path[:-1], path[1:], SCENE_OBSTACLES[:, :2])
    assert np.all(exact >= SCENE_OBSTACLES[:, 2] + SCENE_INFLATE)
    assert math.hypot(10.0, 10.0) <= polyline_length(path) <= 1.05 * math.hypot(10.0, 10.0)


@pytest.mark.parametrize("seed", range(6))
def test_random_scenes_keep_clearance_with_exact_endpoints(seed: int) -> None:
    rng = np.random.default_rng(seed)
    obs = np.column_stack([rng.uniform(1.0, 9.0, (12, 2)), rng.uniform(0.2, 0.8, 12)])
    inflate = 0.4
    start, goal = np.array([-0.5, -0.5]), np.array([10.5, 10.5])
    try:
        path = shortest_path(start, goal, obs, inflate, SCENE_WORKSPACE, 0.1)
    except ValueError as err:  # a random scene may wall the goal off; then A* must agree
        assert "no path" in str(err)
        return
    np.testing.assert_array_equal(path[[0, -1]], [start, goal])
    assert dense_min_clearance(path, obs, inflate) >= -1e-12
    assert polyline_length(path) >= float(np.linalg.norm(goal - start))


def _python_search(free, h, i0, i1, cols, edge_ok) -> np.ndarray:
    """planner._grid_search by the Python A* (the reference of the compiled kernels.astar)."""
    return np.asarray(planner._astar(free.tolist(), h.tolist(), i0, i1, cols, edge_ok), np.int64)


def test_compiled_astar_plans_the_python_astars_paths(monkeypatch) -> None:
    """Random scenes (dense ones that wall the goal off too, start and goal cells next to an
    obstacle, several resolutions) and the random-scene map's drawn scenes: the same path (or
    the same error) with kernels.astar as with planner._astar, every coordinate to the bit."""
    from smfbench.config import load_navigation
    from smfbench.sim import scenes

    cases = []
    rng = np.random.default_rng(7)
    for _ in range(40):
        k = int(rng.integers(1, 25))
        obs = np.column_stack([rng.uniform(0.0, 10.0, (k, 2)), rng.uniform(0.1, 0.9, k)])
        start, goal = rng.uniform(-1.0, 11.0, 2), rng.uniform(-1.0, 11.0, 2)
        res = float(rng.choice([0.05, 0.1, 0.23]))
        cases.append((start, goal, obs, float(rng.uniform(0.0, 0.5)), SCENE_WORKSPACE, res))
    a = np.arange(12) * np.pi / 6
    ring = np.column_stack([5 + 2 * np.cos(a), 5 + 2 * np.sin(a), np.full(12, 0.6)])
    cases.append((np.zeros(2), np.full(2, 5.0), ring, 0.2, SCENE_WORKSPACE, 0.05))  # walled off
    cfg = load_navigation(Path(__file__).resolve().parents[1] / "configs" / "map_random.yaml")
    for trial in range(4):
        drawn = scenes.generate(cfg.scene, cfg.seed, trial)
        sc = cfg.scene
        inflate = sc.vehicle_radius + sc.safety_margin
        cases.append((drawn.start[:2], drawn.goal, drawn.obstacles, inflate, sc.workspace, 0.05))

    def plans():
        out = []
        for case in cases:
            try:
                out.append(shortest_path(*case))
            except ValueError as err:
                out.append(str(err))
        return out

    fast = plans()
    monkeypatch.setattr(planner, "_grid_search", _python_search)
    slow = plans()
    paths = 0
    for a, b in zip(fast, slow, strict=True):
        if isinstance(b, str):
            assert a == b
        else:
            np.testing.assert_array_equal(a, b)
            paths += len(b) > 2
    assert paths >= 10 and any(isinstance(b, str) and "no path" in b for b in slow)


def test_start_or_goal_just_outside_an_obstacle_is_allowed() -> None:
    obs = np.array([[5.0, 0.0, 1.0]])
    start = np.array([5.0 - 1.5 - 1e-9, 0.0])  # clearance 1e-9 m from the inflated circle
    path = shortest_path(start, [10.0, 0.0], obs, 0.5, ((-1.0, 11.0), (-5.0, 5.0)))
    np.testing.assert_array_equal(path[0], start)
    assert dense_min_clearance(path, obs, 0.5) >= -1e-12


def test_no_path_raises_value_error() -> None:
    a = np.arange(12) * np.pi / 6
    ring = np.column_stack([5 + 2 * np.cos(a), 5 + 2 * np.sin(a), np.full(12, 0.6)])
    with pytest.raises(ValueError, match="no path"):
        shortest_path([0.0, 0.0], [5.0, 5.0], ring, 0.2, SCENE_WORKSPACE)
    wall = np.array([[x, 5.0, 0.5] for x in np.arange(-1.0, 11.5, 0.8)])
    with pytest.raises(ValueError, match="no path"):
        shortest_path([0.0, 0.0], [10.0, 10.0], wall, 0.1, SCENE_WORKSPACE)


def test_start_or_goal_inside_an_inflated_obstacle_raises_naming_which() -> None:
    with pytest.raises(ValueError, match=r"start .* inside obstacle 0"):
        shortest_path([2.5, 2.2], [10.0, 10.0], SCENE_OBSTACLES, SCENE_INFLATE, SCENE_WORKSPACE)
    with pytest.raises(ValueError, match=r"goal .* inside obstacle 4"):
        shortest_path([0.0, 0.0], [9.0, 8.7], SCENE_OBSTACLES, SCENE_INFLATE, SCENE_WORKSPACE)
    with pytest.raises(ValueError, match="outside the workspace"):
        shortest_path([-2.0, 0.0], [10.0, 10.0], SCENE_OBSTACLES, SCENE_INFLATE, SCENE_WORKSPACE)


U_TURN = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0], [0.0, 4.0]])


def test_reference_path_arc_length_points_and_headings() -> None:
    ref = ReferencePath(U_TURN)
    assert ref.length == pytest.approx(10.0, abs=1e-15)
    np.testing.assert_allclose(ref.point(4.5), [3.0, 1.5])
    np.testing.assert_allclose(
        ref.point(np.array([0.0, 3.0, 7.0, 10.0, 12.0, -1.0])),
        [[0, 0], [3, 0], [3, 4], [0, 4], [0, 4], [0, 0]],
    )
    heading = ref.heading(np.array([0.0, 1.0, 3.0, 5.0, 7.0, 9.0, 10.0]))
    np.testing.assert_allclose(heading, [0, 0, np.pi / 2, np.pi / 2, np.pi, np.pi, np.pi])
    assert isinstance(ref.heading(1.0), float)


def test_heading_matches_segment_directions_at_segment_midpoints() -> None:
    rng = np.random.default_rng(5)
    pts = np.cumsum(rng.normal(size=(30, 2)), axis=0)
    ref = ReferencePath(pts)
    s_nodes = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    d = np.diff(pts, axis=0)
    np.testing.assert_allclose(
        ref.heading(0.5 * (s_nodes[1:] + s_nodes[:-1])), np.arctan2(d[:, 1], d[:, 0]), atol=1e-14
    )
    np.testing.assert_allclose(ref.point(s_nodes), pts, atol=1e-12)


def test_repeated_points_are_dropped_and_a_degenerate_path_is_rejected() -> None:
    ref = ReferencePath([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    assert ref.length == 3.0
    assert np.isfinite(ref.heading(np.linspace(0, 3, 31))).all()
    with pytest.raises(ValueError, match="distinct"):
        ReferencePath([[1.0, 1.0], [1.0, 1.0]])


def test_project_matches_brute_force_over_dense_samples() -> None:
    rng = np.random.default_rng(9)
    pts = np.cumsum(rng.normal(size=(15, 2)), axis=0)
    ref = ReferencePath(pts)
    s_dense = np.linspace(0.0, ref.length, 200_001)
    dense = ref.point(s_dense)
    for q in rng.uniform(pts.min(0) - 1, pts.max(0) + 1, (50, 2)):
        d_brute = np.linalg.norm(dense - q, axis=1)
        s = ref.project(q)
        d = float(np.linalg.norm(ref.point(s) - q))
        assert d <= d_brute.min() + 1e-12
        assert d >= d_brute.min() - ref.length / 200_000
        hint = float(rng.uniform(0.0, ref.length))
        lo, hi = max(hint - 0.5, 0.0), min(hint + 2.0, ref.length)
        inside = (s_dense >= lo) & (s_dense <= hi)
        s_win = ref.project(q, s_hint=hint)
        assert lo <= s_win <= hi
        d_win = float(np.linalg.norm(ref.point(s_win) - q))
        assert d_brute[inside].min() - 1e-4 <= d_win <= d_brute[inside].min() + 1e-12


def test_project_with_hint_stays_on_its_branch() -> None:
    ref = ReferencePath([[0.0, 0.0], [10.0, 0.0], [10.0, 1.0], [0.0, 1.0]])
    q = np.array([5.0, 0.55])  # 0.45 m from the return branch, 0.55 m from the outbound one
    assert ref.project(q) == pytest.approx(16.0)
    assert ref.project(q, s_hint=4.5) == pytest.approx(5.0)
    assert ref.project(q, s_hint=15.0) == pytest.approx(16.0)


def test_speed_tapers_to_exactly_zero_at_the_goal() -> None:
    ref = ReferencePath(U_TURN)
    assert ref.speed(ref.length, 1.0, 0.5) == 0.0
    assert ref.speed(ref.length + 1.0, 1.0, 0.5) == 0.0
    assert ref.speed(0.0, 1.0, 0.5) == 1.0
    assert ref.speed(ref.length - 1.0, 1.0, 0.5) == 1.0  # sqrt(2 * 0.5 * 1) = v_ref
    assert ref.speed(ref.length - 0.25, 1.0, 0.5) == pytest.approx(0.5)
    v = ref.speed(np.linspace(0, ref.length, 101), 1.0, 0.5)
    assert np.all(np.diff(v) <= 0.0) and v[0] == 1.0 and v[-1] == 0.0
    with pytest.raises(ValueError, match="decel"):
        ref.speed(0.0, 1.0, 0.0)


def test_horizon_spacing_equals_dt_times_speed_on_a_straight_path() -> None:
    ref = ReferencePath([[0.0, 0.0], [3.0, 4.0]])
    dt, v_ref, decel = 0.1, 1.0, 0.8
    hor = ref.horizon(1.0, 80, dt, v_ref, decel)
    assert hor.shape == (81, 4) and np.isfinite(hor).all()
    s = np.linalg.norm(hor[:, :2], axis=1)
    np.testing.assert_allclose(s[0], 1.0)
    expected = np.minimum(s[:-1] + dt * hor[:-1, 3], ref.length)
    np.testing.assert_allclose(s[1:], expected, atol=1e-12)
    np.testing.assert_allclose(hor[:, 3], ref.speed(s, v_ref, decel), atol=1e-12)
    np.testing.assert_allclose(hor[:, 2], math.atan2(4.0, 3.0))
    np.testing.assert_array_equal(hor[-1], [3.0, 4.0, math.atan2(4.0, 3.0), 0.0])


def test_horizon_follows_arc_length_around_corners() -> None:
    ref = ReferencePath(U_TURN)
    hor = ref.horizon(2.0, 30, 0.2, 1.0, 1.0)
    s = np.empty(len(hor))
    s[0] = 2.0
    for k in range(1, len(hor)):  # recover the stage arc lengths by a hinted projection
        s[k] = ref.project(hor[k, :2], s_hint=s[k - 1])
    np.testing.assert_allclose(np.diff(s), np.minimum(0.2 * hor[:-1, 3], 10.0 - s[:-1]), atol=1e-12)
    np.testing.assert_allclose(hor[:, 2], ref.heading(s), atol=1e-12)


def test_horizon_headings_are_unwrapped_across_pi() -> None:
    a = np.linspace(0.0, 4 * np.pi, 161)  # twice round a circle of radius 2 m
    ref = ReferencePath(np.column_stack([2 * np.cos(a), 2 * np.sin(a)]))
    hor = ref.horizon(0.0, 200, 0.25, 1.0, 1.0)
    dtheta = np.diff(hor[:, 2])
    assert np.all(np.abs(dtheta) < np.pi) and np.all(dtheta >= 0.0)
    assert hor[-1, 2] - hor[0, 2] > 3 * np.pi
    tangent = np.arctan2(hor[:, 1], hor[:, 0]) + np.pi / 2  # counter-clockwise circle
    off = np.angle(np.exp(1j * (hor[:, 2] - tangent)))
    assert np.all(np.abs(off) <= np.pi / 80 + 1e-9)  # within half a polygon side's turn
    shifted = ref.horizon(0.0, 5, 0.25, 1.0, 1.0, theta0=2 * np.pi + 0.1)
    assert abs(shifted[0, 2] - (2 * np.pi + 0.1)) < np.pi


def test_non_finite_inputs_raise_instead_of_returning_nan() -> None:
    ref = ReferencePath(U_TURN)
    with pytest.raises(ValueError, match="finite"):
        ref.point(np.nan)
    with pytest.raises(ValueError, match="finite"):
        ref.project([np.nan, 0.0])
    with pytest.raises(ValueError, match="finite"):
        ref.horizon(np.nan, 5, 0.1, 1.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        shortest_path([np.nan, 0.0], [10.0, 10.0], SCENE_OBSTACLES, 0.5, SCENE_WORKSPACE)
