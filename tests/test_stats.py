"""Tests of smfbench.store.stats against scipy as an independent peer, plus analytic edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from smfbench.store.stats import (
    holm,
    mcnemar_exact,
    mean_ci,
    paired_mcnemar,
    pearson,
    pearson_or_none,
    wilson_interval,
)


def _wilson_closed_form(k: int, n: int, confidence: float) -> tuple[float, float]:
    """Wilson written out: (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    z = sps.norm.ppf(0.5 + confidence / 2.0)
    p = k / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - half) / (1 + z * z / n), (centre + half) / (1 + z * z / n)


@settings(max_examples=200, deadline=None)
@given(
    n=st.integers(1, 2000),
    frac=st.floats(0.0, 1.0),
    confidence=st.sampled_from([0.8, 0.9, 0.95, 0.99]),
)
def test_wilson_interval_matches_the_closed_form(n: int, frac: float, confidence: float) -> None:
    k = round(frac * n)
    lo, hi = wilson_interval(k, n, confidence)
    ref_lo, ref_hi = _wilson_closed_form(k, n, confidence)
    assert lo == pytest.approx(max(ref_lo, 0.0), abs=1e-12)
    assert hi == pytest.approx(min(ref_hi, 1.0), abs=1e-12)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_interval_is_bit_for_bit_scipy_binomtest_wilson() -> None:
    """The stored summaries were written with scipy's binomtest; the closed form must not move
    a bit of them (every k of the trial counts the studies use, then random k, n, confidence)."""
    rng = np.random.default_rng(11)
    cases = [(k, n, 0.95) for n in (1, 2, 3, 5, 6, 10, 20, 100) for k in range(n + 1)]
    for _ in range(300):
        n = int(rng.integers(1, 2001))
        cases.append((int(rng.integers(0, n + 1)), n, float(rng.choice([0.8, 0.9, 0.99]))))
    for k, n, confidence in cases:
        ci = sps.binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
        lo = 0.0 if k == 0 else max(0.0, float(ci.low))
        hi = 1.0 if k == n else min(1.0, float(ci.high))
        assert wilson_interval(k, n, confidence) == (lo, hi), (k, n, confidence)


def test_mean_ci_half_width_is_bit_for_bit_scipy_t_ppf() -> None:
    rng = np.random.default_rng(3)
    for n in (2, 3, 5, 10, 30, 100, 1000):
        v = rng.normal(1.0, 0.3, n)
        for confidence in (0.9, 0.95, 0.99):
            half = float(sps.t.ppf(0.5 + confidence / 2.0, n - 1)) * float(v.std(ddof=1))
            m = float(v.mean())
            half /= math.sqrt(n)
            assert mean_ci(v, confidence) == (m, m - half, m + half)


def test_wilson_interval_edges_are_exact() -> None:
    z = sps.norm.ppf(0.975)
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0
    assert hi == pytest.approx(z**2 / (20 + z**2), rel=1e-12)  # analytic upper bound at 0/n
    lo, hi = wilson_interval(20, 20)
    assert hi == 1.0
    assert lo == pytest.approx(20 / (20 + z**2), rel=1e-12)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_wilson_interval_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(5, 4)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(-1, 4)
    with pytest.raises(ValueError, match="confidence"):
        wilson_interval(1, 4, confidence=1.0)


@settings(max_examples=200, deadline=None)
@given(b=st.integers(0, 300), c=st.integers(0, 300))
def test_mcnemar_exact_matches_scipys_binomial_tail(b: int, c: int) -> None:
    p = mcnemar_exact(b, c)
    n = b + c
    if n:  # scipy's binomial tail as the peer (mcnemar_exact sums integers)
        tail = sps.binomtest(min(b, c), n, 0.5, alternative="less").pvalue
        ref = min(1.0, 2.0 * float(tail))
    else:
        ref = 1.0
    assert p == pytest.approx(ref, rel=1e-9, abs=1e-300)
    assert 0.0 <= p <= 1.0
    assert p == mcnemar_exact(c, b)


def test_mcnemar_exact_known_values() -> None:
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(3, 3) == 1.0
    assert mcnemar_exact(0, 5) == pytest.approx(2 / 32)  # 2 * P(X = 0), X ~ Bin(5, 1/2)
    assert mcnemar_exact(1, 9) == pytest.approx(2 * 11 / 1024)


def test_paired_mcnemar_counts_discordant_pairs() -> None:
    a = np.array([1, 1, 1, 0, 0, 1, 0, 1], dtype=bool)
    b = np.array([1, 0, 0, 0, 1, 1, 0, 0], dtype=bool)
    only_a, only_b, p = paired_mcnemar(a, b)
    assert (only_a, only_b) == (3, 1)
    assert p == pytest.approx(sps.binomtest(1, 4, 0.5).pvalue)
    assert paired_mcnemar(a.astype(int), b.astype(int)) == (only_a, only_b, p)
    assert paired_mcnemar(a, a) == (0, 0, 1.0)


def test_paired_mcnemar_rejects_mismatched_or_non_boolean_input() -> None:
    with pytest.raises(ValueError, match="equal lengths"):
        paired_mcnemar(np.ones(3, bool), np.ones(4, bool))
    with pytest.raises(ValueError, match="0/1"):
        paired_mcnemar(np.array([0.5, 1.0]), np.array([1, 0]))


