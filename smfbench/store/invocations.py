"""The wall time of a grid study run over several invocations (a stopped run and its resumes):
`wall_time_s` is the last invocation's, `earlier_wall_time_s` the earlier ones' summed, a
finished one's and a stopped one's alike (a stopped one writes its time as it stops)."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from pathlib import Path

from smfbench.store.results import write_json


def earlier_wall_time(before: dict) -> float:
    """The time of the invocations recorded in `before` (a study's stored spec, {} if none)."""
    return float(before.get("wall_time_s", 0.0)) + float(before.get("earlier_wall_time_s", 0.0))


@contextlib.contextmanager
def timed_invocation(spec: dict, earlier: float, path: Path) -> Iterator[float]:
    """Write spec with `earlier` to path, then run the block (yields its start, perf_counter);
    if the block stops (an interrupt or a failure), path records this invocation's time too,
    and the error that stopped it is the one raised."""
    write_json({**spec, "earlier_wall_time_s": earlier}, path)
    t0 = time.perf_counter()
    try:
        yield t0
    except BaseException:
        stopped = {**spec, "earlier_wall_time_s": earlier + time.perf_counter() - t0}
        with contextlib.suppress(OSError):  # the first error is the one to report
            write_json(stopped, path)
        raise
