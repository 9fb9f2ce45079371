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
