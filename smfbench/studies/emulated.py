"""Re-run a check's tasks as another processor kind computes float64 math (store.results
.emulation): in a child process started with that kind's dispatch environment, read by numpy
and OpenBLAS when they load, its workers inheriting it.

`python -m smfbench.studies.emulated TASKS OUT` runs the pickled (tasks, jobs) of TASKS through
parallel.run_with_progress(tagged, ...) and pickles the results to OUT.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

from smfbench.errors import ResultsError


def run_emulated(tasks: list[tuple], env: dict[str, str | None], jobs: int | None) -> list:
    """tagged(*task) for every task (tag, fn, args), in a child process with env set (None:
    unset); the results in finishing order. A child that fails raises ResultsError with its
    last words."""
    if not tasks:
        return []
    with tempfile.TemporaryDirectory(prefix="smfbench-emulated-") as tmp:
        inp, out = Path(tmp) / "tasks.pkl", Path(tmp) / "results.pkl"
        inp.write_bytes(pickle.dumps((tasks, jobs)))
        cmd = [sys.executable, "-m", "smfbench.studies.emulated", str(inp), str(out)]
        child = {k: v for k, v in {**os.environ, **env}.items() if v is not None}
        proc = subprocess.run(cmd, env=child, capture_output=True, text=True)
        if proc.returncode != 0 or not out.exists():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            raise ResultsError(f"the re-run under {env} failed: {' / '.join(tail)}")
        return pickle.loads(out.read_bytes())


def main(argv: list[str]) -> None:
    """The child: run the tasks of argv[0], write their results to argv[1]."""
    from smfbench.studies.parallel import run_with_progress, tagged

    tasks, jobs = pickle.loads(Path(argv[0]).read_bytes())
    results = run_with_progress(tagged, tasks, "check", jobs, show=False)
    tmp = Path(argv[1]).with_suffix(".tmp")
    tmp.write_bytes(pickle.dumps(results))
    tmp.replace(argv[1])


if __name__ == "__main__":
    main(sys.argv[1:])
