"""What `smfbench check` finds about one stored study (StudyCheck, its Differences) and the
re-run it plans for it (Rerun): the value objects check.py and check_certified.py share."""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd


@dataclass
class Difference:
    """One stored value that a re-run no longer reproduces."""

    study: str
    key: str
    column: str
    stored: object
    now: object


@dataclass
class StudyCheck:
    """The verdict on one stored study."""

    study: str
    kind: str
    trials_checked: int
    stale: str | None
    differences: list[Difference]
    problems: list[str] = field(default_factory=list)  # integrity and consistency, file named
    not_rerun: str | None = None  # why the re-run was not made (another processor kind)
    rerun_as: str | None = None  # the processor kind it was re-run as (store.results.emulation)

    @property
    def ok(self) -> bool:
        """True when the study is intact, consistent, current and every value was reproduced."""
        return self.stale is None and not self.differences and not self.problems


@dataclass
class Rerun:
    """The re-run one study's check needs: its tasks and what to compare their rows with."""

    fn: object  # run_trial or run_filter_trial
    tasks: list[tuple]
    stored: pd.DataFrame
    keys: list[str]
    causes: Rerun | None = None  # the causes table's re-derivation (a navigation study's)
    machine: str | None = None  # store.results.machine_note: why it may not re-run bit for bit
    env: dict[str, str | None] | None = None  # store.results.emulation (None: unset)
