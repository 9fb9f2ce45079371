"""`smfbench check`: every stored figure is guarded (checksums, recomputed summaries, REPORT.md
and the README's answer, re-run trials); a changed weight, a stale config, each kind of tampered
file."""

from __future__ import annotations

import contextlib
import json
import platform
import shutil
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from smfbench.cli import app
from smfbench.config import load_filter, load_navigation
from smfbench.config.presets import PRESETS
from smfbench.report.readme import ANSWER, update_readme
from smfbench.store.results import sha256_file
from smfbench.studies.check import run_check, verdict
from smfbench.studies.filter_study import run_filter_study
from smfbench.studies.grid import run_sweep
from smfbench.studies.options import RunOptions
from smfbench.studies.runner import run_study

from conftest import CONFIGS, ROOT

runner = CliRunner()


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """A small store: navigation (4 trials, 1 with steps), filter (2 trials), a 2-point sweep
    (1 trial each), a README whose answer and a REPORT.md that come from it."""
    base = tmp_path_factory.mktemp("store")
    cfg_file = base / "configs" / "mixed.yaml"
    cfg_file.parent.mkdir()
    cfg_file.write_text((CONFIGS / "mixed.yaml").read_text())
    results = base / "results"
    cfg = load_navigation(cfg_file, ["trials=4"])
    run_study(
        cfg,
        results / "mixed",
        RunOptions(jobs=1, save_steps=1, progress=False),
        config_path="configs/mixed.yaml",
    )
    fcfg = load_filter(CONFIGS / "filter.yaml", ["trials=2"])
    run_filter_study(
        fcfg,
        results / "filter",
        RunOptions(jobs=1, save_steps=1, progress=False),
        config_path=str(CONFIGS / "filter.yaml"),
    )
    run_sweep(
        cfg_file,
        ["noise.measurement.outlier_prob=0,0.2"],
        results / "sweep_p",
        RunOptions(jobs=1, trials=1, resume=False, backend="loky", progress=False),
    )
    readme = base / "README.md"
    readme.write_text(f"# test\n\n{ANSWER[0]}\n{ANSWER[1]}\n\nprose\n")
    update_readme(readme, results)
    return results


@pytest.fixture
def store(pristine, tmp_path):
    """A fresh copy of the small store for one test to edit."""
    shutil.copytree(pristine.parent, tmp_path / "repo")
    return tmp_path / "repo" / "results"


def _check(results, *extra):
    # run from the store's parent and name it relatively, as a user does: the table's study cells
    # stay short (long tmp paths, longer under xdist, would be cut by rich)
    if "--trials" in extra and "--cell-trials" not in extra:  # sweep points re-run as many
        extra = (*extra, "--cell-trials", extra[extra.index("--trials") + 1])
    with contextlib.chdir(results.parent):
        return runner.invoke(app, ["check", "--results", results.name, "--jobs", "1", *extra])


def _rows(output: str) -> dict[str, list[str]]:
    """study -> the cells of its row in the check table (study, kind, trials, verdict)."""
    out = {}
    for line in output.splitlines():
        cells = [c.strip() for c in line.split("│")]
        if len(cells) >= 6 and cells[2] in ("navigation", "filter", "sweep", "document"):
            out[cells[1].rsplit("/", 1)[-1]] = cells[1:5]
    return out


def _verdicts(output: str) -> dict[str, str]:
    """study -> verdict cell, read from the check table's rows."""
    return {k: v[3] for k, v in _rows(output).items()}


def _rewrite_meta_checksum(folder, rel):
    """What a careful forger does: update meta.json's checksum after editing a file."""
    meta = json.loads((folder / "meta.json").read_text())
    meta["files"][rel] = sha256_file(folder / rel)
    (folder / "meta.json").write_text(json.dumps(meta))


def _fail_lines(output: str) -> list[str]:
    return [ln for ln in output.splitlines() if ln.startswith("FAIL ")]


