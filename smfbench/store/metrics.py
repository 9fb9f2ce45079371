"""Estimation-error metrics shared by the filter and navigation studies."""

from __future__ import annotations

import numpy as np

from smfbench.sim.model import STATE_NAMES, THETA, wrap_angle


def estimation_errors(true: np.ndarray, est: np.ndarray) -> np.ndarray:
    """Errors est - true (K, 4) with the heading difference wrapped to (-pi, pi]."""
    err = np.asarray(est, float) - np.asarray(true, float)
    err[:, THETA] = wrap_angle(err[:, THETA])
    return err


def rmse_summary(err: np.ndarray) -> tuple[dict[str, float], np.ndarray]:
    """RMSE per state and of position (err: (K, 4)), and the position errors (K,)."""
    out = {
        f"rmse_{name}": float(np.sqrt(np.mean(err[:, i] ** 2)))
        for i, name in enumerate(STATE_NAMES)
    }
    pos = np.hypot(err[:, 0], err[:, 1])
    out["rmse_pos"] = float(np.sqrt(np.mean(pos**2)))
    return out, pos


def error_summary(err: np.ndarray) -> dict[str, float]:
    """RMSE per state and of position, median and 95th-percentile position error (err: (K, 4))."""
    out, pos = rmse_summary(err)
    out["median_pos_err_m"] = float(np.median(pos))
    out["p95_pos_err_m"] = float(np.percentile(pos, 95))
    return out


def heading_in_interval(theta, lo, hi, tol: float = 1e-12) -> np.ndarray:
    """Whether each heading lies in [lo, hi] modulo 2 pi: the step tables' convention (true and
    measured headings unwrapped, est_theta wrapped to (-pi, pi], lo/hi_theta = est_theta -+ the
    half-width, so past +-pi by up to that; docs/cli.md "Step tables")."""
    d = np.mod(np.asarray(theta, float) - np.asarray(lo, float), 2.0 * np.pi)
    width = np.asarray(hi, float) - np.asarray(lo, float)
    return (d <= width + tol) | (d >= 2.0 * np.pi - tol)


def in_hull(true: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Whether each state (K, 4) lies in its interval hull [lo, hi] (K, 4), heading modulo 2 pi."""
    true, lo, hi = (np.asarray(a, float) for a in (true, lo, hi))
    others = [i for i in range(true.shape[1]) if i != THETA]
    inside = np.all((true[:, others] >= lo[:, others]) & (true[:, others] <= hi[:, others]), 1)
    return inside & heading_in_interval(true[:, THETA], lo[:, THETA], hi[:, THETA])


def step_columns(
    true: np.ndarray,
    meas: np.ndarray,
    est: np.ndarray,
    shapes: np.ndarray,
    u: np.ndarray,
    hulls: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The step-table columns of DESIGN.md 7: true_*, meas_*, est_* (K+1, 4), P_00..P_33 from
    shapes (K+1, 4, 4), u_delta, u_a from the inputs applied after each step (<= K+1, 2),
    NaN where no input followed (the last step), and the interval hull of a set-based
    estimate lo_px..lo_v, hi_px..hi_v from hulls (K+1, 2, 4) (NaN without one: the UKF)."""
    K1 = len(true)
    data: dict[str, np.ndarray] = {}
    for prefix, arr in (("true", true), ("meas", meas), ("est", est)):
        for i, s in enumerate(STATE_NAMES):
            data[f"{prefix}_{s}"] = np.asarray(arr)[:, i]
    flat = np.asarray(shapes).reshape(K1, 16)
    for idx in range(16):
        data[f"P_{idx // 4}{idx % 4}"] = flat[:, idx]
    padded = np.full((K1, 2), np.nan)
    if len(u):
        padded[: len(u)] = np.asarray(u)
    data["u_delta"], data["u_a"] = padded[:, 0], padded[:, 1]
    box = np.full((K1, 2, 4), np.nan) if hulls is None else np.asarray(hulls, float)
    for j, side in enumerate(("lo", "hi")):
        for i, s in enumerate(STATE_NAMES):
            data[f"{side}_{s}"] = box[:, j, i]
    return data


def halfwidths(hulls: np.ndarray | None) -> dict[str, float | None]:
    """Mean interval-hull half-width in px and py over steps (hulls (K, 2, 4)); None without."""
    if hulls is None or len(hulls) == 0:
        return {"halfwidth_px_m": None, "halfwidth_py_m": None}
    half = 0.5 * (np.asarray(hulls)[:, 1, :2] - np.asarray(hulls)[:, 0, :2])
    return {"halfwidth_px_m": float(half[:, 0].mean()), "halfwidth_py_m": float(half[:, 1].mean())}
