"""An extended Kalman filter as an smfbench plugin: the estimator `ekf` and the preset `ekf_mpc`."""

from smfbench_ekf.ekf import ExtendedKalmanFilter
from smfbench_ekf.plugin import EKF_MPC, ESTIMATOR, build

__all__ = ["EKF_MPC", "ESTIMATOR", "ExtendedKalmanFilter", "build"]
