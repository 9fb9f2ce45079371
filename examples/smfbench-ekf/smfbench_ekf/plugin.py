"""The objects the entry points name: the estimator `ekf` and the controller preset `ekf_mpc`."""

from __future__ import annotations

import numpy as np

from smfbench.estimators.base import EstimatorInputs, EstimatorPlugin
from smfbench.sim.model import jacobian_x, step_one
from smfbench_ekf.ekf import ExtendedKalmanFilter


def build(inputs: EstimatorInputs) -> ExtendedKalmanFilter:
    """An EKF of the bicycle model, given the Q and R the built-in UKF is given (and its gate)."""
    Q, R = inputs.kalman_covariances()
    dt, wheelbase = float(inputs.model.dt), float(inputs.model.wheelbase)

    def fx(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return step_one(x, np.asarray(u, float), dt, wheelbase)

    def jacobian(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return jacobian_x(x, u, dt, wheelbase)

    ukf = inputs.ukf
    return ExtendedKalmanFilter(
        inputs.y0, Q, R, fx, jacobian, gate_prob=ukf.gate_prob if ukf.gate == "chi2" else None
    )


ESTIMATOR = EstimatorPlugin(
    build=build,
    uncertainty="covariance",
    description="extended Kalman filter of the bicycle model (example plugin, smfbench-ekf)",
)

# EKF-MPC: the EKF mean as x_0 and the sigma margin kappa_sigma sqrt(n' Sigma n), as ukf_mpc
EKF_MPC = {"estimator": "ekf", "margin": "sigma", "risk": False}
