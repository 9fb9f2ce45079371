"""Estimation-error figures: RMSE grid, position-error CDF, sliding-window RMSE."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from smfbench.figures.common import (
    LINESTYLES,
    STATE_UNITS,
    STATES,
    WINDOW,
    Drawn,
    _colors,
    _ecdf,
    _fig_legend,
    _figure,
    _finish_cdf,
    _save,
    _scenario,
    _sliding_panel,
    _trial0,
    _ukf_based,
    position_errors,
    state_errors,
)
from smfbench.store.facts import facts_of_meta, set_and_box
from smfbench.store.loading import controller_order
from smfbench.store.results import read_parquet


def _error_matrix(sel: pd.DataFrame, i: int) -> np.ndarray:
    """Errors of state i per saved trial (trials, max steps), NaN-padded."""
    series = [state_errors(g.sort_values("step"))[:, i] for _, g in sel.groupby("trial")]
    k = min(len(s) for s in series)  # the steps every saved trial reached
    return np.vstack([s[:k] for s in series])


def _fig_rmse_grid(sibs, out: Path) -> Drawn | None:
    rows = []
    for d, meta in sibs:
        if (d / "steps.parquet").is_file():
            rows.append((d, meta, read_parquet(d / "steps.parquet")))
    rows = [r for r in rows if not r[2].empty]
    if not rows:
        return None
    ctrls: list[str] = []
    for _, meta, st in rows:
        ctrls += [c for c in controller_order(meta, st["controller"].unique()) if c not in ctrls]
    colors = _colors(ctrls)
    fig, axes = _figure(len(rows), 4, figsize=(17, 3.1 * len(rows) + 0.8), squeeze=False)
    for r, (d, meta, st) in enumerate(rows):
        dt = float(meta["config"]["model"]["dt"])
        for i, s in enumerate(STATES):
            ax = axes[r, i]
            for c in ctrls:
                sel = st[st["controller"] == c]
                if sel.empty:
                    continue
                e = _error_matrix(sel, i)
                t = np.arange(e.shape[1]) * dt
                rms = np.sqrt(np.mean(e**2, axis=0))
                band = np.percentile(np.abs(e), [5, 95], axis=0)
                ax.fill_between(t, band[0], band[1], color=colors[c], alpha=0.18, lw=0)
                ax.plot(
                    t,
                    rms,
                    color=colors[c],
                    lw=1.0,
                    ls=LINESTYLES.get(c, "-"),
                    label=f"{c} ({e.shape[0]} trials)",
                )
            ax.set_title(f"{_scenario(d, meta)}: {s}", fontsize=10)
            ax.set_ylabel(f"|error| [{STATE_UNITS[s]}]")
            if r == len(rows) - 1:
                ax.set_xlabel("time [s]")
            ax.grid(alpha=0.3)
    _fig_legend(fig, axes)
    fig.suptitle(
        "Estimation error per scenario and state: RMS across the saved trials (line) "
        "and 5-95% band of |error| (shaded), up to the shortest saved trial"
    )
    return _save(fig, out / "rmse_grid.png")


def _fig_cdf_nav(study_dir, meta, steps, ctrls, out: Path) -> Drawn:
    colors = _colors(ctrls)
    fig, ax = _figure(figsize=(7.2, 4.8))
    errs = []
    for c in ctrls:
        e = position_errors(steps[steps["controller"] == c])
        errs.append(e)
        _ecdf(ax, e, colors[c], c)
    _finish_cdf(ax, errs)
    n = steps.groupby("controller")["trial"].nunique().max()
    ax.set_title(
        f"{_scenario(study_dir, meta)}: CDF of the position estimation error\n"
        f"(all steps of {n} saved trials per controller; dots at p50 and p95)"
    )
    return _save(fig, out / "position_error_cdf.png")


def _pick_pair(meta, trials, ctrls) -> tuple[str, str] | None:
    pair = set_and_box(facts_of_meta(meta), ctrls)
    if pair is not None:
        return pair
    smf = [c for c in ctrls if not _ukf_based(meta, trials, c)]
    ukf = [c for c in ctrls if _ukf_based(meta, trials, c)]
    return (smf[0], ukf[0]) if smf and ukf else None


def _fig_sliding_nav(study_dir, meta, trials, steps, ctrls, out: Path) -> Drawn | None:
    pair = _pick_pair(meta, trials, ctrls)
    if pair is None:
        return None
    a, b = (_trial0(steps, {"controller": c}) for c in pair)
    if a.empty or b.empty:
        return None
    cfg = meta["config"]
    fig, ax = _figure(figsize=(10, 4.4))
    _sliding_panel(ax, a, b, pair, float(cfg["model"]["dt"]), cfg["noise"]["measurement"]["bound"])
    ax.set_xlabel("time [s]")
    _fig_legend(fig, ax, ncol=5)
    ax.set_title(
        f"{_scenario(study_dir, meta)}: sliding-window ({WINDOW} steps) position RMSE, "
        f"{pair[0]} vs {pair[1]}, trial {int(a['trial'].iloc[0])}"
    )
    return _save(fig, out / "sliding_rmse.png")
