"""Certified budgets (smfbench/analysis/certify.py) against scipy and simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom, binomtest

from smfbench.analysis import certify as c


@pytest.mark.parametrize(
    ("k", "n"), [(0, 1), (0, 50), (1, 50), (7, 50), (0, 299), (3, 600), (49, 50)]
)
def test_exact_bounds_equal_scipy_one_sided_clopper_pearson(k, n):
    upper = binomtest(k, n, alternative="less").proportion_ci(0.95, method="exact").high
    lower = binomtest(k, n, alternative="greater").proportion_ci(0.95, method="exact").low
    assert c.cp_upper(k, n) == pytest.approx(upper, abs=1e-11)
    assert c.cp_lower(k, n) == pytest.approx(lower, abs=1e-11)
    # and the definition: P(X <= k | upper) = alpha
    assert binom.cdf(k, n, c.cp_upper(k, n)) == pytest.approx(0.05, rel=1e-8)


def test_all_events_bound_at_one_and_none_at_zero():
    assert c.cp_upper(5, 5) == 1.0
    assert c.cp_lower(0, 5) == 0.0


@pytest.mark.parametrize(("k", "theta"), [(0, 0.01), (1, 0.01), (0, 0.001), (1, 0.001), (2, 0.05)])
def test_trials_needed_is_the_first_n_whose_bound_reaches_the_budget(k, theta):
    n = c.trials_needed(k, theta)
    ci = binomtest(k, n, alternative="less").proportion_ci(0.95, method="exact")
    before = binomtest(k, n - 1, alternative="less").proportion_ci(0.95, method="exact")
    assert ci.high <= theta < before.high


def test_the_issue_sample_sizes():
    assert [c.trials_needed(0, 0.01), c.trials_needed(1, 0.01)] == [299, 473]
    assert [c.trials_needed(0, 0.001), c.trials_needed(1, 0.001)] == [2995, 4742]


def test_rate_text_prints_events_trials_and_the_upper_bound():
    assert c.rate_text(0, 50) == "0/50, <= 5.8%"
    assert c.rate_text(0, 2995) == "0/2995, <= 0.10%"


def test_certifying_e_value_is_a_supermartingale_at_the_null_boundary():
    """E[e-value after n trials] <= 1 at rate theta, summed exactly over the binomial."""
    theta = 0.01
    for n in (10, 100, 400):
        k = np.arange(n + 1)
        logp = binom.logpmf(k, n, theta)
        for log_e in (c.log_e_certify, c.log_e_exceeds):
            e = np.array([log_e(int(j), n, theta) for j in k])
            assert float(np.exp(logp + e).sum()) <= 1 + 1e-9


def test_anytime_upper_bound_decides_as_the_rule_does():
    for k, n in [(0, 300), (0, 350), (1, 600), (0, 1000)]:
        u = c.anytime_upper(k, n)
        assert (c.decide(k, n, 0.01) == c.CERTIFIED) == (u <= 0.01 + 1e-6)
        assert u >= c.cp_upper(k, n)  # anytime validity costs something over a fixed n


def _simulate(rate: float, theta: float, runs: int, cap: int, block: int, seed: int):
    rng = np.random.default_rng(seed)
    return [c.sequential(rng.random(cap) < rate, theta, 0.05, block, cap) for _ in range(runs)]


def test_decision_rule_on_bernoulli_streams_false_certification_at_most_alpha():
    """Rates 0, theta/2, theta, 2 theta, 5 theta: certification at a rate >= theta happens at
    most alpha of the time (plus 3 Monte Carlo standard errors); so does stopping as exceeding
    at a rate <= theta; the table is printed with -s (docs/statistics.md holds it)."""
    theta, runs = 0.01, 2000
    table = c.simulate([0.0, theta / 2, theta, 2 * theta, 5 * theta], theta, runs=runs)
    print("\n" + table.to_string(index=False))
    tol = 0.05 + 3 * math.sqrt(0.05 * 0.95 / runs)
    assert (table.loc[table["rate"] >= theta, "certified"] <= tol).all()
    assert (table.loc[table["rate"] <= theta, "exceeds"] <= tol).all()
    assert table["certified"].iloc[0] == 1.0  # a collision-free stream is always certified
    assert table["median_trials"].iloc[-1] < 600  # at 5 theta it stops long before the cap


def test_false_certification_at_the_boundary_with_a_long_cap():
    """At rate theta with a cap of 20,000 the rule looks 400 times: still <= alpha."""
    theta, runs = 0.01, 400
    res = _simulate(theta, theta, runs, 20000, 50, seed=11)
    rate = sum(r.outcome == c.CERTIFIED for r in res) / runs
    assert rate <= 0.05 + 3 * math.sqrt(0.05 * 0.95 / runs)


def test_design_errors_name_the_quantity():
    with pytest.raises(ValueError, match="budget"):
        c.check_design(0.0, 0.05, 50, 600)
    with pytest.raises(ValueError, match="cap"):
        c.check_design(0.01, 0.05, 50, 10)


def test_fixed_sequence_stops_at_the_first_scale_not_certified():
    order = c.caution_order([0.5, 1.0, 3.0], [0, 7, 0])
    assert order == [3.0, 0.5, 1.0]
    got = c.fixed_sequence(order, {3.0: c.CERTIFIED, 0.5: c.EXCEEDS, 1.0: c.CERTIFIED})
    assert got == [3.0]


def test_fixed_sequence_family_wise_error_at_most_alpha_by_simulation():
    """Three scales at the null boundary (rate theta) tested in a fixed order: the chance that any
    is certified stays <= alpha, though each alone is tested at alpha."""
    theta, runs = 0.02, 3000
    rng = np.random.default_rng(5)
    wrong = 0
    for _ in range(runs):
        common = rng.random(600)  # common random numbers: the scales' streams are dependent
        outcomes = {
            s: c.sequential(common < theta * f, theta, 0.05, 50, 600).outcome
            for s, f in ((3.0, 1.0), (2.0, 1.0), (1.0, 1.5))
        }
        wrong += bool(c.fixed_sequence([3.0, 2.0, 1.0], outcomes))
    assert wrong / runs <= 0.05 + 3 * math.sqrt(0.05 * 0.95 / runs)


def test_futile_exactly_when_no_collision_free_continuation_certifies_by_the_cap():
    """Brute force: a point is futile at (k, n) iff no run of event-free trials after n (up to
    the cap) would be certified; one collision at 1% leaves a cap of 600 out of reach."""
    theta, cap = 0.01, 600
    for k in (0, 1, 2):
        for n in (k, 10, 100, 300, cap):
            if n < k:
                continue
            reach = any(c.decide(k, m, theta) == c.CERTIFIED for m in range(n, cap + 1))
            futile = c.decide(k, n, theta, cap=cap) == c.FUTILE
            assert futile == (not reach and c.decide(k, n, theta) == c.OPEN), (k, n)
    assert c.decide(1, 10, theta, cap=cap) == c.FUTILE
    assert c.decide(1, 10, theta, cap=5000) == c.OPEN  # a long cap can still absorb it
    assert c.decide(0, 10, theta, cap=cap) == c.OPEN


def test_the_futility_stop_changes_no_certification_within_the_cap():
    """The same 600-trial streams with the stop (cap 600) and in effect without it (a cap of
    10**7 that no stream of a few collisions reaches): the same streams certified, at the same
    trials; the stop only ends the others sooner."""
    rng = np.random.default_rng(8)
    for rate in (0.0, 0.002, 0.01, 0.05):
        for _ in range(200):
            x = rng.random(600) < rate
            stop = c.sequential(x, 0.01, 0.05, 10, 600)
            free = c.sequential(x, 0.01, 0.05, 10, 10**7)
            assert (stop.outcome == c.CERTIFIED) == (free.outcome == c.CERTIFIED)
            if stop.outcome == c.CERTIFIED:
                assert stop.trials == free.trials
            assert stop.trials <= free.trials
