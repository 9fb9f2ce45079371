"""Controller facts (smfbench/store/facts.py) read from resolved controllers, never from names,
and the paired test of analysis/rates.py against scipy's exact binomial test."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binomtest

from smfbench.analysis.rates import paired, rates
from smfbench.config import NavigationConfig
from smfbench.mpc.controllers import resolve_all
from smfbench.store.facts import controller_facts, facts_of_meta, facts_records, set_and_box

from conftest import ROOT


def _resolved(controllers: list) -> list[dict]:
    cfg = NavigationConfig(controllers=controllers)
    return [
        json.loads(json.dumps(c.__dict__, default=lambda o: o.model_dump()))
        for c in resolve_all(cfg)
    ]


def test_a_custom_named_filtered_controller_is_paired_with_the_same_config_unfiltered():
    entries = _resolved(
        [
            "smf_mpc",
            "ukf_mpc",
            "smf_zono_mpc",
            {"name": "mine", "preset": "smf_zono_mpc", "safety": "backup"},
        ]
    )
    facts = controller_facts(entries)
    assert facts["mine"].filtered and facts["mine"].base == "smf_zono_mpc"
    assert facts["mine"].set_type == "zonotope" and facts["mine"].guaranteed
    assert facts["smf_mpc"].set_type == "ellipsoid" and facts["smf_mpc"].base is None
    assert facts["ukf_mpc"].set_type == "box" and not facts["ukf_mpc"].guaranteed
    assert set_and_box(facts, list(facts)) == ("smf_mpc", "ukf_mpc")


def test_a_filtered_controller_without_its_unfiltered_config_has_no_base():
    facts = controller_facts(
        _resolved(["smf_mpc", {"name": "z", "preset": "smf_zono_mpc", "safety": "backup"}])
    )
    assert facts["z"].filtered and facts["z"].base is None


def test_written_facts_are_read_back_and_stored_studies_derive_the_same():
    entries = _resolved(["smf_mpc", "smf_mpc_safe", "r_mpc"])
    derived = facts_of_meta({"controllers": entries})
    written = facts_of_meta({"controllers": [], "controller_facts": facts_records(entries)})
    assert written == derived and derived["smf_mpc_safe"].base == "smf_mpc"


@pytest.mark.parametrize("study", ["map_safety", "map_safety_motion"])
def test_every_stored_filtered_controller_finds_its_twin_from_its_config(study):
    for meta_path in sorted((ROOT / "results" / study).glob("*/meta.json")):
        facts = facts_of_meta(json.loads(meta_path.read_text()))
        filtered = [f for f in facts.values() if f.filtered]
        assert filtered, meta_path
        for f in filtered:  # the stored presets happen to be named <base>_safe
            assert f.base is not None and f.name == f"{f.base}_safe", meta_path


def test_paired_is_the_exact_mcnemar_of_the_discordant_trials_both_ran():
    rng = np.random.default_rng(3)
    a, b = rng.random(40) < 0.7, rng.random(40) < 0.4
    t = pd.DataFrame(
        {
            "trial": list(range(40)) + list(range(1, 40)),  # b misses trial 0
            "controller": ["a"] * 40 + ["b"] * 39,
            "success": list(a) + list(b[1:]),
            "outcome": "reached",
        }
    )
    got = paired(t, "a", "b")
    only_a = int((a[1:] & ~b[1:]).sum())
    only_b = int((~a[1:] & b[1:]).sum())
    want = binomtest(min(only_a, only_b), only_a + only_b, 0.5).pvalue
    assert (got.pairs, got.a_only, got.b_only) == (39, only_a, only_b)
    assert got.p_value == pytest.approx(want, rel=1e-12)
    r = rates(t).set_index("controller")
    assert (r.loc["a", "count"], r.loc["a", "n"]) == (int(a.sum()), 40)


def test_a_tube_controller_extends_the_same_config_without_the_tube_whatever_its_name():
    entries = _resolved(
        [
            "smf_mpc",
            "smf_zono_mpc",
            {"name": "tubular", "preset": "smf_tube_mpc"},
            {"name": "wide", "preset": "smf_tube_mpc", "margin_scale": 2.0},
            "smf_tube_mpc_safe",
        ]
    )
    facts = controller_facts(entries)
    assert facts["tubular"].extends == "smf_zono_mpc"
    assert facts["wide"].extends is None  # another margin scale: no controller it extends
    assert facts["smf_tube_mpc_safe"].extends is None  # no filtered zonotopic SMF-MPC here
    assert facts["smf_tube_mpc_safe"].base == "tubular"  # the same config unfiltered
    assert facts["smf_zono_mpc"].extends is None
    # facts written before `extends` existed take it from the stored controllers
    old = [{k: v for k, v in r.items() if k != "extends"} for r in facts_records(entries)]
    assert facts_of_meta({"controllers": entries, "controller_facts": old}) == facts


def test_tube_rows_count_arrivals_unsafe_trials_and_causes_against_scipy():
    from smfbench.analysis.tube import tube_rows

    rng = np.random.default_rng(2)
    cells = []
    for x in ("bias", "drift"):
        n = 60
        out_t = rng.choice(["reached", "timeout", "collision"], n, p=[0.8, 0.15, 0.05])
        out_b = rng.choice(["reached", "out_of_bounds", "collision"], n, p=[0.7, 0.1, 0.2])
        trials = pd.DataFrame(
            {
                "controller": ["t"] * n + ["b"] * n,
                "trial": list(range(n)) * 2,
                "outcome": [*out_t, *out_b],
            }
        ).assign(success=lambda d: d["outcome"] == "reached")
        causes = pd.DataFrame(
            {"controller": ["b", "b", "t"], "cause": ["speed_underestimated"] * 2 + ["blocked"]}
        )
        cells.append({"x": x, "y": 1, "trials": trials, "causes": causes})
    df = tube_rows(cells, [("t", "b")])
    for c, r in zip(cells, df.itertuples(), strict=True):
        t = c["trials"].pivot(index="trial", columns="controller", values="success")
        t_only, b_only = int((t["t"] & ~t["b"]).sum()), int((t["b"] & ~t["t"]).sum())
        assert (r.tube_only, r.base_only) == (t_only, b_only)
        want = binomtest(min(t_only, b_only), t_only + b_only, 0.5).pvalue
        assert r.p_value == pytest.approx(min(1.0, want))
        tr = c["trials"]
        assert r.base_unsafe == int(
            tr[tr.controller == "b"].outcome.isin(["collision", "out_of_bounds"]).sum()
        )
        assert (r.base_speed_underestimated, r.tube_speed_underestimated) == (2, 0)
    ps = sorted(df["p_value"])
    assert df["p_holm"].max() == pytest.approx(min(1.0, max(2 * ps[0], ps[1])))


def test_the_papers_roles_are_the_default_controllers_and_their_facts_fit_the_roles():
    from smfbench.config.presets import PAPER

    assert NavigationConfig().controllers == list(PAPER)
    facts = controller_facts(_resolved(list(PAPER)))
    assert facts[PAPER.smf].set_type == "ellipsoid" and facts[PAPER.smf].guaranteed
    assert {facts[PAPER.ukf].set_type, facts[PAPER.robust].set_type} == {"box"}


def test_smf_type_controllers_differ_from_the_papers_smf_only_in_the_filters_parameters():
    from smfbench.store.facts import variants

    entries = _resolved(
        [
            "smf_mpc",
            "ukf_mpc",
            {"name": "open", "preset": "smf_mpc", "propagation": "open_loop"},
            "smf_zono_mpc",
            "smf_mpc_safe",
            "smf_mpc_omne",
            {"name": "no_risk", "preset": "smf_mpc", "risk": False},
        ]
    )
    assert variants(entries, "smf_mpc") == ["smf_mpc", "smf_zono_mpc", "smf_mpc_omne"]
    assert variants(entries, "absent") == []


def test_a_filter_studys_sets_and_outlier_twins_come_from_its_entries():
    from smfbench.analysis.roles import outlier_twins, set_filters

    smf = {"representation": "ellipsoid", "outliers": "reset"}
    filters = [
        {"name": "a", "estimator": "ukf", "smf": smf},
        {"name": "b", "estimator": "smf", "smf": smf},
        {"name": "c", "estimator": "smf", "smf": {**smf, "outliers": "omne"}},
        {"name": "d", "estimator": "smf", "smf": {**smf, "representation": "zonotope"}},
    ]
    assert set_filters(controller_facts(filters)) == ("b", "d", "a")
    assert outlier_twins(filters) == [("b", "c")]
    assert set_filters(controller_facts(filters[:3])) is None


def test_the_zonotope_study_adds_one_smf_type_controller_on_a_zonotope_to_the_papers_three():
    from smfbench.analysis.roles import zonotope_added
    from smfbench.config.presets import PAPER

    names = [*PAPER, "smf_zono_mpc"]
    entries = _resolved(names)
    assert zonotope_added(names, entries, controller_facts(entries)) == "smf_zono_mpc"
    tube = _resolved([*PAPER, "smf_tube_mpc"])  # on a zonotope, but not the SMF-MPC's variant
    assert zonotope_added([*PAPER, "smf_tube_mpc"], tube, controller_facts(tube)) is None
    assert zonotope_added(list(PAPER), entries[:3], controller_facts(entries[:3])) is None


def test_a_maps_default_pair_and_tube_pairs_come_from_the_facts():
    from smfbench.analysis.roles import default_pair, tube_pairs

    facts = controller_facts(_resolved(["r_mpc", "smf_zono_mpc", "smf_tube_mpc", "smf_mpc"]))
    assert default_pair(facts, set(facts)) == ("smf_mpc", "r_mpc")  # ellipsoid, then box
    no_ellipsoid = {n: f for n, f in facts.items() if n != "smf_mpc"}
    assert default_pair(no_ellipsoid, set(no_ellipsoid)) == ("r_mpc", "smf_tube_mpc")  # names
    assert tube_pairs(facts, facts) == [("smf_tube_mpc", "smf_zono_mpc")]
    assert tube_pairs(facts, ["smf_tube_mpc"]) == []  # what it extends is not in the map
    safe = controller_facts(_resolved(["smf_mpc_safe", "smf_mpc"]))
    del safe["smf_mpc"]  # no unfiltered ellipsoid, no box: the filtered one and its twin
    assert default_pair(safe, {"smf_mpc_safe", "smf_mpc"}) == ("smf_mpc_safe", "smf_mpc")
    assert default_pair({}, {"only"}) is None
