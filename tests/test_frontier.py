"""Frontiers (issue 20): the margin-scale knob, the held-out choice at a collision budget, the
verdict's paired test, and `smfbench frontier` end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from smfbench.analysis.frontier import choose_scale
from smfbench.analysis.map_frames import (
    at_budget,
    budget_verdicts,
    frontier_points,
    set_minus_covariance,
    with_guarantee,
)
from smfbench.cli import app
from smfbench.config import load_navigation
from smfbench.mpc.controllers import resolve_all
from smfbench.report.frontier import frontier_sections, scale_shown, summary
from smfbench.store.loading import MapCell, MapData, NavStudy, load_map
from smfbench.store.stats import mcnemar_exact

from conftest import CONFIGS, ROOT, study_trials

runner = CliRunner()
RESULTS = ROOT / "results"


# ---- the knob


def test_margin_scale_defaults_to_the_mpc_value_and_a_controller_overrides_it():
    cfg = load_navigation(CONFIGS / "mixed.yaml", ["mpc.margin_scale=2"])
    assert {c.name: c.margin_scale for c in resolve_all(cfg)} == {
        "smf_mpc": 2.0,
        "ukf_mpc": 2.0,
        "r_mpc": 2.0,
    }
    cfg = load_navigation(
        CONFIGS / "mixed.yaml",
        ["controllers=[smf_mpc, {name: wide, preset: ukf_mpc, margin_scale: 3}]"],
    )
    assert {c.name: c.margin_scale for c in resolve_all(cfg)} == {"smf_mpc": 1.0, "wide": 3.0}


def test_margin_scale_left_at_1_keeps_the_config_hash():
    from smfbench.config import config_hash

    plain = load_navigation(CONFIGS / "mixed.yaml")
    stored = json.loads((CONFIGS.parent / "results" / "mixed" / "meta.json").read_text())
    assert config_hash(plain) == stored["config_hash"]
    assert (
        config_hash(load_navigation(CONFIGS / "mixed.yaml", ["mpc.margin_scale=1"]))
        == (stored["config_hash"])
    )
    assert (
        config_hash(load_navigation(CONFIGS / "mixed.yaml", ["mpc.margin_scale=2"]))
        != (stored["config_hash"])
    )


@pytest.mark.parametrize("name", ["smf_mpc", "smf_zono_mpc", "ukf_mpc", "r_mpc"])
def test_the_scale_multiplies_each_controllers_margin_in_the_qp_rows(name):
    """At scale s the obstacle rows of the QP (compiled and numpy assembly alike) ask for the
    clearance plus s times the scale-1 margin: the support value, k sigma or the constant."""
    from smfbench.config import NavigationConfig
    from smfbench.mpc.controllers import resolve
    from smfbench.mpc.problem import MPCWeights, StepProblem
    from smfbench.mpc.sqp import SQPController, linearise
    from smfbench.sim.noise import channel_model

    from conftest import random_step_inputs

    cfg = NavigationConfig()
    W, obs = MPCWeights.from_config(cfg), np.asarray(cfg.scene.obstacles, float)
    proc = channel_model(cfg.noise.process)
    rng = np.random.default_rng(20)
    base = resolve(name, cfg)
    for _ in range(10):
        x0, u_prev, u_red, ref_states = random_step_inputs(rng, W.N, W.Nc, (0, 1.5))
        A0 = rng.normal(size=(4, 4))
        P_est = 0.01 * (A0 @ A0.T + 0.1 * np.eye(4))
        G_est = np.linalg.cholesky(P_est) if name == "smf_zono_mpc" else None
        lows = {}
        for s in (1.0, 2.5):
            ctrl = type(base)(**{**base.__dict__, "margin_scale": s})
            sq = SQPController(W, ctrl, obs, cfg.mpc, proc.b, proc.covariance())
            pb = StepProblem(W, ctrl, x0, u_prev, ref_states, obs, None)
            x_nom = pb.rollout(u_red)
            A, B, f_nom = linearise(x_nom, pb.expand(u_red), W.dt, W.wheelbase)
            pb.P_pos = sq.stage_shapes(P_est, x_nom, A)
            pb.G_pos = sq.stage_generators(G_est, x_nom, A)
            rows = slice(sq.st.row_obs, sq.st.row_obs + W.N * len(obs))
            compiled = sq._assemble(pb, x_nom, u_red, A, B, f_nom, ref_states)[3][rows].copy()
            numpy = sq._assemble_numpy(pb, x_nom, u_red, A, B, f_nom, ref_states)[3][rows]
            np.testing.assert_allclose(compiled, numpy, rtol=1e-12, atol=1e-12)
            n = margins_normals(pb, x_nom, obs)
            n_o = (n * obs[None, :, :2]).sum(axis=2)
            clear = obs[None, :, 2] + W.r_vehicle + W.safety_margin
            lows[s] = (compiled.reshape(W.N, len(obs)) - n_o - clear, pb.margins(n))
        (m1_rows, m1), (m2_rows, m2) = lows[1.0], lows[2.5]
        assert np.all(m1 > 0)
        np.testing.assert_allclose(m1_rows, m1, atol=1e-9)
        np.testing.assert_allclose(m2, 2.5 * m1, rtol=1e-12)
        np.testing.assert_allclose(m2_rows, 2.5 * m1_rows, rtol=1e-6, atol=1e-9)


def margins_normals(pb, x_nom, obs):
    """The unit normals the assembly uses: from each obstacle to the planned positions."""
    from smfbench.mpc.margins import normals

    return normals(x_nom[1:, :2], obs)


def test_the_report_names_every_controller_off_scale_1_and_marks_a_given_up_guarantee():
    from smfbench.report.contents import build
    from smfbench.store.loading import Loaded

    entries = [
        {"name": "smf_mpc", "margin": "support", "safety": "none", "margin_scale": 0.5},
        {"name": "smf_safe", "margin": "support", "safety": "backup", "margin_scale": 0.5},
        {"name": "smf_wide", "margin": "support", "safety": "none", "margin_scale": 2.0},
        {"name": "ukf_mpc", "margin": "sigma", "safety": "none", "margin_scale": 0.5},
        {"name": "r_mpc", "margin": "constant", "safety": "none", "margin_scale": 1.0},
    ]
    trials = pd.DataFrame(
        [(e["name"], 0, True, "reached") for e in entries],
        columns=["controller", "trial", "success", "outcome"],
    )
    study = NavStudy(Path("s"), {"controllers": entries}, trials, "s", [e["name"] for e in entries])
    groups = dict(build(Loaded(navigation=[study], filters=[], sweeps=[])))
    (section,) = [s for s in groups["Navigation studies"] if s.name == "margin_scale"]
    assert [r[1:4] for r in section.rows] == [
        ["smf_mpc", "support", "0.5†"],  # the set's support value, scaled below itself
        ["smf_safe", "support", "0.5"],  # the safety filter certifies on the whole set
        ["smf_wide", "support", "2"],
        ["ukf_mpc", "sigma", "0.5"],  # a covariance margin has no guarantee to give up
    ]  # r_mpc runs at 1: not listed
    assert section.data["guarantee_given_up"].tolist() == [True, False, False, False]
    at_1 = NavStudy(Path("t"), {"controllers": entries[-1:]}, trials[-1:], "t", ["r_mpc"])
    assert all(
        s.name != "margin_scale"
        for s in dict(build(Loaded(navigation=[at_1], filters=[], sweeps=[])))["Navigation studies"]
    )


# ---- choosing on tuning trials, reporting on held-out ones


def _study(
    rows: list[tuple[str, int, bool, str]], kinds: dict[str, str], filtered: tuple[str, ...] = ()
) -> NavStudy:
    t = pd.DataFrame(rows, columns=["controller", "trial", "success", "outcome"])
    meta = {
        "controllers": [
            {"name": c, "margin": k, "safety": "backup" if c in filtered else "none"}
            for c, k in kinds.items()
        ]
    }
    return NavStudy(Path("synthetic"), meta, t, "synthetic", list(kinds))


def _outcomes(ctrl: str, tuning: list[str], held_out: list[str]):
    """Rows of one controller: tuning outcomes on even trials, held-out ones on odd trials."""
    rows = [(ctrl, 2 * i, o == "reached", o) for i, o in enumerate(tuning)]
    return rows + [(ctrl, 2 * i + 1, o == "reached", o) for i, o in enumerate(held_out)]


KINDS = {"smf_like": "support", "ukf_like": "sigma", "reckless": "sigma"}


def _synthetic_frontier() -> MapData:
    """One setting, scales 1 and 2, 10 tuning and 10 held-out trials per controller.

    smf_like: the best tuning (scale 1, 10/10 arrivals) is not the best held out (scale 1 has
    3/10 held out, scale 2 has 9/10). ukf_like: scale 1 collides on the tuning trials (2/10),
    scale 2 arrives 5/10 on both halves. reckless: collides at every scale.
    """
    R, C, T = "reached", "collision", "timeout"
    by_scale = {
        1.0: _outcomes("smf_like", [R] * 10, [R] * 3 + [T] * 7)
        + _outcomes("ukf_like", [C] * 2 + [R] * 8, [R] * 10)
        + _outcomes("reckless", [C] * 5 + [R] * 5, [C] * 5 + [R] * 5),
        2.0: _outcomes("smf_like", [R] * 6 + [T] * 4, [R] * 9 + [T])
        + _outcomes("ukf_like", [R] * 5 + [T] * 5, [T] * 5 + [R] * 5)
        + _outcomes("reckless", [C] * 3 + [R] * 7, [C] * 3 + [R] * 7),
    }
    return _one_setting_frontier(by_scale, KINDS, 0.05)


def _one_setting_frontier(
    by_scale: dict[float, list], kinds: dict[str, str], budget: float, filtered=()
) -> MapData:
    """A frontier of one setting `A`: per scale its trial rows, the controllers' margin kinds
    (those in `filtered` behind the safety filter), one collision budget."""
    cells = [
        MapCell(f"type=A,margin_scale={s:g}", 0, iy, "A", s, _study(rows, kinds, filtered))
        for iy, (s, rows) in enumerate(by_scale.items())
    ]
    spec = {
        "x": {"key": "noise.measurement.type", "values": ["A"]},
        "y": {"key": "mpc.margin_scale", "values": list(by_scale)},
        "frontier": {"budgets": [budget]},
    }
    return MapData(Path("synthetic"), spec, "navigation", cells, "synthetic")


def test_the_scale_is_chosen_on_tuning_trials_and_its_rate_reported_held_out():
    m = _synthetic_frontier()
    chosen = at_budget(m).set_index("controller")
    smf = chosen.loc["smf_like"]
    assert smf.scale == 1.0  # best on the tuning trials (10/10), not on the held-out (3/10)
    assert smf.tuning_arrival_rate == 1.0 and smf.arrival_rate == pytest.approx(0.3)
    assert smf.arrivals == 3 and smf.n_held_out == 10
    ukf = chosen.loc["ukf_like"]
    assert ukf.scale == 2.0 and ukf.arrival_rate == pytest.approx(0.5)  # scale 1 over budget
    reckless = chosen.loc["reckless"]
    assert math.isnan(reckless.scale) and reckless.arrival_rate == 0.0  # nothing within budget


def test_the_verdict_is_an_exact_mcnemar_on_the_held_out_trials_at_the_chosen_scales():
    m = _synthetic_frontier()
    v = at_budget(m).iloc[0]
    assert (v.best, v.runner_up) == ("ukf_like", "smf_like")
    # held out, ukf_like at scale 2 arrives on trials 11,13,...,19 (the last five); smf_like at
    # scale 1 on the first three: 5 vs 3 discordant trials
    ukf = np.array([False] * 5 + [True] * 5)
    smf = np.array([True] * 3 + [False] * 7)
    b, c = int((ukf & ~smf).sum()), int((smf & ~ukf).sum())
    assert (v.best_only, v.runner_up_only) == (b, c) == (5, 3)
    assert v.p_value == pytest.approx(mcnemar_exact(b, c))
    assert v.verdict == "none significantly"  # one setting: Holm leaves p as it is, p = 0.73


def test_the_report_gives_the_held_out_rate_of_the_scale_chosen_on_the_tuning_trials():
    m = _synthetic_frontier()
    # smf_like's chosen scale 1 arrives on 10/10 tuning trials but 3/10 held out; the summary,
    # the verdict record and the budget table print the held-out 30%, never the tuning 100%
    (line,) = [summary(v) for v in budget_verdicts(m, 0.05)]
    assert line == (
        "A: ukf_like 50% at scale 2, not significantly above smf_like 30% at scale 1 "
        "(Holm p = 0.7266)"
    )
    (v,) = budget_verdicts(m, 0.05)
    assert (v.best.rate, v.runner_up.rate, v.tie) == (0.5, 0.3, False)
    table = next(s for s in frontier_sections(m) if s.name == "frontier_budget")
    smf = next(r for r in table.rows if r[2] == "smf_like")
    assert smf[3:5] == ["1", "0/10, <= 25.9% / 100%"] and smf[6].startswith("30.0%")
    # ten held-out trials cannot bound a rate at 5%: the budget is not resolved
    assert smf[7].startswith("not resolved (") and "within" not in smf[7]


def _below_1_frontier() -> MapData:
    """One setting, scales 0.5 and 1, 4 tuning and 4 held-out trials per controller: the
    set-based `smf_like` and the filtered `smf_safe` arrive most at 0.5; `ukf_like` ties with
    smf_like's scale-1 rate."""
    R, T = "reached", "timeout"
    kinds = {"smf_like": "support", "smf_safe": "support", "ukf_like": "sigma"}
    by_scale = {
        0.5: _outcomes("smf_like", [R] * 4, [R] * 4)
        + _outcomes("smf_safe", [R] * 4, [R] * 3 + [T])
        + _outcomes("ukf_like", [R] * 2 + [T] * 2, [R] * 2 + [T] * 2),
        1.0: _outcomes("smf_like", [R] * 2 + [T] * 2, [R] * 2 + [T] * 2)
        + _outcomes("smf_safe", [R] + [T] * 3, [R] + [T] * 3)
        + _outcomes("ukf_like", [R] * 3 + [T], [R] * 4),
    }
    return _one_setting_frontier(by_scale, kinds, 0.0, ("smf_safe",))


