"""Where the numbers come from: the report's header line, its studies table and the note on
errored trials."""

from __future__ import annotations

from smfbench.analysis.study_frames import study_records, versions_text
from smfbench.analysis.summaries import errored
from smfbench.report.table import ERROR_MARK, Section, num, of, table
from smfbench.store.loading import Loaded


def header_line(loaded: Loaded) -> str:
    """Versions and git commit(s) of the studies (sweep points and map cells too), on one line."""
    metas = (
        [s.meta for s in loaded.navigation]
        + [s.meta for s in loaded.filters]
        + [p.study.meta for sw in loaded.sweeps for p in sw.points]
        + [c.study.meta for m in loaded.map_data() for c in m.cells]
        + [s.meta for c in loaded.certified for s in c.confirm.values()]
    )
    commits = sorted({str(m.get("git_commit"))[:12] for m in metas if m.get("git_commit")})
    return f"{versions_text(metas)}; git commit {', '.join(commits) or 'unknown'}"


def _with_points(loaded: Loaded) -> list[tuple[str, object]]:
    """(label, study) of the navigation studies and the sweep points."""
    return [(s.label, s) for s in loaded.navigation] + [
        (f"{sw.label}/{p.name}", p.study) for sw in loaded.sweeps for p in sw.points
    ]


def errored_line(loaded: Loaded) -> str | None:
    """One line naming every study with errored trials, or None when there are none."""
    found = [
        f"{label} ({sum(errs.values())} of {len(s.trials)} trials)"
        for label, s in _with_points(loaded)
        if (errs := errored(s.trials))
    ]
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