def test_check_passes_on_unchanged_code_config_and_readme(store):
    res = _check(store, "--trials", "1")
    assert res.exit_code == 0, res.output
    verdicts = _verdicts(res.output)
    assert verdicts == {
        "filter": "ok",
        "mixed": "ok",
        "sweep_p": "ok",
        "outlier_prob=0": "ok",
        "outlier_prob=0.2": "ok",
        "REPORT.md": "ok",
        "README.md": "ok",
    }
    assert not _fail_lines(res.output)


def test_every_stored_file_has_its_checksum_in_meta(store):
    for folder, names in [
        (store / "mixed", {"trials.parquet", "summary.parquet", "steps.parquet"}),
        (
            store / "filter",
            {"filter_trials.parquet", "filter_summary.parquet", "filter_steps.parquet"},
        ),
        (store / "sweep_p", {"sweep.json"}),
    ]:
        files = json.loads((folder / "meta.json").read_text())["files"]
        assert set(files) == names
        assert all(files[n] == sha256_file(folder / n) for n in names)


def _edit_parquet(path, edit):
    df = pd.read_parquet(path)
    edit(df)
    df.to_parquet(path, index=False)


def _set(col, value, where=None):
    def edit(df):
        rows = df.index if where is None else where(df)
        df.loc[rows, col] = value

    return edit


TAMPER = {
    "trials value beyond the first K": (
        "mixed/trials.parquet",
        _set("rmse_pos", 0.0, lambda df: df.index[df["trial"] == 3]),
    ),
    "summary figure": ("mixed/summary.parquet", _set("success_rate", 0.5, lambda df: df.index[:1])),
    "filter_summary figure": (
        "filter/filter_summary.parquet",
        _set("rmse_pos", 0.001, lambda df: df.index[df["filter"] == "smf"]),
    ),
    "steps value": ("mixed/steps.parquet", _set("true_px", 1.0, lambda df: df.index[:1])),
    "filter steps value": (
        "filter/filter_steps.parquet",
        _set("est_px", 0.0, lambda df: df.index[:1]),
    ),
    "sweep point trials": (
        "sweep_p/outlier_prob=0.2/trials.parquet",
        _set("success", False),
    ),
}


@pytest.mark.parametrize("what", list(TAMPER))
def test_a_tampered_table_fails_naming_the_file(store, what):
    rel, edit = TAMPER[what]
    _edit_parquet(store / rel, edit)
    res = _check(store, "--trials", "0")
    assert res.exit_code == 1, res.output
    fails = _fail_lines(res.output)
    assert f"{rel}: edited or truncated" in fails[0], res.output
    # the only other failures allowed: generated documents that show a figure of the edited file
    assert all("README.md: " in f or "REPORT.md: " in f for f in fails[1:]), res.output


def test_an_edited_sweep_json_fails_naming_it(store):
    path = store / "sweep_p" / "sweep.json"
    spec = json.loads(path.read_text())
    spec["points"][1]["values"]["noise.measurement.outlier_prob"] = 0.5
    path.write_text(json.dumps(spec))
    res = _check(store, "--trials", "0")
    assert res.exit_code == 1
    fails = _fail_lines(res.output)
    assert any("sweep_p/sweep.json: edited or truncated" in f for f in fails), res.output


def test_a_truncated_parquet_fails_naming_it(store):
    path = store / "mixed" / "trials.parquet"
    path.write_bytes(path.read_bytes()[:100])
    res = _check(store, "--trials", "0")
    assert res.exit_code == 1
    assert "mixed/trials.parquet: edited or truncated" in res.output


def test_a_deleted_file_fails_naming_it(store):
    (store / "filter" / "filter_steps.parquet").unlink()
    res = _check(store, "--trials", "0")
    assert res.exit_code == 1
    assert "filter/filter_steps.parquet: missing" in res.output


def test_a_file_without_a_checksum_fails_naming_it(store):
    shutil.copy(store / "mixed" / "steps.parquet", store / "mixed" / "extra.parquet")
    res = _check(store, "--trials", "0")
    assert res.exit_code == 1
    assert "mixed/extra.parquet: not covered by a checksum" in res.output