def test_a_set_based_scale_below_1_is_marked_and_the_guarantee_table_keeps_scales_of_1_up():
    m = _below_1_frontier()
    table = next(s for s in frontier_sections(m) if s.name == "frontier_budget")
    scales = {r[2]: r[3] for r in table.rows}
    # smf_like gives its guarantee up below 1; the filtered one keeps its certificate at any
    # scale, and a covariance margin has no guarantee to give up
    assert scales == {"smf_like": "0.5†", "smf_safe": "0.5", "ukf_like": "1"}
    assert "† a scale below 1 gives up the set's guarantee (smf_like)" in table.title
    kept = with_guarantee(m).set_index("controller")
    assert set(kept.index) == {"smf_like", "smf_safe"}  # set-based only
    assert kept.loc["smf_like", "scale"] == 1.0 and kept.loc["smf_like", "arrival_rate"] == 0.5
    assert kept.loc["smf_safe", "scale"] == 0.5 and kept.loc["smf_safe", "arrival_rate"] == 0.75
    (v,) = budget_verdicts(m, 0.0)
    assert (v.best.controller, scale_shown(v.best), v.runner_up.controller) == (
        "smf_like",
        "0.5†",
        "ukf_like",
    )
    assert (v.kept.controller, v.kept.rate, scale_shown(v.kept)) == ("smf_safe", 0.75, "0.5")
    assert v.set_minus_covariance == pytest.approx(0.0)  # 4/4 against ukf_like's 4/4


