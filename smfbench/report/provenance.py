"""Where the numbers come from: the report's header line, its studies table and the note on
errored trials."""

from __future__ import annotations

from smfbench.analysis.study_frames import (
    all_metas,
    commits,
    errored_studies,
    study_records,
    versions_text,
)
from smfbench.report.table import ERROR_MARK, Section, num, of, table
from smfbench.store.loading import Loaded


def header_line(loaded: Loaded) -> str:
    """Versions and git commit(s) of the studies (sweep points and map cells too), on one line."""
    metas = all_metas(loaded)
    return f"{versions_text(metas)}; git commit {', '.join(commits(metas)) or 'unknown'}"


def errored_line(loaded: Loaded) -> str | None:
    """One line naming every study with errored trials, or None when there are none."""
    found = [f"{label} ({k} of {n} trials)" for label, k, n in errored_studies(loaded)]
    if not found:
        return None
    return (
        f"{ERROR_MARK} studies with errored trials (outcome `error`, counted as failures; "
        f"marked {ERROR_MARK}N in the tables): " + ", ".join(found)
    )


def studies_section(loaded: Loaded) -> Section:
    """Where the numbers come from: one row per study folder."""
    dash = of(lambda v: "-" if v is None else str(v), "config_hash")
    return table(
        "studies",
        "Studies in this report",
        study_records(loaded),
        [("study", "study"), ("kind", "kind"), ("folder", "folder"), ("noise", "noise")]
        + [("config hash", dash), ("trials", of(lambda v: "-" if v is None else str(v), "trials"))]
        + [("wall time [s]", of(num(1), "wall_time_s"))]
        + [("errored trials", of(lambda k: f"{ERROR_MARK}{k}" if k else "0", "errored_trials"))],
        left=5,
        nulls=True,
    )
