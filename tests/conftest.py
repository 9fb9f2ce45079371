"""Shared test fixtures and the trial count of the study-sized tests."""

from __future__ import annotations

# first, before numpy loads: importing smfbench chooses the portable arithmetic of every
# process of the run (smfbench/arithmetic.py), pytest-xdist's workers included
import smfbench  # noqa: F401

# isort: split
import os
import signal
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def as_a_terminal_foreground_job() -> None:
    """In the child before exec: SIGINT at its default, as in a terminal's foreground job.

    A process started with SIGINT ignored (a background job of a shell without job control,
    e.g. `make test &` in a script) passes that on through exec, and Python then installs no
    KeyboardInterrupt handler: Ctrl-C is ignored by design and the run finishes (exit 0).
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def interrupt_after(cmd: list[str], parts: Path, pattern: str, n: int, timeout: float = 180.0):
    """Start cmd as a terminal's foreground job in its own group, send the group Ctrl-C once
    `parts` holds n files matching `pattern`, and wait: (process, its stderr)."""
    import subprocess
    import time

    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        start_new_session=True,
        preexec_fn=as_a_terminal_foreground_job,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + timeout
    while time.time() < deadline and len(list(parts.glob(pattern))) < n:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C sends to the whole group
    _, err = proc.communicate(timeout=timeout)
    return proc, err


def study_trials(n: int) -> int:
    """Trials for a study-sized test: n, the same locally and in CI (SMFBENCH_TEST_TRIALS
    overrides). The 100-trial versions of their claims are asserted on the stored results
    (test_stored_claims.py), which `smfbench check` guards."""
    override = os.environ.get("SMFBENCH_TEST_TRIALS")
    return int(override) if override else n


def random_step_inputs(rng: np.random.Generator, N: int, Nc: int, speeds: tuple[float, float]):
    """One random MPC step: x0 (4,) with its speed uniform in `speeds`, u_prev (2,), held inputs
    (Nc, 2) and a reference (N, 4)."""
    x0 = np.array([*rng.uniform(0, 10, 2), rng.uniform(-3, 3), rng.uniform(*speeds)])
    u_prev = rng.uniform([-0.5, -1], [0.5, 1])
    u_red = rng.uniform([-0.5, -1], [0.5, 1], (Nc, 2))
    ref_states = np.column_stack(
        [rng.uniform(0, 10, (N, 2)), rng.uniform(-3, 3, N), rng.uniform(0, 1, N)]
    )
    return x0, u_prev, u_red, ref_states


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
