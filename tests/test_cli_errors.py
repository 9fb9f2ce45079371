"""Every CLI error path through the CLI: exit 2, one line, no traceback, nothing written."""

from __future__ import annotations

import pandas as pd
import pytest
from typer.testing import CliRunner

from smfbench.cli import app
from smfbench.config import NavigationConfig
from smfbench.errors import ConfigError
from smfbench.mpc.qp import MPCStructure, qp_nonzeros
from smfbench.studies.preflight import MAX_EPISODE_STEPS, MAX_QP_NONZEROS, check_navigation

from conftest import CONFIGS

runner = CliRunner()
MIXED = str(CONFIGS / "mixed.yaml")
FAST = ["--set", "scene.max_time_s=2", "--jobs", "1", "-q"]  # 20-step episodes


def _one_line_error(res, *words: str) -> str:
    """The output of a refused command: exit 2, one line, no traceback, naming `words`."""
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    lines = res.output.strip().splitlines()
    assert len(lines) == 1, res.output
    assert "Traceback" not in res.output
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("model.dt=1e-9", "model.dt"),
        ("mpc.horizon=200000", "mpc.horizon"),
        ("mpc.qp_solver=nonexistent", "mpc.qp_solver"),
    ],
)
def test_what_is_knowable_before_the_first_trial_is_refused_before_it(tmp_path, override, field):
    out = tmp_path / "study"
    res = runner.invoke(
        app, ["run", MIXED, "--trials", "1", "--set", override, "--out", str(out), "-q"]
    )
    _one_line_error(res, "mixed.yaml", field)
    assert not out.exists()  # nothing written, not even the folder


def test_the_sizes_that_pass_are_the_documented_limits():
    # the QP nonzeros formula equals the patterns the solver is given
    for N, Nc, n_obs in [(20, 10, 5), (1, 1, 0), (7, 3, 11), (50, 50, 0), (200, 10, 5)]:
        st = MPCStructure(N, Nc, n_obs)
        assert qp_nonzeros(N, Nc, n_obs) == st.P.rows.size + st.A.rows.size
    ok = NavigationConfig.model_validate(
        {"scene": {"max_time_s": MAX_EPISODE_STEPS * 0.1}, "mpc": {"horizon": 200}}
    )
    assert qp_nonzeros(200, 10, 5) <= MAX_QP_NONZEROS
    check_navigation(ok, "x.yaml")  # at the limits: accepted
    too_long = ok.model_copy(update={"scene": ok.scene.model_copy(update={"max_time_s": 2e4})})
    with pytest.raises(ConfigError, match="field 'model.dt'"):
        check_navigation(too_long, "x.yaml")
    many = [[20 + 3 * i, 20, 0.5] for i in range(120)]  # N = 20, 120 obstacles: 11 000+ nonzeros
    crowded = NavigationConfig.model_validate(
        {"scene": {"workspace": [[-1, 400], [-1, 30]], "obstacles": many}}
    )
    with pytest.raises(ConfigError, match="field 'scene.obstacles'"):
        check_navigation(crowded, "x.yaml")


@pytest.mark.parametrize("text", ["", "# only a comment\n\n# and another\n"])
@pytest.mark.parametrize("verb", ["run", "filter"])
def test_an_empty_or_comment_only_file_is_an_error(tmp_path, verb, text):
    path = tmp_path / "empty.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    res = runner.invoke(app, [verb, str(path), "--out", str(out), "-q"])
    _one_line_error(res, str(path), "empty")
    assert not out.exists()


@pytest.mark.parametrize("bad", ["abc", ".nan", "-1"])
@pytest.mark.parametrize("verb", ["run", "filter"])
def test_an_invalid_trials_in_the_file_fails_even_with_the_flag(tmp_path, verb, bad):
    src = CONFIGS / ("mixed.yaml" if verb == "run" else "filter.yaml")
    path = tmp_path / "bad.yaml"
    path.write_text(src.read_text().replace("trials: 100", f"trials: {bad}"))
    out = tmp_path / "out"
    res = runner.invoke(app, [verb, str(path), "--trials", "1", "--out", str(out), "-q"])
    _one_line_error(res, str(path), "'trials'")
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["report", "no/such/dir"], ["no/such/dir"]),
        (["plot", "no/such/dir"], ["no/such/dir"]),
        (["sweep", MIXED, "--set", "mpc.bogus=1,2", "--trials", "1"], ["mpc.bogus"]),
        (["sweep", MIXED, "--set", "mpc.horizon=a,b", "--trials", "1"], ["mpc.horizon"]),
        (["sweep", MIXED, "--set", "mpc.horizon", "--trials", "1"], ["--set"]),
        (["run", MIXED, "--trials", "1", "--backend", "spark"], ["--backend", "spark"]),
        (["run", MIXED, "--trials", "1", "--scheduler", "tcp://x:1"], ["--scheduler"]),
        (["run", MIXED, "--trials", "1", "--controllers", "smf_mpc,nope"], ["nope"]),
    ],
)
def test_bad_arguments_are_one_line_and_write_nothing(tmp_path, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)  # the default output folder results/<name> would be here
    res = runner.invoke(app, args + (["--out", "out"] if args[0] in ("run", "sweep") else []))
    _one_line_error(res, *words)
    assert not (tmp_path / "out").exists() and not (tmp_path / "results").exists()


