"""The estimator interface: what the episode loop, the filter study and the MPC margin use.

Built-in estimators (smf, ukf) and plugins (docs/plugins.md) provide the same thing. A plugin
registers an `EstimatorPlugin` under the entry-point group `smfbench.estimators`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from smfbench.estimators.told import kalman_covariances

# What Estimator.shape is, and so how the MPC turns it into a margin along a normal n:
# "covariance": a covariance Sigma, margin kappa_sigma sqrt(n' Sigma n) (margin: sigma), and
#               open-loop propagation A Sigma A' + Q;
# "set":        the shape P of an ellipsoid {x : (x - c)' P^-1 (x - c) <= 1} containing a set
#               that holds the truth, margin its support function sqrt(n' P n) (margin:
#               support), open-loop propagation the SMF's outer time update; the estimator then
#               also provides contains(x). "ellipsoid", its earlier name, is read as "set".
Uncertainty = Literal["covariance", "set"]
UNCERTAINTIES: tuple[str, ...] = ("covariance", "set")
SET_KINDS: tuple[str, ...] = ("ellipsoid", "zonotope", "box")  # the types of sets/


@runtime_checkable
class Estimator(Protocol):
    """A recursive state estimator for x = [px, py, theta, v], y = x + e.

    Optional, used when present: `contains(x) -> bool` (set estimators: the containment rate),
    `interval_hull() -> (2, 4)` (lower and upper bounds: the half-width columns), `generators`
    (4, m) (a zonotope: the MPC takes its margin and risk from the zonotope),
    `uncertainty_set(kappa_sigma)` (its own sets.UncertaintySet: what the safety filter
    certifies from; without it, sets.estimate_set makes one of centre and shape).
    """

    center: np.ndarray  # (4,) current estimate (SMF centre or UKF mean), heading in (-pi, pi]
    shape: np.ndarray  # (4, 4) SMF shape matrix or covariance (see Uncertainty)
    outliers_rejected: int  # measurement components rejected so far
    resets: int  # re-initialisations from a measurement so far
    last_outlier: bool  # whether the last update rejected any component

    def predict(self, u: np.ndarray) -> None:
        """Time update with input u (2,) = [delta, a]."""

    def update(self, y: np.ndarray) -> None:
        """Measurement update with y (4,) = x + e."""


@dataclass(frozen=True)
class EstimatorInputs:
    """Everything an estimator is built from, for one episode or filter trial.

    model: ModelParams (dt, wheelbase, bounds); process, measurement: sim.noise.NoiseModel (bounds
    `b`, `covariance()`, `kind`); smf, ukf: the study's SMFParams and UKFParams with the
    controller's or filter entry's overrides.
    """

    y0: np.ndarray  # (4,) the first measurement
    model: Any
    process: Any
    measurement: Any
    smf: Any
    ukf: Any

    def kalman_covariances(self) -> tuple[np.ndarray, np.ndarray]:
        """The Q (4, 4) and R (4, 4) the built-in UKF is given (exact or nominal, scaled, a zero
        variance floored): what a fair Kalman-type plugin takes."""
        return kalman_covariances(self.process, self.measurement, self.ukf)


@dataclass(frozen=True)
class EstimatorPlugin:
    """What an entry point of the group `smfbench.estimators` refers to.

    set_kind and guaranteed describe the set its estimator's `uncertainty_set` returns (for
    the stored controller facts and the report): by default a set estimator's set is a
    guaranteed ellipsoid and a covariance's a heuristic box; "representation" (the built-in
    SMF) means the config's `smf.representation`.
    """

    build: Callable[[EstimatorInputs], Estimator]  # a fresh estimator for one episode
    uncertainty: Uncertainty
    description: str = ""
    set_kind: str | None = None
    guaranteed: bool | None = None

    def __post_init__(self) -> None:
        if self.uncertainty == "ellipsoid":  # the earlier name of "set"
            object.__setattr__(self, "uncertainty", "set")
        is_set = self.uncertainty == "set"
        if self.set_kind is None:
            object.__setattr__(self, "set_kind", "ellipsoid" if is_set else "box")
        if self.guaranteed is None:
            object.__setattr__(self, "guaranteed", is_set)
