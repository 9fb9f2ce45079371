"""The table of the stored causes of failed trials (causes.parquet, `smfbench causes`)."""

from __future__ import annotations

import pandas as pd

from smfbench.report.sections import Section


def _cell(k: int, failed: int) -> str:
    return f"{k} ({100.0 * k / failed:.0f}%)" if failed else "-"


def causes_section(
    name: str, title: str, labelled: list[tuple[list[str], pd.DataFrame]], label_cols: list[str]
) -> Section | None:
    """A table: per label (e.g. a map cell) and controller, its failed trials and the count
    (share of the failed) of each cause; None when no study has a causes table."""
    parts = [(lab, c) for lab, c in labelled if c is not None and len(c)]
    if not parts:
        return None
    causes = sorted({str(v) for _, c in parts for v in c["cause"]})
    rows, data = [], []
    for lab, c in parts:
        for ctrl in dict.fromkeys(c["controller"]):
            grp = c[c["controller"] == ctrl]
            failed = len(grp)
            vc = grp["cause"].value_counts()
            rows.append(
                [*lab, str(ctrl), str(failed), *(_cell(int(vc.get(x, 0)), failed) for x in causes)]
            )
            for x in causes:
                k = int(vc.get(x, 0))
                data.append(
                    {
                        **dict(zip(label_cols, lab, strict=True)),
                        "controller": ctrl,
                        "failed": failed,
                        "cause": x,
                        "count": k,
                        "share": k / failed,
                    }
                )
    return Section(
        name,
        title,
        [*label_cols, "controller", "failed", *causes],
        rows,
        pd.DataFrame(data),
        left=len(label_cols) + 1,
    )
