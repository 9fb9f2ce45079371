"""Estimation-error metrics shared by the filter and navigation studies."""

from __future__ import annotations

import numpy as np

from smfbench.model import STATE_NAMES, THETA, wrap_angle


def estimation_errors(true: np.ndarray, est: np.ndarray) -> np.ndarray:
    """Errors est - true (K, 4) with the heading difference wrapped to (-pi, pi]."""
    err = np.asarray(est, float) - np.asarray(true, float)
    err[:, THETA] = wrap_angle(err[:, THETA])
    return err


def error_summary(err: np.ndarray) -> dict[str, float]:
    """RMSE per state and of position, median and 95th-percentile position error (err: (K, 4))."""
    out = {
        f"rmse_{name}": float(np.sqrt(np.mean(err[:, i] ** 2)))
        for i, name in enumerate(STATE_NAMES)
    }
    pos = np.hypot(err[:, 0], err[:, 1])
    out["rmse_pos"] = float(np.sqrt(np.mean(pos**2)))
    out["median_pos_err_m"] = float(np.median(pos))
    out["p95_pos_err_m"] = float(np.percentile(pos, 95))
    return out
