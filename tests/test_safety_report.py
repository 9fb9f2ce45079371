"""The report's safety-filter tables (smfbench/report/safety_sections.py) on a synthetic map:
the counts by hand, the McNemar p against scipy's exact binomial test, the Wilson bound against
its closed form, and the narrative's sums over bounded and unbounded cells."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest
from scipy.stats import binomtest

from smfbench.analysis.map_frames import pair_rows, safety_rows
from smfbench.report.answer import safety_answer
from smfbench.report.links import Links
from smfbench.report.safety_sections import safety_sections
from smfbench.store.loading import Loaded, MapCell, MapData, NavStudy


def _study(noise: str, rows: list[tuple]) -> NavStudy:
    cols = ["controller", "trial", "outcome", "steps", "safety_overrides", "safety_max_run"]
    t = pd.DataFrame([r[:6] for r in rows], columns=cols)
    t["safety_lapse_step"] = [r[6] for r in rows]
    t["success"] = t["outcome"] == "reached"
    meta = {
        "config": {"noise": {"process": {"type": "uniform"}, "measurement": {"type": noise}}},
        "controllers": [  # resolved: `mine` is `x` behind the filter (their facts say so)
            {"name": "mine", "estimator": "smf", "margin": "support", "safety": "backup"},
            {"name": "x", "estimator": "smf", "margin": "support", "safety": "none"},
        ],
    }
    return NavStudy(Path(noise), meta, t, noise, ["mine", "x"])


def _rows(ctrl: str, outcomes: list[str], lapse: list[float | None], filtered: bool):
    return [
        (ctrl, i, o, 100, 3 if filtered else 0, 2 if filtered else 0, lapse[i])
        for i, o in enumerate(outcomes)
    ]


def _map() -> MapData:
    R, C, T = "reached", "collision", "timeout"
    nan = None
    # bounded cell: the filtered controller collides once, after a lapse at step 50 (deciding
    # step 100), and times out where its unfiltered self arrives or collides
    safe = [R, R, T, T, T, C, R, R, R, R]
    plain = [R, R, R, C, C, C, C, R, R, R]
    lapse = [nan] * 5 + [50.0] + [nan] * 4
    uniform = _study(
        "uniform", _rows("mine", safe, lapse, True) + _rows("x", plain, [nan] * 10, False)
    )
    # a cell outside the bounds: the filtered controller collides before its lapse (at 150)
    mixed = _study(
        "mixed",
        _rows("mine", [C] + [R] * 9, [150.0] + [nan] * 9, True)
        + _rows("x", [R] * 10, [nan] * 10, False),
    )
    cells = [
        MapCell("type=uniform", 0, 0, "uniform", 1, uniform),
        MapCell("type=mixed", 1, 0, "mixed", 1, mixed),
    ]
    spec = {
        "x": {"key": "noise.measurement.type", "values": ["uniform", "mixed"]},
        "y": {"key": "k", "values": [1]},
    }
    return MapData(Path("synthetic"), spec, "navigation", cells, "synthetic")


def test_safety_rows_count_by_hand():
    df = safety_rows(_map()).set_index(["cell", "controller"])
    u = df.loc[("type=uniform", "mine")]
    assert (u.n, u.collisions, u.collisions_after_lapse, u.reached, u.timeout) == (10, 1, 1, 6, 3)
    assert u.bounded and u.lapsed_trials == 1 and u.overrides_mean == 3 and u.max_run == 2
    # Wilson 95% upper bound of 1 in 10, closed form
    z, p, n = 1.959963984540054, 0.1, 10
    hi = (p + z * z / (2 * n) + z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))) / (
        1 + z * z / n
    )
    assert u.collision_hi == pytest.approx(hi, rel=1e-9)
    x = df.loc[("type=uniform", "x")]
    assert (x.collisions, x.reached) == (4, 6) and math.isnan(x.overrides_mean)
    m = df.loc[("type=mixed", "mine")]
    assert not m.bounded and m.collisions == 1 and m.collisions_after_lapse == 0


def test_pairs_are_exact_mcnemar_with_holm():
    p = pair_rows(_map()).set_index("cell")
    u = p.loc["type=uniform"]
    assert (
        u.reached_filtered,
        u.reached_unfiltered,
        u.collisions_filtered,
        u.collisions_unfiltered,
    ) == (6, 6, 1, 4)
    # arrivals: the exact McNemar p is the two-sided binomial test on the discordant trials
    safe = [1, 1, 0, 0, 0, 0, 1, 1, 1, 1]
    plain = [1, 1, 1, 0, 0, 0, 0, 1, 1, 1]
    b = sum(s and not q for s, q in zip(safe, plain, strict=True))
    c = sum(q and not s for s, q in zip(safe, plain, strict=True))
    want = binomtest(min(b, c), b + c, 0.5).pvalue if b + c else 1.0
    assert u.p_reached == pytest.approx(want, rel=1e-12)
    # collisions: discordant 0 vs 3 -> exact p = 2 * 0.5^3
    assert u.p_collisions == pytest.approx(0.25, rel=1e-12)
    # Holm over the two rows of each column: the smaller p times 2, then monotone
    pc = sorted(p["p_collisions"])
    assert sorted(p["p_collisions_holm"])[0] == pytest.approx(min(1.0, 2 * pc[0]))


def test_sections_and_the_narrative_bullet():
    m = _map()
    first, second = safety_sections(m)
    assert len(first.rows) == 4 and len(second.rows) == 2
    assert first.rows[0][5] == "1 (<= 40.4%)"  # 1 of 10, Wilson upper 40.4%
    text = safety_answer(Loaded([], [], [], []), Links("", []), every=True)
    assert text is None
    loaded = Loaded([], [], [], [Path("synthetic")])
    loaded._map_data = [m]
    bullet = safety_answer(loaded, Links("", []), every=True)
    head = "(1 bounded-noise setting, additive process noise): mine 1 collision in 10 (<= 40.4%"
    assert head in bullet
    assert "outside the bounds (1 setting): mine 1 collision in 10 (<= 40.4%" in bullet
    # by hand: the bounded cell's collision came after the lapse, the mixed cell's before it
    assert "(<= 40.4%; 0 before a lapse of its certificate), arrives in 60%" in bullet
    assert "(<= 40.4%; 1 before a lapse of its certificate), arrives in 90%" in bullet
    assert bullet.count("before a lapse") == 2  # not for the unfiltered x


def test_the_answer_counts_collisions_before_a_lapse_of_the_filtered_controllers():

    m = _map()
    loaded = Loaded([], [], [], [Path("synthetic")])
    loaded._map_data = [m]
    text = safety_answer(loaded, Links("REPORT.md", []))
    assert "mine 1 collision in 10 (<= 40.4%; 0 before a lapse of its certificate)" in text
    assert "x 4 collisions in 10 (<= " in text and text.count("before a lapse") == 1
    heuristic = _map()
    for c in heuristic.cells:  # the answer names controllers on a guaranteed set only
        for e in c.study.meta["controllers"]:
            e["estimator"] = "ukf"
    loaded._map_data = [heuristic]
    assert safety_answer(loaded, Links("REPORT.md", [])) is None


def test_maps_without_the_filter_have_no_safety_tables():
    """A filter-study map (its cells have no trials) and a map without filtered controllers."""
    from smfbench.store.loading import FilterStudy

    cell = MapCell("a", 0, 0, "a", 1, FilterStudy(Path("f"), {}, pd.DataFrame()))
    filt = MapData(Path("f"), {"x": {"key": "k"}, "y": {"key": "k"}}, "filter", [cell], "f")
    assert safety_rows(filt).empty and pair_rows(filt).empty and safety_sections(filt) == []
    m = _map()
    for c in m.cells:
        c.study.trials = c.study.trials[c.study.trials["controller"] == "x"]
        c.study.controllers = ["x"]
    assert safety_sections(m) == []


def _with_process(m: MapData, model: str, outcomes: dict[str, list[str]], lapse=None) -> MapData:
    """A copy of the synthetic map whose cells run the process model `model` (with motion's eps
    bounds in its config) and, in the uniform cell, the given outcomes per controller."""
    import copy

    out = copy.deepcopy(m)
    out.path = Path(f"synthetic_{model}")
    out.label = f"synthetic_{model}"
    for c in out.cells:
        proc = c.study.meta["config"]["noise"]["process"]
        proc["model"] = model
        if model == "motion":
            proc["motion_bound"] = [0.1, 0.1, 0.025, 0.2, 0.2]
        if c.name == "type=uniform":
            t = c.study.trials
            for ctrl, outs in outcomes.items():
                t.loc[t["controller"] == ctrl, "outcome"] = outs
            if lapse is not None:
                t.loc[t["controller"] == "mine", "safety_lapse_step"] = lapse
    return out


def test_a_motion_map_is_compared_with_its_additive_twin_on_the_same_trials():
    from smfbench.analysis.map_frames import motion_rows
    from smfbench.store.pairing import additive_twin

    R, C, T = "reached", "collision", "timeout"
    base = _map()
    additive = _with_process(base, "additive", {})
    motion = _with_process(
        base,
        "motion",
        {"mine": [R, R, R, R, T, R, R, R, R, R], "x": [R, R, R, C, C, C, C, R, R, R]},
        lapse=[float("nan")] * 10,
    )
    assert additive_twin(motion, [additive, motion]) is additive
    assert additive_twin(additive, [additive, motion]) is None  # only a motion map has one
    other = _with_process(base, "additive", {})
    other.cells[0].study.meta["config"]["noise"]["measurement"]["bound"] = [1, 1, 1, 1]
    assert additive_twin(motion, [other]) is None  # a different config is no twin
    df = motion_rows(motion, additive).set_index(["cell", "controller"])
    u = df.loc[("type=uniform", "mine")]
    # by hand: motion reaches 9 (trial 4 times out), additive 6 (trials 2-5 do not)
    assert (u.reached_motion, u.reached_additive, u.collisions_motion, u.collisions_additive) == (
        9,
        6,
        0,
        1,
    )
    assert (u.lapsed_motion, u.lapsed_additive) == (0, 1)
    # discordant trials: 2, 3, 5 reach only under motion; none only under additive
    assert u.p_reached == pytest.approx(binomtest(0, 3, 0.5).pvalue, rel=1e-12)
    assert math.isnan(df.loc[("type=uniform", "x")].lapsed_motion)  # unfiltered: no lapses
    assert len(df) == 4 and df["p_reached_holm"].max() <= 1.0
    sections = safety_sections(motion, [additive, motion])
    assert [s.name for s in sections][-1] == "map_safety_motion_vs_additive"
    assert sections[-1].rows[0][5:9] == ["9 / 6", sections[-1].rows[0][6], "0 / 1", "0 / 1"]
    assert len(safety_sections(additive, [additive, motion])) == 2


def test_a_custom_named_filtered_controller_shows_in_every_safety_table(tmp_path):
    """A study of `{name: mine, preset: smf_zono_mpc, safety: backup}` beside smf_zono_mpc: its
    meta.json records the facts, and the safety tables, the narrative and the answer name it,
    paired with smf_zono_mpc (the same resolved controller without the filter)."""
    import json

    from test_map import SMALL_SCENE

    from smfbench.config import NavigationConfig
    from smfbench.store.loading import load_navigation
    from smfbench.studies.options import RunOptions
    from smfbench.studies.runner import run_study

    cfg = NavigationConfig.model_validate(
        {
            "name": "custom",
            "trials": 2,
            "scene": SMALL_SCENE,
            "noise": {
                "process": {"type": "uniform", "bound": [0.01, 0.01, 0.005, 0.02]},
                "measurement": {"type": "uniform", "bound": [0.1, 0.1, 0.05, 0.1]},
            },
            "controllers": [
                "smf_zono_mpc",
                {"name": "mine", "preset": "smf_zono_mpc", "safety": "backup"},
            ],
        }
    )
    run_study(cfg, tmp_path / "cell", RunOptions(jobs=1, progress=False))
    facts = json.loads((tmp_path / "cell" / "meta.json").read_text())["controller_facts"]
    mine = next(f for f in facts if f["name"] == "mine")
    assert mine["filtered"] and mine["guaranteed"] and mine["base"] == "smf_zono_mpc"
    assert mine["set_type"] == "zonotope"
    study = load_navigation(tmp_path / "cell")
    cell = MapCell("type=uniform", 0, 0, "uniform", 1, study)
    spec = {
        "x": {"key": "noise.measurement.type", "values": ["uniform"]},
        "y": {"key": "k", "values": [1]},
    }
    m = MapData(tmp_path, spec, "navigation", [cell], "custom")
    first, second = safety_sections(m)
    assert [r[2] for r in first.rows] == ["mine", "smf_zono_mpc"]
    assert [r[2] for r in second.rows] == ["mine vs smf_zono_mpc"]
    loaded = Loaded([], [], [], [tmp_path])
    loaded._map_data = [m]
    assert "additive process noise): mine " in safety_answer(loaded, Links("", []), every=True)
    assert "mine " in safety_answer(loaded, Links("REPORT.md", []))
