"""A report table and its cells: `table` makes a Section's display rows from a frame, one
(header, cell) spec a column; the formatters below are the cells every table shares."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import pandas as pd

from smfbench.analysis.certify import ALPHA, rate_text

ERROR_MARK = "ERR"  # marks a cell whose study has errored trials
# text columns after the leading label columns
TEXT_COLUMNS = frozenset({"verdict", "set's guarantee", "best set-based keeping its guarantee"})


@dataclass
class Section:
    """One table of the report: display cells for table/markdown and tidy data for csv/json."""

    name: str
    title: str
    columns: list[str]
    rows: list[list[str]]
    data: pd.DataFrame
    left: int = 1  # how many leading columns are labels (left-aligned)

    def is_left(self, i: int) -> bool:
        """Whether column i holds text (left-aligned) rather than numbers."""
        return i < self.left or self.columns[i] in TEXT_COLUMNS

    def markdown(self) -> list[str]:
        """The table as GitHub markdown lines (a row of dashes when it has no rows)."""
        rows = self.rows or [["-" for _ in self.columns]]
        align = "|".join(":---" if self.is_left(i) else "---:" for i in range(len(self.columns)))
        return [_md_row(self.columns), f"|{align}|", *(_md_row(r) for r in rows)]


def _md_row(cells: list[str]) -> str:
    return "| " + " | ".join(v.replace("|", "\\|").replace("\n", " ") for v in cells) + " |"


Cell = str | Callable[[Any], str]  # a column's name (its value as text), or row -> text


def table(
    name: str,
    title: str,
    data: pd.DataFrame,
    cells: list[tuple[str, Cell]],
    left: int = 1,
    shown: pd.DataFrame | Iterable[Any] | None = None,
    nulls: bool = False,
) -> Section:
    """A Section of `data` whose display row for each row of `shown` (default: data; a frame or
    any rows) is one cell per (header, cell) pair; with `nulls`, a missing value is None."""
    frame = data if shown is None else shown
    if nulls:
        frame = frame.astype(object).where(frame.notna(), None)
    rows = frame.itertuples() if isinstance(frame, pd.DataFrame) else frame
    display = [[c(r) if callable(c) else str(getattr(r, c)) for _, c in cells] for r in rows]
    return Section(name, title, [h for h, _ in cells], display, data, left)


def md_table(rows: Iterable[Any], cells: list[tuple[str, Cell]], left: int) -> str:
    """A markdown table of `rows` after a finding's bullet (a blank line between)."""
    sec = table("", "", pd.DataFrame(), cells, left, shown=list(rows))
    return "\n\n" + "\n".join(sec.markdown()) + "\n"


def wide(
    data: pd.DataFrame,
    key: str,
    rows: list[tuple[Any, list[str]]],
    across: str,
    order,
    cell: Callable[[Any], str],
) -> list[list[str]]:
    """Display rows of tidy `data` pivoted: per (value of `key`, lead cells) of `rows`, the lead
    cells, then cell(data row) per value of `across` in `order` ("-" where there is none)."""
    got = {(getattr(r, key), getattr(r, across)): r for r in data.itertuples()} if len(data) else {}
    return [
        [*lead, *(cell(got[k, a]) if (k, a) in got else "-" for a in order)] for k, lead in rows
    ]


# ---------------------------------------------------------------------------------------------
# cells: a formatter applied to some of a row's columns


def of(fn: Callable[..., str], *columns: str) -> Callable[[Any], str]:
    """The cell fn(row.c1, row.c2, ...)."""
    return lambda r: fn(*(getattr(r, c) for c in columns))


def only(when: Callable[[Any], bool], cell: Callable[[Any], str]) -> Callable[[Any], str]:
    """cell(row) where when(row), else "-"."""
    return lambda r: cell(r) if when(r) else "-"


def fmt(value, digits: int = 4) -> str:
    """A number to `digits` decimals, "-" when missing."""
    if value is None or (isinstance(value, float) and value != value):
        return "-"
    return f"{value:.{digits}f}"


def num(digits: int, scale: float | None = None) -> Callable[[Any], str]:
    """A value (times `scale`) to `digits` decimals, "-" when missing."""
    return lambda v: fmt(v if v is None or scale is None else v * scale, digits)


def fmt_p(p: float) -> str:
    """A p-value as every table and sentence prints it: `0.0123`, `1.0000`, `4.8e-07`."""
    return f"{p:.4f}" if p >= 1e-3 else f"{p:.1e}"


def success_cell(successes: int, n: int, lo: float, hi: float, errors: int = 0) -> str:
    """`93.0% [86.3, 96.6]`: success rate with its Wilson 95% interval (`ERR` marks errors)."""
    rate = 100.0 * successes / n if n else 0.0
    cell = f"{rate:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"
    return f"{cell} {ERROR_MARK}{errors}" if errors else cell


def bound(k, n, alpha: float = ALPHA) -> str:
    """`0/50, <= 5.8%`: events in trials with the exact one-sided upper bound."""
    return rate_text(int(k), int(n), alpha)


def slash(a, b) -> str:
    """`3 / 1`: a row's two sides."""
    return f"{a} / {b}"


def colon(a, b) -> str:
    """`3:1`: discordant pairs."""
    return f"{a}:{b}"


def yes_no(v) -> str:
    return "yes" if v else "no"


def budget_pct(b: float) -> str:
    """`2%`: a collision budget."""
    return f"{100 * b:g}%"


# the cells every paired test prints: its p and Holm-adjusted p; a verdict of best against
# runner-up on held-out arrivals adds both, their discordant trials first
P_CELLS: list[tuple[str, Cell]] = [("p", of(fmt_p, "p_value")), ("Holm p", of(fmt_p, "p_holm"))]
BEST_CELLS: list[tuple[str, Cell]] = [
    ("best", "best"),
    ("runner-up", "runner_up"),
    ("discordant", of(colon, "best_only", "runner_up_only")),
    *P_CELLS,
]
