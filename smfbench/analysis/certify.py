"""Certified collision budgets (DESIGN.md 16, docs/statistics.md).

- Exact one-sided (Clopper-Pearson) bounds of a binomial rate, and the trials a claim needs.
- An anytime-valid sequential rule for "rate <= theta" against "rate > theta" on a Bernoulli
  stream: two e-processes (mixtures of likelihood ratios, i.e. constant bets), each a
  nonnegative supermartingale under its null, so by Ville's inequality the chance that one ever
  reaches 1/alpha under its null is at most alpha, whenever and however often it is looked at;
  a point stops as futile once certification is out of reach by the cap.
- Learn-then-Test's fixed-sequence selection over tuning points.

Pure functions: no printing, no I/O. No scipy.stats import (about 0.7 s a process).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.special import betaincinv

ALPHA = 0.05
# The certifying e-process bets on alternatives q = c theta (c < 1): weight 0.9 on c = 0 (a
# collision-free stream, the only kind a 1% budget can certify within a few hundred trials),
# the rest spread over c = 1/2, 1/4, 1/8, 1/16 (a stream with collisions, long or at wide budgets).
CERTIFY_BETS: tuple[tuple[float, float], ...] = (
    (0.0, 0.9),
    (0.5, 0.025),
    (0.25, 0.025),
    (0.125, 0.025),
    (0.0625, 0.025),
)
# The e-process against "rate <= theta" bets on q = c theta (c > 1), equal weights over the c
# with c theta < 1.
EXCEED_BETS: tuple[float, ...] = (1.5, 2.0, 3.0, 5.0, 10.0, 20.0)

CERTIFIED, EXCEEDS, OPEN = "certified", "exceeds", "open"
# Stopped for futility: even a collision-free run of trials up to the cap could not bring the
# certifying e-value to 1/alpha (one collision at 1% and a cap of 600 already does that).
FUTILE = "futile"


def _counts(k: int, n: int) -> tuple[int, int]:
    k, n = operator.index(k), operator.index(n)
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    return k, n


def _level(alpha: float) -> float:
    a = float(alpha)
    if not 0.0 < a < 1.0:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha!r}")
    return a


def _rate(theta: float, name: str = "theta") -> float:
    t = float(theta)
    if not 0.0 < t < 1.0:
        raise ValueError(f"{name} must lie in (0, 1), got {theta!r}")
    return t


def cp_upper(k: int, n: int, alpha: float = ALPHA) -> float:
    """Exact one-sided upper bound of a rate from k events in n trials at confidence 1 - alpha:
    scipy's binomtest(k, n, alternative='less').proportion_ci(1 - alpha).high; 1 when n = 0."""
    k, n = _counts(k, n)
    a = _level(alpha)
    if k == n:
        return 1.0
    return float(betaincinv(k + 1, n - k, 1.0 - a))


def cp_lower(k: int, n: int, alpha: float = ALPHA) -> float:
    """Exact one-sided lower bound (scipy's alternative='greater' .low); 0 when k = 0."""
    k, n = _counts(k, n)
    a = _level(alpha)
    if k == 0:
        return 0.0
    return float(betaincinv(k, n - k + 1, a))


def trials_needed(k: int, theta: float, alpha: float = ALPHA, limit: int = 10**8) -> int:
    """The fewest trials n whose exact upper bound with k events is <= theta (299 for k = 0 at
    1%, 473 for k = 1, 2,995 for 0.1%); the bound falls as n grows, so bisection finds it."""
    k = operator.index(k)
    t, a = _rate(theta), _level(alpha)
    if k < 0:
        raise ValueError(f"need k >= 0, got {k}")
    lo, hi = k + 1, max(k + 1, 2)
    while cp_upper(k, hi, a) > t:
        lo, hi = hi, 2 * hi
        if hi > limit:
            raise ValueError(f"more than {limit} trials needed for {k} events at {t:g}")
    while lo < hi:
        mid = (lo + hi) // 2
        if cp_upper(k, mid, a) <= t:
            hi = mid
        else:
            lo = mid + 1
    return lo


