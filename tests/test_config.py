"""Scenario files: defaults, and one clear message (file, field) with exit 2 for bad input."""

from __future__ import annotations

import math

import pytest
import yaml
from typer.testing import CliRunner

from smfbench.cli import app
from smfbench.config import (
    FilterConfig,
    NavigationConfig,
    config_hash,
    load_filter,
    load_navigation,
)
from smfbench.errors import ConfigError

from conftest import CONFIGS

runner = CliRunner()


def test_shipped_configs_validate_with_the_documented_defaults():
    for name in ("gaussian", "uniform", "mixed"):
        cfg = load_navigation(CONFIGS / f"{name}.yaml")
        assert cfg.trials == 100 and cfg.mpc.horizon == 20 and cfg.mpc.control_horizon == 10
        assert cfg.noise.measurement.type == name
        assert cfg.scene.start[2] == pytest.approx(math.pi / 4)
        assert [list(o) for o in cfg.scene.obstacles][0] == [2.5, 2.9, 0.5]
    f = load_filter(CONFIGS / "filter.yaml")
    assert f.steps == 200 and f.noise_types == ["gaussian", "uniform", "mixed"]
    assert f.trials == 100 and f.model.dt == 0.1


def test_defaults_match_the_design():
    cfg = NavigationConfig()
    assert cfg.noise.process.bound == (0.01, 0.01, 0.005, 0.02)
    assert cfg.noise.measurement.bound == (0.10, 0.10, 0.05, 0.10)
    assert cfg.noise.measurement.outlier_prob == 0.05 and cfg.noise.process.outlier_prob == 0.0
    assert cfg.mpc.Q == (10, 10, 1, 1) and cfg.mpc.Rd == (1, 0.1) and cfg.mpc.eps_abs == 1e-4
    assert cfg.model.delta_rate_max == 0.1 and cfg.model.v_max == 1.5
    assert cfg.ukf.alpha == 0.5 and cfg.smf.reset_after == 5


def test_config_hash_ignores_trial_count_but_not_parameters():
    a = NavigationConfig()
    assert config_hash(a) == config_hash(a.model_copy(update={"trials": 7}))
    b = NavigationConfig.model_validate({"mpc": {"horizon": 15}})
    assert config_hash(a) != config_hash(b)


BAD = [
    ("mpc: {horizon: 0}\n", "mpc.horizon"),
    ("mpc: {horizon: -3}\n", "mpc.horizon"),
    ("trials: 0\n", "trials"),
    ("model: {dt: 0}\n", "model.dt"),
    ("scene: {vehicle_radius: -0.1}\n", "scene.vehicle_radius"),
    ("scene: {obstacles: [[1, 1, 0]]}\n", "scene.obstacles.0.2"),
    (
        "noise: {measurement: {type: mixed, bound: [0.1, -0.1, 0.05, 0.1]}}\n",
        "noise.measurement.bound.1",
    ),
    (
        "noise: {measurement: {type: mixed, bound: [0.1, 0.1, 0.05, 0.1], outlier_prob: 1.5}}\n",
        "noise.measurement.outlier_prob",
    ),
    (
        "noise: {measurement: {type: cauchy, bound: [0.1, 0.1, 0.05, 0.1]}}\n",
        "noise.measurement.type",
    ),
    ("mpc: {horizon: ten}\n", "mpc.horizon"),
    ("mpc: {horizn: 10}\n", "mpc.horizn"),
    ("colour: blue\n", "colour"),
    ("scene: {start: [2.5, 2.9, 0, 0]}\n", "scene"),
    ("scene: {goal: [20, 20]}\n", "scene"),
    ("mpc: {control_horizon: 30}\n", "mpc"),
]