def test_a_tie_on_held_out_arrivals_is_called_a_tie():
    m = _below_1_frontier()
    (v,) = budget_verdicts(m, 0.0)
    assert v.best.rate == v.runner_up.rate == 1.0 and v.tie and not v.significant
    assert [summary(v) for v in budget_verdicts(m, 0.0)] == [
        "A: smf_like 100% at scale 0.5†, tied with ukf_like 100% at scale 1"
    ]


def test_a_runner_up_with_no_scale_within_the_budget_arrives_on_no_held_out_trial():
    m = _synthetic_frontier()
    for c in m.cells:  # only smf_like and reckless (which collides at every scale)
        t = c.study.trials
        c.study.trials = t[t["controller"] != "ukf_like"].reset_index(drop=True)
        c.study.controllers = ["smf_like", "reckless"]
    v = at_budget(m).iloc[0]
    assert (v.best, v.runner_up) == ("smf_like", "reckless")
    assert (v.best_only, v.runner_up_only) == (3, 0)  # smf_like's 3 held-out arrivals vs none
    assert v.p_value == pytest.approx(mcnemar_exact(3, 0))


def test_choose_scale_breaks_ties_to_fewer_collisions_then_the_larger_scale():
    rows = pd.DataFrame(
        {
            "scale": [0.5, 1.0, 2.0, 3.0],
            "collision_rate": [0.02, 0.0, 0.0, 0.0],
            "arrival_rate": [0.9, 0.9, 0.9, 0.8],
        }
    )
    assert choose_scale(rows, 0.05) == 2.0
    assert choose_scale(rows, 0.0) == 2.0
    assert choose_scale(rows.assign(collision_rate=0.1), 0.05) is None


