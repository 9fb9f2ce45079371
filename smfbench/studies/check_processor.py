"""Which processor kind the check re-runs a stored study as: here, in a child process that
computes as its kind did (store.results.emulation), or not at all."""

from __future__ import annotations

from smfbench.store.results import emulation, machine_note
from smfbench.studies.check_verdicts import StudyCheck


def processor_env(check: StudyCheck, meta: dict) -> tuple[bool, dict | None]:
    """Whether a study can be re-run here, and the environment of the child that re-runs it
    (None: this process): a study stored on another processor kind that this machine computes
    as (store.results.emulation) is re-run in a child with that kind's dispatch, its kind noted
    in check.rerun_as; one it cannot is verified but not re-run (other_processor)."""
    env = emulation(meta)
    if env is None:
        return not other_processor(check, meta), None
    simd = ", ".join(meta["cpu"]["numpy_simd"])
    shown = " ".join(f"{k}={v!r}" for k, v in env.items() if v is not None)
    check.rerun_as = f"{simd} ({shown})"
    return True, env


def other_processor(check: StudyCheck, meta: dict) -> bool:
    """A study stored on another processor kind is not re-run: a closed loop amplifies the ulp
    by which numpy's (and the compiled kernels') float64 math differs between kinds, so its
    re-run cannot be compared; its files, summaries and documents are still verified."""
    note = machine_note(meta)
    if note is None:
        return False
    check.not_rerun = note
    check.trials_checked = 0
    return True
