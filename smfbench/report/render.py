"""Tables of the studies' results (rich on a terminal, also markdown/csv/json)."""

from __future__ import annotations

import io
import json
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from rich.console import Console
from rich.table import Table
from rich.text import Text

from smfbench.errors import ResultsError
from smfbench.report.contents import Groups, build
from smfbench.report.provenance import errored_line, header_line
from smfbench.report.table import Section
from smfbench.store.loading import Loaded, load

FORMATS = ("table", "markdown", "csv", "json")


def _rich_table(sec: Section) -> Table:
    """A rich table of a section, every cell literal text (`px [m]` is no markup tag)."""
    table = Table()
    for i, c in enumerate(sec.columns):
        table.add_column(Text(c), justify="left" if sec.is_left(i) else "right")
    for row in sec.rows:
        table.add_row(*(Text(v) for v in row))
    return table


def to_markdown(header: str, groups: Groups, notes: list[str] | None = None) -> str:
    """GitHub markdown: a title, the provenance line and notes, a heading and title per table."""
    out = ["# smfbench results", "", header, ""]
    for note in notes or []:
        out += [note, ""]
    for heading, sections in groups:
        out += [f"## {heading}", ""]
        for sec in sections:
            out += [f"### {sec.title}", "", *sec.markdown(), ""]
    return "\n".join(out)


def _parts(loaded: Loaded, pair: tuple[str, str] | None) -> tuple[str, Groups, list[str]]:
    """The report's provenance line, its grouped sections and its notes."""
    return header_line(loaded), build(loaded, pair), [n for n in [errored_line(loaded)] if n]


def report_markdown(loaded: Loaded, pair: tuple[str, str] | None = None) -> str:
    """The markdown report of loaded studies (what `smfbench report --format markdown` prints)."""
    return to_markdown(*_parts(loaded, pair))


def _tidy(groups: Groups) -> list[tuple[str, pd.DataFrame]]:
    return [(sec.name, sec.data) for _, secs in groups for sec in secs]


def _json_value(v):
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if v is pd.NA or v is None:
        return None
    return v


def to_json(groups) -> str:
    """A JSON object keyed by table name, each a list of records (NaN as null)."""
    obj = {
        name: [{k: _json_value(v) for k, v in rec.items()} for rec in df.to_dict(orient="records")]
        for name, df in _tidy(groups)
    }
    return json.dumps(obj, indent=2, allow_nan=False) + "\n"


def to_csv(groups) -> str:
    """One long table: a `table` column naming the table, then the union of the columns."""
    frames = [df.assign(table=name) for name, df in _tidy(groups) if len(df)]
    if not frames:
        return "table\n"
    long = pd.concat(frames, ignore_index=True, sort=False)
    long = long[["table", *(c for c in long.columns if c != "table")]]
    buf = io.StringIO()
    long.to_csv(buf, index=False, lineterminator="\n")
    return buf.getvalue()


WRITERS = {"csv": to_csv, "json": to_json}  # the tidy formats: every table's data


def report(
    dirs: list[Path],
    fmt: str = "table",
    console: Console | None = None,
    pair: tuple[str, str] | None = None,
    root: Path | None = None,
    budgets: list[float] | None = None,
) -> str | None:
    """Print the tables of the given study folders (default: all under `root`, results/) as
    `fmt` (FORMATS), returning the text but for `table`; `budgets` replaces the frontiers'
    stored collision budgets (nothing is re-run)."""
    if fmt not in FORMATS:
        raise ResultsError(f"--format: unknown format {fmt!r} (one of {', '.join(FORMATS)})")
    loaded = load(list(dirs or []), root)
    if budgets is not None:
        frontiers = [m for m in loaded.map_data() if m.is_frontier]
        if not frontiers:
            raise ResultsError("--budget: none of the folders is a frontier (smfbench frontier)")
        for m in frontiers:
            m.spec["frontier"] = {**m.spec["frontier"], "budgets": list(budgets)}
    header, groups, notes = _parts(loaded, pair)
    if fmt == "table":
        console = console or Console()
        console.print(Text(header))
        for note in notes:
            console.print(Text(note, style="bold red"), soft_wrap=True)
        for heading, sections in groups:
            console.rule(Text(heading))
            for sec in sections:  # the title on its own line: a narrow table would wrap it
                console.print(Text(sec.title, style="bold"), soft_wrap=True)
                console.print(_rich_table(sec))
        return None
    text = to_markdown(header, groups, notes) if fmt == "markdown" else WRITERS[fmt](groups)
    if console is None:
        sys.stdout.write(text)
    else:
        console.print(text, markup=False, highlight=False, emoji=False, soft_wrap=True, end="")
    return text
