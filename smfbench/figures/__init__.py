"""Figures of a study folder (PNG), one module per figure family; `plot` is the dispatch point.

A new figure family (e.g. map heatmaps) is a module with a `plot_<kind>(study_dir, meta, out,
skipped) -> list[Drawn]` function registered in PLOTTERS under its study kind.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from smfbench.errors import ResultsError
from smfbench.figures.common import (
    Drawn,
    _meta,
    ellipse_params,
    noise_pdf,
    position_errors,
    position_outliers,
    sliding_rmse,
    state_errors,
)
from smfbench.figures.filter import plot_filter
from smfbench.figures.frontier import plot_frontier
from smfbench.figures.heatmaps import plot_map
from smfbench.figures.navigation import plot_navigation
from smfbench.store.loading import load_map
from smfbench.store.results import add_checksums, read_json

PLOTTERS: dict[str, Callable[[Path, dict, Path, list[str]], list[Drawn]]] = {
    "navigation": plot_navigation,
    "filter": plot_filter,
}

__all__ = [
    "PLOTTERS",
    "Drawn",
    "Rendered",
    "ellipse_params",
    "noise_pdf",
    "plot",
    "position_errors",
    "position_outliers",
    "render",
    "sliding_rmse",
    "state_errors",
]


@dataclass
class Rendered:
    """What `render` drew, and the sibling study folders it had to skip (name and reason)."""

    drawn: list[Drawn]
    skipped: list[str] = field(default_factory=list)

    @property
    def paths(self) -> list[Path]:
        """The PNG files written."""
        return [d.path for d in self.drawn]


def render(study_dir: Path, out_dir: Path | None = None) -> Rendered:
    """Draw and write every figure of a study folder; figures inside it get checksums in meta."""
    study_dir = Path(study_dir)
    if not study_dir.is_dir():
        raise ResultsError(f"{study_dir}: no such folder")
    if (study_dir / "map.json").is_file():
        paths = _plot_map_folder(study_dir, out_dir)
        _checksum_inside(study_dir, paths)
        return Rendered([Drawn(p, None) for p in paths])
    meta = _meta(study_dir)
    kind = meta.get("study")
    if kind not in PLOTTERS:
        raise ResultsError(
            f"{study_dir / 'meta.json'}: unknown study kind {kind!r} ({' or '.join(PLOTTERS)})"
        )
    out = Path(out_dir) if out_dir is not None else study_dir / "plots"
    out.mkdir(parents=True, exist_ok=True)
    skipped: list[str] = []
    drawn = PLOTTERS[kind](study_dir, meta, out, skipped)
    _checksum_inside(study_dir, [d.path for d in drawn])
    return Rendered(drawn, skipped)


def _plot_map_folder(map_dir: Path, out_dir: Path | None) -> list[Path]:
    """A map's heatmaps, or a frontier's figures (its map.json has a `frontier` entry)."""
    if not isinstance(read_json(map_dir / "map.json").get("frontier"), dict):
        return plot_map(map_dir, out_dir)
    out = Path(out_dir) if out_dir is not None else map_dir / "plots"
    out.mkdir(parents=True, exist_ok=True)
    return plot_frontier(load_map(map_dir), out)


def _checksum_inside(study_dir: Path, paths: list[Path]) -> None:
    """Record the checksums of the figures written inside the study folder in its meta.json."""
    inside = [p.resolve() for p in paths if p.resolve().is_relative_to(study_dir.resolve())]
    if inside:
        add_checksums(study_dir, [str(p.relative_to(study_dir.resolve())) for p in inside])


def plot(study_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Write the figures of a navigation or filter study folder as PNGs; return their paths."""
    return render(study_dir, out_dir).paths
