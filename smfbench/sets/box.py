"""The box {x : |x - c| <= half} (componentwise): a UKF's k-sigma box, or a plugin's set."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from smfbench.sets.base import offset


def box_generators(half: np.ndarray) -> np.ndarray:
    """Generators (n, n) of the box |x| <= half (zero widths kept as zero columns)."""
    return np.diag(np.abs(np.asarray(half, float)))


@dataclass(frozen=True, eq=False)
class Box:
    """An axis-aligned box; `guaranteed` only if its estimator proves it holds the truth."""

    center: np.ndarray  # (4,)
    half: np.ndarray  # (4,) half-widths
    guaranteed: bool = False
    kind: ClassVar[str] = "box"

    @classmethod
    def k_sigma(cls, center: np.ndarray, covariance: np.ndarray, kappa_sigma: float) -> Box:
        """The kappa-sigma box of a covariance: half-widths kappa sqrt(diag Sigma) (a heuristic)."""
        half = kappa_sigma * np.sqrt(np.maximum(np.diag(np.asarray(covariance, float)), 0.0))
        return cls(np.asarray(center, float), half)

    def with_position_half(self, r: float) -> Box:
        """The same box with half-width r on both position axes (R-MPC's constant margin)."""
        half = np.array(self.half, float)
        half[:2] = r
        return Box(self.center, half, self.guaranteed)

    def support(self, n: np.ndarray) -> np.ndarray:
        return np.abs(np.asarray(n, float) * np.abs(self.half)).sum(axis=-1)

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        h = np.abs(self.half)
        return self.center - h, self.center + h

    def outer_zonotopes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        c = np.ascontiguousarray(self.center, float).copy()
        return [(c, np.ascontiguousarray(box_generators(self.half)))]

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(np.abs(offset(self.center, x)) <= np.abs(self.half) + tol))
