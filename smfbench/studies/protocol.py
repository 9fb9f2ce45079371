"""The study protocol: a study's tasks, the function that runs one, and its finalisation, so
that one fan-out runs a navigation study, a filter study or every cell of a grid."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from smfbench.studies.options import RunOptions
from smfbench.studies.parallel import run_with_progress, tagged


class Study(Protocol):
    """One study folder's run: what its workers do and what the main process keeps."""

    run_one: Callable[..., Any]  # module-level (it is pickled): run_one(*task) in a worker

    def tasks(self) -> list[tuple]:
        """The arguments of run_one for every unit of work still to do."""

    def store(self, result: Any) -> bool:
        """Keep one finished result (main process); whether to finalise the study now."""

    def finalise(self, wall_s: float) -> Any:
        """Write the study's tables and meta (wall_s: the run's time so far); its summary."""

    def progress(self) -> tuple[int, int]:
        """(done, total) in the unit an interrupted run reports (trials, or 1 for a cell)."""


def run_studies(
    studies: Sequence[Study], label: str, opts: RunOptions, t0: float | None = None
) -> list[Any]:
    """Every study's tasks in one fan-out, each result to its own study; a study is finalised
    as soon as its store() asks for it, the others after the last task. Their summaries, in
    order. A KeyboardInterrupt passes through (the caller says what is stored)."""
    t0 = time.perf_counter() if t0 is None else t0
    done: dict[int, Any] = {}
    tasks = [(k, s.run_one, args) for k, s in enumerate(studies) for args in s.tasks()]

    def store(result: tuple[object, Any]) -> None:
        k, res = result
        if studies[k].store(res):
            done[k] = studies[k].finalise(time.perf_counter() - t0)

    run_with_progress(tagged, tasks, label, opts.jobs, opts.backend, opts.progress, store)
    wall = time.perf_counter() - t0
    for k, study in enumerate(studies):
        if k not in done:
            done[k] = study.finalise(wall)
    return [done[k] for k in range(len(studies))]
