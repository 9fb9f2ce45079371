"""Scene families in studies and `smfbench map`: paired scenes, bit-identical, kill-safe."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from pandas.testing import assert_frame_equal

from smfbench.analysis.map_frames import filter_ratios, paired_cells
from smfbench.config import NavigationConfig
from smfbench.sim.scenes import obstacles_of
from smfbench.store.loading import load_map
from smfbench.store.results import TIMING_COLUMNS
from smfbench.store.stats import holm, mcnemar_exact
from smfbench.studies.options import RunOptions
from smfbench.studies.runner import run_study

from conftest import CONFIGS, ROOT

SMALL_SCENE = {
    "start": [0.0, 0.0, 0.7853981633974483, 0.0],
    "goal": [4.0, 4.0],
    "workspace": [[-1.0, 5.0], [-1.0, 5.0]],
    "max_time_s": 10.0,
    "generator": {
        "kind": "random_disks",
        "count": 2,
        "radius": [0.3, 0.5],
        "area": [[1.0, 3.0], [1.0, 3.0]],
    },
}
SMALL = NavigationConfig.model_validate({"name": "small_random", "trials": 3, "scene": SMALL_SCENE})
X = "noise.measurement.type=uniform,mixed"
Y = "noise.measurement.bound=[0.1,0.1,0.05,0.1],[0.2,0.2,0.1,0.2]"


def _table(folder: Path, name: str = "trials.parquet") -> pd.DataFrame:
    df = pd.read_parquet(folder / name)
    return df.drop(columns=[c for c in TIMING_COLUMNS if c in df.columns])


def _config_file(tmp_path: Path, trials: int) -> Path:
    raw = yaml.safe_load((CONFIGS / "map_random.yaml").read_text())
    raw["trials"] = trials
    raw["controllers"] = ["smf_mpc", "ukf_mpc", "r_mpc"]  # the mechanics, not the stored lineup
    raw["scene"].update(SMALL_SCENE)
    path = tmp_path / "map.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def test_every_controller_sees_the_same_scene_in_trial_i(tmp_path, monkeypatch):
    import smfbench.studies.episode as episode

    seen: dict[tuple[int, str], list] = {}
    real = episode.run_episode

    def spy(cfg, ctrl, trial, path, keep_steps=False, solver=None):
        seen[(trial, ctrl.name)] = (cfg.scene.obstacles, cfg.scene.start, path.points.tolist())
        return real(cfg, ctrl, trial, path, keep_steps, solver)

    monkeypatch.setattr(episode, "run_episode", spy)
    run_study(SMALL, tmp_path, RunOptions(jobs=1, progress=False))
    scenes = pd.read_parquet(tmp_path / "scenes.parquet")
    assert list(scenes["trial"]) == [0, 1, 2]
    for trial in range(3):
        per_ctrl = [v for (t, _), v in seen.items() if t == trial]
        assert len(per_ctrl) == 3 and all(v == per_ctrl[0] for v in per_ctrl)
        stored = obstacles_of(scenes.iloc[trial])
        assert np.array_equal(np.asarray(per_ctrl[0][0]), stored)
    assert len({str(seen[(t, "smf_mpc")][0]) for t in range(3)}) == 3  # trials differ


def test_the_cells_of_a_map_share_each_trials_scene_drawn_once(monkeypatch):
    """trial i's scene depends on the scene, the seed and i alone: cells of other noise draw it
    once per process, and each cell's trial config keeps its own noise (against the uncached
    trial_scene)."""
    from smfbench.config import load_navigation
    from smfbench.sim import scenes
    from smfbench.studies import runner
    from smfbench.studies.episode import trial_scene

    runner._cached_scene.cache_clear()
    cells = [load_navigation(CONFIGS / "map_random.yaml", [f"noise.measurement.type={t}"])
             for t in ("uniform", "bias")]  # fmt: skip
    refs = [[trial_scene(cfg, trial) for trial in range(3)] for cfg in cells]
    calls = []
    real = scenes.generate

    def counted(scene, seed, trial, resolution=None):
        calls.append(trial)
        return real(scene, seed, trial, resolution)

    monkeypatch.setattr(scenes, "generate", counted)
    for cfg, cell_refs in zip(cells, refs, strict=True):
        for trial, (ref_cfg, ref_path, ref_row) in enumerate(cell_refs):
            tcfg, path, row = runner.trial_setup(cfg, trial)
            assert tcfg == ref_cfg and tcfg.noise == cfg.noise
            assert np.array_equal(path.points, ref_path.points) and row == ref_row
    assert calls == [0, 1, 2]  # the first cell's draws; the second cell drew none
    assert cells[0].noise != cells[1].noise
    runner._cached_scene.cache_clear()


def test_min_clearance_recomputed_from_the_stored_scene_and_steps(tmp_path):
    run_study(SMALL, tmp_path, RunOptions(jobs=1, save_steps=3, progress=False))
    trials, steps = _table(tmp_path), _table(tmp_path, "steps.parquet")
    scenes = pd.read_parquet(tmp_path / "scenes.parquet").set_index("trial")
    r_vehicle = SMALL.scene.vehicle_radius
    for rec in trials.itertuples():
        obs = obstacles_of(scenes.loc[rec.trial])
        st = steps[(steps["trial"] == rec.trial) & (steps["controller"] == rec.controller)]
        p = st[["true_px", "true_py"]].to_numpy()
        clear = np.hypot(p[:, None, 0] - obs[:, 0], p[:, None, 1] - obs[:, 1]) - obs[:, 2]
        recomputed = clear.min() - r_vehicle
        assert recomputed == pytest.approx(rec.min_clearance_m, abs=1e-12)
        goal = scenes.loc[rec.trial, ["goal_px", "goal_py"]].to_numpy(float)
        reached = np.linalg.norm(p[-1] - goal) <= SMALL.scene.goal_tolerance
        assert reached == (rec.outcome == "reached")


def test_generated_scenes_are_bit_identical_for_jobs_1_2_and_dask(tmp_path):
    run_study(SMALL, tmp_path / "j1", RunOptions(jobs=1, progress=False))
    run_study(SMALL, tmp_path / "j2", RunOptions(jobs=2, progress=False))
    runs = ["j2"]
    try:
        from smfbench.studies.distributed import dask_client

        with dask_client(None, 2):
            run_study(SMALL, tmp_path / "dask", RunOptions(jobs=2, backend="dask", progress=False))
        runs.append("dask")
    except ImportError:  # pragma: no cover - the dask extra is installed by `make`
        pass
    for name in runs:
        for table in ("trials.parquet", "scenes.parquet"):
            assert_frame_equal(
                _table(tmp_path / "j1", table), _table(tmp_path / name, table), check_exact=True
            )


def test_holm_matches_the_hand_computed_adjustment():
    p = [0.01, 0.04, 0.03, 0.005]
    # sorted 0.005, 0.01, 0.03, 0.04 -> 4(.005), 3(.01), 2(.03), 1(.04) -> running max
    assert holm(p) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])


@pytest.mark.slow
def test_map_sigkill_then_resume_loses_and_duplicates_nothing(tmp_path):
    cfg_path = _config_file(tmp_path, 3)
    y_one = "noise.measurement.bound=[0.2,0.2,0.1,0.2]"
    smf = [sys.executable, "-m", "smfbench", "map", str(cfg_path), "--x", X, "--y", y_one, "-q"]
    from smfbench.studies.grid import run_map

    ref = tmp_path / "ref"  # uninterrupted, in this process (bit-identical for any --jobs)
    run_map(cfg_path, X, y_one, ref, RunOptions(jobs=1, progress=False))
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        smf + ["--out", str(out), "--jobs", "2"],
        cwd=ROOT,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 300
    stored = 0
    while time.time() < deadline and stored < 2:
        stored = len(list(out.glob("*/parts/trial_*.json")))
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    stored = len(list(out.glob("*/parts/trial_*.json")))
    assert 2 <= stored < 6, "the kill must land mid-map"
    assert not list(out.glob("*/trials.parquet"))
    res = subprocess.run(
        smf + ["--out", str(out), "--resume", "--jobs", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    spec = json.loads((ref / "map.json").read_text())
    assert len(spec["cells"]) == 2
    resumed_total = 0
    for cell in spec["cells"]:
        a, b = _table(out / cell["dir"]), _table(ref / cell["dir"])
        assert len(a) == 9 and not a.duplicated(["controller", "trial"]).any()
        assert set(a["trial"]) == {0, 1, 2}
        assert_frame_equal(a, b, check_exact=True)
        assert_frame_equal(
            _table(out / cell["dir"], "scenes.parquet"),
            _table(ref / cell["dir"], "scenes.parquet"),
            check_exact=True,
        )
        resumed_total += json.loads((out / cell["dir"] / "meta.json").read_text())["trials_resumed"]
    assert resumed_total == stored  # every stored trial kept, none run twice
    # the report and heatmaps of the finished map
    m = load_map(out)
    df = paired_cells(m, ("smf_mpc", "ukf_mpc"))
    for r, cell in zip(df.itertuples(), m.cells, strict=True):
        t = cell.study.trials.pivot_table(index="trial", columns="controller", values="success")
        a_only = int(((t["smf_mpc"] == 1) & (t["ukf_mpc"] == 0)).sum())
        b_only = int(((t["smf_mpc"] == 0) & (t["ukf_mpc"] == 1)).sum())
        assert (r.a_only, r.b_only) == (a_only, b_only)
        assert r.p_value == mcnemar_exact(a_only, b_only)
        assert r.difference == pytest.approx(t["smf_mpc"].mean() - t["ukf_mpc"].mean())
    assert list(df["p_holm"]) == pytest.approx(list(holm(df["p_value"])))
    from typer.testing import CliRunner

    from smfbench.cli import app

    # the report and the plots in this process (the CLI as a user calls it, without a new
    # interpreter: the kill above is what needs subprocesses)
    rep = CliRunner().invoke(app, ["report", str(out), "-f", "markdown", "--pair", "ukf_mpc,r_mpc"])
    assert rep.exit_code == 0, rep.output
    assert "ukf_mpc - r_mpc" in rep.stdout and "Holm p" in rep.stdout
    commit = json.loads((out / m.spec["cells"][0]["dir"] / "meta.json").read_text())["git_commit"]
    provenance = rep.stdout.split("\n\n")[1]  # the line under the title: the cells' versions
    assert "versions unknown" not in provenance and "numpy " in provenance
    assert (commit or "unknown")[:12] in provenance
    plot = CliRunner().invoke(app, ["plot", str(out)])
    assert plot.exit_code == 0, plot.output
    assert (out / "plots" / "map_success_difference.png").stat().st_size > 0
    assert (out / "plots" / "map_collision_rate.png").stat().st_size > 0


def test_filter_map_cells_run_the_filter_study_and_report_the_rmse_ratio(tmp_path):
    from smfbench.figures.heatmaps import plot_map
    from smfbench.studies.grid import run_map

    out = run_map(
        CONFIGS / "map_filter.yaml",
        "noise_types=[gaussian],[uniform]",
        "noise.process.bound=[0.01,0.01,0.005,0.02],[0.1,0.1,0.05,0.2]",
        tmp_path / "fmap",
        RunOptions(
            jobs=1,
            trials=3,
            progress=False,
            overrides=["steps=40", "phases=[{steps: [1, 40], delta_amplitude: 0.2}]"],
        ),
    )
    df = filter_ratios(load_map(out))
    assert len(df) == 4
    for r in df.itertuples():
        s = pd.read_parquet(out / r.cell / "filter_trials.parquet")
        s = s[s["noise"] == r.noise]
        smf = s[s["filter"] == "smf"]["rmse_pos"].mean()
        ukf = s[s["filter"] == "ukf"]["rmse_pos"].mean()
        assert r.ratio_pos == pytest.approx(smf / ukf, rel=1e-12)
    meta = json.loads((out / df["cell"].iloc[0] / "meta.json").read_text())
    assert meta["study"] == "filter" and meta["trials"] == 3
    # a resumed, finished filter map keeps every cell as it is
    before = {c: (out / c / "meta.json").stat().st_mtime_ns for c in df["cell"]}
    run_map(
        CONFIGS / "map_filter.yaml",
        "noise_types=[gaussian],[uniform]",
        "noise.process.bound=[0.01,0.01,0.005,0.02],[0.1,0.1,0.05,0.2]",
        out,
        RunOptions(
            jobs=1,
            trials=3,
            resume=True,
            progress=False,
            overrides=["steps=40", "phases=[{steps: [1, 40], delta_amplitude: 0.2}]"],
        ),
    )
    assert before == {c: (out / c / "meta.json").stat().st_mtime_ns for c in df["cell"]}
    assert plot_map(out)[0].stat().st_size > 0


def test_a_resumed_map_keeps_the_time_of_its_earlier_invocations(tmp_path, monkeypatch):
    """map.json's wall_time_s is the last invocation's and earlier_wall_time_s the earlier ones'
    summed: a finished map resumed (nothing left to run) and a stopped invocation lose none."""
    from smfbench.studies import grid

    args = (
        CONFIGS / "map_filter.yaml",
        "noise_types=[gaussian]",
        "noise.process.bound=[0.01,0.01,0.005,0.02]",
        tmp_path / "fmap",
    )
    overrides = ["steps=20", "phases=[{steps: [1, 20], delta_amplitude: 0.2}]"]

    def run(resume: bool) -> dict:
        opts = RunOptions(jobs=1, trials=2, resume=resume, progress=False, overrides=overrides)
        grid.run_map(*args, opts)
        return json.loads((tmp_path / "fmap" / "map.json").read_text())

    first = run(False)
    assert first["earlier_wall_time_s"] == 0.0 and first["wall_time_s"] > 0
    again = run(True)  # every cell kept as it is
    assert again["earlier_wall_time_s"] == first["wall_time_s"]
    run_cells = grid.run_cells

    def stopped(*a, **k):
        run_cells(*a, **k)
        time.sleep(0.2)
        raise KeyboardInterrupt

    monkeypatch.setattr(grid, "run_cells", stopped)
    with pytest.raises(KeyboardInterrupt):
        run(True)
    stop = json.loads((tmp_path / "fmap" / "map.json").read_text())
    assert "wall_time_s" not in stop  # the stopped invocation's time went into the sum
    assert stop["earlier_wall_time_s"] >= first["wall_time_s"] + again["wall_time_s"] + 0.2
    monkeypatch.setattr(grid, "run_cells", run_cells)
    last = run(True)
    assert last["earlier_wall_time_s"] == stop["earlier_wall_time_s"]
    fresh = run(False)  # not a resume: a new run's time alone
    assert fresh["earlier_wall_time_s"] == 0.0


def test_map_input_errors_exit_2_with_one_line(tmp_path):
    for args in (
        ["--x", "noise.measurement.type", "--y", Y],
        ["--x", X, "--y", "noise.measurement.type=gaussian"],
        ["--x", "noise.measurement.type=bogus", "--y", Y],
    ):
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "smfbench",
                "map",
                str(CONFIGS / "map_random.yaml"),
                "--out",
                str(tmp_path / "m"),
                "-q",
                "-n",
                "1",
                *args,
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
        )
        assert res.returncode == 2, res.stderr
        assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr


def test_check_guards_a_stored_map_its_cells_and_their_scenes(tmp_path):
    """A tiny map passes `check`; an edited map.json, heatmap or scenes.parquet fails it."""
    import shutil

    from typer.testing import CliRunner

    from smfbench.cli import app
    from smfbench.figures import plot
    from smfbench.studies.grid import run_map

    results = tmp_path / "results"
    out = run_map(
        _config_file(tmp_path, 1), X, Y, results / "map_small", RunOptions(jobs=1, progress=False)
    )
    plot(out)

    def check(root: Path):
        res = CliRunner().invoke(
            app, ["check", "--results", str(root), "--trials", "0"], env={"COLUMNS": "300"}
        )
        return res.exit_code, res.output

    assert check(results)[0] == 0
    cell = next(p for p in sorted(out.iterdir()) if (p / "scenes.parquet").is_file())
    for victim in (
        out / "map.json",
        out / "plots" / "map_collision_rate.png",
        cell / "scenes.parquet",
    ):
        copy = tmp_path / f"copy_{victim.name}"
        shutil.copytree(results, copy)
        target = copy / victim.relative_to(results)
        target.write_bytes(target.read_bytes() + b" ")
        code, output = check(copy)
        assert code == 1 and victim.name in output and "edited or truncated" in output
