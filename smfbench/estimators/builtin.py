"""The built-in estimators, registered like plugins: the SMF (ellipsoid or zonotope, given the
bounds) and the UKF (given the covariances it is told, estimators.told)."""

from __future__ import annotations

from smfbench.estimators.base import Estimator, EstimatorInputs, EstimatorPlugin
from smfbench.estimators.smf import SetMembershipFilter
from smfbench.estimators.told import floored, ukf_covariances
from smfbench.estimators.ukf import MotionUKF, UnscentedKalmanFilter, bicycle_fx
from smfbench.estimators.zsmf import ZonotopeSMF


def build_smf(inputs: EstimatorInputs) -> Estimator:
    """The SMF of `smf.representation`: an ellipsoid or a zonotope."""
    model, process, smf = inputs.model, inputs.process, inputs.smf
    if smf.representation == "zonotope":
        return ZonotopeSMF(
            inputs.y0,
            process.b,
            inputs.measurement.b,
            model.dt,
            model.wheelbase,
            order=smf.zonotope_order,
            reduction=smf.zonotope_reduction,
            strip_gain=smf.zonotope_strip,
            tighten=smf.tighten,
            reset_after=smf.reset_after,
            outliers=smf.outliers,
            omne_window=smf.omne_window,
            motion_model=process.motion,
        )
    return SetMembershipFilter(
        inputs.y0,
        process.b,
        inputs.measurement.b,
        model.dt,
        model.wheelbase,
        minkowski=smf.minkowski,
        measurement_update=smf.measurement_update,
        tighten=smf.tighten,
        reset_after=smf.reset_after,
        outliers=smf.outliers,
        omne_window=smf.omne_window,
        motion_model=process.motion,
    )


def build_ukf(inputs: EstimatorInputs) -> Estimator:
    """The UKF given the covariances it is told (under the motion model Q(x, u): MotionUKF)."""
    model, process, ukf = inputs.model, inputs.process, inputs.ukf
    Q, R = ukf_covariances(process, inputs.measurement, ukf)
    gate = ukf.gate_prob if ukf.gate == "chi2" else None
    if process.motion:  # Q here is the eps covariance (ukf.MotionUKF)
        return MotionUKF(
            inputs.y0,
            Q,
            floored(R),
            model.dt,
            model.wheelbase,
            alpha=ukf.alpha,
            beta=ukf.beta,
            kappa=ukf.kappa,
            gate_prob=gate,
        )
    return UnscentedKalmanFilter(
        inputs.y0,
        floored(Q),
        floored(R),
        bicycle_fx(model.dt, model.wheelbase),
        alpha=ukf.alpha,
        beta=ukf.beta,
        kappa=ukf.kappa,
        gate_prob=gate,
    )


BUILTIN: dict[str, EstimatorPlugin] = {
    "smf": EstimatorPlugin(
        build_smf,
        "set",
        "set-membership filter (ellipsoid or zonotope: smf.representation)",
        set_kind="representation",
        guaranteed=True,
    ),
    "ukf": EstimatorPlugin(
        build_ukf, "covariance", "unscented Kalman filter", set_kind="box", guaranteed=False
    ),
}
