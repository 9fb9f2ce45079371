"""Shared pieces of the figures: constants, pure helpers, loading, colours, layout, saving."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: set before pyplot is imported

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402
from scipy import special  # noqa: E402

from smfbench.config.presets import PAPER  # noqa: E402
from smfbench.config.schema import DEFAULT_FILTERS  # noqa: E402
from smfbench.errors import ResultsError  # noqa: E402
from smfbench.sim.noise import NoiseModel  # noqa: E402
from smfbench.store.facts import facts_of_meta  # noqa: E402
from smfbench.store.metrics import estimation_errors  # noqa: E402
from smfbench.store.results import read_json, read_parquet  # noqa: E402

DPI = 110
STATES = ("px", "py", "theta", "v")
STATE_UNITS = {"px": "m", "py": "m", "theta": "rad", "v": "m/s"}
ELLIPSE_EVERY = 15  # steps between drawn position ellipses
WINDOW = 10  # steps of the sliding RMSE window (1 s at dt = 0.1 s)
OUTLIER_FACTOR = 2.0  # a measurement error beyond this many bounds is an impulse outlier
LINESTYLES = {PAPER.robust: (0, (5, 2))}  # shares the UKF with PAPER.ukf: dashed so both show
TRIAL_COLORS = ("tab:purple", "tab:olive", "tab:cyan", "tab:brown", "tab:pink", "tab:gray")
KNOWN_COLORS = {  # the paper's three controllers, and the SMF and UKF of a filter study
    PAPER.smf: "tab:blue",
    PAPER.ukf: "tab:red",
    PAPER.robust: "tab:green",
    **dict(zip(DEFAULT_FILTERS, ("tab:blue", "tab:red"), strict=True)),
}
OUTLIER_COLOR = "tab:orange"


def ellipse_params(P2: np.ndarray, scale: float = 1.0) -> tuple[float, float, float]:
    """(width, height, angle_deg) of {p: (p - c)' (scale P2)^-1 (p - c) <= 1}, P2: (2, 2)."""
    P2 = 0.5 * (np.asarray(P2, float) + np.asarray(P2, float).T)
    lam, vec = np.linalg.eigh(scale * P2)
    lam = np.clip(lam, 0.0, None)
    angle = math.degrees(math.atan2(vec[1, 1], vec[0, 1]))
    return 2.0 * math.sqrt(lam[1]), 2.0 * math.sqrt(lam[0]), angle


def noise_pdf(model: NoiseModel, x: np.ndarray) -> np.ndarray:
    """Density of one noise component (bound b = model.bound[0]) at x (n,)."""
    x = np.asarray(x, float)
    b = float(model.bound[0])
    s = b / 3.0
    if model.kind == "uniform":
        return np.where(np.abs(x) <= b, 1.0 / (2.0 * b), 0.0)
    gauss = np.exp(-0.5 * (x / s) ** 2) / (s * math.sqrt(2.0 * math.pi))
    if model.kind == "gaussian" or model.outlier_prob == 0.0:
        return gauss
    lo, hi = (float(v) * b for v in model.outlier_scale)
    if hi > lo:  # N(0, s^2) convolved with the two-sided uniform impulse on [lo, hi]

        def cdf(z):
            return 0.5 * (1.0 + special.erf(z / (s * math.sqrt(2.0))))

        imp = (cdf(x + hi) - cdf(x + lo) + cdf(x - lo) - cdf(x - hi)) / (2.0 * (hi - lo))
    else:
        imp = 0.5 * (np.exp(-0.5 * ((x - lo) / s) ** 2) + np.exp(-0.5 * ((x + lo) / s) ** 2))
        imp = imp / (s * math.sqrt(2.0 * math.pi))
    p = float(model.outlier_prob)
    return (1.0 - p) * gauss + p * imp


def sliding_rmse(err: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """Trailing-window RMSE (K,) of the errors err (K,): sqrt(mean of the last `window` e^2)."""
    sq = pd.Series(np.asarray(err, float) ** 2)
    return np.sqrt(sq.rolling(window, min_periods=1).mean().to_numpy())


def position_errors(df: pd.DataFrame) -> np.ndarray:
    """|est - true| of the position (K,) of one step table."""
    return np.hypot(
        df["est_px"].to_numpy() - df["true_px"].to_numpy(),
        df["est_py"].to_numpy() - df["true_py"].to_numpy(),
    )


def state_errors(df: pd.DataFrame) -> np.ndarray:
    """est - true (K, 4), heading wrapped."""
    return estimation_errors(
        df[[f"true_{s}" for s in STATES]].to_numpy(), df[[f"est_{s}" for s in STATES]].to_numpy()
    )


def position_outliers(df: pd.DataFrame, bound) -> np.ndarray:
    """Steps (K,) bool whose position measurement error exceeds OUTLIER_FACTOR x the bound."""
    bx, by = float(bound[0]), float(bound[1])
    ex = np.abs(df["meas_px"].to_numpy() - df["true_px"].to_numpy())
    ey = np.abs(df["meas_py"].to_numpy() - df["true_py"].to_numpy())
    out = np.zeros(len(df), bool)
    if bx > 0:
        out |= ex > OUTLIER_FACTOR * bx
    if by > 0:
        out |= ey > OUTLIER_FACTOR * by
    return out


def _meta(folder: Path) -> dict:
    if not (folder / "meta.json").is_file():
        raise ResultsError(f"{folder}: no meta.json (not a study folder)")
    return read_json(folder / "meta.json")


def _steps(folder: Path, name: str) -> pd.DataFrame:
    path = folder / name
    if not path.is_file():
        raise ResultsError(f"{folder}: no {name}; re-run with --save-steps K to plot it")
    steps = read_parquet(path)
    if steps.empty:
        raise ResultsError(f"{path}: no saved steps; re-run with --save-steps K")
    return steps


def _ukf_based(meta: dict, trials: pd.DataFrame | None, name: str) -> bool:
    """Whether a controller's estimator has no guaranteed set (its facts; without them, no
    containment recorded)."""
    facts = facts_of_meta(meta)
    if name in facts:
        return not facts[name].guaranteed
    if trials is not None and "containment_rate" in trials:
        rates = trials.loc[trials["controller"] == name, "containment_rate"]
        return bool(len(rates)) and bool(rates.isna().all())
    return False


def _colors(names) -> dict[str, str]:
    cycle = [
        c
        for c in plt.rcParams["axes.prop_cycle"].by_key()["color"]
        if c not in ("#1f77b4", "#d62728", "#2ca02c")
    ]
    out, i = {}, 0
    for n in names:
        if n in KNOWN_COLORS:
            out[n] = KNOWN_COLORS[n]
        else:
            out[n] = cycle[i % len(cycle)]
            i += 1
    return out


def _siblings(folder: Path, skipped: list[str] | None = None) -> list[tuple[Path, dict]]:
    """Navigation study folders beside this one (itself included), Gaussian to heavy tails.

    A sibling whose meta.json or tables do not load is left out and named in `skipped`.
    """
    folder = Path(folder)
    found = []
    parent = folder.resolve().parent
    for d in sorted(p for p in parent.iterdir() if p.is_dir()):
        if d.resolve() == folder.resolve():
            found.append((folder, _meta(folder)))
        elif (d / "meta.json").is_file():
            try:
                meta = read_json(d / "meta.json")
                if not isinstance(meta, dict) or meta.get("study") != "navigation":
                    continue
                read_parquet(d / "trials.parquet")
                if (d / "steps.parquet").is_file():
                    read_parquet(d / "steps.parquet")
            except ResultsError as exc:
                if skipped is not None:
                    skipped.append(f"{d.name} ({exc})")
                continue
            found.append((d, meta))
    return sorted(found, key=lambda x: (float(x[1].get("kl_measurement") or 0.0), _scenario(*x)))


def _scenario(folder: Path, meta: dict) -> str:
    return str(meta.get("scenario") or meta.get("config", {}).get("name") or folder.name)


def _figure(nrows: int = 1, ncols: int = 1, **kw):
    """A figure laid out by matplotlib's constrained layout (room for outside legends)."""
    return plt.subplots(nrows, ncols, layout="constrained", **kw)


def _fig_legend(fig, axes, ncol: int = 6) -> None:
    """One legend below the figure from every labelled artist of the axes (no repeats)."""
    seen: dict[str, object] = {}
    for ax in np.ravel(axes):
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    if seen:
        fig.legend(
            list(seen.values()),
            list(seen),
            loc="outside lower center",
            ncol=ncol,
            fontsize=8,
            frameon=False,
        )


@dataclass
class Drawn:
    """One written figure: its PNG and the matplotlib Figure drawn (closed, still inspectable)."""

    path: Path
    figure: plt.Figure


def _save(fig, path: Path) -> Drawn:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return Drawn(path, fig)


def _trial0(steps: pd.DataFrame, by: dict) -> pd.DataFrame:
    """The first saved trial of one group (e.g. {"controller": "smf_mpc"}), sorted by step."""
    sel = steps
    for k, v in by.items():
        sel = sel[sel[k] == v]
    if sel.empty:
        return sel
    return sel[sel["trial"] == sel["trial"].min()].sort_values("step")


def _mark_outliers(ax, t: np.ndarray, mask: np.ndarray, label: bool = True) -> None:
    for i, tk in enumerate(t[mask]):
        ax.axvline(
            tk,
            color=OUTLIER_COLOR,
            alpha=0.45,
            lw=1.0,
            label=f"position outlier (|e| > {OUTLIER_FACTOR:g} b)" if label and i == 0 else None,
        )


def _draw_scene(ax, cfg: dict, reference) -> None:
    sc = cfg["scene"]
    grow = float(sc.get("vehicle_radius", 0.0)) + float(sc.get("safety_margin", 0.0))
    (x0, x1), (y0, y1) = sc["workspace"]
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="black", lw=1.2))
    for i, (ox, oy, r) in enumerate(sc.get("obstacles", [])):
        ax.add_patch(
            Circle(
                (ox, oy), r, color="0.45", alpha=0.85, lw=0, label="obstacle" if i == 0 else None
            )
        )
        ax.add_patch(
            Circle(
                (ox, oy),
                r + grow,
                fill=False,
                ls="--",
                ec="0.35",
                lw=0.9,
                label="obstacle + vehicle radius + margin" if i == 0 else None,
            )
        )
    if reference is not None and len(reference):
        ref = np.asarray(reference, float)
        ax.plot(ref[:, 0], ref[:, 1], color="black", ls=":", lw=1.4, label="reference path")
    sx, sy = sc["start"][:2]
    gx, gy = sc["goal"][:2]
    ax.plot(sx, sy, marker="o", color="tab:green", ms=8, ls="none", label="start")
    ax.plot(gx, gy, marker="*", color="gold", mec="black", ms=13, ls="none", label="goal")
    ax.add_patch(
        Circle((gx, gy), float(sc.get("goal_tolerance", 0.0)), fill=False, ec="goldenrod", lw=1.2)
    )
    pad = 0.3
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _ecdf(ax, err: np.ndarray, color: str, label: str) -> None:
    e = np.sort(err[np.isfinite(err)])
    if e.size == 0:
        return
    y = np.arange(1, e.size + 1) / e.size
    p50, p95 = np.percentile(e, [50, 95])
    ax.plot(
        e,
        y,
        color=color,
        lw=1.6,
        ls=LINESTYLES.get(label, "-"),
        label=f"{label}: p50 {100 * p50:.1f} cm, p95 {100 * p95:.1f} cm",
    )
    ax.plot([p50, p95], [0.5, 0.95], "o", color=color, mec="black", ms=6)
    for p, q in ((p50, 0.5), (p95, 0.95)):
        ax.plot([p, p], [0, q], color=color, ls=":", lw=1.0)


