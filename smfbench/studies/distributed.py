"""The Dask backend: joblib's `dask` backend on a dask.distributed cluster (optional extra)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from smfbench.errors import UserError

SCHEDULER_TIMEOUT_S = 5


@contextlib.contextmanager
def dask_client(scheduler: str | None, jobs: int | None) -> Iterator[object]:
    """A Client on `scheduler`, or on a LocalCluster of `jobs` single-threaded workers."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise UserError(
            "--backend dask needs dask.distributed: pip install 'smfbench[dask]'"
        ) from None
    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise UserError(
                f"--scheduler {scheduler}: no Dask scheduler answered within "
                f"{SCHEDULER_TIMEOUT_S} s ({reason})"
            ) from None
        with client:
            same_arithmetic(client, f"--scheduler {scheduler}")
            yield client
        return
    from smfbench.studies.parallel import resolve_jobs

    n = resolve_jobs(jobs)
    with (
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=40,
        ) as cluster,
        Client(cluster) as client,
    ):
        same_arithmetic(client, "--backend dask (a local cluster)")
        yield client


def worker_cpu() -> dict:
    """store.results.cpu() of the process it runs in (a Dask worker's)."""
    import smfbench  # noqa: F401 - as a task's unpickling would: the arithmetic chosen first
    from smfbench.store.results import cpu

    return cpu()


def same_arithmetic(client, where: str) -> None:
    """Refuse a cluster whose workers compute another arithmetic than this process (their
    processor kind or numpy's dispatch, smfbench/arithmetic.py): their trials would not be this
    run's bit for bit, and the run records this process's kind."""
    from smfbench.arithmetic import PORTABLE_ENV
    from smfbench.store.results import cpu

    here = cpu()
    for worker, kind in sorted(client.run(worker_cpu).items()):
        if kind != here:
            env = " ".join(f"{k}={v!r}" for k, v in PORTABLE_ENV.items())
            raise UserError(
                f"{where}: worker {worker} computes as {kind['numpy_simd']} on "
                f"{kind['machine']}, this process as {here['numpy_simd']} on {here['machine']}: "
                f"start the workers with {env} (the portable arithmetic, docs/usage.md), or "
                "run here with the workers' (SMFBENCH_ARITHMETIC=native)"
            )
