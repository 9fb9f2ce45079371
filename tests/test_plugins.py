"""Estimators and controllers from other packages: discovery through entry points, one clear
error for an unknown or broken plugin, `validate` lists them, and a study with the example
plugin's ekf_mpc is bit-identical for --jobs 1, 2 and Dask."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from pandas.testing import assert_frame_equal

from smfbench import plugins
from smfbench.config import FilterConfig, NavigationConfig, load_filter
from smfbench.errors import ConfigError
from smfbench.mpc.controllers import resolve_all
from smfbench.store.results import TIMING_COLUMNS
from smfbench.studies.filter_study import run_filter_study
from smfbench.studies.options import RunOptions
from smfbench.studies.preflight import check_filter, installed_lines
from smfbench.studies.runner import check_study, run_study

from conftest import CONFIGS

PLUGIN_MODULE = """
import numpy as np
from smfbench.estimators.base import EstimatorPlugin

class NoUpdate:
    def __init__(self, y0):
        self.center, self.shape = np.array(y0, float), np.eye(4)
        self.outliers_rejected = self.resets = 0
        self.last_outlier = False
    def predict(self, u):
        pass

class WrongShape(NoUpdate):
    def update(self, y):
        self.center = np.zeros(3)

class BoxSMF:
    # the built-in SMF whose set is its ellipsoid's interval hull: a box that holds the
    # ellipsoid, so guaranteed wherever the SMF's ellipsoid is
    def __init__(self, inputs):
        from smfbench.estimators.builtin import build_smf
        self.inner = build_smf(inputs)
    def __getattr__(self, name):
        return getattr(self.inner, name)
    def predict(self, u):
        self.inner.predict(u)
    def update(self, y):
        self.inner.update(y)
    def uncertainty_set(self, kappa_sigma):
        from smfbench.sets import Box
        return Box(self.inner.center, self.inner.uncertainty_set().half_widths(), guaranteed=True)
    def contains(self, x, tol=1e-9):
        return self.uncertainty_set(1.0).contains(x, tol)

NOT_A_PLUGIN = {"build": None}
NO_UPDATE = EstimatorPlugin(build=lambda i: NoUpdate(i.y0), uncertainty="covariance")
WRONG_SHAPE = EstimatorPlugin(build=lambda i: WrongShape(i.y0), uncertainty="covariance")
NO_CONTAINS = EstimatorPlugin(build=lambda i: WrongShape(i.y0), uncertainty="ellipsoid")
BAD_PRESET = {"estimator": "ukf", "margin": "wide", "risk": False}
BOX_SMF = EstimatorPlugin(build=BoxSMF, uncertainty="set", set_kind="box", guaranteed=True)
"""

ENTRY_POINTS = """
[smfbench.estimators]
missing_module = no_such_module_for_smfbench:X
not_a_plugin = fake_smfbench_plugins:NOT_A_PLUGIN
no_update = fake_smfbench_plugins:NO_UPDATE
wrong_shape = fake_smfbench_plugins:WRONG_SHAPE
no_contains = fake_smfbench_plugins:NO_CONTAINS
box_smf = fake_smfbench_plugins:BOX_SMF