@pytest.mark.parametrize(("text", "field"), BAD)
def test_bad_navigation_config_names_file_and_field(tmp_path, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_navigation(path)
    msg = str(info.value)
    assert str(path) in msg and f"'{field}'" in msg and "\n" not in msg


def test_unknown_key_is_called_unknown(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("mpc: {horizn: 10}\n")
    with pytest.raises(ConfigError, match="unknown key"):
        load_navigation(path)


def test_start_inside_obstacle_message_says_which(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("scene: {start: [2.5, 2.9, 0, 0]}\n")
    with pytest.raises(ConfigError, match=r"start .* inside obstacles\[0\]"):
        load_navigation(path)


@pytest.mark.parametrize("goal", ["[0, 0]", "[0.2, 0.2]"])
def test_a_goal_within_tolerance_of_the_start_is_a_config_error(tmp_path, goal):
    """Hypothesis found it: a goal at the start left the planner with one point (a traceback)."""
    path = tmp_path / "g.yaml"
    path.write_text(f"trials: 5\nseed: 0\nscene: {{goal: {goal}}}\n")
    res = CliRunner().invoke(app, ["validate", str(path)])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert "field 'scene'" in res.output and "nothing to navigate" in res.output


def test_yaml_syntax_error_gives_line_and_column(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("mpc:\n  horizon: [1, 2\n")
    with pytest.raises(ConfigError, match=r"YAML syntax error at line \d+, column \d+"):
        load_navigation(path)


def test_missing_and_non_mapping_files(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_navigation(tmp_path / "nope.yaml")
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        load_navigation(p)


def test_filter_phases_must_cover_the_steps(tmp_path):
    raw = yaml.safe_load((CONFIGS / "filter.yaml").read_text())
    raw["phases"] = raw["phases"][:-1]
    with pytest.raises(ConfigError, match="phases cover steps 1..175"):
        from smfbench.config import validate

        validate(FilterConfig, raw, "filter.yaml")


def test_set_overrides_are_yaml_not_eval(tmp_path):
    cfg = load_navigation(
        CONFIGS / "mixed.yaml", ["mpc.horizon=12", "noise.measurement.outlier_prob=0.1"]
    )
    assert cfg.mpc.horizon == 12 and cfg.noise.measurement.outlier_prob == 0.1
    with pytest.raises(ConfigError, match="mpc.horizon"):
        load_navigation(CONFIGS / "mixed.yaml", ["mpc.horizon=__import__('os')"])
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        load_navigation(CONFIGS / "mixed.yaml", ["mpc.horizon"])


@pytest.mark.parametrize("verb", ["run", "filter"])
def test_cli_bad_config_exits_2_with_one_line_and_no_traceback(tmp_path, verb):
    path = tmp_path / "bad.yaml"
    path.write_text("mpc: {horizon: 0}\n" if verb == "run" else "steps: -1\n")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    keep = out_dir / "keep.txt"
    keep.write_text("earlier results")
    res = runner.invoke(app, [verb, str(path), "--out", str(out_dir)])
    assert res.exit_code == 2
    text = res.output.strip()
    assert "Traceback" not in text and len(text.splitlines()) == 1
    assert str(path) in text and ("mpc.horizon" in text or "steps" in text)
    assert keep.read_text() == "earlier results"


def test_cli_missing_file_exits_2(tmp_path):
    res = runner.invoke(app, ["run", str(tmp_path / "missing.yaml")])
    assert res.exit_code == 2 and "file not found" in res.output


def test_every_preset_can_be_named_as_a_preset_and_every_shipped_config_validates():
    """Every preset (built in or a plugin's) resolves when named as `preset`; others do not."""
    from smfbench.config import NavigationConfig, load_filter, load_navigation
    from smfbench.config.presets import PRESETS, preset_names
    from smfbench.errors import ConfigError
    from smfbench.estimators import registry
    from smfbench.mpc.controllers import resolve_all

    assert preset_names()[: len(PRESETS)] == list(PRESETS)
    for name in preset_names():
        cfg = NavigationConfig.model_validate({"controllers": [{"name": "c", "preset": name}]})
        (ctrl,) = resolve_all(cfg)
        assert ctrl.name == "c" and ctrl.estimator in registry.names()
    bad = NavigationConfig.model_validate({"controllers": [{"name": "c", "preset": "nope"}]})
    with pytest.raises(ConfigError, match=r"controllers\[0\]\.preset: unknown preset 'nope'"):
        resolve_all(bad)
    for path in sorted(CONFIGS.glob("*.yaml")):
        text = path.read_text()
        (load_filter if "phases:" in text else load_navigation)(path)