def pct(x: float) -> str:
    """A rate as the report prints a bound: one decimal from 1%, two below (5.8%, 0.10%)."""
    return f"{100 * x:.1f}%" if x >= 0.01 or x == 0 else f"{100 * x:.2f}%"


def rate_text(k: int, n: int, alpha: float = ALPHA) -> str:
    """`0/50, <= 5.8%`: the events, the trials and the exact one-sided upper bound."""
    return f"{k}/{n}, <= {pct(cp_upper(k, n, alpha))}"


def _log_lr(k: int, n: int, q: float, theta: float) -> float:
    """log of the likelihood ratio of rate q against rate theta for k events in n trials."""
    if q == 0.0:
        return -math.inf if k else -n * math.log1p(-theta)
    return k * math.log(q / theta) + (n - k) * (math.log1p(-q) - math.log1p(-theta))


def _log_mix(terms: list[tuple[float, float]]) -> float:
    """log sum w exp(l) over (w, l) pairs, stably."""
    top = max(lv for _, lv in terms)
    if top == -math.inf:
        return -math.inf
    return top + math.log(sum(w * math.exp(lv - top) for w, lv in terms))


def log_e_certify(k: int, n: int, theta: float) -> float:
    """log e-value against H0: rate >= theta after k events in n trials (CERTIFY_BETS).

    Each term prod_i (q/theta)^X_i ((1-q)/(1-theta))^(1-X_i) with q < theta has a factor of
    conditional mean 1 + (p - theta)(q - theta)/(theta (1 - theta)) <= 1 for every rate
    p >= theta: a nonnegative supermartingale, and so is their mixture with fixed weights."""
    k, n = _counts(k, n)
    t = _rate(theta)
    return _log_mix([(w, _log_lr(k, n, c * t, t)) for c, w in CERTIFY_BETS])


def log_e_exceeds(k: int, n: int, theta: float) -> float:
    """log e-value against H0: rate <= theta after k events in n trials (EXCEED_BETS, q > theta;
    the same argument with the inequality turned)."""
    k, n = _counts(k, n)
    t = _rate(theta)
    qs = [c * t for c in EXCEED_BETS if c * t < 1.0] or [(1.0 + t) / 2]
    return _log_mix([(1.0 / len(qs), _log_lr(k, n, q, t)) for q in qs])


def certifiable(k: int, cap: int, theta: float, alpha: float = ALPHA) -> bool:
    """Whether k events leave certification possible by `cap` trials: the certifying e-value
    grows with every event-free trial, so its best reach with k events is at n = cap."""
    return log_e_certify(k, cap, theta) >= -math.log(_level(alpha))


def decide(k: int, n: int, theta: float, alpha: float = ALPHA, cap: int | None = None) -> str:
    """`certified` (the e-value against rate > theta has reached 1/alpha), `exceeds` (the one
    against rate <= theta has), `futile` (with a cap: certification is out of reach by the cap),
    or `open`. Stopping for futility only ever gives up a certification, so it cannot raise the
    chance of a false one."""
    a = _level(alpha)
    if log_e_certify(k, n, theta) >= -math.log(a):
        return CERTIFIED
    if log_e_exceeds(k, n, theta) >= -math.log(a):
        return EXCEEDS
    if cap is not None and not certifiable(k, cap, theta, a):
        return FUTILE
    return OPEN


def anytime_upper(k: int, n: int, alpha: float = ALPHA, tol: float = 1e-7) -> float:
    """The anytime-valid upper bound: the smallest theta the certifying e-process rejects
    (its e-value grows with theta, so the rejected thetas are an interval [u, 1)). A point is
    certified at a budget exactly when this bound is <= the budget (up to tol)."""
    k, n = _counts(k, n)
    target = -math.log(_level(alpha))
    lo, hi = 0.0, 1.0
    if n == 0 or log_e_certify(k, n, 1.0 - 1e-12) < target:
        return 1.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if mid > 0 and log_e_certify(k, n, mid) >= target:
            hi = mid
        else:
            lo = mid
    return hi


