"""analysis/summaries.py: per-controller frames of a study's trials, checked by hand and
against scipy's t-interval and Wilson interval."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from smfbench.analysis.summaries import (
    cause_shares,
    column_means,
    column_means_ci,
    controller_rates,
    outcome_counts,
)
from smfbench.store.stats import wilson_interval


def _trials() -> pd.DataFrame:
    outcome = ["reached", "collision", "reached", "error", "reached", "timeout", "reached"]
    return pd.DataFrame(
        {
            "controller": ["a", "a", "a", "a", "b", "b", "b"],
            "trial": [0, 1, 2, 3, 0, 1, 2],
            "outcome": outcome,
            "success": [o == "reached" for o in outcome],
            "rmse_px": [1.0, 2.0, 4.0, np.nan, 3.0, 3.0, 6.0],
            "time_to_goal_s": [10.0, 99.0, 20.0, 99.0, 5.0, 99.0, 7.0],
        }
    )


def test_controller_rates_count_successes_errors_and_the_wilson_interval():
    df = controller_rates(_trials(), ["b", "a", "none"]).set_index("controller")
    assert df.loc["a", ["n", "successes", "errors"]].tolist() == [4, 2, 1]
    assert df.loc["b", "success_rate"] == pytest.approx(2 / 3)
    assert (df.loc["a", "ci_lo"], df.loc["a", "ci_hi"]) == pytest.approx(wilson_interval(2, 4))
    assert df.loc["none", "n"] == 0 and math.isnan(df.loc["none", "success_rate"])
    assert list(df.index) == ["b", "a", "none"]


def test_outcome_counts_per_controller():
    df = outcome_counts(_trials(), ["a", "b"], ["reached", "collision", "timeout"])
    assert df.to_dict("records") == [
        {"controller": "a", "n": 4, "reached": 2, "collision": 1, "timeout": 0},
        {"controller": "b", "n": 3, "reached": 2, "collision": 0, "timeout": 1},
    ]


def test_means_with_t_interval_skip_nan_and_a_missing_column():
    df = column_means_ci(_trials(), ["a"], ["rmse_px", "absent"])
    a = df.iloc[0]
    x = np.array([1.0, 2.0, 4.0])
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    assert (a["mean"], a["ci_lo"], a["ci_hi"], a["n"]) == pytest.approx((x.mean(), lo, hi, 3))
    assert df.iloc[1]["n"] == 0 and math.isnan(df.iloc[1]["mean"])


def test_column_means_take_the_successful_trials_where_told():
    df = column_means(_trials(), ["a", "b"], ["time_to_goal_s", "absent"], ("time_to_goal_s",))
    assert df["time_to_goal_s"].tolist() == [15.0, 6.0]
    assert df["absent"].tolist() == [None, None]


def test_cause_shares_per_controller_in_the_tables_order():
    causes = pd.DataFrame({"controller": ["b", "a", "b"], "cause": ["x", "y", "x"]})
    df = cause_shares(causes, ["x", "y"])
    assert df[["controller", "failed", "cause", "count"]].values.tolist() == [
        ["b", 2, "x", 2],
        ["b", 2, "y", 0],
        ["a", 1, "x", 0],
        ["a", 1, "y", 1],
    ]
    assert df["share"].tolist() == [1.0, 0.0, 0.0, 1.0]


def test_payoff_tests_pair_each_smf_type_controller_with_the_baseline_and_holm_over_all():
    from smfbench.analysis.payoff import payoff_tests, significant
    from smfbench.store.stats import holm, mcnemar_exact

    n = 12
    rows = [(c, i, "reached" if c != "u" or i < 2 else "timeout") for c in "su" for i in range(n)]
    trials = pd.DataFrame(rows, columns=["controller", "trial", "outcome"])
    trials["success"] = trials["outcome"] == "reached"
    no_base = trials[trials["controller"] == "s"]
    df = payoff_tests([("one", trials, ["s"]), ("two", no_base, ["s"])], "u")
    assert df["label"].tolist() == ["one", "one"]  # a setting without the baseline: none
    arr = df[df["what"] == "more arrivals"].iloc[0]
    assert (arr["a_only"], arr["b_only"], bool(arr["smf_better"])) == (10, 0, True)
    assert arr["p_value"] == pytest.approx(mcnemar_exact(10, 0))
    assert df["p_holm"].tolist() == pytest.approx(holm(df["p_value"]).tolist())
    assert significant(df, better=True)["what"].tolist() == ["more arrivals"]
    assert significant(df, better=False).empty


def test_filter_rows_pair_the_chosen_filters_per_noise_and_count_centre_wins():
    from smfbench.analysis.filters import STATES, centre_wins, contained, filter_rows

    rows = []
    for noise, smf, ukf in (("gaussian", 1.0, 2.0), ("mixed", 3.0, 2.0)):
        for name, v in (("smf", smf), ("ukf", ukf)):
            rows.append({"filter": name, "noise": noise, **dict.fromkeys(STATES, v)})
            rows[-1]["containment_rate"] = 1.0 if noise == "gaussian" else float("nan")
    rows.append({"filter": "smf", "noise": "uniform", **dict.fromkeys(STATES, 0.0)})
    got = filter_rows(pd.DataFrame(rows), ("smf", "ukf"), ["mixed", "uniform", "gaussian"])
    assert [noise for noise, *_ in got] == ["mixed", "gaussian"]  # uniform lacks the UKF
    assert centre_wins(got) == (4, 8)
    assert contained(got) == [("gaussian", 1.0)]


def test_worst_case_sums_each_controllers_searches_beside_the_baseline():
    from smfbench.analysis.falsify import worst_case

    rows = []
    for opt, found in (("cma", [True, False]), ("random", [False, False])):
        for scene, f in enumerate(found):
            rows.append({"setting": 0, "setting_label": "s", "controller": "a", "optimizer": opt})
            rows[-1].update(scene=scene, falsified=f, episodes=10, budget=10, filtered=False)
            rows[-1].update(best_robustness_m=-0.1 if f else 0.2, violated_before_lapse=False)
            rows[-1].update(worst_cert_robustness_m=0.2, episodes_to_falsify=3 if f else None)
    df = worst_case(pd.DataFrame(rows), ["a", "b"])
    assert df.to_dict("records")[0] | {"worst_cert_robustness_m": None} == {
        "controller": "a",
        "falsified": 1,
        "searches": 2,
        "baseline_falsified": 0,
        "episodes": 20,
        "filtered": False,
        "violated_before_lapse": 0,
        "worst_cert_robustness_m": None,
    }
    assert df["controller"].tolist() == ["a"]  # b was not searched
