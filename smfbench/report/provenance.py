"""Where the numbers come from: the report's header line, its studies table and the note on
errored trials."""

from __future__ import annotations

import pandas as pd

from smfbench.analysis.summaries import errored, nan_to_none
from smfbench.report.table import ERROR_MARK, Section, num, of, table
from smfbench.store.loading import Loaded
from smfbench.store.results import PACKAGES


def versions_text(metas: list[dict]) -> str:
    """`smfbench 0.1, python 3.11.9, numpy 1.26 / 2.0, ...`: every version the studies ran on."""
    found: dict[str, set[str]] = {}
    for m in metas:
        for k, v in (m.get("versions") or {}).items():
            found.setdefault(str(k), set()).add(str(v))
    order = ["smfbench", "python", *(p for p in PACKAGES if p != "smfbench")]
    names = [n for n in order if n in found] + sorted(set(found) - set(order))
    return ", ".join(f"{n} {' / '.join(sorted(found[n]))}" for n in names) or "versions unknown"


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
    items = (
        [("navigation", s.label, s.meta, s.path, s) for s in loaded.navigation]
        + [("filter", s.label, s.meta, s.path, None) for s in loaded.filters]
        + [
            ("sweep point", f"{sw.label}/{p.name}", p.study.meta, p.study.path, p.study)
            for sw in loaded.sweeps
            for p in sw.points
        ]
    )
    data = []
    for kind, label, meta, path, nav in items:
        cfg = meta.get("config", {})
        noise = (
            cfg.get("noise", {}).get("measurement", {}).get("type", "-")
            if kind != "filter"
            else ", ".join(cfg.get("noise_types") or [])
        )
        data.append({"study": label, "kind": kind, "folder": path.name, "noise": noise})
        data[-1].update({k: meta.get(k) for k in ("trials", "config_hash", "git_commit")})
        data[-1]["wall_time_s"] = nan_to_none(meta.get("wall_time_s"))
        data[-1]["errored_trials"] = sum(errored(nav.trials).values()) if nav is not None else 0
        data[-1]["versions"] = versions_text([meta])
    dash = of(lambda v: "-" if v is None else str(v), "config_hash")
    return table(
        "studies",
        "Studies in this report",
        pd.DataFrame(data),
        [("study", "study"), ("kind", "kind"), ("folder", "folder"), ("noise", "noise")]
        + [("config hash", dash), ("trials", of(lambda v: "-" if v is None else str(v), "trials"))]
        + [("wall time [s]", of(num(1), "wall_time_s"))]
        + [("errored trials", of(lambda k: f"{ERROR_MARK}{k}" if k else "0", "errored_trials"))],
        left=5,
        nulls=True,
    )
