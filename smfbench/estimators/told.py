"""What each estimator is told of the noise: the UKF's Q and R, the SMF's bounds (for meta.json)."""

from __future__ import annotations

import numpy as np

from smfbench.sim.noise import NoiseModel

UKF_VARIANCE_FLOOR = 1e-10


def ukf_covariances(process: NoiseModel, measurement: NoiseModel, ukf) -> tuple:
    """The Q (4, 4) and R (4, 4) the UKF is told: exact or nominal, times noise_scale."""
    if ukf.noise == "nominal":
        Q, R = np.diag(process.nominal_variance()), np.diag(measurement.nominal_variance())
    else:
        Q, R = process.covariance(), measurement.covariance()
    if ukf.noise_scale != 1.0:
        Q, R = ukf.noise_scale * Q, ukf.noise_scale * R
    return Q, R


def kalman_covariances(process: NoiseModel, measurement: NoiseModel, ukf) -> tuple:
    """The Q (4, 4) and R (4, 4) the UKF is built with: ukf_covariances, a zero variance floored."""
    Q, R = ukf_covariances(process, measurement, ukf)
    return floored(Q), floored(R)


def ukf_given(process: NoiseModel, measurement: NoiseModel, ukf) -> dict:
    """What one UKF is told, for meta.json: mode, scale, gate, Q and R."""
    Q, R = ukf_covariances(process, measurement, ukf)
    return {
        "noise": ukf.noise,
        "noise_scale": ukf.noise_scale,
        "gate": ukf.gate,
        "gate_prob": ukf.gate_prob,
        "Q": Q.tolist(),
        "R": R.tolist(),
    }


def floored(cov: np.ndarray) -> np.ndarray:
    """A zero variance (noise type none) would make the UKF's innovation singular: floor it."""
    return cov + np.diag(np.where(np.diag(cov) > 0.0, 0.0, UKF_VARIANCE_FLOOR))


def noise_given(process: NoiseModel, measurement: NoiseModel, ukf=None) -> dict:
    """The noise parameters each estimator is given: UKF Q and R, SMF bounds (for meta.json)."""
    told = (
        ukf_given(process, measurement, ukf)
        if ukf is not None
        else {"Q": process.covariance().tolist(), "R": measurement.covariance().tolist()}
    )
    out = {
        "ukf": told,
        "smf": {"process_bound": process.b.tolist(), "measurement_bound": measurement.b.tolist()},
        "kl_process": process.kl_from_gaussian(),
        "kl_measurement": measurement.kl_from_gaussian(),
    }
    if process.motion:  # the bounds and Q are then those of the eps (sim/motion.py)
        out["process_model"] = "motion"
    return out
