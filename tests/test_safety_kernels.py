"""The safety filter's Python-float arithmetic in compiled form (mpc/skernels.py): CPython's
math.hypot ported, robust_target against its Python oracle (tests/reference_impl.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smfbench.config import NavigationConfig, SafetyParams
from smfbench.mpc import skernels as sk
from smfbench.mpc.safety import SafetyFilter

import reference_impl as ref

B_W = np.array([0.01, 0.01, 0.005, 0.02])
SPECIAL = [
    0.0,
    -0.0,
    5e-324,
    -5e-324,
    1e-310,
    2.2250738585072014e-308,
    1e-300,
    1e-160,
    0.3,
    1.0,
    3.0,
    4.0,
    1e150,
    1e300,
    1.7976931348623157e308,
    math.inf,
    -math.inf,
    math.nan,
]


def _same(a: float, b: float) -> bool:
    """Equal to the bit (NaN equal to NaN)."""
    return (a != a and b != b) or np.float64(a).tobytes() == np.float64(b).tobytes()


def test_python_hypot_is_cpythons_math_hypot_to_the_bit():
    rng = np.random.default_rng(31)
    pairs = [(a, b) for a in SPECIAL for b in SPECIAL]
    scales = 10.0 ** rng.integers(-320, 308, (4000, 1))  # tiny to huge, subnormal included
    pairs += [tuple(v) for v in rng.normal(size=(4000, 2)) * scales]
    pairs += [tuple(v) for v in rng.uniform(-3.0, 3.0, (100_000, 2))]  # the gaps' range
    pairs += [(float(a), float(a) * 1.0000001) for a in rng.uniform(0, 1, 2000)]  # near equal
    libm_differs = 0
    for a, b in pairs:
        want = math.hypot(a, b)
        assert _same(sk.python_hypot(a, b), want), (a, b)
        with np.errstate(over="ignore"):  # the largest pairs overflow to inf, as math.hypot
            libm_differs += not _same(float(np.hypot(a, b)), want)
    assert libm_differs > 0  # the port is needed: libm's hypot is another function


def _scene_filter(rng: np.random.Generator, **safety) -> SafetyFilter:
    cfg = NavigationConfig()
    k = int(rng.integers(0, 8))
    obs = np.column_stack([rng.uniform(0.0, 10.0, (k, 2)), rng.uniform(0.1, 0.9, k)])
    scene = cfg.scene.model_copy(update={"obstacles": obs.tolist()})
    return SafetyFilter(SafetyParams(**safety), cfg.model, scene, B_W)


@pytest.mark.parametrize("seed", range(4))
def test_robust_target_kernel_equals_the_python_rule_to_the_bit(seed: int):
    """Random scenes and sets (1-20 generators: numpy's pairwise sums of the radii; centres near
    obstacles and the workspace's edges, at rest and moving, every heading): the same speed
    as the Python rule, and all three answers (0, -r_v, +r_v) seen."""
    rng = np.random.default_rng(seed)
    seen = set()
    for trial in range(60):
        sf = _scene_filter(rng, reverse_speed=float(rng.choice([0.0, 0.1, 0.3])))
        for _ in range(40):
            m = int(rng.integers(1, 21))
            G = rng.normal(size=(4, m)) * rng.uniform(0.001, 0.3, (4, 1))
            if len(sf.obstacles) and rng.uniform() < 0.6:
                o = sf.obstacles[rng.integers(len(sf.obstacles))]
                c_xy = o[:2] + rng.normal(size=2) * (o[2] + 0.6)
            else:
                c_xy = rng.uniform(-1.5, 11.5, 2)
            c = np.array([*c_xy, rng.uniform(-math.pi, math.pi), rng.normal() * 0.3])
            got, want = sf.robust_target(c, G), ref.robust_target(sf, c, G)
            assert _same(got, want), (trial, c, G)
            seen.add(0 if want == 0 else int(math.copysign(1, want)))
    assert seen == {0, -1, 1}


def test_robust_target_kernel_equals_the_python_rule_in_filtered_episodes(monkeypatch):
    """Every set the filter's hold target sees in two map_safety episodes."""
    from pathlib import Path

    from smfbench.config import load_navigation
    from smfbench.mpc import safety
    from smfbench.mpc.controllers import resolve
    from smfbench.studies.episode import run_episode, trial_scene

    calls = []
    kernel = safety.SafetyFilter.robust_target

    def both(self, c, G):
        got = kernel(self, c, G)
        calls.append(_same(got, ref.robust_target(self, c, G)))
        return got

    monkeypatch.setattr(safety.SafetyFilter, "robust_target", both)
    root = Path(__file__).resolve().parents[1]
    cfg = load_navigation(root / "configs" / "map_safety.yaml", ["mpc.qp_solver=daqp"])
    for trial in range(2):
        tcfg, path, _ = trial_scene(cfg, trial)
        run_episode(tcfg, resolve("smf_mpc_safe", tcfg), trial, path)
    assert len(calls) > 100 and all(calls)
