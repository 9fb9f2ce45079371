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


class Invocation:
    """This invocation's start (perf_counter) and the earlier ones' time."""

    def __init__(self, earlier: float) -> None:
        self.earlier = earlier
        self.start = time.perf_counter()

    def times(self) -> dict[str, float]:
        """The record's two fields, as the invocation finishes."""
        return {
            "wall_time_s": time.perf_counter() - self.start,
            "earlier_wall_time_s": self.earlier,
        }


@contextlib.contextmanager
def timed_invocation(spec: dict, earlier: float, path: Path) -> Iterator[Invocation]:
    """Write spec with `earlier` to path, then run the block (yields the Invocation); if the
    block stops (an interrupt or a failure), path records this invocation's time too, and the
    error that stopped it is the one raised."""
    write_json({**spec, "earlier_wall_time_s": earlier}, path)
    run = Invocation(earlier)
    try:
        yield run
    except BaseException:
        stopped = {**spec, "earlier_wall_time_s": earlier + time.perf_counter() - run.start}
        with contextlib.suppress(OSError):  # the first error is the one to report
            write_json(stopped, path)
        raise
