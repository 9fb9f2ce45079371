"""Map heatmaps: success-rate difference (significance marked), collision rate, RMSE ratio."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm, TwoSlopeNorm  # noqa: E402
from matplotlib.ticker import FormatStrFormatter  # noqa: E402

from smfbench.analysis.map_frames import (  # noqa: E402
    default_pair,
    filter_ratios,
    paired_cells,
)
from smfbench.analysis.rates import ALPHA  # noqa: E402
from smfbench.store.loading import MapData, load_map, value_label  # noqa: E402

SIG_NOTE = f"* Holm-adjusted p < {ALPHA}"


def _grid(m: MapData, df, column: str) -> np.ndarray:
    """A (len(y), len(x)) array of df[column] at each cell's (iy, ix); NaN where missing."""
    nx, ny = len(m.spec["x"]["values"]), len(m.spec["y"]["values"])
    out = np.full((ny, nx), np.nan)
    for r in df.itertuples():
        out[int(r.iy), int(r.ix)] = float(getattr(r, column))
    return out


def _axes_labels(ax, m: MapData, first: bool = True) -> None:
    xs = [value_label(v) for v in m.spec["x"]["values"]]
    ys = [value_label(v) for v in m.spec["y"]["values"]]
    ax.set_xticks(range(len(xs)), xs, rotation=20 if max(map(len, xs)) > 8 else 0)
    ax.set_yticks(range(len(ys)), ys if first else [])
    ax.set_xlabel(m.x_key)
    if first:
        ax.set_ylabel(m.y_key)


def _annotate(ax, im, values: np.ndarray, fmt: str, sig: np.ndarray | None = None) -> None:
    """Write each cell's value (and * where significant), white on dark cells."""
    for (iy, ix), v in np.ndenumerate(values):
        if np.isnan(v):
            continue
        r, g, b, _ = im.cmap(im.norm(v))
        color = "white" if 0.299 * r + 0.587 * g + 0.114 * b < 0.5 else "black"
        mark = "*" if sig is not None and sig[iy, ix] else ""
        ax.text(ix, iy, fmt.format(v) + mark, ha="center", va="center", fontsize=9, color=color)


def _panels(n: int, nx: int, ny: int):
    return plt.subplots(
        1, n, figsize=(2.0 + 1.5 * nx * n, 1.6 + ny), squeeze=False, layout="constrained"
    )


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def _success_difference(m: MapData, pair: tuple[str, str], out: Path) -> Path:
    df = paired_cells(m, pair)
    diff = 100 * _grid(m, df, "difference")
    sig = _grid(m, df, "p_holm") < ALPHA
    lim = max(float(np.nanmax(np.abs(diff))) if np.isfinite(diff).any() else 0.0, 1.0)
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * diff.shape[1], 1.2 + 1.0 * diff.shape[0]))
    im = ax.imshow(diff, cmap="RdBu", norm=TwoSlopeNorm(0.0, -lim, lim), origin="lower")
    _annotate(ax, im, diff, "{:+.0f}", sig)
    _axes_labels(ax, m)
    a, b = pair
    fig.colorbar(im, ax=ax, label=f"success rate {a} - {b} [pp]")
    ax.set_title(f"{m.label}: {a} - {b} success rate\n{SIG_NOTE} (exact McNemar)", fontsize=10)
    return _save(fig, out / "map_success_difference.png")


def _collision(m: MapData, out: Path) -> Path:
    ctrls = m.controllers
    nx, ny = len(m.spec["x"]["values"]), len(m.spec["y"]["values"])
    grids = []
    for ctrl in ctrls:
        grid = np.full((ny, nx), np.nan)
        for c in m.cells:
            g = c.study.trials[c.study.trials["controller"] == ctrl]
            if len(g):
                grid[c.iy, c.ix] = 100 * float((g["outcome"] == "collision").mean())
        grids.append(grid)
    vmax = max(max(float(np.nanmax(g)) for g in grids), 1.0)
    fig, axes = _panels(len(ctrls), nx, ny)
    for k, (ax, ctrl, grid) in enumerate(zip(axes[0], ctrls, grids, strict=True)):
        im = ax.imshow(grid, cmap="Reds", vmin=0, vmax=vmax, origin="lower")
        _annotate(ax, im, grid, "{:.0f}")
        _axes_labels(ax, m, k == 0)
        ax.set_title(ctrl, fontsize=10)
    fig.colorbar(im, ax=list(axes[0]), label="collision rate [%]", shrink=0.8)
    fig.suptitle(f"{m.label}: collision rate per cell", fontsize=11)
    return _save(fig, out / "map_collision_rate.png")