@settings(max_examples=100, deadline=None)
@given(n=st.integers(3, 200), seed=st.integers(0, 2**32 - 1), rho=st.floats(-0.99, 0.99))
def test_pearson_matches_scipy_pearsonr(n: int, seed: int, rho: float) -> None:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n)
    y = rho * x + math.sqrt(1 - rho**2) * rng.standard_normal(n)
    assert pearson(x, y) == pytest.approx(sps.pearsonr(x, y).statistic, abs=1e-12)


def test_pearson_is_exact_on_lines_and_scale_invariant() -> None:
    x = np.array([1.0, 2.0, 4.0, 8.0])
    assert pearson(x, 3 * x - 2) == 1.0
    assert pearson(x, -x) == -1.0
    assert pearson(1e-200 * x, 1e200 * x**2) == pytest.approx(sps.pearsonr(x, x**2).statistic)


def test_pearson_raises_and_pearson_or_none_returns_none_when_undefined() -> None:
    cases = [([1.0, 2.0], [3.0, 4.0]), ([0.1, 0.1, 0.1], [1.0, 2.0, 3.0]), ([1, 2, 3], [5, 5, 5])]
    for x, y in cases:
        with pytest.raises(ValueError, match="undefined"):
            pearson(x, y)
        assert pearson_or_none(x, y) is None
    assert pearson_or_none([1, 2, 3], [1, 2, 4]) == pytest.approx(
        sps.pearsonr([1, 2, 3], [1, 2, 4]).statistic
    )


def test_pearson_rejects_nan_and_mismatched_lengths() -> None:
    with pytest.raises(ValueError, match="finite"):
        pearson_or_none([1.0, np.nan, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="equal length"):
        pearson_or_none([1.0, 2.0, 3.0], [1.0, 2.0])


def test_mean_ci_matches_scipy_t_interval_and_ignores_nan() -> None:
    rng = np.random.default_rng(7)
    v = rng.normal(2.0, 0.5, 25)
    m, lo, hi = mean_ci(np.concatenate([v, [np.nan, np.nan]]))
    ref_lo, ref_hi = sps.t.interval(0.95, v.size - 1, loc=v.mean(), scale=sps.sem(v))
    assert m == pytest.approx(v.mean(), rel=1e-14)
    assert (lo, hi) == pytest.approx((ref_lo, ref_hi), rel=1e-12)
    m99, lo99, hi99 = mean_ci(v, confidence=0.99)
    assert lo99 < lo < m < hi < hi99


def test_mean_ci_covers_the_true_mean_at_the_nominal_rate() -> None:
    rng = np.random.default_rng(2024)
    trials, n, mu = 4000, 8, 1.5
    samples = rng.normal(mu, 2.0, (trials, n))
    covered = sum(lo <= mu <= hi for _, lo, hi in map(mean_ci, samples))
    lo_ok, hi_ok = sps.binomtest(covered, trials).proportion_ci(0.999)
    assert lo_ok <= 0.95 <= hi_ok


def test_mean_ci_agrees_with_a_bootstrap_interval_for_a_large_sample() -> None:
    rng = np.random.default_rng(11)
    v = rng.exponential(1.0, 400)
    m, lo, hi = mean_ci(v)
    boot = sps.bootstrap(
        (v,),
        np.mean,
        confidence_level=0.95,
        n_resamples=4000,
        method="percentile",
        random_state=np.random.default_rng(3),
    )
    width = hi - lo
    assert boot.confidence_interval.low == pytest.approx(lo, abs=0.1 * width)
    assert boot.confidence_interval.high == pytest.approx(hi, abs=0.1 * width)


def test_mean_ci_edge_cases() -> None:
    assert mean_ci([3.25]) == (3.25, 3.25, 3.25)
    assert mean_ci([np.nan, 3.25, np.nan]) == (3.25, 3.25, 3.25)
    m, lo, hi = mean_ci([2.0, 2.0, 2.0])
    assert lo == m == hi == 2.0
    with pytest.raises(ValueError, match="non-NaN"):
        mean_ci([np.nan, np.nan])
    with pytest.raises(ValueError, match="non-NaN"):
        mean_ci([])
    with pytest.raises(ValueError, match="finite"):
        mean_ci([1.0, np.inf])


def _holm_rejections(p: list[float], alpha: float) -> set[int]:
    """Holm's step-down procedure as written: reject while (m - j) p_(j) <= alpha."""
    order = sorted(range(len(p)), key=lambda i: p[i])
    rejected: set[int] = set()
    for j, i in enumerate(order):
        if (len(p) - j) * p[i] > alpha:
            break
        rejected.add(i)
    return rejected


@settings(max_examples=200, deadline=None)
@given(p=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=12))
def test_holm_adjusted_p_rejects_exactly_what_the_step_down_procedure_rejects(p) -> None:
    adj = holm(p)
    assert adj.shape == (len(p),)
    assert ((adj >= np.asarray(p)) & (adj <= 1.0)).all()
    for alpha in (0.001, 0.01, 0.05, 0.1, 0.5):
        assert {i for i, a in enumerate(adj) if a <= alpha} == _holm_rejections(p, alpha)


def test_holm_known_values() -> None:
    # m = 3: sorted 0.01, 0.02, 0.04 -> 3 * 0.01, max(0.03, 2 * 0.02), max(0.04, 1 * 0.04)
    assert holm([0.04, 0.01, 0.02]) == pytest.approx([0.04, 0.03, 0.04])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    assert holm([]).size == 0
    with pytest.raises(ValueError, match="p-values"):
        holm([0.1, math.nan])
