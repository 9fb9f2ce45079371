"""Trajectory figures: paths with ellipses over the scene, inputs, speed profiles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Ellipse

from smfbench.figures.common import (
    ELLIPSE_EVERY,
    KNOWN_COLORS,
    LINESTYLES,
    TRIAL_COLORS,
    Drawn,
    _colors,
    _draw_scene,
    _fig_legend,
    _figure,
    _save,
    _scenario,
    _trial0,
    _ukf_based,
    ellipse_params,
)


def _fig_trajectories(study_dir, meta, trials, steps, ctrls, out: Path) -> Drawn:
    cfg = meta["config"]
    n = len(ctrls)
    fig, axes = _figure(1, n, figsize=(5.0 * n, 5.6), squeeze=False)
    outcome = {}
    if trials is not None:
        outcome = {(r.controller, int(r.trial)): r.outcome for r in trials.itertuples()}
    for ax, c in zip(axes[0], ctrls, strict=True):
        _draw_scene(ax, cfg, meta.get("reference_path"))
        sel = steps[steps["controller"] == c]
        trial_ids = sorted(sel["trial"].unique())
        for j, tr in enumerate(trial_ids):
            df = sel[sel["trial"] == tr].sort_values("step")
            oc = outcome.get((c, int(tr)), "?")
            ax.plot(
                df["true_px"],
                df["true_py"],
                color=TRIAL_COLORS[j % len(TRIAL_COLORS)],
                lw=1.4,
                label=f"trial {tr} ({oc})",
            )
            if oc in ("collision", "out_of_bounds", "error"):
                ax.plot(
                    df["true_px"].iloc[-1], df["true_py"].iloc[-1], "x", color="red", ms=9, mew=2
                )
        ukf = _ukf_based(meta, trials, c)
        if trial_ids:
            df = sel[sel["trial"] == trial_ids[0]].sort_values("step")
            for k, row in enumerate(df.iloc[::ELLIPSE_EVERY].itertuples()):
                P2 = np.array([[row.P_00, row.P_01], [row.P_01, row.P_11]])
                w, h, ang = ellipse_params(P2, 4.0 if ukf else 1.0)
                ax.add_patch(
                    Ellipse(
                        (row.est_px, row.est_py),
                        w,
                        h,
                        angle=ang,
                        fill=False,
                        ec=KNOWN_COLORS.get(c, "tab:purple"),
                        lw=1.0,
                        label=("2-sigma position ellipse" if ukf else "SMF position ellipse")
                        + f" (trial {trial_ids[0]})"
                        if k == 0
                        else None,
                    )
                )
        kind = "UKF" if ukf else "SMF"
        ax.set_title(f"{c} ({kind} estimator)")
        ax.legend(loc="lower right", fontsize=7, framealpha=0.85)
    noise = cfg.get("noise", {}).get("measurement", {}).get("type", "?")
    fig.suptitle(
        f"{_scenario(study_dir, meta)} ({noise} measurement noise): true trajectories "
        f"of the saved trials, position sets every {ELLIPSE_EVERY} steps"
    )
    return _save(fig, out / "trajectories.png")


def _fig_inputs(study_dir, meta, steps, ctrls, out: Path) -> Drawn:
    cfg = meta["config"]
    dt = float(cfg["model"]["dt"])
    colors = _colors(ctrls)
    fig, (a1, a2) = _figure(2, 1, figsize=(10, 6.0), sharex=True)
    for c in ctrls:
        df = _trial0(steps, {"controller": c})
        t = df["step"].to_numpy() * dt
        ls = LINESTYLES.get(c, "-")
        a1.step(t, df["u_delta"], where="post", color=colors[c], lw=1.2, ls=ls, label=c)
        a2.step(t, df["u_a"], where="post", color=colors[c], lw=1.2, ls=ls, label=c)
    dmax, amax = float(cfg["model"]["delta_max"]), float(cfg["model"]["accel_max"])
    for ax, lim, name, unit in (
        (a1, dmax, "steering angle", "rad"),
        (a2, amax, "acceleration", "m/s²"),
    ):
        ax.axhline(lim, color="black", ls="--", lw=1.0, label="input bound")
        ax.axhline(-lim, color="black", ls="--", lw=1.0)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.set_ylim(-1.15 * lim, 1.15 * lim)
        ax.grid(alpha=0.3)
    a2.set_xlabel("time [s]")
    _fig_legend(fig, (a1, a2))
    a1.set_title(
        f"{_scenario(study_dir, meta)}: control inputs of the first saved trial with their bounds"
    )
    return _save(fig, out / "inputs.png")


def _fig_speed(study_dir, meta, steps, ctrls, out: Path) -> Drawn:
    cfg = meta["config"]
    dt = float(cfg["model"]["dt"])
    colors = _colors(ctrls)
    fig, ax = _figure(figsize=(10, 4.2))
    for c in ctrls:
        df = _trial0(steps, {"controller": c})
        ax.plot(
            df["step"].to_numpy() * dt,
            df["true_v"],
            color=colors[c],
            lw=1.4,
            ls=LINESTYLES.get(c, "-"),
            label=c,
        )
    vmax = float(cfg["model"]["v_max"])
    ax.axhline(vmax, color="black", ls="--", lw=1.0, label=f"v_max = {vmax:g} m/s")
    v_ref = cfg.get("mpc", {}).get("v_ref")
    if v_ref is not None:
        ax.axhline(float(v_ref), color="0.5", ls=":", lw=1.0, label=f"v_ref = {v_ref:g} m/s")
    ax.set_ylim(0, 1.1 * vmax)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("true speed [m/s]")
    ax.grid(alpha=0.3)
    _fig_legend(fig, ax)
    ax.set_title(f"{_scenario(study_dir, meta)}: speed profile of the first saved trial")
    return _save(fig, out / "speed_profiles.png")
