"""smfbench benchmarks (`make bench`): per-step timings, hot spots, study wall times, targets.

Usage: python benchmarks/bench.py [--section steps,episode,hotspots,planner,slsqp,filter,...]
       [--jobs J] [--episodes E] [--trials N] [--states S] [--sweep-trials T] [--out DIR]
Sections (one module each in benchmarks/sections/): steps (per-step breakdown per backend,
solver iterations, the Python-around-the-solver ratio), safety (time per control step of each
safety-filtered controller against its unfiltered self), tube (the tube controllers' step
against the zonotopic SMF-MPC's), episode (the share of an episode's time in set-up,
estimator, linearisation + condensing, QP, safety filter, plant + noise, recording and the
rest, per controller, on the random-scene map), hotspots (each optimised function
against its reference implementation in tests/reference_impl.py), kernels (each compiled numba
kernel against the numpy code it replaced, and its compile time), osqp (OSQP settings and warm
starts on the identical QP sequence of closed-loop episodes), backends (every installed QP
backend on recorded QP sequences: time, iterations, cost gap, violation), planner (the scene's
A* path), slsqp (SQP-OSQP vs SLSQP), filter (filter study), studies (the full paper study, with
osqp and with daqp), sweep (loky vs dask, long), test (`make test` without CI, long), all.
Each section writes its figures as JSON into DIR/last_run/ (default DIR: benchmarks/) as soon
as it is done; benchmarks/render.py then writes DIR/last_run.md from them (and prints it),
ending with every target that the chosen sections measure and whether it is "met" or "not
met". Timings are of this machine.
"""

from __future__ import annotations

# first, before numpy loads: the arithmetic the product runs with (smfbench/arithmetic.py)
import smfbench

# isort: split
import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import render  # noqa: E402
from sections import (  # noqa: E402
    backends,
    episode,
    filters,
    hotspots,
    kernels,
    maketest,
    osqp,
    planner,
    safety,
    slsqp,
    steps,
    studies,
    sweep,
    tube,
)

# the sections in the order they run (and are reported), each called with the options
SECTIONS = {
    "steps": lambda a: steps.run(a.episodes),
    "safety": lambda a: safety.run(a.episodes),
    "tube": lambda a: tube.run(a.episodes),
    "episode": lambda a: episode.run(a.episodes),
    "kernels": lambda a: kernels.run(),
    "hotspots": lambda a: hotspots.run(),
    "osqp": lambda a: osqp.run(min(a.episodes, 3)),
    "backends": lambda a: backends.run(min(a.episodes, 5)),
    "planner": lambda a: planner.run(),
    "slsqp": lambda a: slsqp.run(a.states),
    "filter": lambda a: filters.run(a.jobs),
    "studies": lambda a: studies.run(a.jobs, a.trials),
    "sweep": lambda a: sweep.run(a.jobs, a.sweep_trials),
    "test": lambda a: maketest.run(),
}
ALL_SECTIONS = (
    "steps",
    "safety",
    "tube",
    "episode",
    "hotspots",
    "kernels",
    "osqp",
    "backends",
    "planner",
    "slsqp",
    "filter",
    "studies",
    "sweep",
    "test",
)
DEFAULT_SECTIONS = (
    "steps,safety,tube,episode,hotspots,kernels,osqp,backends,planner,slsqp,filter,studies,test"
)


def speed_probe() -> float:
    """Seconds of a fixed job (matmuls and a Python loop), best of 3. This VM's speed drifts
    (one session measured the same code up to 1.6x slower for minutes): compare timings from runs
    whose probes agree."""
    a = np.random.default_rng(0).random((300, 300))
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(200):
            a @ a
        s = 0
        for i in range(3_000_000):
            s += i
        best = min(best, time.perf_counter() - t0)
    return best


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


def main() -> None:
    """Run the chosen sections, each into its JSON, and render the report."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--section", default=DEFAULT_SECTIONS, help=f"comma list of {ALL_SECTIONS}")
    ap.add_argument("--trials", type=int, default=None, help="trials per navigation study")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--episodes", type=int, default=5, help="trials per controller in `steps`")
    ap.add_argument("--states", type=int, default=15)
    ap.add_argument("--sweep-trials", type=int, default=2000)
    ap.add_argument("--out", type=Path, default=HERE, help="where last_run/ and last_run.md go")
    args = ap.parse_args()
    sections = ALL_SECTIONS if args.section == "all" else tuple(args.section.split(","))
    unknown = sorted(set(sections) - set(ALL_SECTIONS))
    if unknown:
        sys.exit(f"bench.py: --section: unknown {', '.join(unknown)} (choose from {ALL_SECTIONS})")
    run_dir = args.out / "last_run"
    run_dir.mkdir(parents=True, exist_ok=True)
    for old in run_dir.glob("*.json"):
        old.unlink()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    chosen = [s for s in SECTIONS if s in sections]
    run = {
        "processor": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "load": load,
        "probe_s": speed_probe(),
        "arithmetic": smfbench.ARITHMETIC,  # smfbench/arithmetic.py
        "sections": [],
    }
    _write_json(run_dir / render.RUN_FILE, run)
    for name in chosen:
        _write_json(run_dir / f"{name}.json", SECTIONS[name](args))
        run["sections"].append(name)
        _write_json(run_dir / render.RUN_FILE, run)
    print(render.write(run_dir))


if __name__ == "__main__":
    main()
