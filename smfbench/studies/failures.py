"""Trials that raised: count them and say so, for every verb that runs trials (exit code 1)."""

from __future__ import annotations

import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from smfbench.store.results import read_parquet

if TYPE_CHECKING:  # pandas is imported where used: a worker runs its trials without it
    import pandas as pd

MAX_MESSAGES = 3
TRIAL_TABLES = ("trials.parquet", "filter_trials.parquet")


@dataclass(frozen=True)
class TrialErrors:
    """How many records (one per controller or filter and trial) raised, and the first messages."""

    errored: int
    total: int
    messages: tuple[str, ...]

    @property
    def nothing_measured(self) -> bool:
        """Every record raised: the tables hold no measurement at all."""
        return self.total > 0 and self.errored == self.total

    def text(self) -> str:
        """The lines the CLI prints (empty when no trial raised)."""
        if not self.errored:
            return ""
        if self.nothing_measured:
            head = (
                f"every one of the {self.total} trial runs raised an exception: nothing was "
                "measured (the tables hold only `error` outcomes)"
            )
        else:
            head = (
                f"{self.errored} of {self.total} trial runs raised an exception (outcome "
                "`error`; the other results are stored but incomplete)"
            )
        lines = [f"{head}; first distinct messages:"]
        lines += [f"  {m}" for m in self.messages]
        return "\n".join(lines)


def error_message(exc: BaseException) -> str:
    """`Type: message at file:line` of the innermost frame, as stored in the `error` column."""
    last = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
    where = f" at {Path(last.filename).name}:{last.lineno}" if last else ""
    return f"{type(exc).__name__}: {exc}{where}"


def trial_errors(trials: pd.DataFrame) -> TrialErrors:
    """Count the records whose `error` column is set; keep the first distinct messages."""
    if "error" not in trials.columns or trials.empty:
        return TrialErrors(0, len(trials), ())
    bad = trials[trials["error"].notna()]
    who = next((c for c in ("controller", "filter") if c in trials.columns), None)
    seen: dict[str, str] = {}
    for _, row in bad.iterrows():
        msg = str(row["error"])
        if msg not in seen and len(seen) < MAX_MESSAGES:
            where = f"{row[who]} trial {int(row['trial'])}" if who else f"trial {row['trial']}"
            seen[msg] = f"{where}: {msg}"
    return TrialErrors(len(bad), len(trials), tuple(seen.values()))


def study_errors(*folders: Path) -> TrialErrors:
    """The errors of the trial tables stored in one or more study folders, added up."""
    tables = []
    for folder in folders:
        for name in TRIAL_TABLES:
            if (Path(folder) / name).exists():
                tables.append(read_parquet(Path(folder) / name))
    if not tables:
        return TrialErrors(0, 0, ())
    import pandas as pd

    return trial_errors(pd.concat(tables, ignore_index=True))
