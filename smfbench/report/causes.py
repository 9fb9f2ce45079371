"""The table of the stored causes of failed trials (causes.parquet, `smfbench causes`)."""

from __future__ import annotations

import pandas as pd

from smfbench.analysis.summaries import labelled_cause_shares
from smfbench.report.table import Section, wide


def _share(r) -> str:
    return f"{r.count} ({100.0 * r.count / r.failed:.0f}%)" if r.failed else "-"


def causes_section(
    name: str, title: str, labelled: list[tuple[list[str], pd.DataFrame]], label_cols: list[str]
) -> Section | None:
    """Per label (a map cell) and controller: failed trials and each cause's count (share); None
    without any causes table."""
    causes, parts = labelled_cause_shares(labelled)
    if not parts:
        return None
    rows, frames = [], []
    for lab, shares in parts:
        failed = shares.groupby("controller", sort=False)["failed"].first()
        lead = [(ctrl, [*lab, str(ctrl), str(int(k))]) for ctrl, k in failed.items()]
        rows += wide(shares, "controller", lead, "cause", causes, _share)
        frames.append(shares.assign(**dict(zip(label_cols, lab, strict=True))))
    data = pd.concat(frames, ignore_index=True)
    data = data[[*label_cols, *data.columns[: -len(label_cols)]]]
    columns = [*label_cols, "controller", "failed", *causes]
    return Section(name, title, columns, rows, data, left=len(label_cols) + 1)
