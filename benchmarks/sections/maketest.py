"""Section test: wall time of `make test` as a newcomer runs it (no CI variable, full trial
counts)."""

from __future__ import annotations

import os
import subprocess
import time

from .common import ROOT, TEST_TARGET_S, target


def run() -> dict:
    """`make test` in the repository, timed; its exit code and last line."""
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "SMFBENCH_TEST_TRIALS")}
    t0 = time.perf_counter()
    proc = subprocess.run(
        ["make", "--no-print-directory", "test"], cwd=ROOT, env=env, capture_output=True, text=True
    )
    wall = time.perf_counter() - t0
    tail = (proc.stdout.strip().splitlines() or ["(no output)"])[-1]
    return {
        "wall_s": wall,
        "returncode": proc.returncode,
        "last_line": tail,
        "targets": [target("make test without CI [s]", wall, TEST_TARGET_S, "{:.0f}")],
    }
