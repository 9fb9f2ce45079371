"""Uncertainty sets: what an estimator says the state may be (docs/development.md).

`Ellipsoid`, `Zonotope` and `Box` share one protocol (`UncertaintySet`): support, interval hull,
outer zonotopes, containment, and `guaranteed` (does the estimator prove the truth is inside).
The modules `ellipsoid` and `zonotope` also hold the set algebra the filters use.
"""

from smfbench.sets.base import SetValued, UncertaintySet
from smfbench.sets.box import Box
from smfbench.sets.ellipsoid import Ellipsoid
from smfbench.sets.estimate import estimate_set
from smfbench.sets.zonotope import Zonotope

__all__ = ["Box", "Ellipsoid", "SetValued", "UncertaintySet", "Zonotope", "estimate_set"]
