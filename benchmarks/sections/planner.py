"""Section planner: wall time of the mixed scene's shortest path (A* on its grid plus
shortcuts), best of 3."""

from __future__ import annotations

import time

import numpy as np

from .common import CONFIGS, PLANNER_TARGET_S, target


def run() -> dict:
    """The best of 3 plans of the mixed scene's path, s."""
    from smfbench.config import load_navigation
    from smfbench.sim.planner import shortest_path

    cfg = load_navigation(CONFIGS / "mixed.yaml")
    sc = cfg.scene
    args = (
        np.asarray(sc.start[:2]),
        np.asarray(sc.goal),
        np.asarray(sc.obstacles, float),
        sc.vehicle_radius + sc.safety_margin,
        sc.workspace,
        sc.planner_resolution,
    )
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        shortest_path(*args)
        best = min(best, time.perf_counter() - t0)
    return {
        "resolution_m": sc.planner_resolution,
        "best_s": best,
        "targets": [target("scene path planned [s]", best, PLANNER_TARGET_S, "{:.3f}")],
    }
