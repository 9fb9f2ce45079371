"""What the sections share: paths, the targets' limits, percentiles, timers, a target record."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
CONFIGS = ROOT / "configs"

# the targets of issue 10 (and the planner's, moved here from test_planner)
RATIO_TARGET = 1.5  # (estimator + QP build + QP solve) / QP solve, median over trials
FILTER_RATIO_TARGET = 1.5  # SMF step / UKF step in the filter study
ZONO_FILTER_RATIO_TARGET = 3.0  # zonotopic SMF step / UKF step in the same run (issue 30)
FULL_STUDY_TARGET_S = 60.0
FILTER_STUDY_TARGET_S = 6.0
TEST_TARGET_S = 180.0
PLANNER_TARGET_S = 0.2
DENSE_MEDIAN_MS = 0.1  # issue 21: the dense backend's solve on recorded QPs, per controller
DENSE_P95_MS = 0.25
SAFETY_RATIO_TARGET = 2.0  # time per control step, filtered / unfiltered (issue 19)
TUBE_RATIO_TARGET = 1.5  # time per control step, tube / the zonotopic SMF-MPC (issue 33)


def target(name: str, value: float, limit: float, fmt: str = "{:.2f}") -> dict:
    """One target `value <= limit`, as the renderer prints it (fmt formats both numbers)."""
    return {"name": name, "value": float(value), "limit": float(limit), "fmt": fmt}


def pct(a, q) -> float:
    """The q-th percentile of a."""
    return float(np.percentile(np.asarray(a, float), q))


def median_p95(a) -> list[float]:
    """[median, p95] of a."""
    return [pct(a, 50), pct(a, 95)]


def counting(solver) -> list[int]:
    """Wrap the solver's QP backend to record OSQP iterations per solve."""
    iters: list[int] = []
    backend = getattr(solver, "backend", None)
    if backend is not None:
        real = backend.solve

        def solve(*args, **kwargs):
            sol = real(*args, **kwargs)
            iters.append(int(sol.iterations))
            return sol

        backend.solve = solve
    return iters


def installed_direct_backends() -> tuple[str, ...]:
    """osqp, and daqp when it is installed (the backends a study can run on directly)."""
    try:
        import daqp  # noqa: F401
    except ImportError:
        return ("osqp",)
    return ("osqp", "daqp")


def best_us(fn, reps: int) -> float:
    """Best of 5 mean times of `reps` calls, in microseconds (least disturbed by other load)."""
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t0) / reps)
    return 1e6 * best


def reference_impl():
    """tests/reference_impl.py (the old implementations), or None when it is not there."""
    sys.path.insert(0, str(ROOT / "tests"))
    try:
        import reference_impl as ref
    except ImportError:
        return None
    return ref