def test_pareto_points_are_exactly_the_undominated_ones():
    m = _synthetic_frontier()
    pts = frontier_points(m)
    allp = pts[pts["part"] == "all"].set_index(["controller", "scale"])
    # smf_like: scale 1 (0 col, 65% arr) and 2 (0 col, 75%): 2 dominates 1
    assert not allp.loc[("smf_like", 1.0), "pareto"] and allp.loc[("smf_like", 2.0), "pareto"]
    # ukf_like: scale 1 (10% col, 90% arr), scale 2 (0%, 50%): neither dominates
    assert allp.loc[("ukf_like", 1.0), "pareto"] and allp.loc[("ukf_like", 2.0), "pareto"]
    assert allp.loc[("smf_like", 1.0), "arrival_rate"] == pytest.approx(13 / 20)


def test_set_minus_covariance_compares_the_best_of_each_family():
    m = _synthetic_frontier()
    df = set_minus_covariance(m, at_budget(m), 0.05)
    r = df.iloc[0]
    assert r.best_set_based == pytest.approx(0.3) and r.best_covariance_based == pytest.approx(0.5)
    assert r.difference == pytest.approx(-0.2)


# ---- the command


def _small_config(tmp_path: Path) -> Path:
    raw = yaml.safe_load((CONFIGS / "mixed.yaml").read_text())
    raw["scene"]["max_time_s"] = 6.0
    path = tmp_path / "frontier.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.slow