def test_a_study_without_checksums_fails(store):
    meta = json.loads((store / "mixed" / "meta.json").read_text())
    del meta["files"]
    (store / "mixed" / "meta.json").write_text(json.dumps(meta))
    res = _check(store, "--trials", "0")
    assert res.exit_code == 1
    assert "mixed: no checksums: regenerate with make results" in res.output


@pytest.mark.parametrize(
    ("rel", "key", "edit"),
    [
        (
            "mixed/summary.parquet",
            "smf_mpc",
            _set("rmse_pos", 0.001, lambda df: df.index[df["controller"] == "smf_mpc"]),
        ),
        (
            "filter/filter_summary.parquet",
            "smf/mixed",
            _set("rmse_pos", 0.001, lambda df: df.index[df["noise"] == "mixed"][:1]),
        ),
        (
            "sweep_p/outlier_prob=0/summary.parquet",
            "smf_mpc",
            _set("successes", 0, lambda df: df.index[df["controller"] == "smf_mpc"]),
        ),
    ],
)
def test_a_summary_edited_with_its_checksum_fails_against_the_stored_trials(store, rel, key, edit):
    # the forger also rewrites the checksum: the summary recomputed from the trials catches it
    _edit_parquet(store / rel, edit)
    folder = (store / rel).parent
    _rewrite_meta_checksum(folder, (store / rel).name)
    res = _check(store, "--trials", "0")
    assert res.exit_code == 1, res.output
    fails = [
        f for f in _fail_lines(res.output) if "README.md: " not in f and "REPORT.md: " not in f
    ]
    assert len(fails) == 1 and f"{rel}: {key} " in fails[0], res.output
    assert "the summary of" in fails[0]


def _document_lines(store, name):
    path = store / "REPORT.md" if name == "REPORT.md" else store.parent / "README.md"
    return path, path.read_text().splitlines()


def _edit_first(store, name, starts):
    """Edit a figure in the first line of a generated document starting with `starts`."""
    path, lines = _document_lines(store, name)
    i = next(i for i, ln in enumerate(lines) if ln.startswith(starts))
    old = lines[i]
    lines[i] = next(old.replace(d, str((int(d) + 1) % 10), 1) for d in "0123456789" if d in old)
    assert lines[i] != old
    path.write_text("\n".join(lines) + "\n")
    return i


@pytest.mark.parametrize(
    "doc, starts, message",
    [
        ("REPORT.md", "| smf_mpc |", "REPORT.md: the report differs"),  # a table
        ("REPORT.md", "- **Point estimate:**", "REPORT.md: the report differs"),  # the narrative
        ("README.md", "- **The paper's scene", "README.md: the answer differs"),
    ],
    ids=["report-table", "report-narrative", "readme-answer"],
)
def test_an_edited_number_in_a_generated_document_fails_naming_its_line(
    store, doc, starts, message
):
    i = _edit_first(store, doc, starts)
    res = _check(store, "--trials", "0")
    assert res.exit_code == 1
    fails = _fail_lines(res.output)
    assert len(fails) == 1 and message in fails[0], res.output
    assert f"at line {i + 1} " in fails[0]


def test_a_missing_report_fails_naming_it(store):
    (store / "REPORT.md").unlink()
    res = _check(store, "--trials", "0")
    assert res.exit_code == 1
    fails = _fail_lines(res.output)
    assert len(fails) == 1 and "REPORT.md: missing; run `make readme`" in fails[0], res.output


def test_unreadable_meta_exits_2_with_one_line(store):
    (store / "filter" / "meta.json").write_text("{not json")
    res = _check(store)
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "filter/meta.json" in lines[0] and "JSON" in lines[0]