[smfbench.controllers]
bad_preset = fake_smfbench_plugins:BAD_PRESET
"""


@pytest.fixture
def fake_plugins(tmp_path, monkeypatch):
    """A distribution `fake-smfbench-plugins` with broken entry points, on sys.path."""
    site = tmp_path / "site"
    dist = site / "fake_smfbench_plugins-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: fake-smfbench-plugins\nVersion: 0.1\n"
    )
    (dist / "entry_points.txt").write_text(ENTRY_POINTS)
    (site / "fake_smfbench_plugins.py").write_text(PLUGIN_MODULE)
    monkeypatch.syspath_prepend(str(site))
    plugins.clear_cache()
    yield site
    plugins.clear_cache()
    sys.modules.pop("fake_smfbench_plugins", None)


def _nav(estimator: str) -> NavigationConfig:
    spec = {"name": "mine", "estimator": estimator, "margin": "sigma", "risk": False}
    return NavigationConfig.model_validate({"trials": 1, "controllers": ["ukf_mpc", spec]})


def test_the_example_plugin_is_installed_and_listed():
    found = {i.name: i for i in plugins.installed(plugins.ESTIMATORS)}
    assert found["ekf"].distribution == "smfbench-ekf" and found["ekf"].value.startswith(
        "smfbench_ekf"
    )
    lines = installed_lines()
    assert lines[0].startswith("estimators: smf, ukf (built in); plugins")
    assert "ekf (smfbench-ekf 0.1.0)" in lines[0]
    assert "ekf_mpc (smfbench-ekf 0.1.0)" in lines[1]


def test_a_config_names_plugin_presets_and_estimators_like_built_in_ones():
    cfg = NavigationConfig.model_validate(
        {
            "controllers": [
                "ekf_mpc",
                {"name": "ekf_k3", "preset": "ekf_mpc", "kappa_sigma": 3.0},
                {"name": "ekf_const", "estimator": "ekf", "margin": "constant", "risk": False},
            ]
        }
    )
    a, b, c = resolve_all(cfg)
    assert (a.estimator, a.margin, a.risk, a.kappa_sigma) == ("ekf", "sigma", False, 2.0)
    assert (b.estimator, b.kappa_sigma) == ("ekf", 3.0)
    assert c.margin == "constant" and c.margin_constant == pytest.approx(np.hypot(0.1, 0.1))


@pytest.mark.parametrize(
    ("estimator", "says"),
    [
        ("nope", "unknown estimator 'nope'; installed: smf, ukf"),
        ("missing_module", "does not load (ModuleNotFoundError"),
        ("not_a_plugin", "is a dict, not a smfbench.estimators.base.EstimatorPlugin"),
        ("no_update", "the estimator it builds has no update"),
        ("wrong_shape", "center must be (4,) and shape (4, 4), got (3,)"),
        ("no_contains", "the estimator it builds has no contains"),
    ],
)
def test_an_unknown_or_broken_estimator_is_one_config_error(fake_plugins, estimator, says):
    with pytest.raises(ConfigError) as exc:
        check_study(_nav(estimator), config_path="my.yaml")
    msg = str(exc.value)
    assert msg.startswith("my.yaml: ") and "controllers" in msg and says in msg
    if estimator != "nope":
        assert f"smfbench.estimators:{estimator}" in msg  # names the entry point


def test_a_plugins_guaranteed_box_is_what_the_safety_filter_certifies_from(
    fake_plugins, monkeypatch
):
    """A set-valued plugin (the SMF's interval hull, declared guaranteed) behind the safety
    filter: at every step the filter is handed that box, not the UKF's k-sigma box nor an
    ellipsoid's parallelotope, and certifies from its generators."""
    from smfbench.estimators import registry
    from smfbench.mpc.safety import SafetyFilter, estimate_sets
    from smfbench.sets import Box
    from smfbench.studies.episode import run_episode
    from smfbench.studies.runner import trial_setup

    assert (registry.set_kind("box_smf"), registry.guaranteed("box_smf")) == ("box", True)
    spec = {
        "name": "mine",
        "estimator": "box_smf",
        "margin": "support",
        "risk": True,
        "safety": "backup",
    }
    cfg = NavigationConfig.model_validate({"trials": 1, "controllers": [spec]})
    check_study(cfg)  # the plugin and its set pass the protocol check
    seen, certified = [], []
    original = SafetyFilter.filter

    def spy(self, found, u, u_prev):
        seen.append(found)
        certified.append(estimate_sets(found, self.margin, self.margin_constant))
        return original(self, found, u, u_prev)

    tcfg, path, _ = trial_setup(cfg, 0)
    ctrl = resolve_all(cfg)[0]
    run_episode(tcfg, ctrl, 0, path)  # the kernels' warm-up (it runs the filter too) done
    monkeypatch.setattr(SafetyFilter, "filter", spy)
    record, _, log = run_episode(tcfg, ctrl, 0, path)
    assert len(seen) == record["steps"] and len(seen) > 10
    for found, sets, hull in zip(seen, certified, log.hull, strict=False):
        assert isinstance(found, Box) and found.guaranteed
        ((c, G),) = sets
        lo, hi = np.asarray(hull)
        assert np.array_equal(G, np.diag(found.half)) and np.allclose(c + found.half, hi)


def test_a_broken_controller_preset_is_one_config_error(fake_plugins):
    cfg = NavigationConfig.model_validate({"controllers": ["bad_preset"]})
    with pytest.raises(
        ConfigError,
        match=r"controllers.bad_preset: entry point "
        r"smfbench.controllers:bad_preset: field 'margin'",
    ):
        resolve_all(cfg)
    with pytest.raises(ConfigError, match="unknown controller 'bad'; presets are .*ekf_mpc"):
        resolve_all(NavigationConfig.model_validate({"controllers": ["bad"]}))


def test_validate_lists_broken_plugins_without_failing_a_config_that_does_not_use_them(
    fake_plugins,
):
    text = "\n".join(installed_lines())
    assert "no_update (fake-smfbench-plugins 0.1)" in text
    assert "missing_module (fake-smfbench-plugins 0.1; broken:" in text
    assert "bad_preset (fake-smfbench-plugins 0.1; broken:" in text
    check_study(_nav("ekf"))  # unaffected


def test_a_filter_study_with_a_broken_or_unknown_estimator_is_one_config_error(fake_plugins):
    base = load_filter(CONFIGS / "filter.yaml", ["trials=1"]).model_dump()
    for filters, field in (
        (["smf", "kf"], "filters[1]"),
        (["smf", {"name": "mine", "estimator": "no_update"}], "filters[1].estimator"),
    ):
        cfg = FilterConfig.model_validate({**base, "filters": filters})
        with pytest.raises(ConfigError) as exc:
            check_filter(cfg, "f.yaml")
        assert str(exc.value).startswith(f"f.yaml: field '{field}': ")
    assert "smfbench.estimators:no_update): the estimator it builds has no update" in str(exc.value)


def test_cli_exits_2_with_one_line_naming_file_field_and_entry_point(fake_plugins, tmp_path):
    cfg = tmp_path / "broken.yaml"
    spec = {"name": "mine", "estimator": "no_update", "margin": "sigma", "risk": False}
    cfg.write_text(yaml.safe_dump({"trials": 1, "controllers": ["ukf_mpc", spec]}))
    env = {**os.environ, "PYTHONPATH": str(fake_plugins)}
    for verb in (["validate"], ["run", "--out", str(tmp_path / "out")]):
        res = subprocess.run(
            [sys.executable, "-m", "smfbench", *verb[:1], str(cfg), *verb[1:]],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        assert res.returncode == 2, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in res.stderr
        assert str(cfg) in lines[0] and "controllers.mine" in lines[0]
        assert "smfbench.estimators:no_update" in lines[0]
    assert not (tmp_path / "out").exists()  # nothing written


def test_validate_prints_the_installed_plugins(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "smfbench", "validate", str(CONFIGS / "mixed.yaml")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert "ekf (smfbench-ekf 0.1.0)" in res.stdout and "ekf_mpc (smfbench-ekf" in res.stdout


EKF_STUDY = NavigationConfig.model_validate(
    {
        "name": "ekf_small",
        "trials": 2,
        "noise": {
            "measurement": {"type": "mixed", "bound": [0.1, 0.1, 0.05, 0.1], "outlier_prob": 0.05}
        },
        "controllers": ["ukf_mpc", "ekf_mpc"],
    }
)


def _table(folder: Path, name: str) -> pd.DataFrame:
    df = pd.read_parquet(folder / name)
    return df.drop(columns=[c for c in TIMING_COLUMNS if c in df.columns])


def test_an_ekf_mpc_study_is_bit_identical_for_jobs_1_2_and_dask(tmp_path):
    pytest.importorskip("dask.distributed")
    from smfbench.studies.distributed import dask_client

    run_study(EKF_STUDY, tmp_path / "j1", RunOptions(jobs=1, save_steps=2, progress=False))
    run_study(EKF_STUDY, tmp_path / "j2", RunOptions(jobs=2, save_steps=2, progress=False))
    with dask_client(None, 2):
        run_study(
            EKF_STUDY,
            tmp_path / "dask",
            RunOptions(jobs=2, save_steps=2, backend="dask", progress=False),
        )
    for name in ("trials.parquet", "steps.parquet", "summary.parquet"):
        ref = _table(tmp_path / "j1", name)
        for other in ("j2", "dask"):
            assert_frame_equal(ref, _table(tmp_path / other, name), check_exact=True)
    trials = _table(tmp_path / "j1", "trials.parquet")
    assert sorted(set(trials["controller"])) == ["ekf_mpc", "ukf_mpc"] and len(trials) == 4
    assert (trials["outcome"] != "error").all() and trials["error"].isna().all()
    ekf = trials[trials["controller"] == "ekf_mpc"]
    assert ekf["containment_rate"].isna().all() and np.isfinite(ekf["rmse_pos"]).all()
    steps = _table(tmp_path / "j1", "steps.parquet")
    first = steps[steps["step"] == 0].sort_values(["trial", "controller"])
    for col in ("true_px", "meas_px", "meas_theta"):  # trial i: the same start and noise
        pair = first[col].to_numpy().reshape(-1, 2)
        np.testing.assert_array_equal(pair[:, 0], pair[:, 1])
    meta = json.loads((tmp_path / "j1" / "meta.json").read_text())
    assert meta["estimator_plugins"]["ekf"]["distribution"] == "smfbench-ekf"


def test_a_filter_study_runs_the_ekf_beside_the_ukf(tmp_path):
    cfg = load_filter(CONFIGS / "filter.yaml", ["trials=2", "filters=[ukf,ekf]"])
    run_filter_study(cfg, tmp_path, RunOptions(jobs=1, progress=False))
    t = pd.read_parquet(tmp_path / "filter_trials.parquet")
    assert len(t) == 2 * 3 * 2 and t["error"].isna().all()
    ekf = t[t["filter"] == "ekf"]
    assert ekf["containment_rate"].isna().all() and np.isfinite(ekf["rmse_pos"]).all()
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["estimator_plugins"]["ekf"]["entry_point"] == "smfbench_ekf:ESTIMATOR"


def test_a_built_in_study_records_no_plugins(tmp_path):
    cfg = EKF_STUDY.model_copy(update={"trials": 1, "controllers": ["ukf_mpc"]})
    run_study(cfg, tmp_path, RunOptions(jobs=1, progress=False))
    assert "estimator_plugins" not in json.loads((tmp_path / "meta.json").read_text())


def test_an_entry_point_module_is_imported_once_per_process(fake_plugins):
    a = plugins.load(plugins.ESTIMATORS, "no_update")
    assert plugins.load(plugins.ESTIMATORS, "no_update") is a
