"""The choices the findings state (analysis/choices.py and its neighbours), each against an
independent computation: brute force over the frame or the loaded studies."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pandas as pd

from smfbench.analysis import choices, falsify
from smfbench.analysis.certified import newcomer_sides
from smfbench.analysis.rates import ALPHA, paired
from smfbench.analysis.studies import payoff, zono_studies
from smfbench.config.presets import PAPER
from smfbench.store.loading import NavStudy, load, load_map

from conftest import ROOT


def _study(label: str, rates: dict[str, float], n: int = 40, seed: int = 0) -> NavStudy:
    """A navigation study whose controllers succeed at the given rates (outcomes and clearances
    drawn from seed)."""
    rng = np.random.default_rng(seed)
    rows = []
    for c, p in rates.items():
        for i in range(n):
            ok = bool(rng.random() < p)
            rows.append({"controller": c, "trial": i, "success": ok})
            rows[-1]["outcome"] = "reached" if ok else str(rng.choice(["collision", "timeout"]))
            rows[-1]["min_clearance_m"] = float(rng.uniform(0.1, 1.0))
    return NavStudy(Path(label), {}, pd.DataFrame(rows), label, list(rates))


def _scenes() -> list[NavStudy]:
    return [
        _study(f"s{i}", {"a": pa, "b": pb, "c": 0.5}, seed=i)
        for i, (pa, pb) in enumerate([(0.9, 0.4), (0.3, 0.8), (0.6, 0.6), (1.0, 0.2)])
    ]


def _rate(s: NavStudy, c: str) -> float:
    t = s.trials[s.trials["controller"] == c]
    return t["success"].mean()


def test_worst_scene_and_controller_are_the_lowest_success_rates():
    scenes = _scenes()
    for c in "abc":
        rates = {s.label: _rate(s, c) for s in scenes}
        low = min(rates.values())
        want = sorted(k for k, r in rates.items() if r == low)[0]
        got = choices.worst_scene(scenes, c)
        assert (got.label if got else None) == (want if low < 1 else None)
    assert choices.worst_scene(scenes, "missing") is None
    perfect = [_study("p", {"a": 1.0, "b": 1.0})]
    assert choices.worst_scene(perfect, "a") is None
    for s in scenes:
        rates = {c: _rate(s, c) for c in "abc"}
        want = sorted(c for c, r in rates.items() if r == min(rates.values()))[0]
        assert choices.worst_controller(s, "abc") == want


def test_clearance_ranges_span_the_per_scene_means():
    scenes = _scenes()
    got = choices.clearance_ranges([s.trials for s in scenes], ["a", "c"])
    for c, lo, hi in got:
        means = [
            np.mean([r.min_clearance_m for r in s.trials.itertuples() if r.controller == c])
            for s in scenes
        ]
        assert np.isclose(lo, min(means)) and np.isclose(hi, max(means))
    assert [c for c, *_ in got] == ["a", "c"]


def test_pair_test_is_the_pairs_row_in_either_order():
    s = _scenes()[0]
    for a, b in itertools.permutations("abc", 2):
        t = choices.pair_test(s, a, b)
        assert {t.controller_a, t.controller_b} == {a, b}
        want = paired(s.trials, t.controller_a, t.controller_b)
        assert (t.a_only, t.b_only, t.p_value) == (want.a_only, want.b_only, want.p_value)
        assert t.p_holm >= t.p_value
    assert choices.pair_test(s, "a", "missing") is None


def test_the_clearest_payoff_and_most_discordant_zonotope_study_on_the_stored_results():
    loaded = load([], ROOT / "results")
    found = payoff(loaded)
    c = choices.clearest_payoff(found, PAPER.ukf)
    safer = found.wins[found.wins["what"] == "fewer collisions"]
    best = safer.sort_values(["p_holm", "label"]).iloc[0]
    assert (c.label, c.controller, c.p_holm) == (best["label"], best["controller"], best["p_holm"])
    t = found.studies[c.label].trials
    for name, k in ((c.controller, c.collisions), (PAPER.ukf, c.baseline_collisions)):
        assert k == ((t["controller"] == name) & (t["outcome"] == "collision")).sum()
    tests = choices.zonotope_tests(zono_studies(loaded), PAPER.smf)
    s, top = choices.most_discordant(tests)
    assert top.a_only + top.b_only == max(t.a_only + t.b_only for _, t in tests)


def test_guarantee_leaders_side_and_significance():
    from smfbench.analysis import map_frames as fr
    from smfbench.store import pairing

    a = load_map(ROOT / "results" / "frontier_random")
    b = load_map(ROOT / "results" / "frontier_random_tube")
    df = fr.guarantee_leaders(pairing.joined(a, b), 0.01, b.controllers, a.controllers)
    for r in df.itertuples():
        want = "tied" if r.a_rate == r.b_rate else ("above" if r.a_rate > r.b_rate else "below")
        assert (r.side, r.significant) == (want, r.p_holm < ALPHA)


def test_safety_findings_split_the_totals_by_bound_and_guarantee():
    from smfbench.analysis.map_frames import safety_findings, safety_totals_of

    m = load_map(ROOT / "results" / "map_safety")
    totals = safety_totals_of(m)
    for every in (False, True):
        bounded, outside = safety_findings(m, every)
        keep = [
            r.bounded and (every or m.facts[r.controller].guaranteed) for r in totals.itertuples()
        ]
        assert bounded.equals(totals[keep])
        assert outside.equals(totals[[not b for b in totals["bounded"]]])
        assert len(bounded) and bounded["bounded"].all()


def test_newcomer_sides_and_proof_state():
    v = pd.DataFrame(
        {
            "setting": list("pqrst"),
            "new_arrivals": [9, 3, 5, 7, 4],
            "old_arrivals": [2, 8, 5, np.nan, 1],
            "old_best": ["x", "x", "x", None, "x"],
            "significant": [True, True, False, False, False],
        }
    )
    assert newcomer_sides(v) == (["p"], ["q"], ["s"])
    assert falsify.proof_state(0, True) is None
    assert falsify.proof_state(2, True) == falsify.FAILED
    assert falsify.proof_state(1, False) == falsify.HEURISTIC


def test_a_maps_significant_cells_by_brute_force():
    from smfbench.analysis.map_frames import default_pair, filter_ratios, paired_cells
    from smfbench.analysis.maps import better_cells, lower_rmse_cells, ratio_verdict

    m = load_map(ROOT / "results" / "map_random")
    a, b = default_pair(m)
    df = paired_cells(m, (a, b))
    got = better_cells(df, a, b)
    for side, cells in zip((a, b), got, strict=True):
        assert cells == [r.cell for r in df.itertuples() if r.verdict == f"{side} better"]
    assert sum(map(len, got)) and set(got[0]).isdisjoint(got[1])
    df = filter_ratios(load_map(ROOT / "results" / "map_filter"))
    lower, higher = lower_rmse_cells(df)
    assert lower == [r.cell for r in df.itertuples() if r.p_holm < ALPHA and r.ratio_pos < 1]
    assert higher == [r.cell for r in df.itertuples() if r.p_holm < ALPHA and r.ratio_pos > 1]
    said = {r.cell: ratio_verdict(r.ratio_pos, r.p_holm) for r in df.itertuples()}
    assert [c for c, v in said.items() if v == "SMF lower"] == lower
    assert ratio_verdict(1.0, 0.01) == "UKF lower"
    assert ratio_verdict(0.5, 0.5) == "no significant difference"


def test_none_certified_counts_and_spans():
    from smfbench.analysis.certified import none_certified
    from smfbench.analysis.certify import EXCEEDS, FUTILE, OPEN

    choices = pd.DataFrame(
        {
            "reason": [EXCEEDS, OPEN, FUTILE, EXCEEDS, OPEN],
            "reason_collisions": [5, 1, 2, 7, 1],
            "reason_trials": [40, 600, 130, 20, 600],
        }
    )
    w = none_certified(choices)
    assert (w.exceed, w.left, w.collisions, w.trials) == (2, 3, (1, 2), (130, 600))
    w = none_certified(choices[choices["reason"] == EXCEEDS])
    assert (w.exceed, w.left, w.collisions, w.trials) == (2, 0, (0, 0), (0, 0))


def test_controllers_by_success_and_their_top_failure():
    from smfbench.analysis.summaries import top_failure

    s = _scenes()[1]
    rates = {c: _rate(s, c) for c in s.controllers}
    assert choices.by_success(s) == sorted(rates, key=lambda c: (-rates[c], c))
    for c in s.controllers:
        fails = s.trials[(s.trials["controller"] == c) & (s.trials["outcome"] != "reached")]
        counts = fails["outcome"].value_counts()
        top = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))[0]
        assert top_failure(s.trials, c) == (top[1], top[0])
    tied = pd.DataFrame({"controller": "a", "outcome": ["timeout", "collision", "reached"]})
    assert top_failure(tied, "a") == (1, "collision")
    assert top_failure(tied, "b") is None


def test_monte_carlo_beside_the_first_optimizers_rows():
    rates = pd.DataFrame(
        {
            "setting": [0, 0, 1, 0],
            "controller": ["a", "b", "a", "a"],
            "optimizer": ["cma", "cma", "cma", "random"],
        }
    )
    mc = pd.DataFrame(
        {"setting": [0, 0, 1], "controller": ["a", "a", "b"], "family": ["u", "b", "u"]}
    )
    got = falsify.beside_monte_carlo(rates, mc)
    assert [(r.setting, r.controller, list(c["family"])) for r, c in got] == [(0, "a", ["u", "b"])]


def test_labelled_cause_shares_skip_labels_without_causes():
    from smfbench.analysis.summaries import cause_shares, labelled_cause_shares

    c1 = pd.DataFrame({"controller": ["a", "a", "b"], "cause": ["blocked", "late", "blocked"]})
    c2 = pd.DataFrame({"controller": ["a"], "cause": ["stuck"]})
    labelled = [(["x0"], c1), (["x1"], None), (["x2"], c1.iloc[:0]), (["x3"], c2)]
    causes, parts = labelled_cause_shares(labelled)
    assert causes == ["blocked", "late", "stuck"]
    assert [lab for lab, _ in parts] == [["x0"], ["x3"]]
    assert parts[1][1].equals(cause_shares(c2, causes))


def test_frontier_verdict_rows_and_the_certified_design_shares():
    from smfbench.analysis import map_frames as fr
    from smfbench.analysis.certified import design_shares
    from smfbench.analysis.frontier import FRONTIER_VERDICT_COLUMNS, verdict_rows

    chosen = fr.at_budget(load_map(ROOT / "results" / "frontier_random"))
    data, shown = verdict_rows(chosen)
    pairs = list(dict.fromkeys(zip(chosen["budget"], chosen["setting"], strict=True)))
    assert list(zip(data["budget"], data["setting"], strict=True)) == pairs
    assert list(data.columns) == list(FRONTIER_VERDICT_COLUMNS)
    assert len(shown) == sum(isinstance(b, str) for b in data["best"])
    t = {"fixed_design": 400, "sequential": 100, "cap_design": 900}
    assert design_shares(t) == (25.0, 225.0)