def test_a_changed_controller_weight_fails_with_a_readable_diff(store, monkeypatch):
    preset = dict(PRESETS["smf_mpc"], risk_weight=5.0)
    monkeypatch.setitem(PRESETS, "smf_mpc", preset)
    res = _check(store, "--trials", "1")
    assert res.exit_code == 1
    out = res.output
    assert _verdicts(out)["mixed"].startswith("FAIL") and "differences" in _verdicts(out)["mixed"]
    assert _verdicts(out)["filter"] == "ok"
    table = out.split("differences (")[1]
    assert "smf_mpc" in table and "stored" in table and "now" in table
    assert "ukf_mpc" not in table  # only the changed controller moved


def test_an_edited_config_file_is_reported_stale(store):
    cfg_file = store.parent / "configs" / "mixed.yaml"
    cfg_file.write_text(cfg_file.read_text().replace("horizon: 20", "horizon: 15"))
    res = _check(store, "--trials", "0")  # staleness is the config hash: no re-run needed
    assert res.exit_code == 1 and "stale" in _verdicts(res.output)["mixed"]


def test_a_missing_store_exits_2(tmp_path):
    res = _check(tmp_path / "nothing")
    assert res.exit_code == 2 and "no stored results" in res.output


def test_a_filter_study_with_named_entries_is_consistent_with_its_trials(tmp_path):
    """The recomputed summary uses the study's own filter entries (zonotope SMF, UKF variants)."""
    from smfbench.config import load_filter
    from smfbench.studies.check import verify_summary
    from smfbench.studies.filter_study import run_filter_study

    cfg = load_filter(CONFIGS / "filter_families.yaml", ["trials=1", "noise_types=[uniform]"])
    run_filter_study(cfg, tmp_path, RunOptions(jobs=1, progress=False))
    assert verify_summary(tmp_path, "filter", "families") == []


def test_cell_trials_sets_the_re_runs_of_sweep_points_apart_from_studies(store):
    checks = {Path(c.study).name: c for c in run_check(store, trials=1, jobs=1, cell_trials=0)}
    assert checks["mixed"].trials_checked == 1 and checks["filter"].trials_checked == 1
    for point in ("outlier_prob=0", "outlier_prob=0.2"):
        assert checks[point].trials_checked == 0 and checks[point].ok  # files, summary still
    res = _check(store, "--trials", "0", "--cell-trials", "1")
    assert res.exit_code == 0, res.output
    assert {k: v[2] for k, v in _rows(res.output).items()} == {
        "mixed": "0",
        "filter": "0",
        "sweep_p": "0",
        "outlier_prob=0": "1",
        "outlier_prob=0.2": "1",
        "REPORT.md": "0",
        "README.md": "0",
    }


def test_a_rerun_on_another_processor_kind_names_it():
    """meta.json records the processor kind; a re-run that differs on another kind says why
    (numpy's float64 SIMD math differs by an ulp between kinds), and nothing when it is the same."""
    from smfbench.store.results import cpu, machine_note

    here = cpu()
    assert here["machine"] and set(here["numpy_simd"]) <= {"AVX512_SKX", "AVX512F", "AVX2", "FMA3"}
    assert machine_note({"cpu": here}) is None
    assert machine_note({}) is None  # made before the processor was recorded
    other = {"machine": here["machine"], "numpy_simd": ["AVX512_SKX", *here["numpy_simd"]]}
    note = machine_note({"cpu": other})
    assert "AVX512_SKX" in note and "regenerate with make results" in note


def test_a_fresh_study_records_the_processor_it_ran_on(pristine):
    from smfbench.store.results import cpu

    meta = json.loads((pristine / "mixed" / "meta.json").read_text())
    assert meta["cpu"] == cpu()


