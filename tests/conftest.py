"""Shared test fixtures and the trial count of the slow studies (reduced in CI)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def study_trials(full: int, ci: int) -> int:
    """Trials for a study-sized test: `full` locally, `ci` when CI=true (never skipped)."""
    override = os.environ.get("SMFBENCH_TEST_TRIALS")
    if override:
        return int(override)
    return ci if os.environ.get("CI", "").lower() in ("1", "true", "yes") else full


@pytest.fixture
def root() -> Path:
    return ROOT


def pytest_configure(config) -> None:
    """Compile (or load) the numba kernels once, before any xdist worker starts (each would
    otherwise compile them itself on a cold cache; smfbench/compiled.py)."""
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has warmed up
        return
    from smfbench.compiled import warm_up

    warm_up()
