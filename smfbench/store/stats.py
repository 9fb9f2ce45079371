"""Wilson intervals, exact McNemar tests, Holm adjustment, Pearson r, t-intervals of a mean."""

from __future__ import annotations

import functools
import math
import operator
from fractions import Fraction

import numpy as np
from scipy.special import ndtri, stdtrit

# No scipy.stats: its import costs about 0.7 s a process (a study's run, its workers, a report).


def _check_confidence(confidence: float) -> float:
    """Validate a confidence level in (0, 1)."""
    c = float(confidence)
    if not 0.0 < c < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    return c


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (lo, hi) of a binomial proportion; n = 0 gives (0.0, 1.0)."""
    k, n = operator.index(successes), operator.index(n)
    c = _check_confidence(confidence)
    if n < 0 or not 0 <= k <= max(n, 0):
        raise ValueError(f"need 0 <= successes <= n, got successes={k}, n={n}")
    if n == 0:
        return 0.0, 1.0
    # Newcombe (1998) method 3, the operations of scipy.stats.binomtest(k, n).proportion_ci(
    # method="wilson") in its order (bit for bit; tests/test_stats.py compares the two)
    p = k / n
    z = ndtri(0.5 + 0.5 * c)
    denom = 2 * (n + z**2)
    center = (2 * n * p + z**2) / denom
    delta = z / denom * math.sqrt(4 * n * p * (1 - p) + z**2)
    lo = 0.0 if k == 0 else max(0.0, float(center - delta))
    hi = 1.0 if k == n else min(1.0, float(center + delta))
    return lo, hi


@functools.lru_cache(maxsize=4096)
def mcnemar_exact(b: int, c: int) -> float:
    """Exact two-sided McNemar p-value from the discordant counts: min(1, 2 P(X <= min(b, c))),
    X ~ Binomial(b + c, 1/2), summed in integers and rounded once (no scipy.stats import)."""
    b, c = operator.index(b), operator.index(c)
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got b={b}, c={c}")
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1))  # 2^n P(X <= min(b, c))
    return min(1.0, float(Fraction(2 * tail, 2**n)))


def holm(p_values) -> np.ndarray:
    """Holm step-down adjusted p-values (m,) of one family of m tests, in the order given."""
    p = np.asarray(p_values, dtype=float).ravel()
    if p.size and (np.isnan(p).any() or (p < 0).any() or (p > 1).any()):
        raise ValueError("p-values must lie in [0, 1]")
    m = p.size
    if m == 0:
        return p
    order = np.argsort(p, kind="stable")
    stepped = np.maximum.accumulate((m - np.arange(m)) * p[order])
    out = np.empty(m)
    out[order] = np.minimum(1.0, stepped)
    return out


def _as_bool_vector(x: np.ndarray, name: str) -> np.ndarray:
    """A 1-D boolean array from bools or 0/1 values; anything else is an error."""
    a = np.asarray(x)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    if a.dtype != bool:
        if a.size and not np.isin(a, (0, 1)).all():
            raise ValueError(f"{name} must hold booleans or 0/1 values")
        a = a.astype(bool)
    return a


def paired_mcnemar(success_a: np.ndarray, success_b: np.ndarray) -> tuple[int, int, float]:
    """Paired outcomes (n,) bool of two controllers -> (a-only count, b-only count, exact p)."""
    a = _as_bool_vector(success_a, "success_a")
    b = _as_bool_vector(success_b, "success_b")
    if a.shape != b.shape:
        raise ValueError(f"paired outcomes need equal lengths, got {a.size} and {b.size}")
    only_a = int(np.count_nonzero(a & ~b))
    only_b = int(np.count_nonzero(~a & b))
    return only_a, only_b, mcnemar_exact(only_a, only_b)


def _pearson_checked(x: np.ndarray, y: np.ndarray) -> float | None:
    """Pearson r of x (n,), y (n,); None if n < 3 or a variance is zero; bad input raises."""
    xa = np.asarray(x, dtype=float)
    ya = np.asarray(y, dtype=float)
    if xa.ndim != 1 or ya.shape != xa.shape:
        raise ValueError(f"pearson needs 1-D arrays of equal length, got {xa.shape}, {ya.shape}")
    if not (np.isfinite(xa).all() and np.isfinite(ya).all()):
        raise ValueError("pearson inputs must be finite (no NaN or inf)")
    if xa.size < 3 or np.ptp(xa) == 0.0 or np.ptp(ya) == 0.0:
        return None
    dx = xa - xa.mean()
    dy = ya - ya.mean()
    dx /= np.abs(dx).max()  # rescale so the sums neither overflow nor underflow; r is invariant
    dy /= np.abs(dy).max()
    denom = math.sqrt(float(dx @ dx) * float(dy @ dy))
    if denom == 0.0:
        return None
    return float(np.clip(float(dx @ dy) / denom, -1.0, 1.0))


def pearson(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson correlation r in [-1, 1] of x (n,), y (n,); raises ValueError if undefined."""
    r = _pearson_checked(x, y)
    if r is None:
        raise ValueError(
            "Pearson r is undefined: need at least 3 points and non-zero variance in both x and y"
        )
    return r


def pearson_or_none(x: np.ndarray, y: np.ndarray) -> float | None:
    """Pearson r of x (n,), y (n,), or None if fewer than 3 points or a variance is zero."""
    return _pearson_checked(x, y)


def mean_ci(values: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean, lo, hi): the mean of values (n,) and its Student-t interval; NaN entries ignored."""
    c = _check_confidence(confidence)
    v = np.asarray(values, dtype=float).ravel()
    v = v[~np.isnan(v)]
    if v.size == 0:
        raise ValueError("mean_ci needs at least one non-NaN value")
    if not np.isfinite(v).all():
        raise ValueError("mean_ci values must be finite apart from ignored NaN entries")
    m = float(v.mean())
    if v.size == 1:
        return m, m, m
    half = float(stdtrit(v.size - 1, 0.5 + c / 2.0)) * float(v.std(ddof=1)) / math.sqrt(v.size)
    return m, m - half, m + half