def test_a_study_stored_on_another_processor_kind_is_verified_but_not_re_run(pristine, tmp_path):
    """Its re-run cannot be compared (a closed loop amplifies an ulp): check says so, re-runs
    nothing, and still verifies its files (an edited table fails)."""
    import shutil

    from smfbench.store.results import cpu

    root = tmp_path / "results"
    shutil.copytree(pristine / "mixed", root / "mixed")
    meta_path = root / "mixed" / "meta.json"
    meta = json.loads(meta_path.read_text())
    here = cpu()
    meta["cpu"] = {"machine": here["machine"], "numpy_simd": ["AVX512_SKX", "AVX512F"]}
    if meta["cpu"] == here:
        meta["cpu"]["numpy_simd"] = ["AVX2"]
    meta_path.write_text(json.dumps(meta))
    (check,) = [c for c in run_check(root, trials=2, jobs=1) if c.kind == "navigation"]
    assert check.ok and check.trials_checked == 0
    assert "re-run on" in check.not_rerun and "not re-run" in verdict(check)
    with open(root / "mixed" / "trials.parquet", "ab") as fh:
        fh.write(b"x")
    (check,) = [c for c in run_check(root, trials=2, jobs=1) if c.kind == "navigation"]
    assert not check.ok and any("trials.parquet" in p for p in check.problems)


def test_which_processor_kinds_this_machine_re_runs_as():
    """emulation: an environment only for a stored kind that differs from this one, that it
    knows how to compute as, on the same machine type with those features."""
    from smfbench.arithmetic import CHOICE_VAR, native_env
    from smfbench.store.results import EMULATIONS, cpu, emulation, native_cpu

    here = cpu()
    avx2 = {"machine": here["machine"], "numpy_simd": ["AVX2", "FMA3"]}
    assert emulation({"cpu": here}) is None and emulation({}) is None
    assert emulation({"cpu": {**avx2, "machine": "riscv64"}}) is None
    assert emulation({"cpu": {**avx2, "numpy_simd": ["AVX2"]}}) is None  # no known emulation
    if here["numpy_simd"] != avx2["numpy_simd"] and "AVX2" in here["numpy_simd"]:
        assert emulation({"cpu": avx2}) == {**EMULATIONS[("AVX2", "FMA3")], CHOICE_VAR: None}
    native = native_cpu()  # a portable process re-runs what this processor stored natively
    if native != here:
        assert emulation({"cpu": native}) == native_env()
        more = {**native, "numpy_simd": ["AVX512_SPR", *native["numpy_simd"]]}
        assert emulation({"cpu": more}) is None  # a kind this processor is not


def test_the_emulating_child_dispatches_numpy_as_the_stored_kind():
    """The child process of studies/emulated.py computes numpy's float64 tan on the baseline
    loop, as an AVX2 machine does, whatever this machine would pick (AVX-512: SVML's)."""
    from numpy.lib.introspect import opt_func_info

    from smfbench.store.results import EMULATIONS
    from smfbench.studies.emulated import run_emulated

    env = EMULATIONS[("AVX2", "FMA3")]
    [(tag, info)] = run_emulated([("t", opt_func_info, ("^tan$", "^d"))], env, 1)
    assert tag == "t" and info["tan"]["dd"]["current"].startswith("baseline")


def test_the_native_child_dispatches_numpy_as_the_processor_does():
    """From a portable process, the child for a study stored natively computes with the
    processor's own dispatch: on AVX-512, numpy's tan on its X86_V4 (SVML) loop."""
    from numpy.lib.introspect import opt_func_info

    from smfbench.arithmetic import native_env
    from smfbench.store.results import native_cpu
    from smfbench.studies.emulated import run_emulated

    [(_, info)] = run_emulated([("t", opt_func_info, ("^tan$", "^d"))], native_env(), 1)
    current = info["tan"]["dd"]["current"]
    if "AVX512_SKX" in native_cpu()["numpy_simd"]:
        assert current == "X86_V4"
    else:
        assert current.startswith("baseline")