def test_frontier_runs_every_controller_at_every_scale_on_paired_trials(tmp_path, monkeypatch):
    config, out = _small_config(tmp_path), tmp_path / "fr"
    n = study_trials(2)
    args = [
        "frontier",
        str(config),
        "--scale",
        "1,2",
        "--x",
        "noise.measurement.type=uniform,mixed",
    ]
    res = runner.invoke(app, [*args, "--trials", str(n), "--jobs", "2", "--out", str(out), "-q"])
    assert res.exit_code == 0, res.output
    spec = json.loads((out / "map.json").read_text())
    assert spec["frontier"]["budgets"] == [0.01, 0.05]
    assert spec["y"] == {"key": "mpc.margin_scale", "values": [1, 2]}
    m = load_map(out)
    assert len(m.cells) == 4
    for c in m.cells:  # every controller, every trial, the cell's scale in its config
        assert c.study.meta["config"]["mpc"]["margin_scale"] == float(c.y)
        assert sorted(c.study.trials.groupby("controller").size()) == [n, n, n]
    # trial i sees the same noise at every scale: the true start state and scene agree
    a, b = (c.study.trials for c in m.cells if c.x == "mixed")
    assert (a["seed"].to_numpy() == b["seed"].to_numpy()).all()
    from smfbench.report.render import report

    text = report([out], "markdown", console=None_console())
    assert "arrivals at a collision budget" in text and "verdict per setting" in text
    res = runner.invoke(app, ["plot", str(out)])
    assert res.exit_code == 0, res.output
    pngs = sorted(p.name for p in (out / "plots").glob("*.png"))
    assert pngs == [
        "frontier_mixed.png",
        "frontier_set_minus_covariance.png",
        "frontier_uniform.png",
    ]
    # resumable: a second run with --resume runs nothing new and keeps the tables
    import smfbench.studies.protocol as protocol

    fanned_out = []
    real = protocol.run_with_progress

    def counting(fn, tasks, *a, **k):
        fanned_out.append(len(tasks))
        return real(fn, tasks, *a, **k)

    monkeypatch.setattr(protocol, "run_with_progress", counting)
    done = out / "type=mixed,margin_scale=2" / "trials.parquet"
    before = done.read_bytes()
    metas = {m: m.read_bytes() for m in out.glob("*/meta.json")}
    res = runner.invoke(app, [*args, "--trials", str(n), "--out", str(out), "--resume", "-q"])
    assert res.exit_code == 0, res.output
    assert fanned_out == [0] and done.read_bytes() == before  # no trial run again, same table
    assert metas and {m: m.read_bytes() for m in metas} == metas  # every cell kept as it is


