"""Section sweep: a sweep of about `trials` trials in all with loky and with a 2-worker Dask
LocalCluster; wall time and the main process's peak RSS."""

from __future__ import annotations

import resource
import shutil
import tempfile
import time
from pathlib import Path

from .common import CONFIGS

PROBS = (0.0, 0.02, 0.05, 0.1, 0.2)


def run(jobs: int, trials: int) -> dict:
    """outlier_prob over PROBS, smf_mpc and ukf_mpc, trials // len(PROBS) per point."""
    from smfbench.studies.distributed import dask_client
    from smfbench.studies.grid import run_sweep

    probs = list(PROBS)
    per_point = max(trials // len(probs), 1)
    rows = []
    for backend in ("loky", "dask"):
        out = Path(tempfile.mkdtemp())
        extra = ["controllers=[smf_mpc,ukf_mpc]"]
        t0 = time.perf_counter()
        items = ["noise.measurement.outlier_prob=" + ",".join(map(str, probs))]
        if backend == "dask":
            with dask_client(None, jobs):
                run_sweep(
                    CONFIGS / "mixed.yaml", items, out, _options(jobs, per_point, "dask", extra)
                )
        else:
            run_sweep(CONFIGS / "mixed.yaml", items, out, _options(jobs, per_point, "loky", extra))
        wall = time.perf_counter() - t0
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        shutil.rmtree(out)
        rows.append({"backend": backend, "wall_s": wall, "peak_rss_mib": rss})
    return {"probs": probs, "per_point": per_point, "rows": rows, "targets": []}


def _options(jobs: int, trials: int, backend: str, extra: list[str]):
    from smfbench.studies.options import RunOptions

    return RunOptions(
        jobs=jobs, trials=trials, resume=False, backend=backend, progress=False, overrides=extra
    )
