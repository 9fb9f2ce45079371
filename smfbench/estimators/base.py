"""The estimator interface shared by the SMF and the UKF."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Estimator(Protocol):
    """A recursive state estimator for x = [px, py, theta, v]."""

    center: np.ndarray  # (4,) current estimate (SMF centre or UKF mean)
    shape: np.ndarray  # (4, 4) SMF shape matrix or UKF covariance
    outliers_rejected: int  # measurement components rejected so far
    resets: int  # re-initialisations from a measurement so far
    last_outlier: bool  # whether the last update rejected any component

    def predict(self, u: np.ndarray) -> None:
        """Time update with input u (2,)."""

    def update(self, y: np.ndarray) -> None:
        """Measurement update with y (4,) = x + e."""
