"""Build an estimator from a validated config: the registered builder of its kind."""

from __future__ import annotations

import numpy as np

from smfbench.estimators import registry
from smfbench.estimators.base import Estimator, EstimatorInputs
from smfbench.sim.noise import NoiseModel


def make_estimator(
    kind: str,
    y0: np.ndarray,
    model,
    process: NoiseModel,
    measurement: NoiseModel,
    smf,
    ukf,
) -> Estimator:
    """The estimator `kind` (built-in or plugin, estimators.registry; the caller checked it
    exists) for one episode, from the first measurement y0."""
    inputs = EstimatorInputs(np.asarray(y0, float).copy(), model, process, measurement, smf, ukf)
    return registry.spec(kind, "estimator").build(inputs)
