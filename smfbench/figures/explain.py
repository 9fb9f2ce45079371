"""The figure of one explained trial: the scene and paths above, its diagnostics over time below."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.patches import Circle, Ellipse

from smfbench.figures.common import (
    ELLIPSE_EVERY,
    _draw_scene,
    _figure,
    _save,
    ellipse_params,
)


def plot_explained(
    out: Path,
    cfg: dict,
    reference: np.ndarray,
    true: np.ndarray,
    est: np.ndarray,
    shapes: np.ndarray,
    scale: float,
    steps: pd.DataFrame,
    tightened: np.ndarray | None,
    title: str,
    dt: float,
    cause_step: int,
) -> Path:
    """Write the figure of one replayed trial to `out`.

    true, est (K+1, 4) states; shapes (K+1, 4, 4) the set shapes or covariances, drawn as
    {p: (p - c)' (scale P)^-1 (p - c) <= 1}; steps the diagnostics table; tightened (J, 3) the
    obstacles grown by r_vehicle + safety + the margin at the cause step (None: not drawn).
    """
    fig, axes = _figure(5, 1, figsize=(9.0, 13.0), gridspec_kw={"height_ratios": [3.2, 1, 1, 1, 1]})
    ax = axes[0]
    _draw_scene(ax, cfg, reference)
    if tightened is not None:
        for i, (ox, oy, r) in enumerate(tightened):
            ax.add_patch(
                Circle(
                    (ox, oy), r, fill=False, ec="tab:orange", lw=1.0,
                    label="tightened at the cause step" if i == 0 else None,
                )
            )  # fmt: skip
    ax.plot(true[:, 0], true[:, 1], color="black", lw=1.4, label="true path")
    ax.plot(est[:, 0], est[:, 1], color="tab:blue", lw=1.0, ls="--", label="estimate")
    for k in range(0, len(est), ELLIPSE_EVERY):
        w, h, ang = ellipse_params(shapes[k][:2, :2], scale)
        ax.add_patch(
            Ellipse(
                (est[k, 0], est[k, 1]), w, h, angle=ang, fill=False, ec="tab:blue", lw=0.6,
                alpha=0.7, label="position set / k-sigma ellipse" if k == 0 else None,
            )
        )  # fmt: skip
    end = true[-1, :2]
    ax.plot(*end, "x", color="tab:red", ms=9, mew=2, label="outcome")
    if 0 <= cause_step < len(true):
        ax.plot(*true[cause_step, :2], "o", color="tab:orange", ms=6, label="cause step")
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    t = steps["step"].to_numpy() * dt
    panels = [
        (axes[1], [("slack_stage1_m", "slack, stage 1"), ("slack_max_m", "slack, horizon")], "m"),
        (
            axes[2],
            [("margin_m", "margin along n"), ("error_normal_m", "error along n")],
            "m",
        ),
        (axes[3], [("true_v", "true speed"), ("est_v", "estimated speed")], "m/s"),
        (
            axes[4],
            [
                ("next_clearance_m", "true clearance"),
                ("next_halfplane_clearance_m", "half-plane clearance"),
                ("required_clearance_m", "required (safety + margin)"),
            ],
            "m",
        ),
    ]
    for a, cols, unit in panels:
        for col, label in cols:
            if col in steps:
                a.plot(t, steps[col].to_numpy(float), lw=1.0, label=label)
        a.axvline(cause_step * dt, color="tab:orange", lw=0.8, ls=":")
        a.set_ylabel(unit)
        a.legend(fontsize=7, loc="upper left")
        a.grid(alpha=0.3)
    axes[4].axhline(0.0, color="black", lw=0.6)
    axes[4].set_xlabel("time, s")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return _save(fig, out).path


def explain_figure(rp, out: Path) -> Path:
    """The figure of a Replay (studies/replay.py): its arrays, its cause and its scene."""
    log = rp.log
    true = np.asarray(log.true, float)
    est = np.asarray(log.est, float)
    shapes = np.asarray(log.shape, float)
    ctrl_sigma = rp.sigma_scale
    steps = rp.steps()
    cause = rp.cause
    tightened = None
    if cause is not None:
        m1 = rp.probe.margins_at(min(cause.step, len(rp.probe.steps) - 1))
        if m1 is not None:
            o = rp.probe.obstacles
            grow = rp.probe.r_vehicle + rp.probe.safety_margin
            tightened = np.column_stack([o[:, :2], o[:, 2] + grow + m1])
    cfg = rp.cfg.model_dump(mode="json")
    said = f"cause {cause.cause} (step {cause.step})" if cause else "no failure"
    title = (
        f"{rp.folder.name}\n{rp.controller} trial {rp.trial}, {rp.record['outcome']} at step "
        f"{rp.record['steps']}; {said}"
    )
    return plot_explained(
        out, cfg, np.asarray(rp.path.points), true, est, shapes, ctrl_sigma, steps, tightened,
        title, rp.cfg.model.dt, cause.step if cause else -1,
    )  # fmt: skip