def test_a_study_stored_natively_is_re_run_bit_for_bit_in_the_native_child(tmp_path):
    """A study a native process stored on this processor (SMFBENCH_ARITHMETIC=native) is
    re-run by a portable check in the native child (arithmetic.native_env) and equals itself:
    the path the studies of other processors' native kinds take, end to end."""
    import os
    import subprocess
    import sys

    from smfbench.arithmetic import native_env
    from smfbench.store.results import cpu, native_cpu

    native = native_cpu()
    if not native or native == cpu():
        pytest.skip("this process computes natively: a native study is re-run in it")
    shutil.copytree(CONFIGS, tmp_path / "configs")
    env = {k: v for k, v in {**os.environ, **native_env()}.items() if v is not None}
    out = tmp_path / "results" / "native_mixed"
    cmd = [sys.executable, "-m", "smfbench", "run", "configs/mixed.yaml", "--out", str(out)]
    cmd += ["--trials", "2", "--controllers", "smf_mpc", "--jobs", "1", "--quiet"]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads((out / "meta.json").read_text())["cpu"] == native
    checks = run_check(tmp_path / "results", trials=2, jobs=1)
    (check,) = [c for c in checks if c.kind == "navigation"]
    assert check.ok and check.trials_checked == 2, check.problems
    assert check.rerun_as.startswith(", ".join(native["numpy_simd"]))


def test_a_study_stored_on_an_emulated_kind_is_re_run_bit_for_bit(tmp_path):
    """The repository's results/mixed (stored with AVX2) re-runs bit for bit: as AVX2 computes
    where this machine has more (numpy's dispatch and OpenBLAS's kernels of that kind), natively
    on an AVX2 machine."""
    from smfbench.store.results import cpu

    shutil.copytree(ROOT / "results" / "mixed", tmp_path / "results" / "mixed")
    shutil.copytree(CONFIGS, tmp_path / "configs")
    stored = json.loads((tmp_path / "results" / "mixed" / "meta.json").read_text())["cpu"]
    checks = run_check(tmp_path / "results", trials=2, jobs=1)
    (check,) = [c for c in checks if c.kind == "navigation"]
    assert check.ok and check.trials_checked == 2 and check.not_rerun is None
    if stored != cpu():
        assert check.rerun_as.startswith(", ".join(stored["numpy_simd"]))
        assert "re-run as" in verdict(check)


def test_a_failed_emulated_re_run_fails_its_studies_only(pristine, tmp_path, monkeypatch):
    """A child process that fails (studies/emulated.py) fails the studies it was re-running,
    with its message; a study stored on this machine is still re-run and compared."""
    from smfbench.errors import ResultsError
    from smfbench.store.results import cpu, emulation, native_cpu
    from smfbench.studies import emulated

    # results/mixed, recorded as stored on a kind that this machine computes as in a child
    # (from a portable process its own native kind; from a native one the portable AVX2 kind)
    meta = json.loads((pristine / "mixed" / "meta.json").read_text())
    kinds = [native_cpu(), {"machine": platform.machine(), "numpy_simd": ["AVX2", "FMA3"]}]
    other = [k for k in kinds if k and k != cpu() and emulation({**meta, "cpu": k}) is not None]
    if not other:
        pytest.skip("this machine computes no other stored kind: nothing is emulated")
    elsewhere = tmp_path / "results" / "stored_elsewhere"
    shutil.copytree(pristine / "mixed", elsewhere)
    (elsewhere / "meta.json").write_text(json.dumps({**meta, "cpu": other[0]}))
    shutil.copytree(pristine / "mixed", tmp_path / "results" / "stored_here")
    shutil.copytree(CONFIGS, tmp_path / "configs")

    def fail(tasks, env, jobs):
        raise ResultsError("the re-run under that environment failed: boom")

    monkeypatch.setattr(emulated, "run_emulated", fail)
    checks = run_check(tmp_path / "results", trials=1, jobs=1)
    by_name = {Path(c.study).name: c for c in checks if c.kind == "navigation"}
    elsewhere, here = by_name["stored_elsewhere"], by_name["stored_here"]
    assert not elsewhere.ok and any("boom" in p for p in elsewhere.problems)
    assert here.ok and here.trials_checked == 1
