"""Frontier figures: per setting collision rate against arrival rate through the scales, and the
heatmap of arrivals at the tightest budget, best set-based minus best covariance-based."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import TwoSlopeNorm  # noqa: E402

from smfbench.analysis.frontier import scale_text  # noqa: E402
from smfbench.analysis.map_frames import (  # noqa: E402
    at_budget,
    budgets,
    frontier_points,
    set_minus_covariance,
    unguarded_below_1,
)
from smfbench.figures.heatmaps import _annotate  # noqa: E402
from smfbench.store.loading import MapData  # noqa: E402


def _file_part(setting: str) -> str:
    """A setting label as a file-name part (letters, digits, . _ - only)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", setting).strip("_") or "setting"


MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")  # a marker and a dash per controller, so
LINESTYLES = ("-", "--", "-.", ":")  # that two controllers on the same points both show


def _frontier_figure(m: MapData, points, setting: str, out: Path) -> Path:
    g = points[(points["part"] == "all") & (points["setting"] == setting)]
    unguarded = unguarded_below_1(m)
    fig, ax = plt.subplots(figsize=(6.4, 4.8), layout="constrained")
    for i, (ctrl, gc) in enumerate(g.groupby("controller", sort=False)):
        gc = gc.sort_values("scale")
        x, y = 100 * gc["collision_rate"].to_numpy(), 100 * gc["arrival_rate"].to_numpy()
        xerr = 100 * np.abs(gc[["collision_lo", "collision_hi"]].to_numpy().T - x / 100)
        yerr = 100 * np.abs(gc[["arrival_lo", "arrival_hi"]].to_numpy().T - y / 100)
        line = ax.errorbar(
            x,
            y,
            xerr=xerr,
            yerr=yerr,
            marker=MARKERS[i % len(MARKERS)],
            linestyle=LINESTYLES[i % len(LINESTYLES)],
            markerfacecolor="none" if i % 2 else None,
            capsize=2,
            label=ctrl,
        )
        for xi, yi, s in zip(x, y, gc["scale"], strict=True):
            ax.annotate(
                scale_text(float(s), ctrl in unguarded),
                (xi, yi),
                textcoords="offset points",
                xytext=(4, 4),
                fontsize=7,
                color=line[0].get_color(),
            )
    for b in budgets(m):
        ax.axvline(100 * b, color="grey", linestyle="--", linewidth=0.8)
        ax.text(  # above the axes, where no point is
            100 * b,
            1.005,
            f"{100 * b:g}%",
            transform=ax.get_xaxis_transform(),
            fontsize=7,
            color="grey",
            ha="center",
            va="bottom",
        )
    ax.set_xlabel(
        "collision rate [%] (Wilson 95%)"
        + ("; dashed: the collision budgets" if budgets(m) else "")
    )
    ax.set_ylabel("arrival rate [%] (Wilson 95%)")
    note = "; †: below 1, the set's guarantee given up" if unguarded else ""
    ax.set_title(f"{m.label}: {m.x_key} = {setting}\nlabels: margin scale{note}", pad=12)
    ax.set_xlim(left=-0.03 * ax.get_xlim()[1])  # 0 just inside the frame, at any zoom
    ax.set_ylim(-2, 102)
    ax.legend(fontsize=8)
    path = out / f"frontier_{_file_part(setting)}.png"
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def _difference_heatmap(m: MapData, chosen, out: Path) -> Path | None:
    tight = min(budgets(m), default=None)
    if tight is None:
        return None
    df = set_minus_covariance(m, chosen, tight)
    values = np.full((1, len(m.spec["x"]["values"])), np.nan)
    for r in df.itertuples():
        values[0, int(r.ix)] = 100 * r.difference
    fig, ax = plt.subplots(figsize=(2.0 + 1.5 * values.shape[1], 2.6), layout="constrained")
    lim = max(1.0, float(np.nanmax(np.abs(values))) if np.isfinite(values).any() else 1.0)
    im = ax.imshow(values, cmap="RdBu", norm=TwoSlopeNorm(0.0, -lim, lim), aspect="auto")
    _annotate(ax, im, values, "{:+.0f}")
    labels = sorted(df.itertuples(), key=lambda r: r.ix)
    ax.set_xticks([r.ix for r in labels], [r.setting for r in labels], rotation=20)
    ax.set_yticks([])
    ax.set_xlabel(m.x_key)
    ax.set_title(
        f"{m.label}: held-out arrivals at the {100 * tight:g}% collision budget,\n"
        f"best set-based minus best covariance-based [pp]"
    )
    fig.colorbar(im, ax=ax, label="pp")
    path = out / "frontier_set_minus_covariance.png"
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_frontier(m: MapData, out: Path) -> list[Path]:
    """One frontier figure per setting and the set-minus-covariance heatmap."""
    points = frontier_points(m)
    chosen = at_budget(m, points)
    paths = [
        _frontier_figure(m, points, s, out)
        for s in points.sort_values("ix")["setting"].drop_duplicates()
    ]
    heat = _difference_heatmap(m, chosen, out)
    return paths + ([heat] if heat is not None else [])
