"""`smfbench frontier --certify` (studies/certify.py): the design's errors, the chains against
the rule run on the same stream, common random numbers, end to end with resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from smfbench.analysis import certify as rule
from smfbench.cli import app
from smfbench.store.results import TIMING_COLUMNS
from smfbench.studies import certify as study

from conftest import CONFIGS

runner = CliRunner()


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        (["--budget", "0"], "--budget"),
        (["--budget", "1"], "--budget"),
        (["--budget", "0.01,0.05"], "--budget"),
        (["--budget", "0.01", "--cap", "20", "--block", "50"], "--cap"),
        (["--budget", "0.01", "--block", "0"], "--block"),
        (["--budget", "0.01", "--confirm-trials", "100"], "--confirm-trials"),
        (["--budget", "0.01", "--alpha", "1.5"], "--alpha"),
        (["--budget", "0.01", "--trials", "10"], "--trials"),
    ],
)
def test_a_bad_certified_design_is_one_error_naming_the_option(tmp_path, extra, field):
    out = tmp_path / "c"
    res = runner.invoke(
        app, ["frontier", str(CONFIGS / "mixed.yaml"), "--certify", "--out", str(out), *extra]
    )
    assert res.exit_code == 2, res.output
    assert field in res.output and "Traceback" not in res.output
    assert not out.exists()


def test_certify_options_need_certify(tmp_path):
    res = runner.invoke(app, ["frontier", str(CONFIGS / "mixed.yaml"), "--cap", "100"])
    assert res.exit_code == 2 and "--cap needs --certify" in res.output


def _records(events: np.ndarray) -> dict[int, dict]:
    return {
        i: {"outcome": "collision" if e else "reached", "success": not e}
        for i, e in enumerate(events)
    }


def test_a_chain_decides_each_scale_as_the_rule_does_and_stops_at_the_first_not_certified():
    d = study.Design(budget=0.05, cap=300, block=20)
    rng = np.random.default_rng(3)
    streams = {3.0: rng.random(300) < 0.0, 2.0: rng.random(300) < 0.3, 1.0: np.zeros(300, bool)}
    chain = study.Chain(0, "c", [3.0, 2.0, 1.0])
    recs = {s: _records(x) for s, x in streams.items()}
    assert study.advance(chain, recs, d) == []
    for s in (3.0, 2.0):  # the same decision and trials as the rule on that stream alone
        want = rule.sequential(streams[s], 0.05, 0.05, 20, 300)
        got = chain.results[s]
        assert (got["decision"], got["trials"], got["collisions"]) == (
            want.outcome,
            want.trials,
            want.events,
        )
    assert chain.results[2.0]["decision"] == rule.EXCEEDS
    assert 1.0 not in chain.results and chain.done  # after a failure: not tested
    assert study.choose(chain) == 3.0


def test_a_chain_asks_for_the_next_block_of_its_open_point_only():
    d = study.Design(budget=0.01, cap=600, block=50)
    chain = study.Chain(0, "c", [2.0, 1.0])
    need = study.advance(chain, {2.0: _records(np.zeros(120, bool))}, d)
    assert need == list(range(120, 150))  # block 3 of scale 2 (trials 100-149), its missing part


def _untimed(rec: dict) -> dict:
    """A record without its wall-clock timings (the only fields a re-run may change)."""
    return {k: v for k, v in rec.items() if k not in TIMING_COLUMNS}


def _small_config(tmp_path: Path) -> Path:
    raw = yaml.safe_load((CONFIGS / "mixed.yaml").read_text())
    raw["scene"]["max_time_s"] = 6.0
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def test_a_controller_alone_on_a_trial_gives_the_record_it_gives_among_others(tmp_path):
    """Common random numbers: an open point runs its controller alone; the record is bit for bit
    the one it gets beside the other controllers."""
    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve_all
    from smfbench.studies.runner import run_trial

    cfg = load_navigation(_small_config(tmp_path), ["seed=7"])
    ctrls = resolve_all(cfg)
    together = run_trial(cfg, ctrls, 3, False).records
    (alone,) = run_trial(cfg, [ctrls[1]], 3, False).records
    assert _untimed(alone) == _untimed(together[1])


ARGS = [
    "--scale",
    "1,2",
    "--x",
    "noise.measurement.type=uniform,mixed",
    "--budget",
    "0.3",
    "--certify",
    "--cap",
    "20",
    "--block",
    "5",
    "--order-trials",
    "4",
    "-q",
]


@pytest.mark.slow
def test_certified_frontier_end_to_end_resumed_after_an_interrupt_equals_a_straight_run(
    tmp_path, monkeypatch
):
    config = _small_config(tmp_path)
    straight = tmp_path / "straight"
    res = runner.invoke(
        app, ["frontier", str(config), *ARGS, "--jobs", "2", "--out", str(straight)]
    )
    assert res.exit_code == 0, res.output
    spec = json.loads((straight / "certify.json").read_text())
    d = spec["design"]
    assert d["confirm_trials"] == rule.trials_needed(0, 0.3)
    for p in spec["points"]:  # stopped at a block end or not tested
        assert p["trials"] % d["block"] == 0 and p["trials"] <= d["cap"]
    # block b of every point is the same trials: the same trial index has the same seed
    from smfbench.store.loading import load_certified

    c = load_certified(straight)
    seeds = c.trials.groupby("trial")["seed"].nunique()
    assert (seeds == 1).all()
    # confirmation: each chosen point on the held-out trials of a third stream, paired
    for ch in spec["chosen"]:
        t = c.confirm[ch["ix"]].trials
        assert sorted(t.loc[t["controller"] == ch["controller"], "trial"]) == list(
            range(d["confirm_trials"])
        )
        assert c.confirm[ch["ix"]].meta["seed"] == spec["seeds"]["confirm"]
        cfg = c.confirm[ch["ix"]].meta["controllers"]
        assert {e["name"]: e["margin_scale"] for e in cfg}[ch["controller"]] == ch["scale"]
    assert len({spec["seeds"][k] for k in ("order", "test", "confirm")}) == 3
    t = spec["trials"]
    assert t["sequential"] == sum(p["trials"] for p in spec["points"])
    assert t["fixed_design"] == len(spec["points"]) * rule.trials_needed(0, 0.3)
    # the report: bounds beside every collision count, within only where certified
    from smfbench.report.render import report

    text = report([straight], "markdown", console=None)
    assert "Certified frontier straight" in text and "<= " in text

    # smfbench check: checksums, every decision replayed from the stored trials, first trials
    from smfbench.studies.check import run_check

    checks = run_check(straight, trials=1, jobs=1, cell_trials=1)
    kinds = {ch.kind for ch in checks}
    assert {"certified", "map", "navigation"} <= kinds
    assert all(ch.ok for ch in checks), [(ch.study, ch.problems, ch.differences) for ch in checks]
    edited = json.loads((straight / "certify.json").read_text())
    edited["points"][0]["trials"] += d["block"]
    (straight / "certify.json").write_text(json.dumps(edited))
    (bad,) = [ch for ch in run_check(straight, 0, cell_trials=0) if ch.kind == "certified"]
    assert any("its stored trials give" in p for p in bad.problems)
    (straight / "certify.json").write_text(json.dumps(spec))

    # the same run interrupted in its second round, then resumed (one worker)
    calls = []
    real = study.run_with_progress

    def interrupting(fn, tasks, *a, **k):
        calls.append(len(tasks))
        if len(calls) == 2:
            real(fn, tasks[:3], *a, **k)
            raise KeyboardInterrupt
        return real(fn, tasks, *a, **k)

    stopped = tmp_path / "stopped"
    monkeypatch.setattr(study, "run_with_progress", interrupting)
    res = runner.invoke(app, ["frontier", str(config), *ARGS, "--jobs", "1", "--out", str(stopped)])
    assert res.exit_code == 130 and "--resume" in res.output, res.output
    # the stopped invocation's own wall time is kept for the resumed run's record
    halted = json.loads((stopped / "certify.json").read_text())
    assert "wall_time_s" not in halted and halted["earlier_wall_time_s"] > 0
    monkeypatch.setattr(study, "run_with_progress", real)
    res = runner.invoke(
        app, ["frontier", str(config), *ARGS, "--jobs", "1", "--out", str(stopped), "--resume"]
    )
    assert res.exit_code == 0, res.output
    again = json.loads((stopped / "certify.json").read_text())
    assert again["earlier_wall_time_s"] == halted["earlier_wall_time_s"]
    for key in ("points", "chosen", "trials", "seeds", "design"):
        assert again[key] == spec[key]
    for cell in spec["cells"]:  # bit for bit but the timings, whatever --jobs and the interrupt
        name = f"sequential/{cell['name']}/trials.parquet"
        a, b = (pd.read_parquet(root / name) for root in (straight, stopped))
        keep = [col for col in a.columns if col not in TIMING_COLUMNS]
        pd.testing.assert_frame_equal(a[keep], b[keep])
    # a resume with another cap is refused; one with another block replays the stored trials
    # through the new looks and stores what a run from scratch with that block stores
    res = runner.invoke(
        app, ["frontier", str(config), *ARGS, "--cap", "25", "--out", str(stopped), "--resume"]
    )
    assert res.exit_code == 2 and "refusing to mix" in res.output
    block4 = [*ARGS, "--block", "4", "--jobs", "1"]
    res = runner.invoke(app, ["frontier", str(config), *block4, "--out", str(stopped), "--resume"])
    assert res.exit_code == 0, res.output
    fresh = tmp_path / "fresh"
    res = runner.invoke(app, ["frontier", str(config), *block4, "--out", str(fresh)])
    assert res.exit_code == 0, res.output
    a, b = (json.loads((root / "certify.json").read_text()) for root in (stopped, fresh))
    assert a["design"]["block"] == 4
    assert a["earlier_wall_time_s"] == again["wall_time_s"] + again["earlier_wall_time_s"]
    assert b["earlier_wall_time_s"] == 0.0
    for key in ("points", "chosen", "trials", "rounds", "design"):
        assert a[key] == b[key], key
    for cell in spec["cells"]:
        name = f"sequential/{cell['name']}/trials.parquet"
        x, y = (pd.read_parquet(root / name) for root in (stopped, fresh))
        keep = [col for col in x.columns if col not in TIMING_COLUMNS]
        pd.testing.assert_frame_equal(x[keep], y[keep])


def _synthetic_certified():
    """One setting: `a` certified at scale 2 (350 trials) then exceeding at 1; `b` open at the
    cap at scale 2 with one collision, scale 1 not tested; `a` confirmed on 299 trials."""
    from smfbench.store.loading import CertifiedData, NavStudy

    design = {"budget": 0.01, "alpha": 0.05, "cap": 600, "block": 50}
    design.update(order_trials=50, confirm_trials=299)
    pts = [
        ("a", 2.0, 0, 0, "certified", 350, 0, 300),
        ("a", 1.0, 1, 1, "exceeds", 100, 6, 95),
        ("b", 2.0, 0, 0, "open", 600, 1, 500),
        ("b", 1.0, 1, 2, "not tested", 0, 0, 0),
    ]
    points = [
        {"ix": 0, "controller": c, "scale": s, "rank": r, "order_collisions": oc, "decision": dec}
        | {"trials": n, "collisions": k, "arrivals": arr}
        for c, s, r, oc, dec, n, k, arr in pts
    ]
    spec = {
        "design": design,
        "x": {"key": "noise.measurement.type", "values": ["bias"]},
        "points": points,
        "chosen": [{"ix": 0, "controller": "a", "scale": 2.0, "confirm_dir": "type=bias"}],
        "trials": {"sequential": 1050, "fixed_design": 4 * 299, "fixed_design_per_point": 299}
        | {"cap_design": 2400, "order": 200, "confirm": 299, "saving": 0.0},
    }
    held = pd.DataFrame(
        {"controller": "a", "trial": range(299), "outcome": "reached", "success": True}
    )
    study_ = NavStudy(Path("c/confirm/type=bias"), {}, held, "x", ["a"])
    return CertifiedData(Path("c"), spec, pd.DataFrame(), {0: study_}, "c")


def test_certified_report_says_within_only_where_certified_and_how_many_trials_otherwise():
    from smfbench.report.certified import certified_sections

    secs = {s.name: s for s in certified_sections(_synthetic_certified())}
    choice = {r[1]: r for r in secs["certified_choice"].rows}
    assert choice["a"][2] == "2" and choice["a"][4] == "0/299, <= 1.00%"
    assert choice["a"][6] == "within 1.0% (certified)"
    assert choice["b"][2] == "none" and "within" not in " ".join(choice["b"])
    need = rule.trials_needed(1, 0.01)  # 473 (checked against scipy in test_certify)
    assert choice["b"][6].startswith("not resolved: 1/600") and f"{need:,}" in choice["b"][6]
    decisions = [r[-1] for r in secs["certified_points"].rows]
    assert decisions[-1].startswith("not tested")
    text = [r[5] for r in secs["certified_points"].rows]  # each sequential count, anytime bound
    assert text[0] == f"0/350, <= {rule.pct(rule.anytime_upper(0, 350))}"
    trials = secs["certified_trials"].rows
    assert trials[0][1] == "1,050" and trials[1][1] == "1,196"


def test_a_resume_refuses_a_certified_frontier_computed_with_another_arithmetic(tmp_path):
    """certify.json records the arithmetic from its start (smfbench/arithmetic.py): a resume
    under another is refused, naming both kinds; one from before it was recorded is compared
    on its design only."""
    import json

    from smfbench.errors import ResultsError
    from smfbench.store.results import cpu
    from smfbench.studies.certify import CERTIFY_FILE, _check_resume

    spec = {"design": {"block": 1}, "x": 1, "scales": [1.0], "controllers": ["a"], "cpu": cpu()}
    spec |= {"seeds": {}, "config_hashes": ["h"]}
    path = tmp_path / CERTIFY_FILE
    path.write_text(json.dumps(spec))
    assert _check_resume(tmp_path, spec, True) == spec
    other = {**cpu(), "numpy_simd": ["AVX512_SPR", *cpu()["numpy_simd"]]}
    path.write_text(json.dumps({**spec, "cpu": other}))
    with pytest.raises(ResultsError, match=r"computed as \['AVX512_SPR'.*refusing to mix"):
        _check_resume(tmp_path, spec, True)
    path.write_text(json.dumps({k: v for k, v in spec.items() if k != "cpu"}))
    _check_resume(tmp_path, spec, True)  # from before the arithmetic was recorded
