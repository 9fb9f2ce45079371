"""The uncertainty set of an estimate: the estimator's own, or what its declared kind makes of
its centre and shape."""

from __future__ import annotations

from functools import cache

import numpy as np

from smfbench.sets.base import SetValued, UncertaintySet
from smfbench.sets.box import Box
from smfbench.sets.ellipsoid import Ellipsoid


def estimate_set(est, uncertainty: str, kappa_sigma: float) -> UncertaintySet:
    """The set of estimator `est` now.

    An estimator that returns its own set (sets.SetValued: every built-in one, and a plugin
    that defines `uncertainty_set`) gives it; otherwise its declared uncertainty decides: a set
    estimator's shape is a guaranteed ellipsoid, a covariance gives the kappa-sigma box (a
    heuristic).
    """
    if _returns_own_set(type(est)):
        return est.uncertainty_set(kappa_sigma)
    center = np.asarray(est.center, float)
    if uncertainty == "covariance":
        return Box.k_sigma(center, est.shape, kappa_sigma)
    return Ellipsoid(center, np.asarray(est.shape, float))


@cache
def _returns_own_set(cls: type) -> bool:
    """Whether the estimator class is SetValued (it defines uncertainty_set), asked once per
    class: a runtime-checkable protocol's isinstance costs 4 us, and the safety filter asks
    every control step."""
    return issubclass(cls, SetValued)
