"""Filter-study figures: trajectories with outliers, sliding RMSE, error CDFs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from smfbench.config.schema import DEFAULT_FILTERS
from smfbench.figures.common import (
    KNOWN_COLORS,
    OUTLIER_COLOR,
    OUTLIER_FACTOR,
    WINDOW,
    Drawn,
    _ecdf,
    _fig_legend,
    _figure,
    _finish_cdf,
    _save,
    _sliding_panel,
    _steps,
    _trial0,
    position_errors,
    position_outliers,
)
from smfbench.figures.noise import _fig_noise_pdfs, _model_of

SMF, UKF = DEFAULT_FILTERS  # the filters these figures compare (a filter study's default)


def _noises(meta: dict, steps: pd.DataFrame) -> list[str]:
    order = list(meta.get("config", {}).get("noise_types") or [])
    present = list(dict.fromkeys(steps["noise"].astype(str)))
    return [n for n in order if n in present] + sorted(set(present) - set(order))


def _draw_filter_xy(ax, ref, smf, ukf, out_mask, labels: bool = True) -> None:
    """Measurements (grey, outliers marked), the truth and both estimates in the xy plane."""
    ax.scatter(
        ref["meas_px"],
        ref["meas_py"],
        s=6,
        color="0.6",
        alpha=0.7,
        label="measurements" if labels else None,
        zorder=1,
    )
    if out_mask.any():
        ax.scatter(
            ref["meas_px"][out_mask],
            ref["meas_py"][out_mask],
            marker="x",
            s=40,
            color=OUTLIER_COLOR,
            lw=1.6,
            zorder=4,
            label=f"outlier measurement (|e| > {OUTLIER_FACTOR:g} b)" if labels else None,
        )
    ax.plot(
        ref["true_px"],
        ref["true_py"],
        color="black",
        lw=2.0,
        label="true" if labels else None,
        zorder=2,
    )
    for name, df in ((SMF, smf), (UKF, ukf)):
        if not df.empty:
            ax.plot(
                df["est_px"],
                df["est_py"],
                color=KNOWN_COLORS[name],
                lw=1.2,
                label=f"{name.upper()} estimate" if labels else None,
                zorder=3,
            )


def _zoom_inset(ax, ref, worst, smf, ukf, out_mask, dt: float, half: float = 0.6) -> None:
    """A zoomed inset (lower left) around the largest estimation error after the first 20 steps."""
    err = position_errors(worst)
    skip = min(20, len(err) - 1)  # the initial transient is the same for every noise
    k = skip + int(np.argmax(err[skip:]))
    cx, cy = float(worst["true_px"].iloc[k]), float(worst["true_py"].iloc[k])
    ins = ax.inset_axes([0.02, 0.02, 0.38, 0.38])
    _draw_filter_xy(ins, ref, smf, ukf, out_mask, labels=False)
    ins.set_xlim(cx - half, cx + half)
    ins.set_ylim(cy - half, cy + half)
    ins.set_aspect("equal")
    ins.tick_params(labelsize=6)
    ins.set_title(f"zoom: largest error, t = {float(worst['step'].iloc[k]) * dt:.1f} s", fontsize=7)
    ax.indicate_inset_zoom(ins, edgecolor="0.3")


def _fig_filter_trajectory(meta, steps, noises, out: Path) -> Drawn:
    bound = meta["config"]["noise"]["measurement"]["bound"]
    dt = float(meta["config"]["model"]["dt"])
    n = len(noises)
    fig, axes = _figure(1, n, figsize=(5.4 * n, 5.2), squeeze=False)
    for ax, noise in zip(axes[0], noises, strict=True):
        smf = _trial0(steps, {"filter": SMF, "noise": noise})
        ukf = _trial0(steps, {"filter": UKF, "noise": noise})
        ref = smf if not smf.empty else ukf
        out_mask = position_outliers(ref, bound)
        _draw_filter_xy(ax, ref, smf, ukf, out_mask)
        ax.set_aspect("equal", adjustable="datalim")
        _zoom_inset(ax, ref, smf if not smf.empty else ukf, smf, ukf, out_mask, dt)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{noise} noise, trial {int(ref['trial'].iloc[0])}")
        ax.grid(alpha=0.3)
    _fig_legend(fig, axes)
    fig.suptitle(
        "Filter study: true trajectory, measurements and SMF / UKF estimates "
        "(inset: zoom on the largest SMF error)"
    )
    return _save(fig, out / "filter_trajectory.png")


def _fig_sliding_filter(meta, steps, noises, out: Path) -> Drawn:
    cfg = meta["config"]
    dt = float(cfg["model"]["dt"])
    bound = cfg["noise"]["measurement"]["bound"]
    fig, axes = _figure(
        len(noises), 1, figsize=(10, 2.9 * len(noises) + 0.6), sharex=True, squeeze=False
    )
    for ax, noise in zip(axes[:, 0], noises, strict=True):
        a = _trial0(steps, {"filter": SMF, "noise": noise})
        b = _trial0(steps, {"filter": UKF, "noise": noise})
        if a.empty or b.empty:
            ax.set_title(f"{noise} noise: needs both SMF and UKF steps")
            continue
        _sliding_panel(ax, a, b, DEFAULT_FILTERS, dt, bound)
        ax.set_title(f"{noise} noise, trial {int(a['trial'].iloc[0])}", fontsize=10)
    axes[-1, 0].set_xlabel("time [s]")
    _fig_legend(fig, axes)
    fig.suptitle(f"Filter study: sliding-window ({WINDOW} steps) position RMSE, SMF vs UKF")
    return _save(fig, out / "sliding_rmse.png")


def _fig_cdf_filter(meta, steps, noises, out: Path) -> Drawn:
    n = len(noises)
    fig, axes = _figure(1, n, figsize=(5.2 * n, 4.6), squeeze=False)
    for ax, noise in zip(axes[0], noises, strict=True):
        errs = []
        for name in DEFAULT_FILTERS:
            sel = steps[(steps["filter"] == name) & (steps["noise"] == noise)]
            if sel.empty:
                continue
            e = position_errors(sel)
            errs.append(e)
            _ecdf(ax, e, KNOWN_COLORS[name], name.upper())
        _finish_cdf(ax, errs)
        trials = steps.loc[steps["noise"] == noise, "trial"].nunique()
        ax.set_title(f"{noise} noise ({trials} saved trials)")
    fig.suptitle("Filter study: CDF of the position estimation error (dots at p50, p95)")
    return _save(fig, out / "position_error_cdf.png")


def plot_filter(study_dir: Path, meta: dict, out: Path, skipped: list[str]) -> list[Drawn]:
    """The figures of a filter study."""
    steps = _steps(study_dir, "filter_steps.parquet")
    noises = _noises(meta, steps)
    channel = meta["config"]["noise"]["measurement"]
    drawn = [
        _fig_filter_trajectory(meta, steps, noises, out),
        _fig_sliding_filter(meta, steps, noises, out),
        _fig_cdf_filter(meta, steps, noises, out),
        _fig_noise_pdfs([(f"{noise} noise", _model_of(channel, noise)) for noise in noises], out),
    ]
    return [d for d in drawn if d is not None]
