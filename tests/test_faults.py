"""Fault injection: a failing trial, an unsolvable QP, unwritable folders, fuzzed configs."""

from __future__ import annotations

import contextlib
import errno
import os
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from smfbench.cli import app
from smfbench.config import NavigationConfig
from smfbench.errors import ResultsError
from smfbench.mpc.controllers import resolve_all
from smfbench.mpc.qp import OSQPBackend, QPSolution
from smfbench.studies.episode import reference_path, run_episode
from smfbench.studies.options import RunOptions
from smfbench.studies.runner import run_study

runner = CliRunner()
SMALL = NavigationConfig.model_validate({"name": "faults", "trials": 3})


def _explode_on_trial_one(ctrl, trial):
    if trial == 1 and ctrl.name == "ukf_mpc":
        raise RuntimeError("injected failure")


def test_a_trial_that_raises_is_marked_error_and_the_study_goes_on(tmp_path):
    run_study(SMALL, tmp_path, RunOptions(jobs=1, progress=False), inject=_explode_on_trial_one)
    trials = pd.read_parquet(tmp_path / "trials.parquet")
    bad = trials[trials["outcome"] == "error"]
    assert len(bad) == 1 and bad.iloc[0]["trial"] == 1 and bad.iloc[0]["controller"] == "ukf_mpc"
    assert "RuntimeError: injected failure" in bad.iloc[0]["error"]
    assert (trials[trials["outcome"] != "error"]["outcome"] == "reached").sum() >= 6
    summary = pd.read_parquet(tmp_path / "summary.parquet").set_index("controller")
    assert summary.loc["ukf_mpc", "error"] == 1 and summary.loc["ukf_mpc", "n"] == 3


def test_an_unsolvable_qp_is_counted_and_the_episode_continues(monkeypatch):
    real = OSQPBackend.solve
    calls = {"n": 0}

    def flaky(self, *args):
        calls["n"] += 1
        if 20 <= calls["n"] < 26 or calls["n"] == 1:  # the very first and six in a row fail
            return QPSolution(False, None, "primal infeasible (injected)", 0.0)
        return real(self, *args)

    monkeypatch.setattr(OSQPBackend, "solve", flaky)
    cfg = NavigationConfig()
    ctrl = resolve_all(cfg)[1]
    rec, _, log = run_episode(cfg, ctrl, 0, reference_path(cfg))
    assert rec["qp_failures"] == 7
    assert rec["outcome"] == "reached"  # the episode went on to the goal
    # no plan yet: brake to rest, never into reverse
    v_hat = log.est[0][3]
    assert log.u[0][0] == 0.0 and log.u[0][1] == pytest.approx(-max(v_hat, 0.0) / 0.1)
    assert np.all(np.isfinite(np.asarray(log.u)))


@contextlib.contextmanager
def _tiny_tmpfs(path: Path, options: str):
    path.mkdir()
    res = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True
    )
    try:
        yield res.returncode == 0
    finally:
        if res.returncode == 0:
            subprocess.run(["umount", str(path)], capture_output=True)


def _simulate(monkeypatch, code):
    """Where mounting is not allowed, make writes in the results module fail with `code`."""
    import smfbench.store.results as results

    def fail(*a, **k):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(results.os, "write", fail)


@pytest.mark.parametrize(
    ("options", "code", "words"),
    [
        ("size=64k,ro", errno.EROFS, "not writable"),
        ("size=8k", errno.ENOSPC, "not writable"),
    ],
)
def test_unwritable_output_folder_fails_before_any_trial(
    tmp_path, monkeypatch, options, code, words
):
    mnt = tmp_path / "mnt"
    ran = []
    with _tiny_tmpfs(mnt, options) as mounted:
        if mounted and "ro" not in options:
            with contextlib.suppress(OSError):  # fill the folder up
                (mnt / "filler").write_bytes(b"x" * 64 * 1024)
        if not mounted:
            _simulate(monkeypatch, code)
        with pytest.raises(ResultsError, match=words):
            run_study(
                SMALL,
                mnt / "study",
                RunOptions(jobs=1, progress=False),
                inject=lambda c, t: ran.append(t),
            )
    assert ran == []


def test_output_under_a_file_is_a_clear_cli_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = runner.invoke(
        app, ["run", "configs/mixed.yaml", "--trials", "1", "--out", str(blocker / "sub")]
    )
    assert res.exit_code == 2 and "not writable" in res.output
    assert len(res.output.strip().splitlines()) == 1


