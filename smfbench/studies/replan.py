"""A reference path that makes room (`replan: true`, docs/tube.md): the controller's reference is
planned again, with the same A*, from the estimate to the goal, inflated by the set's current
position margin, once the vehicle has been blocked (an obstacle slack of every QP active, or the
QP failed) or has crawled (its estimate moved less than `mpc.crawl_speed` times the time) for
`mpc.replan_after_s`. Crawling is judged by the estimate's displacement, not its speed: a biased
speed measurement can hold the estimated speed above a threshold while the vehicle stands."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from smfbench.sim.planner import ReferencePath, shortest_path

MAX_REPLANS = 10  # per episode: a vehicle blocked for good is not re-planned for ever
SLACK_ACTIVE = 1e-6  # m: an obstacle slack above this is active
ROOM_GROWTH = 0.02  # m: the margin has outgrown the reference's inflation by more than this
SAMPLE_STEP = 0.05  # m: the reference ahead is checked every this much arc length


def too_close(path: ReferencePath, s: float, ahead: float, obstacles: np.ndarray, room: float):
    """Whether the reference within `ahead` m of arc length s passes an obstacle's edge closer
    than `room` (sampled every SAMPLE_STEP m, the ends included)."""
    if not len(obstacles):
        return False
    s_end = min(s + ahead, path.length)
    n = max(2, int(math.ceil((s_end - s) / SAMPLE_STEP)) + 1)
    pts = path.point(np.linspace(s, s_end, n))
    d = np.hypot(pts[:, None, 0] - obstacles[:, 0], pts[:, None, 1] - obstacles[:, 1])
    return bool(np.any(d - obstacles[:, 2] < room))


def slack_active(solver) -> bool:
    """Whether the last QP of an SQP controller softened an obstacle (or wall) constraint, or
    found no solution."""
    sol, st = getattr(solver, "last_sol", None), getattr(solver, "st", None)
    if sol is None or st is None or not sol.found or sol.z is None:
        return True
    return bool(np.any(np.asarray(sol.z[st.s0 : st.s0 + st.ns]) > SLACK_ACTIVE))


@dataclass
class Replanner:
    """One episode's re-planning: when to plan again, and how often it did."""

    scene: object  # config.Scene
    patience: int  # control steps blocked or crawling before a re-plan
    crawl_distance: float  # m: moving less than this over `patience` steps is crawling
    ahead: float  # m: how far along the reference the room is checked
    count: int = 0
    inflation: float = field(init=False)  # m: the widest inflation a plan has asked for
    stuck: int = 0  # consecutive steps with an active slack
    trail: deque = field(init=False)  # the estimate's last patience + 1 positions

    def __post_init__(self) -> None:
        self.trail = deque(maxlen=self.patience + 1)
        self.base = self.scene.vehicle_radius + self.scene.safety_margin  # the first plan's
        self.inflation = self.base
        self.obstacles = np.asarray(self.scene.obstacles, float).reshape(-1, 3)

    @classmethod
    def for_config(cls, cfg) -> Replanner:
        mp = cfg.mpc
        patience = max(1, math.ceil(mp.replan_after_s / cfg.model.dt))
        ahead = cfg.mpc.horizon * cfg.model.dt * cfg.mpc.v_ref  # the horizon's reach at v_ref
        return cls(cfg.scene, patience, mp.crawl_speed * patience * cfg.model.dt, ahead)

    def update(
        self, path: ReferencePath, solver, center: np.ndarray, margin: float, s: float = 0.0
    ):
        """The reference to follow from now: `path`, or a new one planned from `center` with
        inflation r_vehicle + safety_margin + margin (margin: the controller's position reach,
        m). Planned again when blocked or crawling for the patience, or at once when the margin
        has outgrown the reference's inflation and the reference within the horizon's reach of
        arc length s passes an obstacle closer than the margin needs (before the vehicle is in
        a gap its margin cannot pass)."""
        self.trail.append(np.asarray(center[:2], float).copy())
        moved = float(np.hypot(*(self.trail[-1] - self.trail[0])))
        crawled = len(self.trail) > self.patience and moved < self.crawl_distance
        self.stuck = self.stuck + 1 if slack_active(solver) else 0
        need = self.base + margin
        cramped = need > self.inflation + ROOM_GROWTH and too_close(
            path, s, self.ahead, self.obstacles, need
        )
        if not (crawled or cramped or self.stuck >= self.patience) or self.count >= MAX_REPLANS:
            return path
        self.stuck = 0
        self.trail.clear()
        self.inflation = max(self.inflation, need)
        sc = self.scene
        for inflate in (need, self.base):  # the margin's room, else at least a way round
            try:
                pts = shortest_path(
                    np.asarray(center[:2], float),
                    np.asarray(sc.goal, float),
                    self.obstacles,
                    inflate,
                    sc.workspace,
                    sc.planner_resolution,
                )
            except ValueError:  # the estimate inside an inflated obstacle, or no way
                continue
            self.count += 1
            return ReferencePath(pts)
        return path