def test_a_cluster_whose_workers_compute_another_arithmetic_is_refused():
    """A worker of another processor kind or dispatch (a remote worker started without the
    portable arithmetic) would compute other trials than this process: refused, naming the
    worker, both kinds and the environment to start it with; alike workers pass."""
    from smfbench.errors import UserError
    from smfbench.store.results import cpu
    from smfbench.studies.distributed import same_arithmetic, worker_cpu

    class Cluster:  # client.run(fn): {worker address: fn() there}
        def __init__(self, kinds: dict) -> None:
            self.kinds = kinds

        def run(self, fn):
            assert fn is worker_cpu
            return self.kinds

    here = cpu()
    assert worker_cpu() == here
    same_arithmetic(Cluster({"tcp://a:1": here, "tcp://b:1": dict(here)}), "--scheduler s")
    other = {**here, "numpy_simd": ["AVX512_SKX", *here["numpy_simd"]]}
    with pytest.raises(UserError) as err:
        same_arithmetic(Cluster({"tcp://a:1": here, "tcp://b:1": other}), "--scheduler s")
    msg = str(err.value)
    assert msg.startswith("--scheduler s: worker tcp://b:1 computes as ['AVX512_SKX'")
    assert "NPY_ENABLE_CPU_FEATURES='X86_V2 X86_V3'" in msg and "OPENBLAS_CORETYPE" in msg


def test_a_dask_scheduler_that_does_not_answer_is_refused_quickly(tmp_path, monkeypatch):
    pytest.importorskip("dask.distributed")
    import smfbench.studies.distributed as distributed

    monkeypatch.setattr(distributed, "SCHEDULER_TIMEOUT_S", 1)  # the wait, not the behaviour
    out = tmp_path / "out"
    res = runner.invoke(
        app,
        ["run", MIXED, "--trials", "1", "--backend", "dask", "--scheduler", "tcp://127.0.0.1:9"]
        + ["--out", str(out), "-q"],
    )
    _one_line_error(
        res, "--scheduler", "tcp://127.0.0.1:9", "no Dask scheduler answered within 1 s"
    )
    assert not out.exists()


def test_resume_with_a_changed_config_is_refused_and_keeps_the_stored_trials(tmp_path):
    out = tmp_path / "out"
    res = runner.invoke(app, ["run", MIXED, "--trials", "1", "--out", str(out), *FAST])
    assert res.exit_code == 0, res.output
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    res = runner.invoke(
        app,
        ["run", MIXED, "--trials", "2", "--out", str(out), *FAST, "--set", "seed=7", "--resume"],
    )
    _one_line_error(res, str(out), "refusing to mix")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def _raise_on(trials: set[int] | None, controller: str | None = None):
    """A run_episode that raises for the given trials (None: every trial) of one controller."""
    from smfbench.studies import episode

    real = episode.run_episode

    def fake(cfg, ctrl, trial, *args, **kwargs):
        if (trials is None or trial in trials) and controller in (None, ctrl.name):
            raise RuntimeError(f"injected failure in trial {trial}")
        return real(cfg, ctrl, trial, *args, **kwargs)

    return fake


def test_one_errored_trial_in_ten_gives_exit_1_and_the_count(tmp_path, monkeypatch):
    from smfbench.studies import episode

    monkeypatch.setattr(episode, "run_episode", _raise_on({3}, "ukf_mpc"))
    out = tmp_path / "out"
    res = runner.invoke(app, ["run", MIXED, "--trials", "10", "--out", str(out), *FAST])
    assert res.exit_code == 1, res.output
    assert "1 of 30 trial runs raised" in res.output
    assert "ukf_mpc trial 3: RuntimeError: injected failure in trial 3" in res.output
    assert "success rate" in res.output  # the other 29 are a result and are shown
    trials = pd.read_parquet(out / "trials.parquet")
    assert (trials["outcome"] == "error").sum() == 1 and len(trials) == 30


def test_a_run_where_every_trial_errored_says_nothing_was_measured(tmp_path, monkeypatch):
    from smfbench.studies import episode

    monkeypatch.setattr(episode, "run_episode", _raise_on(None))
    res = runner.invoke(app, ["run", MIXED, "--trials", "2", "--out", str(tmp_path / "o"), *FAST])
    assert res.exit_code == 1, res.output
    assert "every one of the 6 trial runs raised" in res.output
    assert "nothing was measured" in res.output and "success rate" not in res.output
    # distinct messages only, at most three
    assert res.output.count("injected failure in trial 0") == 1


def test_a_sweep_with_errored_trials_exits_1(tmp_path, monkeypatch):
    from smfbench.studies import episode

    monkeypatch.setattr(episode, "run_episode", _raise_on({0}, "r_mpc"))
    res = runner.invoke(
        app,
        ["sweep", MIXED, "--set", "mpc.horizon=15,20", "--trials", "1"]
        + ["--out", str(tmp_path / "sw"), "--jobs", "1", "-q"]
        + ["--backend", "loky"],
    )
    assert res.exit_code == 1, res.output
    assert "2 of 6 trial runs raised" in res.output


def test_a_filter_study_with_an_errored_trial_exits_1(tmp_path, monkeypatch):
    from smfbench.studies import filter_study

    real = filter_study._run_filter

    def flaky(cfg, name, kind, smf, ukf, noise_type, *args):
        if name == "ukf" and noise_type == "mixed":
            raise FloatingPointError("injected")
        return real(cfg, name, kind, smf, ukf, noise_type, *args)

    monkeypatch.setattr(filter_study, "_run_filter", flaky)
    out = tmp_path / "f"
    res = runner.invoke(
        app,
        [
            "filter",
            str(CONFIGS / "filter.yaml"),
            "--trials",
            "2",
            "--out",
            str(out),
            "-q",
            "-j",
            "1",
        ],
    )
    assert res.exit_code == 1, res.output
    assert "2 of 12 trial runs raised" in res.output and "ukf trial 0: FloatingPointError" in (
        res.output
    )
    trials = pd.read_parquet(out / "filter_trials.parquet")
    assert trials["error"].notna().sum() == 2 and len(trials) == 12
