"""One heading convention in every exported step table (issue 22, item 5): true/meas headings
unwrapped, est_theta wrapped, the hull about it; compared modulo 2 pi, containment recomputed
from the exported columns equals what the filter measured (stored `inside`, containment_rate)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from smfbench.sim.model import wrap_angle
from smfbench.store.metrics import heading_in_interval, in_hull

from conftest import ROOT

STATES = ("px", "py", "theta", "v")
TWO_PI = 2.0 * np.pi


def _cols(df: pd.DataFrame, prefix: str) -> np.ndarray:
    return df[[f"{prefix}_{s}" for s in STATES]].to_numpy(float)


def _in_ellipsoid(df: pd.DataFrame, tol: float = 1e-9) -> np.ndarray:
    """Containment in E(est, P) from the exported columns, the heading difference wrapped."""
    d = _cols(df, "true") - _cols(df, "est")
    d[:, 2] = wrap_angle(d[:, 2])
    P = df[[f"P_{i}{j}" for i in range(4) for j in range(4)]].to_numpy(float).reshape(-1, 4, 4)
    q = np.einsum("ki,ki->k", d, np.linalg.solve(P, d[:, :, None])[:, :, 0])
    return q <= 1.0 + tol


def test_heading_in_interval_against_brute_force_over_turns():
    rng = np.random.default_rng(22)
    theta = rng.uniform(-15, 15, 20_000)
    lo = rng.uniform(-4, 4, theta.size)
    hi = lo + rng.uniform(0, 7, theta.size)  # some wider than a full turn
    brute = np.zeros(theta.size, bool)
    for k in range(-4, 5):  # theta + 2 pi k in [lo, hi] for some turn k
        t = theta + TWO_PI * k
        brute |= (t >= lo) & (t <= hi)
    assert np.array_equal(heading_in_interval(theta, lo, hi), brute)
    assert heading_in_interval(np.pi + 0.05, np.pi - 0.1, np.pi + 0.1)  # across +pi
    assert heading_in_interval(-np.pi + 0.05, np.pi - 0.1, np.pi + 0.1)  # wrapped truth
    assert heading_in_interval(4.3, 4.25 - TWO_PI, 4.35 - TWO_PI)  # unwrapped truth
    assert not heading_in_interval(0.0, 0.1, 0.2)


def _stored(name: str) -> pd.DataFrame:
    path = ROOT / "results" / name
    if not path.exists():
        pytest.skip(f"{path} is not stored")
    return pd.read_parquet(path)


@pytest.mark.parametrize("study", ["filter", "filter_families"])
def test_filter_steps_containment_from_the_exported_columns_equals_the_measured(study):
    steps = _stored(f"{study}/filter_steps.parquet")
    trials = _stored(f"{study}/filter_trials.parquet")
    smf = steps[steps["filter"] == "smf"]  # the ellipsoidal SMF: its P is its set
    assert smf["true_theta"].abs().max() > np.pi  # the truth's heading does leave (-pi, pi]
    inside = _in_ellipsoid(smf)
    rate = pd.Series(inside).groupby([smf["noise"].to_numpy(), smf["trial"].to_numpy()]).mean()
    stored = trials.set_index(["filter", "noise", "trial"]).loc["smf", "containment_rate"]
    assert np.array_equal(rate.to_numpy(), stored.loc[rate.index].to_numpy())
    for name, grp in steps.groupby("filter"):
        if grp["lo_theta"].isna().all():
            continue  # a UKF: no hull
        hull = in_hull(_cols(grp, "true"), _cols(grp, "lo"), _cols(grp, "hi"))
        raw = (grp["true_theta"] >= grp["lo_theta"]) & (grp["true_theta"] <= grp["hi_theta"])
        if name == "smf":  # the set lies in its hull: contained => in the hull
            assert not np.any(inside & ~hull)
            assert raw.mean() < hull.mean()  # what comparing unwrapped to wrapped got wrong
        rate_hull = pd.Series(hull).groupby([grp["noise"].to_numpy(), grp["trial"].to_numpy()])
        measured = trials.set_index(["filter", "noise", "trial"]).loc[name, "containment_rate"]
        got = rate_hull.mean()
        assert np.all(got.to_numpy() >= measured.loc[got.index].to_numpy())


@pytest.mark.parametrize("study", ["gaussian", "mixed", "zonotope_mixed", "zonotope_random"])
def test_navigation_steps_inside_is_recomputed_from_the_exported_columns(study):
    steps = _stored(f"{study}/steps.parquet")
    for name, grp in steps.groupby("controller"):
        if grp["lo_theta"].isna().all():
            assert not grp["inside"].any()  # no set, nothing contained
            continue
        stored = grp["inside"].to_numpy(bool)
        hull = in_hull(_cols(grp, "true"), _cols(grp, "lo"), _cols(grp, "hi"))
        assert not np.any(stored & ~hull), name  # the set lies in its hull
        if name == "smf_mpc":  # the ellipsoidal SMF: P is the set, containment exactly
            assert np.array_equal(_in_ellipsoid(grp), stored)
