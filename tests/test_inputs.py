"""Inputs cannot write outside the results (issue 22, item 4): `name` and every folder name
derived from input is one safe path component, else exit 2 naming the field, nothing written."""

from __future__ import annotations

import json
import string

import pytest
import yaml
from typer.testing import CliRunner

from smfbench.cli import app
from smfbench.errors import ResultsError
from smfbench.names import MAX_LENGTH, unsafe_reason
from smfbench.store.loading import load_map, load_sweep
from smfbench.studies.axes import grid_points, parse_grid

from conftest import CONFIGS, ROOT

runner = CliRunner()


def _files(folder) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def _refused(res, *words: str) -> str:
    """Exit 2, one line, no traceback, naming every word."""
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def test_the_rule_by_brute_force_over_every_printable_character():
    allowed = set(string.ascii_letters + string.digits + "._-=,+:[]{}")  # the documented rule
    for c in map(chr, range(32, 127)):
        name = f"a{c}b"
        assert (unsafe_reason(name) is None) == (c in allowed), name
    for bad in ("", ".", "..", ".hidden", "../x", "/tmp/x", "a/b", "a\\b", "a b", "é", "a\0b"):
        assert unsafe_reason(bad) is not None, bad
    assert unsafe_reason("x" * MAX_LENGTH) is None
    assert unsafe_reason("x" * (MAX_LENGTH + 1)) is not None


def test_every_stored_folder_and_shipped_config_name_stays_valid():
    names = [yaml.safe_load(p.read_text())["name"] for p in sorted(CONFIGS.glob("*.yaml"))]
    specs = sorted((ROOT / "results").rglob("sweep.json")) + sorted(
        (ROOT / "results").rglob("map.json")
    )
    assert specs  # the stored sweeps and maps are there to check
    for spec in specs:
        data = json.loads(spec.read_text())
        names += [p["dir"] for p in data.get("points", data.get("cells", []))]
    names += [p.name for p in (ROOT / "results").iterdir() if p.is_dir()]
    assert len(names) > 50
    assert [n for n in names if unsafe_reason(n) is not None] == []
    # the grid folder names are rebuilt as stored (check re-runs them under these names)
    for spec in specs:
        data = json.loads(spec.read_text())
        if "points" in data:
            grid = {k: [] for k in data["keys"]}
            for p in data["points"]:
                for k, v in p["values"].items():
                    if v not in grid[k]:
                        grid[k].append(v)
            assert [p.name for p in grid_points(grid)] == [p["dir"] for p in data["points"]]


@pytest.mark.parametrize(
    ("verb", "src"), [("run", "mixed.yaml"), ("filter", "filter.yaml"), ("map", "mixed.yaml")]
)
@pytest.mark.parametrize("bad", ["ABS", "../x", "../../x", "..", "a/b"])
def test_a_config_name_that_is_not_one_folder_is_refused(tmp_path, monkeypatch, verb, src, bad):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)  # the default output folder results/<name> would be here
    name = str(tmp_path / "x") if bad == "ABS" else bad
    cfg = yaml.safe_load((CONFIGS / src).read_text())
    cfg["name"] = name
    (work / "c.yaml").write_text(yaml.safe_dump(cfg))
    axes = ["--x", "mpc.horizon=10,15", "--y", "seed=1,2"] if verb == "map" else []
    res = runner.invoke(app, [verb, "c.yaml", "--trials", "1", "-q", *axes])
    _refused(res, "c.yaml", "field 'name'", repr(name))
    assert _files(tmp_path) == {"work", "work/c.yaml"}  # nothing written, not even a folder


def test_a_set_name_that_is_not_one_folder_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["run", str(CONFIGS / "mixed.yaml"), "-n", "1", "--set", "name=a/b"])
    _refused(res, "field 'name'", "'a/b'")
    assert _files(tmp_path) == set()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["sweep", "--set", "noise.measurement.type=uniform,../x"], ["--set", "type=../x"]),
        (["sweep", "--set", "seed=1,/tmp/x"], ["--set seed", "'/'"]),
        (["sweep", "--set", "seed=1,a*b"], ["--set seed", "'*'"]),
        (["map", "--x", "seed=1,2", "--y", "mpc.horizon=10,a/b"], ["--y mpc.horizon", "'/'"]),
        (["map", "--x", "name=a/../b,c", "--y", "seed=1,2"], ["--x name", "'/'"]),
    ],
)
def test_a_grid_value_that_is_not_one_folder_is_refused(tmp_path, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    verb, *rest = args
    res = runner.invoke(app, [verb, str(CONFIGS / "mixed.yaml"), "-n", "1", "-q", *rest])
    _refused(res, *words)
    assert _files(tmp_path) == set()


def test_grid_folder_names_are_unchanged_for_ordinary_values():
    grid = parse_grid(["noise.measurement.bound=[0.1,0.1,0.05,0.1],[0.2, 0.2, 0.1, 0.2]"])
    grid.update(parse_grid(["mpc.horizon=10,-1.5e-05"]))
    names = [p.name for p in grid_points(grid)]
    assert names[0] == "bound=[0.1,0.1,0.05,0.1],horizon=10"
    assert names[-1] == "bound=[0.2,0.2,0.1,0.2],horizon=-1.5e-05"


def test_a_stored_sweep_or_map_pointing_outside_is_refused(tmp_path):
    (tmp_path / "sw").mkdir()
    point = {"name": "p", "values": {"seed": 1}, "dir": "../elsewhere"}
    (tmp_path / "sw" / "sweep.json").write_text(json.dumps({"keys": ["seed"], "points": [point]}))
    with pytest.raises(ResultsError, match=r"sweep.json: field 'points\[0\].dir'"):
        load_sweep(tmp_path / "sw")
    (tmp_path / "mp").mkdir()
    cell = {"name": "c", "dir": "/tmp", "ix": 0, "iy": 0, "x": 1, "y": 2}
    spec = {"study": "navigation", "x": {"key": "a", "values": [1]}, "y": {"key": "b"}}
    spec["y"]["values"] = [2]
    (tmp_path / "mp" / "map.json").write_text(json.dumps({**spec, "cells": [cell]}))
    with pytest.raises(ResultsError, match=r"map.json: field 'cells\[0\].dir'"):
        load_map(tmp_path / "mp")