def _rmse_ratio(m: MapData, out: Path) -> Path:
    df = filter_ratios(m)
    one_each = not df["cell"].duplicated().any()  # e.g. x = noise_types: one panel for all
    noises = ["all"] if one_each else list(dict.fromkeys(df["noise"]))
    nx, ny = len(m.spec["x"]["values"]), len(m.spec["y"]["values"])
    ratios = df["ratio_pos"].to_numpy(float)
    span = max(float(np.nanmax(np.abs(np.log(ratios)))), np.log(1.1))
    norm = LogNorm(np.exp(-span), np.exp(span))
    fig, axes = _panels(len(noises), nx, ny)
    for k, (ax, noise) in enumerate(zip(axes[0], noises, strict=True)):
        sel = df if one_each else df[df["noise"] == noise]
        grid = _grid(m, sel, "ratio_pos")
        sig = _grid(m, sel, "p_holm") < ALPHA
        im = ax.imshow(grid, cmap="RdBu_r", norm=norm, origin="lower")
        _annotate(ax, im, grid, "{:.2f}", sig)
        _axes_labels(ax, m, k == 0)
        if not one_each:
            ax.set_title(f"{noise} noise", fontsize=10)
    bar = fig.colorbar(im, ax=list(axes[0]), label="SMF / UKF position RMSE", shrink=0.8)
    bar.ax.yaxis.set_major_formatter(FormatStrFormatter("%.2g"))
    bar.ax.yaxis.set_minor_formatter(FormatStrFormatter("%.2g"))
    fig.suptitle(
        f"{m.label}: SMF/UKF position RMSE ratio (< 1: SMF better)\n{SIG_NOTE} (Wilcoxon)",
        fontsize=10,
    )
    return _save(fig, out / "map_rmse_ratio.png")


def _causes(m: MapData, out: Path) -> Path | None:
    """A heatmap per cause (rows) and controller (columns): the share of each cell's trials
    that failed with that cause; None when no cell has a causes table."""
    tables = {(c.iy, c.ix): (c, c.causes()) for c in m.cells}
    found = [t for _, t in tables.values() if t is not None and len(t)]
    if not found:
        return None
    causes = sorted({str(v) for t in found for v in t["cause"]})
    ctrls = list(dict.fromkeys(str(v) for t in found for v in t["controller"]))
    nx, ny = len(m.spec["x"]["values"]), len(m.spec["y"]["values"])
    fig, axes = plt.subplots(
        len(causes),
        len(ctrls),
        figsize=(2.0 + 1.5 * nx * len(ctrls), 0.6 + (0.9 + 0.55 * ny) * len(causes)),
        squeeze=False,
        layout="constrained",
    )
    for i, cause in enumerate(causes):
        for j, ctrl in enumerate(ctrls):
            grid = np.full((ny, nx), np.nan)
            for c, t in tables.values():
                n = int((c.study.trials["controller"] == ctrl).sum())
                if t is not None and n:
                    k = int(((t["controller"] == ctrl) & (t["cause"] == cause)).sum())
                    grid[c.iy, c.ix] = 100.0 * k / n
            ax = axes[i, j]
            im = ax.imshow(grid, cmap="Purples", vmin=0, vmax=100, origin="lower")
            _annotate(ax, im, grid, "{:.0f}")
            _axes_labels(ax, m, j == 0)
            if i < len(causes) - 1:
                ax.set_xticks([])
                ax.set_xlabel("")
            ax.set_title(f"{ctrl}: {cause}", fontsize=9)
    fig.colorbar(im, ax=list(axes.ravel()), label="share of the cell's trials [%]", shrink=0.5)
    fig.suptitle(f"{m.label}: causes of the failed trials per cell", fontsize=11)
    return _save(fig, out / "map_causes.png")


def plot_map_causes(map_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Write a map's cause heatmaps (if its cells have causes tables); return the paths."""
    m = load_map(Path(map_dir))
    out = Path(out_dir) if out_dir is not None else m.path / "plots"
    out.mkdir(parents=True, exist_ok=True)
    done = _causes(m, out) if m.kind != "filter" else None
    return [] if done is None else [done]


def plot_map(
    map_dir: Path, out_dir: Path | None = None, pair: tuple[str, str] | None = None
) -> list[Path]:
    """Write a map's heatmaps as PNGs into <map>/plots (or out_dir); return their paths."""
    m = load_map(Path(map_dir))
    out = Path(out_dir) if out_dir is not None else m.path / "plots"
    out.mkdir(parents=True, exist_ok=True)
    if m.kind == "filter":
        return [_rmse_ratio(m, out)]
    paths = [_success_difference(m, pair or default_pair(m), out), _collision(m, out)]
    causes = _causes(m, out)
    return paths if causes is None else [*paths, causes]