KEYS = {
    "trials": st.one_of(st.integers(-3, 5), st.text(max_size=3), st.none()),
    "seed": st.one_of(st.integers(-5, 10**6), st.floats(allow_nan=True)),
    "mpc": st.fixed_dictionaries(
        {},
        optional={
            "horizon": st.one_of(st.integers(-5, 40), st.floats(), st.text(max_size=2)),
            "control_horizon": st.integers(-2, 30),
            "Q": st.lists(st.floats(-1, 20), max_size=5),
            "qp_solver": st.sampled_from(["osqp", "daqp", "clarabel", "nope"]),
            "bogus": st.integers(),
        },
    ),
    "scene": st.fixed_dictionaries(
        {},
        optional={
            "start": st.lists(st.floats(-3, 12, allow_nan=False), min_size=0, max_size=5),
            "goal": st.lists(st.floats(-3, 12, allow_nan=False), min_size=1, max_size=3),
            "vehicle_radius": st.floats(-1, 2),
            "obstacles": st.lists(st.lists(st.floats(-2, 12), min_size=2, max_size=4), max_size=4),
            "goal_tolerance": st.floats(-1, 1),
        },
    ),
    "noise": st.fixed_dictionaries(
        {},
        optional={
            "measurement": st.fixed_dictionaries(
                {},
                optional={
                    "type": st.sampled_from(["gaussian", "uniform", "mixed", "none", "cauchy"]),
                    "bound": st.lists(st.floats(-0.5, 0.5), max_size=5),
                    "outlier_prob": st.floats(-1, 2),
                },
            ),
        },
    ),
    "controllers": st.lists(
        st.one_of(
            st.sampled_from(["smf_mpc", "ukf_mpc", "r_mpc", "x"]),
            st.fixed_dictionaries({"name": st.text(max_size=4)}),
        ),
        max_size=3,
    ),
}


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.fixed_dictionaries({}, optional=KEYS))
def test_fuzzed_configs_validate_or_exit_2_never_a_traceback(tmp_path, data):
    path = tmp_path / "fuzz.yaml"
    path.write_text(yaml.safe_dump(data))
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code in (0, 2), res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert "Traceback" not in res.output
    if res.exit_code == 2:
        assert str(path) in res.output or "controllers" in res.output or "scene" in res.output


def test_a_second_writer_is_refused_naming_the_folder_and_the_holder(tmp_path):
    from smfbench.store.lock import LOCK_NAME, folder_lock

    with folder_lock(tmp_path, command="smfbench run first.yaml"):
        with pytest.raises(ResultsError) as exc, folder_lock(tmp_path, command="second"):
            pass
        msg = str(exc.value)
        assert str(tmp_path) in msg and f"pid {os.getpid()}" in msg and "first.yaml" in msg
    assert not (tmp_path / LOCK_NAME).exists()  # released and removed
    with folder_lock(tmp_path):  # free again
        pass


def test_a_stale_lock_of_a_killed_run_is_taken_over(tmp_path):
    import signal
    import sys

    from smfbench.store.lock import LOCK_NAME, folder_lock

    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from smfbench.store.lock import folder_lock\n"
            f"with folder_lock({str(tmp_path)!r}, 'holder'):\n"
            "    print('locked', flush=True); time.sleep(600)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert holder.stdout.readline().strip() == "locked"
    with pytest.raises(ResultsError, match=f"pid {holder.pid}"), folder_lock(tmp_path):
        pass
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    assert (tmp_path / LOCK_NAME).exists()  # the killed run could not clean up
    with folder_lock(tmp_path, "next"):
        pass  # the kernel released the flock: the stale file is simply taken over


def test_two_runs_into_one_folder_the_second_exits_2_and_the_first_keeps_its_rows(tmp_path):
    import signal
    import sys
    import time

    out = tmp_path / "same"
    cmd = [sys.executable, "-m", "smfbench", "run", "configs/mixed.yaml", "--out", str(out)]
    cmd += ["--trials", "3", "--jobs", "1", "-q", "--set", "scene.max_time_s=3"]
    root = Path(__file__).resolve().parents[1]
    first = subprocess.Popen(cmd, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "parts" / "manifest.json").exists():
        time.sleep(0.05)
    first.send_signal(signal.SIGSTOP)  # hold the first mid-run, lock taken, while the second runs
    try:
        before = sorted((p.relative_to(out), p.stat().st_mtime_ns) for p in out.rglob("*"))
        second = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=120)
        after = sorted((p.relative_to(out), p.stat().st_mtime_ns) for p in out.rglob("*"))
    finally:
        first.send_signal(signal.SIGCONT)
    assert second.returncode == 2, second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and str(out) in lines[0] and f"pid {first.pid}" in lines[0], lines
    assert after == before  # the refused run touched nothing
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    trials = pd.read_parquet(out / "trials.parquet")
    assert sorted(zip(trials["controller"], trials["trial"], strict=True)) == sorted(
        (c, i) for c in ("smf_mpc", "ukf_mpc", "r_mpc") for i in range(3)
    )


def test_a_written_table_that_lost_rows_is_not_reported_as_success(tmp_path, monkeypatch):
    import smfbench.studies.runner as runner_mod

    real = runner_mod.write_parquet

    def clobbered(df, path, sort_by=None):  # as if another process rewrote the table meanwhile
        if Path(path).name == "trials.parquet":
            df = df[df["trial"] != 1]
        real(df, path, sort_by)

    monkeypatch.setattr(runner_mod, "write_parquet", clobbered)
    with pytest.raises(ResultsError, match="3 of the 9 .* are missing"):
        run_study(SMALL, tmp_path, RunOptions(jobs=1, progress=False))