def test_report_budget_reanalyses_the_stored_frontier_as_brute_force_does():
    """`report --budget 0.02` on the stored frontier: each controller's scale and held-out
    arrivals at a 2% budget, recomputed here from the raw trial tables."""
    folder = RESULTS / "frontier_random"
    res = runner.invoke(app, ["report", str(folder), "--budget", "0.02", "-f", "json"])
    assert res.exit_code == 0, res.output
    budget = pd.DataFrame(json.loads(res.output[res.output.index("{") :])["frontier_budget"])
    assert set(budget["budget"]) == {0.02}
    spec = json.loads((folder / "map.json").read_text())
    for cell in (c for c in spec["cells"] if c["x"] == "adversarial"):
        t = pd.read_parquet(folder / cell["dir"] / "trials.parquet")
        t["scale"] = float(cell["y"])
        cell["trials"] = t
    trials = pd.concat([c["trials"] for c in spec["cells"] if "trials" in c])
    for ctrl, g in trials.groupby("controller"):
        tune, held = g[g["trial"] % 2 == 0], g[g["trial"] % 2 == 1]
        per = tune.groupby("scale").agg(
            col=("outcome", lambda o: (o == "collision").mean()), arr=("success", "mean")
        )
        ok = per[per["col"] <= 0.02]
        row = budget[(budget["setting"] == "adversarial") & (budget["controller"] == ctrl)]
        if ok.empty:
            assert row["scale"].isna().all() and (row["arrival_rate"] == 0).all(), ctrl
            continue
        best = ok.sort_values(["arr", "col"], ascending=[False, True])
        top = best[(best["arr"] == best["arr"].iloc[0]) & (best["col"] == best["col"].iloc[0])]
        scale = float(top.index.max())  # ties: fewer collisions, then the larger scale
        expect = held[held["scale"] == scale]["success"].mean()
        assert row["scale"].iloc[0] == scale, ctrl
        assert row["arrival_rate"].iloc[0] == pytest.approx(expect), ctrl


def test_report_budget_on_folders_without_a_frontier_exits_2():
    res = runner.invoke(app, ["report", str(RESULTS / "mixed"), "--budget", "0.02"])
    assert res.exit_code == 2 and "--budget" in res.output and "Traceback" not in res.output


def None_console():  # noqa: N802 - a console that prints nowhere
    import io

    from rich.console import Console

    return Console(file=io.StringIO())


@pytest.mark.parametrize(
    "extra, field",
    [
        (["--scale", "0,1"], "--scale"),
        (["--scale", "1,abc"], "--scale"),
        (["--scale", "1,1"], "--scale"),
        (["--budget", "1.5"], "--budget"),
        (["--x", "mpc.margin_scale=1,2"], "--x"),
    ],
)
def test_frontier_input_errors_exit_2_naming_the_flag_and_write_nothing(tmp_path, extra, field):
    out = tmp_path / "fr"
    res = runner.invoke(app, ["frontier", str(CONFIGS / "mixed.yaml"), "--out", str(out), *extra])
    assert res.exit_code == 2, res.output
    assert field in res.output and "Traceback" not in res.output
    assert not out.exists()


def test_frontier_refuses_a_filter_config(tmp_path):
    res = runner.invoke(
        app, ["frontier", str(CONFIGS / "filter.yaml"), "--out", str(tmp_path / "f")]
    )
    assert res.exit_code == 2 and "navigation config" in res.output


def test_the_make_target_runs_the_frontier_config_with_every_family_and_scale():
    import shlex
    import subprocess

    from smfbench.studies.axes import parse_axis, parse_scales
    from smfbench.studies.grid import DEFAULT_SCALES

    text = subprocess.run(
        ["make", "-n", "--no-print-directory", "frontier-random"],
        cwd=CONFIGS.parent,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.replace("\\\n", " ")
    (line,) = {ln for ln in text.splitlines() if " frontier configs/frontier_random.yaml" in ln}
    argv = shlex.split(line)
    assert parse_scales(argv[argv.index("--scale") + 1]) == list(DEFAULT_SCALES)
    key, values = parse_axis(argv[argv.index("--x") + 1], "--x")
    assert key == "noise.measurement.type" and len(values) == 6
    cfg = load_navigation(CONFIGS / "frontier_random.yaml")
    assert [c.name for c in resolve_all(cfg)] == [
        "smf_mpc",
        "smf_zono_mpc",
        "ukf_mpc",
        "ukf_mpc_gated",
        "r_mpc",
        "smf_mpc_safe",
        "smf_zono_mpc_safe",
        "ukf_mpc_safe",
    ]
