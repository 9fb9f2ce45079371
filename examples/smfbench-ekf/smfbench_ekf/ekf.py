"""Extended Kalman filter for x+ = f(x, u) + w, y = x + e (every state measured)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.special import gammaincinv

from smfbench.sim.model import THETA, wrap_angle

Fn = Callable[[np.ndarray, np.ndarray], np.ndarray]


class ExtendedKalmanFilter:
    """EKF with the smfbench estimator interface: predict(u), update(y), center, shape.

    Time update x- = f(x, u), P- = F P F' + Q with F = df/dx at (x, u); measurement update with
    H = I, the heading residual wrapped to (-pi, pi], Joseph-form covariance. It starts like the
    built-in UKF: x = y0, P = R. With `gate_prob`, a component whose normalised innovation
    squared exceeds the chi-square(1) quantile is skipped and counted, as the UKF's chi2 gate.
    """

    def __init__(
        self,
        y0: np.ndarray,
        Q: np.ndarray,
        R: np.ndarray,
        fx: Fn,
        jacobian: Fn,
        angle_index: int | None = THETA,
        gate_prob: float | None = None,
    ) -> None:
        self.fx, self.jacobian = fx, jacobian
        self.Q = np.asarray(Q, float)
        self.R = np.asarray(R, float)
        self.angle_index = angle_index
        n = len(y0)
        self.center = np.asarray(y0, float).copy()
        self._wrap(self.center)
        self.shape = self.R.copy() if np.any(self.R) else 1e-6 * np.eye(n)
        self._eye = np.eye(n)
        self.gate = None if gate_prob is None else float(2.0 * gammaincinv(0.5, gate_prob))
        self.outliers_rejected = 0
        self.resets = 0  # an EKF never re-initialises
        self.last_outlier = False

    def _wrap(self, x: np.ndarray) -> None:
        if self.angle_index is not None:
            x[self.angle_index] = wrap_angle(x[self.angle_index])

    def predict(self, u: np.ndarray) -> None:
        """x- = f(x, u), P- = F P F' + Q."""
        F = self.jacobian(self.center, u)
        x = np.array(self.fx(self.center, u), float)
        self._wrap(x)
        P = F @ self.shape @ F.T + self.Q
        self.center, self.shape = x, 0.5 * (P + P.T)

    def update(self, y: np.ndarray) -> None:
        """Kalman update with y (4,) = x + e, H = I (only the components the gate keeps)."""
        r = np.asarray(y, float) - self.center
        self._wrap(r)
        P, R = self.shape, self.R
        if self.gate is not None:
            keep = r * r / np.diag(P + R) <= self.gate
            self.last_outlier = not bool(keep.all())
            self.outliers_rejected += int((~keep).sum())
            if not keep.any():
                return
            if not keep.all():  # the update with only the kept rows of H = I
                H, R_k = self._eye[keep], R[np.ix_(keep, keep)]
                K = np.linalg.solve(H @ P @ H.T + R_k, H @ P).T  # P H' S^-1
                self._apply(K @ r[keep], self._eye - K @ H, K, R_k)
                return
        K = np.linalg.solve(P + R, P).T  # P S^-1 with H = I, S = P + R (S and P symmetric)
        self._apply(K @ r, self._eye - K, K, R)

    def _apply(self, dx: np.ndarray, IKH: np.ndarray, K: np.ndarray, R: np.ndarray) -> None:
        """x += dx (heading wrapped), Joseph form P = (I - K H) P (I - K H)' + K R K'."""
        x = self.center + dx
        self._wrap(x)
        P = IKH @ self.shape @ IKH.T + K @ R @ K.T
        self.center, self.shape = x, 0.5 * (P + P.T)
