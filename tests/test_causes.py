"""Failure causes: cases whose cause is known by construction, one per rule; the probe only reads.

Closed-loop cases build the situation each rule names (a zero margin under the adversarial
error, a gap narrower than the tightened clearance, a start too fast to brake, a time limit too
short); the rules no closed loop reaches cheaply are checked on hand-built step records.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from smfbench.config import NavigationConfig
from smfbench.mpc.controllers import resolve_all
from smfbench.sim.braking import braking_paths, can_stop
from smfbench.sim.model import step_one
from smfbench.sim.planner import ReferencePath
from smfbench.studies import causes
from smfbench.studies.diagnostics import StepProbe, _Step
from smfbench.studies.episode import reference_path, run_episode
from smfbench.studies.options import RunOptions
from smfbench.studies.replay import diagnose

QUIET = {
    "process": {"type": "none", "bound": [0.01, 0.01, 0.005, 0.02]},
    "measurement": {"type": "none", "bound": [0.1, 0.1, 0.05, 0.1]},
}
ZERO_MARGIN = [{"name": "r0", "preset": "r_mpc", "margin_constant": 0.0}]
# a corridor along y = 0 through a gap between two discs: 0.56 m of free width for a 0.6 m
# vehicle, far below the tightened 2 (r_vehicle + safety) = 0.64 m
GAP = {
    "start": [0, 0, 0, 0],
    "goal": [8, 0],
    "obstacles": [[4, 0.78, 0.5], [4, -0.78, 0.5]],
    "waypoints": [[4, 0]],
    "workspace": [[-1, 9], [-3, 3]],
    "safety_margin": 0.02,
    "max_time_s": 20,
}


def _cfg(**kw) -> NavigationConfig:
    return NavigationConfig.model_validate({"noise": QUIET, "controllers": ["r_mpc"], **kw})


def _cause(cfg: NavigationConfig, name: str):
    rp = diagnose(cfg, resolve_all(cfg, [name])[0], 0)
    return rp.record, rp.cause


def test_zero_margin_under_the_adversarial_error_is_estimate_outside_margin():
    noise = {**QUIET, "measurement": {"type": "adversarial", "bound": [0.3, 0.3, 0.15, 0.3]}}
    rec, cause = _cause(_cfg(noise=noise, controllers=ZERO_MARGIN), "r0")
    assert rec["outcome"] == "collision"
    assert cause.cause == "estimate_outside_margin"
    assert cause.figures["margin_m"] == 0.0 and cause.figures["error_normal_m"] > 0.1


def test_gap_narrower_than_the_tightened_clearance_default_penalty_is_constraint_relaxed():
    # tracking weighted up so that pushing through beats standing at the default penalty
    cfg = _cfg(scene=GAP, controllers=ZERO_MARGIN, mpc={"Q": [100.0, 100.0, 1.0, 1.0]})
    rec, cause = _cause(cfg, "r0")
    assert rec["outcome"] == "collision"
    assert cause.cause == "constraint_relaxed" and cause.figures["slack_max_m"] > 0.01


def test_gap_narrower_than_the_tightened_clearance_large_penalty_is_blocked():
    mpc = {"Q": [100.0, 100.0, 1.0, 1.0], "slack_linear": 1e6, "slack_quadratic": 1e6}
    rec, cause = _cause(_cfg(scene=GAP, controllers=ZERO_MARGIN, mpc=mpc), "r0")
    assert rec["outcome"] == "timeout"
    assert cause.cause == "blocked" and cause.figures["cut_depth_m"] > 0.0


def test_start_too_fast_for_the_braking_distance_is_cannot_brake():
    # 1.5 m/s with 1 m/s^2 needs 1.2 m to stop; the disc's edge is 0.6 m ahead
    scene = {
        "start": [0, 0, 0, 1.5],
        "goal": [8, 0],
        "obstacles": [[1.2, 0, 0.3]],
        "waypoints": [[1.2, 1.5]],
        "workspace": [[-1, 9], [-3, 3]],
        "max_time_s": 10,
    }
    rec, cause = _cause(_cfg(scene=scene), "r_mpc")
    assert rec["outcome"] == "collision"
    assert cause.cause == "cannot_brake" and cause.step == 0


def test_time_limit_while_cruising_is_slow():
    rec, cause = _cause(_cfg(scene={"max_time_s": 3.0}), "r_mpc")
    assert rec["outcome"] == "timeout" and cause.cause == "slow"
    assert cause.figures["speed"] > causes.V_REST


def test_rest_just_outside_a_tiny_goal_tolerance_is_stopped_off_goal():
    rec, cause = _cause(_cfg(scene={"goal_tolerance": 0.001}), "r_mpc")
    assert rec["outcome"] == "timeout" and cause.cause == "stopped_off_goal"
    assert 0.001 < cause.figures["goal_distance_m"] <= causes.NEAR_GOAL_M


def test_the_probe_only_reads_the_run_is_bit_for_bit_the_same():
    cfg = NavigationConfig.model_validate({"name": "probe"})
    path = reference_path(cfg)
    for ctrl in resolve_all(cfg):
        a, _, la = run_episode(cfg, ctrl, 2, path)
        b, _, lb = run_episode(cfg, ctrl, 2, path, probe=StepProbe.for_config(cfg))
        assert np.array_equal(np.asarray(la.true), np.asarray(lb.true)), ctrl.name
        assert np.array_equal(np.asarray(la.u), np.asarray(lb.u)), ctrl.name
        for key in (k for k in a if "ms" not in k):  # every figure but the timings
            assert a[key] == b[key] or (a[key] != a[key] and b[key] != b[key]), (ctrl.name, key)


def test_probe_slacks_are_the_qp_solution_and_clearances_agree_with_the_geometry():
    cfg = _cfg(scene=GAP, controllers=ZERO_MARGIN, mpc={"Q": [100.0, 100.0, 1.0, 1.0]})
    rp = diagnose(cfg, resolve_all(cfg, ["r0"])[0], 0)
    t = rp.steps()
    true = np.asarray(rp.log.true)
    o = rp.probe.obstacles
    for _, row in t.iloc[::7].iterrows():
        k, j = int(row["step"]), int(row["obstacle"])
        p = true[k + 1, :2]
        assert row["next_clearance_m"] == pytest.approx(
            np.linalg.norm(p - o[j, :2]) - o[j, 2] - 0.3
        )
        # a half-plane through a unit normal never exceeds the disc (Cauchy-Schwarz)
        assert row["next_halfplane_clearance_m"] <= row["next_clearance_m"] + 1e-12
        assert row["slack_stage1_m"] <= row["slack_horizon_m"] <= row["slack_max_m"]
    assert (t["slack_max_m"] > causes.SLACK_TOL_M).any()


def test_braking_paths_follow_the_model_under_full_braking():
    x = np.array([1.0, 2.0, 0.3, 1.2])
    paths = braking_paths(x, 0.05, 0.1, 0.5, 1.0, 0.5, 0.1, n_programs=5)
    for prog in range(5):  # each program re-run with step_one, its steering recomputed
        target = np.linspace(-0.5, 0.5, 5)[prog]
        xs, d = x.copy(), 0.05
        for k in range(paths.shape[1] - 1):
            d += min(max(target - d, -0.1), 0.1)
            a = -min(1.0, xs[3] / 0.1)
            xs = step_one(xs, np.array([d, a]), 0.1, 0.5)
            assert np.allclose(paths[prog, k + 1], xs[:2], rtol=0, atol=1e-12)
        assert xs[3] == pytest.approx(0.0, abs=1e-12)
    # the stopping arc length is T (v + (v - T a) + ...) = 0.1 (1.2 + 1.1 + ... + 0.1) = 0.78
    arc = np.linalg.norm(np.diff(paths[2], axis=0), axis=1).sum()
    assert arc == pytest.approx(0.78, abs=1e-12)


def test_can_stop_against_the_braking_distance():
    x = np.array([0.0, 0.0, 0.0, 1.2])  # stops after 0.78 m straight ahead
    wall = lambda edge: np.array([[edge + 5.0, 0.0, 5.0]])  # noqa: E731 - a near-flat wall
    assert can_stop(x, 0.0, wall(0.3 + 0.80), 0.3, 0.1, 0.5, 1.0, 0.5, 0.1)
    assert not can_stop(x, 0.0, wall(0.3 + 0.70), 0.3, 0.1, 0.5, 1.0, 0.5, 0.1)
    assert can_stop(x, 0.0, np.zeros((0, 3)), 0.3, 0.1, 0.5, 1.0, 0.5, 0.1)


# ---- rules no cheap closed loop reaches: hand-built records ---------------------------------


def _probe(obstacle=(5.0, 0.0, 0.5)) -> StepProbe:
    return StepProbe(np.array([obstacle]), 0.3, 0.2, np.array([10.0, 0.0]), 0.1, 0.5)


def _step(k, x_true, x_est, s=0.0, m=0.1, qp_failed=False, f_hat=None) -> _Step:
    x_true, x_est = np.asarray(x_true, float), np.asarray(x_est, float)
    st = _Step(k, x_true, x_est, np.zeros(2), np.zeros(2), qp_failed, "solved", 10, "none")
    st.n1 = np.array([[-1.0, 0.0]])  # the vehicle approaches from the left of the obstacle
    st.m1, st.s1, st.s_max = np.array([m]), np.array([s]), np.array([s])
    st.f_hat = np.zeros(4) if f_hat is None else np.asarray(f_hat, float)  # far from the disc
    return st


def _approach(n: int, v: float = 0.5, est_v: float | None = None) -> tuple[list, np.ndarray]:
    """True states creeping to the obstacle at (5, 0): the last one inside it."""
    xs = np.linspace(3.0, 4.25, n + 1)
    true = np.column_stack([xs, np.zeros(n + 1), np.zeros(n + 1), np.full(n + 1, v)])
    ev = v if est_v is None else est_v
    steps = [_step(k, true[k], [true[k, 0], 0, 0, ev]) for k in range(n)]
    return steps, true


def test_rule_qp_failure_when_the_fallback_acted_before_the_collision():
    probe = _probe()
    probe.steps, true = _approach(30)
    probe.steps[25].qp_failed = True
    assert causes.collision_cause(probe, true, 30, _cfg(), (0.5, 0.1)).cause == "qp_failure"


def test_rule_speed_underestimated_when_the_estimate_stands_and_the_truth_creeps():
    probe = _probe()
    probe.steps, true = _approach(30, v=0.1, est_v=0.0)
    assert causes.collision_cause(probe, true, 30, _cfg(), (0.5, 0.1)).cause == (
        "speed_underestimated"
    )


def test_rule_linearisation_when_the_model_successor_breaks_a_kept_half_plane():
    probe = _probe()
    probe.steps, true = _approach(30)
    # the QP kept stage 1 (no slack), but f(x_hat, u) lies 0.05 m inside the tightened disc
    inside = 5.0 - (0.5 + 0.3 + 0.2 + 0.1) + 0.05
    probe.steps[28].f_hat = np.array([inside, 0.0, 0.0, 0.5])
    assert causes.collision_cause(probe, true, 30, _cfg(), (0.5, 0.1)).cause == "linearisation"


def test_rule_other_when_no_rule_applies():
    probe = _probe()
    probe.steps, true = _approach(30)
    assert causes.collision_cause(probe, true, 30, _cfg(), (0.5, 0.1)).cause == "other"


def test_rule_estimate_reached_when_the_estimate_was_at_the_goal_and_the_truth_was_not():
    probe = _probe()
    true = np.column_stack([np.linspace(7.0, 8.4, 61), np.zeros(61), np.zeros(61), np.zeros(61)])
    true[:, 3] = 0.0
    true[:30, 3] = 0.2  # came, then stood 1.6 m short of the goal: not stopped_off_goal
    steps = [_step(k, true[k], true[k]) for k in range(60)]
    steps[40].x_est = np.array([9.9, 0.0, 0.0, 0.0])  # the estimate 0.1 m from the goal
    probe.steps = steps
    path = ReferencePath(np.array([[0.0, 0.0], [10.0, 0.0]]))
    cause = causes.timeout_cause(probe, true, path, _cfg())
    assert cause.cause == "estimate_reached" and cause.step == 40


def test_rules_out_of_bounds_in_their_order():
    probe = _probe()
    probe.steps, _ = _approach(20)
    assert causes.out_of_bounds_cause(probe, 20, 0.3).cause == "no_edge_constraint"
    probe.steps[3].x_est = np.array([9.9, 0.0, 0.0, 0.5])  # the estimate once at the goal
    assert causes.out_of_bounds_cause(probe, 20, 0.3).cause == "estimate_reached"
    for st in probe.steps:  # the estimate stands, the truth creeps on at 0.5 m/s
        st.x_est[3] = 0.0
    assert causes.out_of_bounds_cause(probe, 20, 0.3).cause == "speed_underestimated"
    probe.steps[15].qp_failed = True
    assert causes.out_of_bounds_cause(probe, 20, 0.3).cause == "qp_failure"


# ---- the stored causes table: `smfbench causes`, `explain`, guarded by check ----------------


@pytest.fixture(scope="module")
def gap_study(tmp_path_factory):
    """A 2-trial study on the gap: the zero-margin R-MPC collides, R-MPC stands at the gap."""
    from smfbench.studies.runner import run_study

    root = tmp_path_factory.mktemp("causes") / "results"
    cfg = NavigationConfig.model_validate(
        {
            "name": "gap",
            "trials": 2,
            "noise": QUIET,
            "scene": GAP,
            "controllers": [*ZERO_MARGIN, "r_mpc"],
            "mpc": {"Q": [100.0, 100.0, 1.0, 1.0]},
        }
    )
    run_study(cfg, root / "gap", RunOptions(jobs=1, progress=False))
    return root


def test_causes_command_writes_a_checksummed_table_that_check_guards(gap_study, tmp_path):
    import json
    import shutil

    from typer.testing import CliRunner

    from smfbench.cli import app
    from smfbench.store.results import sha256_file
    from smfbench.studies.check import run_check

    root = tmp_path / "results"
    shutil.copytree(gap_study, root)
    out = CliRunner().invoke(app, ["causes", str(root / "gap"), "--jobs", "1"])
    assert out.exit_code == 0, out.output
    table = pd.read_parquet(root / "gap" / "causes.parquet")
    trials = pd.read_parquet(root / "gap" / "trials.parquet")
    failed = trials[trials["outcome"] != "reached"]
    assert len(table) == len(failed) == 4  # both controllers fail both trials
    assert table["reproduced"].all()
    by = dict(zip(table["controller"], table["cause"], strict=False))
    assert by == {"r0": "constraint_relaxed", "r_mpc": "blocked"}
    meta = json.loads((root / "gap" / "meta.json").read_text())
    assert meta["files"]["causes.parquet"] == sha256_file(root / "gap" / "causes.parquet")
    assert all(c.ok for c in run_check(root, trials=2)), "check fails on a fresh causes table"
    # a forged cause, its checksum rewritten: the re-derivation catches it
    table.loc[table["controller"] == "r0", "cause"] = "linearisation"
    table.to_parquet(root / "gap" / "causes.parquet", index=False)
    meta["files"]["causes.parquet"] = sha256_file(root / "gap" / "causes.parquet")
    (root / "gap" / "meta.json").write_text(json.dumps(meta))
    (check,) = run_check(root, trials=2)
    # the two soonest-ended failed trials are re-derived: both forged r0 rows
    assert [(d.key, d.column, d.stored, d.now) for d in check.differences] == [
        (f"r0/{t}", "cause", "linearisation", "constraint_relaxed") for t in (0, 1)
    ]


def test_explain_prints_the_cause_and_writes_the_figure(gap_study, tmp_path):
    from typer.testing import CliRunner

    from smfbench.cli import app

    png = tmp_path / "fig.png"
    args = ["explain", str(gap_study / "gap"), "-c", "r0", "-t", "1", "-o", str(png)]
    out = CliRunner().invoke(app, args)
    assert out.exit_code == 0, out.output
    assert "cause constraint_relaxed" in out.output and "timeline" in out.output
    assert png.stat().st_size > 10_000 and png.with_suffix(".parquet").exists()
    steps = pd.read_parquet(png.with_suffix(".parquet"))
    assert (steps["slack_max_m"] > causes.SLACK_TOL_M).any()


def test_explain_of_an_unknown_trial_exits_2_naming_the_file(gap_study):
    from typer.testing import CliRunner

    from smfbench.cli import app

    out = CliRunner().invoke(app, ["explain", str(gap_study / "gap"), "-c", "r0", "-t", "7"])
    assert out.exit_code == 2 and "trials.parquet" in out.output and "Traceback" not in out.output


def test_report_tables_heatmap_and_narrative_count_the_stored_causes(gap_study, tmp_path):
    import shutil

    from smfbench.figures.heatmaps import _causes
    from smfbench.report.answer import failures_answer
    from smfbench.report.links import Links
    from smfbench.report.map_sections import map_causes_section
    from smfbench.store.loading import Loaded, MapCell, MapData, load_navigation
    from smfbench.studies.replay import write_causes

    root = tmp_path / "results"
    shutil.copytree(gap_study, root)
    write_causes(root / "gap", jobs=1, show=False)
    spec = {"x": {"key": "scene.kind", "values": ["gap"]}, "y": {"key": "k", "values": [1]}}
    cell = MapCell("gap", 0, 0, "gap", 1, load_navigation(root / "gap"))
    m = MapData(root, spec, "navigation", [cell], "gapmap")
    sec = map_causes_section(m)
    assert sec.columns == ["kind", "k", "controller", "failed", "blocked", "constraint_relaxed"]
    assert sec.rows == [["gap", "1", "r0", "2", "0 (0%)", "2 (100%)"],
                        ["gap", "1", "r_mpc", "2", "2 (100%)", "0 (0%)"]]  # fmt: skip
    png = _causes(m, tmp_path)
    assert png.name == "map_causes.png" and png.stat().st_size > 10_000
    text = failures_answer(Loaded([], [], [], _map_data=[m]), Links("", []), every=True)
    assert "r0 fails 2 of 2: 2 collisions (most constraint_relaxed, 100%)" in text
    assert "r_mpc fails 2 of 2: 2 timeouts (most blocked, 100%)" in text


def test_save_steps_joins_the_diagnostics_to_the_step_table():
    cfg = _cfg(scene={"max_time_s": 3.0})
    ctrl = resolve_all(cfg, ["r_mpc"])[0]
    rec, steps, log = run_episode(cfg, ctrl, 0, reference_path(cfg), keep_steps=True)
    assert len(steps) == rec["steps"] + 1  # one row per logged state, as before
    probe = StepProbe.for_config(cfg)
    run_episode(cfg, ctrl, 0, reference_path(cfg), probe=probe)
    diag = probe.table(np.asarray(log.true))
    for col in ("slack_max_m", "margin_m", "error_normal_m", "next_clearance_m"):
        assert np.array_equal(steps[col].to_numpy(float)[:-1], diag[col].to_numpy(float))
        assert np.isnan(steps[col].iloc[-1])  # after the last control step: nothing
    assert steps["qp_failed"].iloc[:-1].eq(False).all() and steps["qp_failed"].isna().iloc[-1]