def _finish_cdf(ax, errs: list[np.ndarray]) -> None:
    allv = np.concatenate([e[np.isfinite(e)] for e in errs]) if errs else np.array([1.0])
    ax.set_xlim(0, float(np.percentile(allv, 99.5)) * 1.05 if allv.size else 1.0)
    ax.set_ylim(0, 1.01)
    ax.axhline(0.5, color="0.6", lw=0.6, ls="--")
    ax.axhline(0.95, color="0.6", lw=0.6, ls="--")
    ax.set_xlabel("position error |est - true| [m]")
    ax.set_ylabel("cumulative share of steps")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)


def _sliding_panel(
    ax, a: pd.DataFrame, b: pd.DataFrame, names: tuple[str, str], dt: float, bound
) -> None:
    k = min(len(a), len(b))
    a, b = a.iloc[:k], b.iloc[:k]
    t = a["step"].to_numpy() * dt
    ra = sliding_rmse(position_errors(a))
    rb = sliding_rmse(position_errors(b))
    ca, cb = KNOWN_COLORS.get(names[0], "tab:blue"), KNOWN_COLORS.get(names[1], "tab:red")
    ax.fill_between(
        t,
        ra,
        rb,
        where=ra <= rb,
        interpolate=True,
        color=ca,
        alpha=0.2,
        lw=0,
        label=f"{names[0]} better (lower RMSE)",
    )
    ax.fill_between(
        t,
        ra,
        rb,
        where=ra > rb,
        interpolate=True,
        color=cb,
        alpha=0.2,
        lw=0,
        label=f"{names[1]} better (lower RMSE)",
    )
    ax.plot(t, ra, color=ca, lw=1.4, label=names[0])
    ax.plot(t, rb, color=cb, lw=1.4, label=names[1])
    _mark_outliers(ax, t, position_outliers(a, bound))
    ax.set_ylabel(f"{WINDOW}-step RMSE pos [m]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
