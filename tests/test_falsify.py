"""`smfbench falsify`: a search over bounded noise sequences that finds what is known to be there,
measures robustness as the clearance it is, replays bit for bit and stays inside the bounds."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from pandas.testing import assert_frame_equal
from typer.testing import CliRunner

from smfbench.cli import app
from smfbench.sim.noise import load_recorded
from smfbench.sim.sequences import SequenceSpace, admissible

from conftest import ROOT, interrupt_after

runner = CliRunner()

BASE = {
    "name": "narrow",
    "seed": 7,
    "trials": 1,
    "noise": {
        "process": {"type": "uniform", "bound": [0.01, 0.01, 0.005, 0.02]},
        "measurement": {"type": "uniform", "bound": [0.10, 0.10, 0.05, 0.10]},
    },
    "scene": {
        "start": [0.0, 0.0, 0.0, 0.0],
        "goal": [4.0, 0.0],
        "goal_tolerance": 0.3,
        "workspace": [[-1.0, 5.0], [-1.5, 1.5]],
        "vehicle_radius": 0.3,
        "safety_margin": 0.2,
        "max_time_s": 10.0,
        # a 0.7 m gap between two disks on the path: 5 cm each side of a 0.6 m vehicle
        "obstacles": [[2.0, 0.55, 0.2], [2.0, -0.55, 0.2]],
        "waypoints": [[2.0, 0.0]],
    },
    "mpc": {"qp_solver": "daqp"},
    "controllers": [{"name": "bare", "estimator": "ukf", "margin": "none", "risk": False}],
}


def _config(tmp_path: Path, name: str = "narrow", **scene) -> Path:
    data = yaml.safe_load(yaml.safe_dump(BASE))
    data["name"] = name
    data["scene"].update(scene)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _falsify(cfg: Path, out: Path, *args: str):
    res = runner.invoke(app, ["falsify", str(cfg), "--out", str(out), "-q", "--jobs", "1", *args])
    assert res.exit_code == 0, res.output
    return pd.read_parquet(out / "falsify.parquet")


def _run_recorded(cfg: Path, out: Path, process: Path, measurement: Path) -> pd.DataFrame:
    """`smfbench run` of cfg with both channels read from recorded files: its step table."""
    res = runner.invoke(
        app,
        [
            "run", str(cfg), "--out", str(out), "-q", "--jobs", "1", "--save-steps", "1",
            "--set", "noise.process.type=recorded", "--set", f"noise.process.file={process}",
            "--set", "noise.measurement.type=recorded",
            "--set", f"noise.measurement.file={measurement}",
        ],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    return pd.read_parquet(out / "steps.parquet")


def test_decode_is_piecewise_constant_within_the_box_and_reaches_its_vertices():
    space = SequenceSpace((0.01, 0.02, 0.005, 0.02), (0.1, 0.2, 0.05, 0.1), steps=37, segments=4)
    rng = np.random.default_rng(3)
    for _ in range(20):
        z = space.sample(rng)
        w, e = space.decode(z)
        levels = np.clip(z.reshape(2, 4, 4), -1, 1)
        for ch, seq, rows, b in ((0, w, 37, space.b_w), (1, e, 38, space.b_e)):
            assert seq.shape == (rows, 4)
            for k in range(rows):  # brute force: which quarter of the rows k falls in
                j = min(int(4 * k / rows), 3)
                np.testing.assert_array_equal(seq[k], levels[ch, :, j] * np.asarray(b))
        assert admissible(w, e, space.b_w, space.b_e)
    w, e = space.decode(np.full(space.dim, space.reach))  # past 1: the box's vertex
    np.testing.assert_array_equal(e, np.broadcast_to(space.b_e, e.shape))
    np.testing.assert_array_equal(w, np.broadcast_to(space.b_w, w.shape))
    assert not admissible(w * 1.001, e, space.b_w, space.b_e)


def test_a_margin_free_controller_in_a_narrow_passage_is_falsified_and_replays(tmp_path):
    cfg = _config(tmp_path)
    out = tmp_path / "narrow_out"
    searches = _falsify(cfg, out, "--scenes", "1", "--budget", "30")
    assert searches["falsified"].all(), searches
    assert (searches["best_robustness_m"] < 0).all()
    assert (searches["episodes_to_falsify"] <= 30).all()
    evals = pd.read_parquet(out / "evaluations.parquet")
    # the search stopped at its first collision: the last evaluation is the first negative one
    for _, g in evals.groupby("optimizer"):
        neg = g[g["robustness_m"] < 0]
        assert neg["evaluation"].min() == g["evaluation"].max()
    for r in searches.itertuples():
        files = {
            ch: out / "sequences" / "s00" / r.optimizer / "r00" / f"bare.{ch}.npz"
            for ch in ("process", "measurement")
        }
        w = load_recorded(str(files["process"])).noise[0]
        e = load_recorded(str(files["measurement"])).noise[0]
        assert admissible(
            w, e, BASE["noise"]["process"]["bound"], BASE["noise"]["measurement"]["bound"]
        )
        replay = tmp_path / f"replay_{r.optimizer}"
        steps = _run_recorded(cfg, replay, files["process"], files["measurement"])
        trial = pd.read_parquet(replay / "trials.parquet").iloc[0]
        assert (trial["outcome"], trial["steps"]) == (r.worst_outcome, r.worst_steps)
        meas = steps[["meas_px", "meas_py", "meas_theta", "meas_v"]].to_numpy()
        true = steps[["true_px", "true_py", "true_theta", "true_v"]].to_numpy()
        np.testing.assert_allclose(meas - true, e[: len(true)], atol=1e-12)
    res = runner.invoke(app, ["explain", str(out), "-c", "bare", "-t", "0",
                              "--out", str(tmp_path / "x.png")])  # fmt: skip
    assert res.exit_code == 0 and "warning" not in res.output, res.output
    assert "collision" in res.output or "out_of_bounds" in res.output


def test_without_obstacles_the_robustness_is_the_workspace_clearance(tmp_path):
    cfg = _config(
        tmp_path, "open", obstacles=[], waypoints=None, workspace=[[-0.5, 4.5], [-0.45, 0.45]]
    )
    out = tmp_path / "open_out"
    searches = _falsify(cfg, out, "--scenes", "1", "--budget", "12", "--optimizer", "cma")
    r = searches.iloc[0]
    files = [out / "sequences/s00/cma/r00" / f"bare.{ch}.npz" for ch in ("process", "measurement")]
    steps = _run_recorded(cfg, tmp_path / "open_replay", *files)
    px, py = steps["true_px"].to_numpy(), steps["true_py"].to_numpy()
    edge = [min(x + 0.5, 4.5 - x, y + 0.45, 0.45 - y) for x, y in zip(px, py, strict=True)]
    assert r["best_robustness_m"] == pytest.approx(min(edge), abs=1e-12)
    assert np.isfinite(r["best_robustness_m"])
    # nothing found: the whole budget, cut exactly (CMA-ES's generations are 17 wide)
    assert not r["falsified"] and r["episodes"] == 12


def test_the_searches_are_the_same_whatever_jobs(tmp_path):
    cfg = _config(tmp_path)
    args = ["--scenes", "2", "--budget", "6", "--runs", "2"]
    a = tmp_path / "j1"
    _falsify(cfg, a, *args)
    res = runner.invoke(app, ["falsify", str(cfg), "--out", str(tmp_path / "j2"), "-q",
                              "--jobs", "2", *args])  # fmt: skip
    assert res.exit_code == 0, res.output
    for name in ("falsify.parquet", "evaluations.parquet", "cross.parquet"):
        assert_frame_equal(
            pd.read_parquet(a / name), pd.read_parquet(tmp_path / "j2" / name), check_exact=True
        )
    searches = pd.read_parquet(a / "falsify.parquet")
    assert len(searches) == 2 * 2 * 2  # scenes x runs x optimizers
    # the same run seed for every controller: the random baseline's first candidate is fixed
    # by (scene, run) alone, so the two runs of a scene differ and each repeats on a re-run
    worst = searches.set_index(["scene", "optimizer", "run"])["worst_params"]
    assert list(worst.loc[(0, "random", 0)]) != list(worst.loc[(0, "random", 1)])


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--set", "noise.measurement.bound=[0.1,0.1,0,0.1]"], ["noise.measurement.bound", "0"]),
        (["--budget", "0"], ["--budget"]),
        (["--controllers", "nobody"], ["nobody"]),
        (["--optimizer", "annealing"], ["--optimizer", "annealing"]),
        (["--spec", "eventually"], ["--spec"]),
        (["--x", "noise.measurement.type=uniform,bias"], ["--x", "bound"]),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, args, words):
    cfg = _config(tmp_path)
    out = tmp_path / "bad"
    res = runner.invoke(app, ["falsify", str(cfg), "--out", str(out), "-q", *args])
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    for w in words:
        assert w in res.output
    assert not out.exists()


def test_a_recorded_file_that_does_not_fit_names_the_field(tmp_path):
    cfg = _config(tmp_path)
    bad = tmp_path / "short.npz"
    np.savez(bad, noise=np.zeros((1, 5, 4)), variance=np.ones(4))
    res = runner.invoke(
        app,
        ["run", str(cfg), "--out", str(tmp_path / "r"), "-q",
         "--set", "noise.measurement.type=recorded", "--set", f"noise.measurement.file={bad}"],
    )  # fmt: skip
    assert res.exit_code == 2 and "noise.measurement.file" in res.output, res.output
    res = runner.invoke(
        app, ["run", str(cfg), "--out", str(tmp_path / "r"), "-q",
              "--set", "noise.measurement.type=recorded"],
    )  # fmt: skip
    assert res.exit_code == 2 and "file" in res.output, res.output


def test_ctrl_c_keeps_the_finished_searches_for_resume(tmp_path):
    cfg = _config(tmp_path)
    out = tmp_path / "stopped"
    cmd = [sys.executable, "-m", "smfbench", "falsify", str(cfg), "--out", str(out), "-q",
           "--scenes", "4", "--budget", "8", "--jobs", "1"]  # fmt: skip
    proc, err = interrupt_after(cmd, out / "parts", "search_*.parquet", 2)
    kept = len(list((out / "parts").glob("search_*.parquet")))
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err
    assert 2 <= kept < 8
    res = subprocess.run([*cmd, "--resume"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    ref = tmp_path / "ref"
    _falsify(cfg, ref, "--scenes", "4", "--budget", "8")
    assert_frame_equal(
        pd.read_parquet(out / "falsify.parquet"),
        pd.read_parquet(ref / "falsify.parquet"),
        check_exact=True,
    )


def test_recorded_noise_replays_a_drawn_study_bit_for_bit(tmp_path):
    """The recorded family against an independent truth: the sequences a uniform study drew,
    written as files, give the very same trials when read back."""
    from smfbench.config import load_navigation
    from smfbench.sim.noise import channel_model, draw_trial_noise, save_recorded
    from smfbench.studies.episode import max_steps

    cfg_path = _config(tmp_path)
    cfg = load_navigation(cfg_path, ["trials=3", "controllers=[smf_mpc,ukf_mpc]"])
    proc = channel_model(cfg.noise.process, cfg.model.dt)
    meas = channel_model(cfg.noise.measurement, cfg.model.dt)
    drawn = [draw_trial_noise(proc, meas, cfg.seed, i, max_steps(cfg)) for i in range(3)]
    save_recorded(tmp_path / "w.npz", np.stack([w for w, _ in drawn]), proc.variance())
    save_recorded(tmp_path / "e.npz", np.stack([e for _, e in drawn]), meas.variance())
    common = ["-q", "--jobs", "1", "--trials", "3", "--set", "controllers=[smf_mpc,ukf_mpc]"]
    res = runner.invoke(app, ["run", str(cfg_path), "--out", str(tmp_path / "drawn"), *common])
    assert res.exit_code == 0, res.output
    res = runner.invoke(
        app,
        ["run", str(cfg_path), "--out", str(tmp_path / "rec"), *common,
         "--set", "noise.process.type=recorded",
         "--set", f"noise.process.file={tmp_path / 'w.npz'}",
         "--set", "noise.measurement.type=recorded",
         "--set", f"noise.measurement.file={tmp_path / 'e.npz'}"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    from smfbench.store.results import TIMING_COLUMNS

    def table(d):
        t = pd.read_parquet(d / "trials.parquet")
        return t.drop(columns=[c for c in [*TIMING_COLUMNS, "noise"] if c in t.columns])

    assert_frame_equal(table(tmp_path / "drawn"), table(tmp_path / "rec"), check_exact=True)


def test_check_reproduces_a_stored_falsification_and_catches_an_edited_sequence(tmp_path):
    import json

    from smfbench.sim.noise import save_recorded
    from smfbench.store.results import sha256_file
    from smfbench.studies.check import run_check

    root = tmp_path / "results"
    cfg = _config(tmp_path)
    _falsify(cfg, root / "fz", "--scenes", "2", "--budget", "4")
    checks = [c for c in run_check(root, trials=2, cell_trials=2, jobs=1) if c.kind == "falsify"]
    assert len(checks) == 1 and checks[0].ok, checks
    assert checks[0].trials_checked == 2 * 2 + 2  # worst of 2 scenes x 2 optimizers, 2 firsts
    # an edited sequence with its checksum updated: consistency and the replay catch it
    path = root / "fz" / "sequences/s00/cma/r00/bare.measurement.npz"
    rec = load_recorded(str(path))
    noise = rec.noise.copy()
    noise[0, :, 0] = -noise[0, :, 0]
    save_recorded(path, noise, rec.variance)
    meta = json.loads((root / "fz" / "meta.json").read_text())
    meta["files"]["sequences/s00/cma/r00/bare.measurement.npz"] = sha256_file(path)
    (root / "fz" / "meta.json").write_text(json.dumps(meta))
    check = next(c for c in run_check(root, trials=2, cell_trials=2, jobs=1) if c.kind == "falsify")
    assert not check.ok
    assert any("decoded worst_params" in p for p in check.problems)


def test_the_report_tables_count_what_the_searches_found(tmp_path):
    """The analysis frames against counts made by hand from the stored searches."""
    from smfbench.analysis.falsify import against_baseline, falsification_rates

    cfg = _config(tmp_path)
    out = tmp_path / "rep"
    searches = _falsify(cfg, out, "--scenes", "3", "--budget", "4")
    rates = falsification_rates(searches)
    for r in rates.itertuples():
        g = searches[searches["optimizer"] == r.optimizer]
        assert r.falsified == int(g["falsified"].sum()) and r.searches == len(g)
        assert r.worst_robustness_m == g["best_robustness_m"].min()
        assert r.episodes == int(g["episodes"].sum())
    paired = against_baseline(searches).iloc[0]
    a = searches[searches["optimizer"] == "cma"].set_index("scene")["falsified"]
    b = searches[searches["optimizer"] == "random"].set_index("scene")["falsified"]
    assert paired["only_cma"] == int((a & ~b).sum()) and paired["only_random"] == int(
        (b & ~a).sum()
    )
    res = runner.invoke(app, ["report", str(out), "--format", "markdown"])
    assert res.exit_code == 0, res.output
    assert "Falsification `rep`: per setting" in res.output
    assert "CMA-ES against uniform random search" in res.output


def test_a_collision_while_certified_is_a_failed_proof_only_for_a_guaranteed_set():
    from smfbench.report.falsify_sections import rates_section, worst_case_finding
    from smfbench.store.loading import FalsifyData

    rows = []
    for ctrl in ("mine_smf", "mine_ukf"):
        for scene in range(2):
            rows.append(
                {"setting": 0, "setting_label": "x1", "controller": ctrl, "scene": scene,
                 "optimizer": "cma", "run": 0, "filtered": True, "budget": 5, "episodes": 5,
                 "best_robustness_m": -0.01, "falsified": True, "episodes_to_falsify": 3,
                 "violated_before_lapse": scene == 0, "worst_cert_robustness_m": -0.01}
            )  # fmt: skip
    meta = {
        "controller_order": ["mine_smf", "mine_ukf"],
        "controllers": [
            {"name": "mine_smf", "estimator": "smf"},
            {"name": "mine_ukf", "estimator": "ukf"},
        ],
    }
    fd = FalsifyData(Path("f"), meta, pd.DataFrame(rows), pd.DataFrame(), "f")
    cells = {r[1]: r[-1] for r in rates_section(fd).rows}
    assert cells["mine_smf"].startswith("**FAILED PROOF** 1/2")
    assert cells["mine_ukf"].startswith("(heuristic set) 1/2")
    text = worst_case_finding(fd)
    assert "FAILED PROOF mine_smf 1" in text and "FAILED PROOF mine_ukf" not in text


def test_a_bound_dependent_controller_is_resolved_on_each_setting(tmp_path):
    """r_mpc's constant margin is the norm of its setting's position bound, in every setting."""
    from smfbench.studies.falsify import plan_falsify
    from smfbench.studies.search import SearchOptions

    cfg = _config(tmp_path)
    plan = plan_falsify(
        cfg, "noise.measurement.bound=[0.1,0.1,0.05,0.1],[0.2,0.2,0.1,0.2]", None, 1, 1,
        ("random",), SearchOptions(budget=1), ["controllers=[r_mpc]"],
    )  # fmt: skip
    margins = [ctrls[0].margin_constant for ctrls in plan.resolved]
    assert margins == pytest.approx([np.hypot(0.1, 0.1), np.hypot(0.2, 0.2)])


def test_resume_of_a_finished_falsification_runs_nothing_and_keeps_its_files(tmp_path):
    from smfbench.store.results import sha256_file

    cfg = _config(tmp_path)
    out = tmp_path / "done"
    args = ["--scenes", "2", "--budget", "3"]
    _falsify(cfg, out, *args)
    before = {p: sha256_file(p) for p in out.rglob("*") if p.is_file()}
    _falsify(cfg, out, *args, "--resume")
    assert {p: sha256_file(p) for p in out.rglob("*") if p.is_file()} == before


def test_check_calls_a_falsification_stale_when_its_config_file_changed(tmp_path):
    from smfbench.studies.check import run_check

    root = tmp_path / "results"
    cfg = _config(tmp_path)
    _falsify(cfg, root / "fz", "--scenes", "1", "--budget", "2", "--optimizer", "random")
    (check,) = [c for c in run_check(root, trials=0, cell_trials=0, jobs=1) if c.kind == "falsify"]
    assert check.stale is None
    cfg.write_text(cfg.read_text().replace("goal_tolerance: 0.3", "goal_tolerance: 0.35"))
    (check,) = [c for c in run_check(root, trials=0, cell_trials=0, jobs=1) if c.kind == "falsify"]
    assert check.stale is not None and "now hashes to" in check.stale


def test_a_resume_refuses_searches_computed_with_another_arithmetic(tmp_path):
    """The searches' manifest records the arithmetic (smfbench/arithmetic.py): a resume under
    another refuses, naming both kinds; one from before it was recorded resumes; alike resume."""
    import json

    from smfbench.errors import ResultsError
    from smfbench.store.results import cpu
    from smfbench.studies.falsify import SearchStore

    store = SearchStore(tmp_path)
    fingerprint = {"settings": [["a", "h"]], "controllers": ["smf_mpc"], "options": {}}
    store.start(fingerprint, resume=False)
    manifest = store.dir / "manifest.json"
    assert json.loads(manifest.read_text())["cpu"] == cpu()
    store.start(fingerprint, resume=True)  # the same arithmetic
    other = {**cpu(), "numpy_simd": ["AVX512_SPR", *cpu()["numpy_simd"]]}
    manifest.write_text(json.dumps({**fingerprint, "cpu": other}))
    with pytest.raises(ResultsError, match=r"computed as \['AVX512_SPR'.*refusing to mix"):
        store.start(fingerprint, resume=True)
    manifest.write_text(json.dumps(fingerprint))  # recorded before the arithmetic was
    store.start(fingerprint, resume=True)
    with pytest.raises(ResultsError, match="other settings"):
        store.start({**fingerprint, "controllers": ["ukf_mpc"]}, resume=True)
