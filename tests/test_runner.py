"""The study runner: bit-identical for any --jobs, resumable, kill-safe, Dask = loky."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pandas.testing import assert_frame_equal

from smfbench.config import NavigationConfig, config_hash, load_navigation
from smfbench.errors import ResultsError
from smfbench.store.results import TIMING_COLUMNS, read_parquet, write_parquet
from smfbench.studies.options import RunOptions
from smfbench.studies.runner import TRIAL_KEYS, PartStore, TrialResult, run_study

from conftest import CONFIGS, ROOT, interrupt_after

SMALL = NavigationConfig.model_validate(
    {
        "name": "small",
        "trials": 4,
        "noise": {
            "measurement": {"type": "mixed", "bound": [0.1, 0.1, 0.05, 0.1], "outlier_prob": 0.05}
        },
    }
)


def _table(folder: Path, name: str = "trials.parquet") -> pd.DataFrame:
    df = pd.read_parquet(folder / name)
    return df.drop(columns=[c for c in TIMING_COLUMNS if c in df.columns])


def test_results_are_bit_identical_for_any_number_of_jobs(tmp_path):
    run_study(SMALL, tmp_path / "j1", RunOptions(jobs=1, save_steps=2, progress=False))
    run_study(SMALL, tmp_path / "j2", RunOptions(jobs=2, save_steps=2, progress=False))
    assert_frame_equal(_table(tmp_path / "j1"), _table(tmp_path / "j2"), check_exact=True)
    assert_frame_equal(
        _table(tmp_path / "j1", "steps.parquet"),
        _table(tmp_path / "j2", "steps.parquet"),
        check_exact=True,
    )
    trials = _table(tmp_path / "j1")
    assert len(trials) == 12 and set(trials["controller"]) == {"smf_mpc", "ukf_mpc", "r_mpc"}
    assert not (tmp_path / "j1" / "parts").exists()  # merged, then dropped
    summary = pd.read_parquet(tmp_path / "j1" / "summary.parquet")
    assert (summary["n"] == 4).all()
    assert (
        (summary["ci_lo"] <= summary["success_rate"])
        & (summary["success_rate"] <= summary["ci_hi"])
    ).all()


def test_resume_skips_stored_trials_and_matches_an_uninterrupted_run(tmp_path):
    full = tmp_path / "full"
    run_study(SMALL, full, RunOptions(jobs=1, progress=False))
    part = tmp_path / "part"
    run_study(SMALL.model_copy(update={"trials": 2}), part, RunOptions(jobs=1, progress=False))
    calls = []

    def count(ctrl, trial):
        calls.append(trial)

    run_study(SMALL, part, RunOptions(jobs=1, resume=True, progress=False), inject=count)
    assert sorted(set(calls)) == [2, 3]  # trials 0 and 1 were not run again
    assert_frame_equal(_table(full), _table(part), check_exact=True)


def test_a_rerun_without_steps_drops_the_old_step_table(tmp_path):
    cfg = SMALL.model_copy(update={"trials": 1})
    run_study(cfg, tmp_path, RunOptions(jobs=1, save_steps=1, progress=False))
    assert (tmp_path / "steps.parquet").exists()
    run_study(cfg, tmp_path, RunOptions(jobs=1, save_steps=0, progress=False))
    assert not (tmp_path / "steps.parquet").exists()


def test_a_finished_study_resumed_is_kept_as_it_is_and_more_trials_run_only_the_new(tmp_path):
    """--resume on a study finished as asked runs nothing and rewrites nothing (meta.json keeps
    its wall time and commit); asked for more trials, only the new ones run; a table that is
    not the one meta.json names is not taken as finished."""
    import json

    out = tmp_path / "s"
    two = SMALL.model_copy(update={"trials": 2})
    run_study(two, out, RunOptions(jobs=1, progress=False))
    stored = {f: (out / f).read_bytes() for f in ("meta.json", "trials.parquet", "summary.parquet")}
    ran = []

    def count(ctrl, trial):
        ran.append(trial)

    summary = run_study(two, out, RunOptions(jobs=1, resume=True, progress=False), inject=count)
    assert ran == [] and {f: (out / f).read_bytes() for f in stored} == stored
    assert_frame_equal(summary, pd.read_parquet(out / "summary.parquet"))
    run_study(SMALL, out, RunOptions(jobs=1, resume=True, progress=False), inject=count)
    assert sorted(set(ran)) == list(range(2, SMALL.trials))
    assert json.loads((out / "meta.json").read_text())["trials"] == SMALL.trials
    ran.clear()
    table = (out / "trials.parquet").read_bytes()
    meta = json.loads((out / "meta.json").read_text())
    meta["files"]["trials.parquet"] = "0" * 64  # not the table it names: merged again
    (out / "meta.json").write_text(json.dumps(meta))
    run_study(SMALL, out, RunOptions(jobs=1, resume=True, progress=False), inject=count)
    assert ran == [] and (out / "trials.parquet").read_bytes() == table
    assert json.loads((out / "meta.json").read_text())["trials_resumed"] == SMALL.trials


def test_resume_refuses_a_changed_config_unless_forced(tmp_path):
    out = tmp_path / "s"
    run_study(SMALL.model_copy(update={"trials": 1}), out, RunOptions(jobs=1, progress=False))
    changed = SMALL.model_copy(update={"seed": 99, "trials": 1})
    with pytest.raises(ResultsError, match="refusing to mix"):
        run_study(changed, out, RunOptions(jobs=1, resume=True, progress=False))
    run_study(changed, out, RunOptions(jobs=1, resume=True, force=True, progress=False))
    assert (pd.read_parquet(out / "trials.parquet")["seed"] == 99).all()


def test_resume_refuses_trials_computed_with_another_arithmetic_unless_forced(tmp_path):
    """Parts or a finished table made by another processor kind or dispatch (their recorded
    cpu, smfbench/arithmetic.py) are not mixed with this process's trials: refused, naming both
    kinds; --force starts over; a store from before the cpu was recorded resumes."""
    import json

    from smfbench.store.results import cpu

    other = {**cpu(), "numpy_simd": ["AVX512_SPR", *cpu()["numpy_simd"]]}
    one = SMALL.model_copy(update={"trials": 1})
    out = tmp_path / "s"
    run_study(one, out, RunOptions(jobs=1, progress=False))
    assert json.loads((out / "meta.json").read_text())["cpu"] == cpu()
    meta = json.loads((out / "meta.json").read_text())
    (out / "meta.json").write_text(json.dumps({**meta, "cpu": other}))
    with pytest.raises(ResultsError, match=r"computed as \['AVX512_SPR'.*refusing to mix"):
        run_study(SMALL.model_copy(update={"trials": 2}), out, RunOptions(jobs=1, resume=True))
    # an interrupted run's parts: their manifest says how they were computed
    parts = tmp_path / "p"
    store = PartStore(parts)
    store.start(config_hash(SMALL), SMALL.seed)
    manifest = json.loads((store.dir / "manifest.json").read_text())
    assert manifest["cpu"] == cpu()
    (store.dir / "manifest.json").write_text(json.dumps({**manifest, "cpu": other}))
    with pytest.raises(ResultsError, match="refusing to mix"):
        run_study(SMALL, parts, RunOptions(jobs=1, resume=True, progress=False))
    run_study(one, parts, RunOptions(jobs=1, resume=True, force=True, progress=False))
    assert len(pd.read_parquet(parts / "trials.parquet")) > 0
    del manifest["cpu"]  # recorded before it was: resumed as this process's
    store.start(config_hash(one), one.seed)
    (store.dir / "manifest.json").write_text(
        json.dumps(manifest | {"config_hash": config_hash(one)})
    )
    run_study(one, parts, RunOptions(jobs=1, resume=True, progress=False))


def _study_file(tmp_path: Path, trials: int) -> Path:
    text = (CONFIGS / "mixed.yaml").read_text().replace("trials: 100", f"trials: {trials}")
    path = tmp_path / "kill.yaml"
    path.write_text(text)
    return path


def test_sigkill_mid_run_then_resume_loses_and_duplicates_nothing(tmp_path):
    cfg_path = _study_file(tmp_path, 6)
    smf = [sys.executable, "-m", "smfbench"]
    ref = tmp_path / "ref"  # uninterrupted, in this process (bit-identical for any --jobs)
    run_study(load_navigation(cfg_path), ref, RunOptions(jobs=1, progress=False))
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        smf + ["run", str(cfg_path), "--out", str(out), "-q", "--jobs", "2"],
        cwd=ROOT,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "parts").glob("trial_*.json"))) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    stored = len(list((out / "parts").glob("trial_*.json")))
    assert 2 <= stored < 6, "the kill must land mid-run"
    assert not (out / "trials.parquet").exists()
    res = subprocess.run(
        smf + ["run", str(cfg_path), "--out", str(out), "-q", "--resume", "--jobs", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    resumed, reference = _table(out), _table(ref)
    assert len(resumed) == len(reference) == 18
    assert not resumed.duplicated(["controller", "trial"]).any()  # duplicated 0
    assert set(resumed["trial"]) == set(range(6))  # lost 0
    assert_frame_equal(resumed, reference, check_exact=True)
    import json

    assert json.loads((out / "meta.json").read_text())["trials_resumed"] == stored


def test_ctrl_c_stops_cleanly_keeps_finished_trials_and_says_how_to_resume(tmp_path):
    cfg_path = _study_file(tmp_path, 6)
    out = tmp_path / "interrupted"
    cmd = [sys.executable, "-m", "smfbench", "run", str(cfg_path), "--out", str(out), "-q"]
    proc, err = interrupt_after(cmd, out / "parts", "trial_*.json", 2, timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err and "interrupted" in err
    kept = len(list((out / "parts").glob("trial_*.json")))
    assert kept >= 2
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "smfbench",
            "run",
            str(cfg_path),
            "--out",
            str(out),
            "-q",
            "--resume",
            "--jobs",
            "1",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    assert len(pd.read_parquet(out / "trials.parquet")) == 18


def test_dask_local_cluster_gives_the_same_trials_as_loky(tmp_path):
    pytest.importorskip("dask.distributed")
    from smfbench.studies.distributed import dask_client

    run_study(SMALL, tmp_path / "loky", RunOptions(jobs=2, progress=False))
    with dask_client(None, 2):
        run_study(SMALL, tmp_path / "dask", RunOptions(jobs=2, backend="dask", progress=False))
    assert_frame_equal(_table(tmp_path / "loky"), _table(tmp_path / "dask"), check_exact=True)


def test_sweep_runs_one_study_per_point(tmp_path):
    from smfbench.studies.grid import run_sweep

    out, results = run_sweep(
        CONFIGS / "mixed.yaml",
        ["noise.measurement.outlier_prob=0,0.2", "mpc.horizon=15"],
        tmp_path / "sw",
        RunOptions(jobs=1, trials=1, resume=False, backend="loky", progress=False),
    )
    names = [p.name for p, _ in results]
    assert names == ["outlier_prob=0,horizon=15", "outlier_prob=0.2,horizon=15"]
    for name in names:
        meta = pd.read_json(out / name / "meta.json", typ="series")
        assert meta["config"]["mpc"]["horizon"] == 15
    cfg = load_navigation(CONFIGS / "mixed.yaml", meta["overrides"])
    assert cfg.noise.measurement.outlier_prob == 0.2


def _awkward_trial(t: int) -> TrialResult:
    """Records as run_trial returns them, with what a JSON round trip could get wrong: NaN,
    infinities, -0.0, floats that need 17 digits, big ints, None beside ints, a key only some
    controllers have, an error record; a scene with lists (an empty one too)."""
    base = {"controller": "a", "trial": t, "outcome": "reached", "success": True, "steps": 40}
    recs = [
        {**base, "x": 0.1 + 0.2, "y": float("nan"), "lapse": None, "error": None},
        {**base, "controller": "b", "x": -0.0, "y": float("inf"), "lapse": t, "error": None},
        {**base, "controller": "c", "x": 2.0**-1074, "y": -1e308, "lapse": None, "replans": 3},
        {"controller": "d", "trial": t, "outcome": "error", "success": False, "error": "boom"},
    ]
    if t % 2:
        recs[0]["lapse"] = 2**62 + 1
    scene = {"trial": t, "start_px": 1.0 / 3.0, "obstacles_x": [0.5, 1e-300], "path_x": []}
    return TrialResult(t, recs, None, scene)


def _lists(df: pd.DataFrame) -> pd.DataFrame:
    """The frame with array cells as lists."""
    return df.map(lambda v: list(v) if isinstance(v, np.ndarray) else v)


def test_json_parts_load_as_the_parquet_parts_they_replace(tmp_path):
    """The JSON part store against the Parquet parts written before (write_parquet per part,
    read back, concatenated in trial order): the same merged frames, dtypes and values, and the
    same final Parquet file; a store holding both kinds (a resume of a finished table splits it
    back into Parquet parts) loads them together in trial order."""
    trials = [_awkward_trial(t) for t in range(6)]
    store = PartStore(tmp_path / "new")
    store.start("h", 0)
    for res in trials:
        store.write(res)
    old = tmp_path / "old"
    old.mkdir()
    for res in trials:
        write_parquet(pd.DataFrame([res.scene]), old / f"scene_{res.trial}.parquet", ["trial"])
        write_parquet(pd.DataFrame(res.records), old / f"trial_{res.trial}.parquet", TRIAL_KEYS)
    for kind, keys in (("trial", TRIAL_KEYS), ("scene", ["trial"])):
        expected = pd.concat(
            [read_parquet(old / f"{kind}_{t}.parquet") for t in range(6)], ignore_index=True
        )
        merged = store.load(kind)
        assert_frame_equal(  # a list cell: Parquet gives an array, JSON the list it stored
            _lists(merged.sort_values(keys, kind="stable").reset_index(drop=True)),
            _lists(expected.sort_values(keys, kind="stable").reset_index(drop=True)),
            check_exact=True,
        )
        write_parquet(merged, tmp_path / f"{kind}_new.parquet", keys)
        write_parquet(expected, tmp_path / f"{kind}_old.parquet", keys)
        assert (tmp_path / f"{kind}_new.parquet").read_bytes() == (
            tmp_path / f"{kind}_old.parquet"
        ).read_bytes()
    assert store.done() == set(range(6))
    for t in (6, 7):  # a finished table's trials split back as Parquet parts
        rows = pd.DataFrame(_awkward_trial(t).records)
        write_parquet(rows, store.dir / f"trial_{t:07d}.parquet", TRIAL_KEYS)
    assert store.done() == set(range(8))
    assert store.load("trial")["trial"].tolist() == [t for t in range(8) for _ in range(4)]
