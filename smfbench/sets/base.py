"""What an uncertainty set can do: the protocol every set an estimator returns satisfies.

A set holds the state x = [px, py, theta, v] (heading differences wrapped). `guaranteed` says
whether the estimator proves the truth lies in it whenever the noise respects its bounds (a
set-membership filter's set), or whether it is a heuristic (a UKF's k-sigma box).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from smfbench.sim.model import THETA, wrap_angle


@runtime_checkable
class UncertaintySet(Protocol):
    """A convex set of states, centred at `center` (4,)."""

    center: np.ndarray
    guaranteed: bool

    @property
    def kind(self) -> str:
        """The set's type as stored and printed: "ellipsoid", "zonotope" or "box"."""

    def support(self, n: np.ndarray) -> np.ndarray:
        """How far the set reaches from its centre along directions n (4,) or (k, 4)."""

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        """The smallest box [lo, hi] (4,), (4,) containing the set."""

    def outer_zonotopes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Zonotopes (centre (4,), generators (4, m)) each containing the set, tightest first."""

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether the state x (4,) lies in the set (heading difference wrapped)."""


@runtime_checkable
class SetValued(Protocol):
    """An estimator that returns its own uncertainty set."""

    def uncertainty_set(self, kappa_sigma: float) -> UncertaintySet:
        """The set of the current estimate (kappa_sigma: a covariance's confidence scale)."""


def offset(center: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x - center (4,), the heading difference wrapped to (-pi, pi]."""
    d = np.asarray(x, float) - center
    d[THETA] = wrap_angle(d[THETA])
    return d
