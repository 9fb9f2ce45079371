"""Compiled (numba) kernels of the sets' algebra: the ellipsoid's principal parallelotope.

The numpy code's operations in its order: the symmetrised shape, LAPACK's dsyevd through
numba's np.linalg.eigh (the routine numpy's eigh calls), np.maximum's rule (a NaN or the first
of equals kept). On this machine the results are ellipsoid.principal_parallelotope's to the last
bit (tests/test_kernels.py). Imports nothing of smfbench (sets/ is below the estimators).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smfbench import array_boxing  # noqa: F401 - its boxer, before any kernel compiles

_NJIT = {"cache": True, "nogil": False, "fastmath": False, "error_model": "numpy"}


@njit(**_NJIT)
def principal_parallelotope(P: np.ndarray) -> np.ndarray:
    """ellipsoid.principal_parallelotope of a finite P (n, n): V diag(sqrt(max(lam, 0))) of
    the eigen-decomposition of 0.5 (P + P')."""
    n = P.shape[0]
    S = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            S[i, j] = 0.5 * (P[i, j] + P[j, i])
    lam, V = np.linalg.eigh(S)
    out = np.empty((n, n))
    for j in range(n):
        lj = lam[j]
        r = math.sqrt(lj if (lj >= 0.0 or math.isnan(lj)) else 0.0)
        for i in range(n):
            out[i, j] = V[i, j] * r
    return out


@njit(**_NJIT)
def outer_generators(P: np.ndarray) -> tuple[bool, np.ndarray, np.ndarray]:
    """Ellipsoid.outer_zonotopes' generators of a square P (n, n): whether P is finite, its
    principal parallelotope, and its interval hull's box diag(sqrt(max(diag P, 0))) (the
    np.maximum of ellipsoid.half_widths: -0.0 and below made 0.0, NaN kept). A P that is not
    finite gives (False, and empty arrays): the numpy code takes it."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            if not np.isfinite(P[i, j]):
                return False, np.empty((0, 0)), np.empty((0, 0))
    box = np.zeros((n, n))
    for i in range(n):
        d = P[i, i]
        box[i, i] = abs(math.sqrt(d if (d > 0.0 or d != d) else 0.0))
    return True, principal_parallelotope(P), box