@dataclass(frozen=True)
class Decision:
    """Where a sequential run stopped: `certified`, `exceeds`, `futile` (certification out of
    reach by the cap) or `open` (the stream ended first), the trials it used and the events."""

    outcome: str
    trials: int
    events: int


def check_design(theta: float, alpha: float, block: int, cap: int) -> None:
    """Validate a sequential design (ValueError naming the quantity)."""
    _rate(theta, "budget")
    _level(alpha)
    if operator.index(block) < 1:
        raise ValueError(f"block must be at least 1 trial, got {block}")
    if operator.index(cap) < block:
        raise ValueError(f"cap ({cap}) must be at least one block ({block})")


def block_ends(block: int, cap: int) -> list[int]:
    """The trial counts at which the rule looks: block, 2 block, ..., and the cap."""
    ends = list(range(block, cap + 1, block))
    return ends if ends and ends[-1] == cap else [*ends, cap]


BLOCK, CAP = 10, 600  # the default design: looks every 10 trials, at most 600 a point


def sequential(
    events: np.ndarray, theta: float, alpha: float = ALPHA, block: int = BLOCK, cap: int = CAP
) -> Decision:
    """Run the rule on a stream of events (n,) bool in blocks: stop at the first block end where
    it decides (a point that can no longer be certified by the cap is `futile` there; at the
    cap every point not certified is), else where the stream ends."""
    check_design(theta, alpha, block, cap)
    x = np.asarray(events, dtype=bool)
    cum = np.concatenate([[0], np.cumsum(x)])
    n = 0
    for n in block_ends(block, min(cap, x.size)):
        d = decide(int(cum[n]), n, theta, alpha, cap)
        if d != OPEN:
            return Decision(d, n, int(cum[n]))
    return Decision(OPEN, n, int(cum[n]))


def caution_order(scales: Sequence[float], events: Sequence[int]) -> list[float]:
    """Learn-then-Test's testing order, most cautious first: fewest events on the ordering
    trials, ties to the larger scale. Learnt on trials the test does not use."""
    if len(scales) != len(events):
        raise ValueError("one event count per scale")
    pairs = sorted(zip(scales, events, strict=True), key=lambda p: (p[1], -p[0]))
    return [float(s) for s, _ in pairs]


def fixed_sequence(order: Sequence[float], outcomes: dict[float, str]) -> list[float]:
    """The scales Learn-then-Test certifies: the prefix of `order` whose outcomes are all
    `certified` (it stops at the first that is not). Each test at level alpha, the chance of
    any false certification stays <= alpha: a false one needs the first true null in the order
    rejected, which happens with probability <= alpha."""
    out = []
    for s in order:
        if outcomes.get(s) != CERTIFIED:
            break
        out.append(float(s))
    return out


def simulate(
    rates: Sequence[float],
    theta: float,
    alpha: float = ALPHA,
    block: int = BLOCK,
    cap: int = CAP,
    runs: int = 2000,
    seed: int = 0,
):
    """The rule on `runs` Bernoulli streams per true rate: a frame with, per rate, the share of
    runs certified, stopped as exceeding and stopped as futile (certification out of reach by
    the cap), and the median trials used."""
    import pandas as pd

    rows = []
    for j, rate in enumerate(rates):
        rng = np.random.default_rng([seed, j])
        got = [sequential(rng.random(cap) < rate, theta, alpha, block, cap) for _ in range(runs)]
        share = {o: sum(d.outcome == o for d in got) / runs for o in (CERTIFIED, EXCEEDS, FUTILE)}
        rows.append(
            {
                "rate": float(rate),
                "certified": share[CERTIFIED],
                "exceeds": share[EXCEEDS],
                "futile": share[FUTILE],
                "median_trials": float(np.median([d.trials for d in got])),
                "mean_trials": float(np.mean([d.trials for d in got])),
                "runs": runs,
            }
        )
    return pd.DataFrame(rows)
