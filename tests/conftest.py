"""Shared test fixtures and the trial count of the study-sized tests."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def study_trials(n: int) -> int:
    """Trials for a study-sized test: n, the same locally and in CI (SMFBENCH_TEST_TRIALS
    overrides). The 100-trial versions of their claims are asserted on the stored results
    (test_stored_claims.py), which `smfbench check` guards."""
    override = os.environ.get("SMFBENCH_TEST_TRIALS")
    return int(override) if override else n


@pytest.fixture
def root() -> Path:
    return ROOT


def pytest_configure(config) -> None:
    """Compile (or load) the numba kernels once, before any xdist worker starts (each would
    otherwise compile them itself on a cold cache; smfbench/compiled.py)."""
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has warmed up
        return
    from smfbench.compiled import refresh_cache, warm_up

    refresh_cache()  # a kernel edited since the cache was built: no stale compiled code
    warm_up()
