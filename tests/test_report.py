"""The report: numbers checked against hand-computed values on small synthetic study folders."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pandas as pd
import pytest
from rich.console import Console

from smfbench.errors import ResultsError
from smfbench.report.render import report
from smfbench.store.summary import summarise_trials
from smfbench.studies.filter_study import ERROR_METRICS

VERSIONS = {"python": "3.11.7", "smfbench": "0.1.0", "numpy": "2.4.6"}


def _trial_rows(scenario: str, controller: str, successes: list[bool], **cols) -> list[dict]:
    rows = []
    for i, ok in enumerate(successes):
        row = {
            "scenario": scenario,
            "noise": scenario,
            "controller": controller,
            "trial": i,
            "seed": 7,
            "outcome": "reached" if ok else "collision",
            "success": bool(ok),
            "steps": 150,
            "time_to_goal_s": 15.0 if ok else math.nan,
            "min_clearance_m": 0.3,
            "path_length_m": 14.5,
            "max_deviation_m": 0.2,
            "mean_deviation_m": 0.05,
            "rmse_px": 0.02,
            "rmse_py": 0.02,
            "rmse_theta": 0.01,
            "rmse_v": 0.02,
            "rmse_pos": 0.03,
            "solve_ms_mean": 1.0,
            "solve_ms_p95": 2.0,
            "estimator_ms_mean": 0.2,
            "build_ms_mean": 0.4,
            "qp_ms_mean": 0.5,
            "qp_failures": 0,
            "outliers_rejected": 0,
            "filter_resets": 0,
            "containment_rate": math.nan if "ukf" in controller else 0.9,
            "steer_saturation": 0.01,
            "cruise_speed_std": 0.03,
            "brake_distance_m": 1.0,
            "error": None,
        }
        for k, v in cols.items():
            row[k] = v[i] if isinstance(v, list) else v
        rows.append(row)
    return rows


def write_nav(
    folder,
    scenario: str,
    successes: dict[str, list[bool]],
    kl: float = 0.0,
    extra: dict[str, dict] | None = None,
    shuffle: bool = False,
):
    """A navigation study folder with the given per-controller success sequences."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for c, seq in successes.items():
        rows += _trial_rows(scenario, c, seq, **(extra or {}).get(c, {}))
    trials = pd.DataFrame(rows)
    if shuffle:  # pairing must go by the trial index, not the row order
        trials = trials.sample(frac=1.0, random_state=3).reset_index(drop=True)
    trials.to_parquet(folder / "trials.parquet")
    summarise_trials(trials, list(successes)).to_parquet(folder / "summary.parquet")
    meta = {
        "study": "navigation",
        "scenario": scenario,
        "config_hash": f"hash-{scenario}",
        "trials": max(len(s) for s in successes.values()),
        "versions": VERSIONS,
        "git_commit": "0123456789abcdef0123",
        "wall_time_s": 1.5,
        "kl_measurement": kl,
        "kl_process": 0.0,
        "controllers": [{"name": c} for c in successes],
        "config": {
            "name": scenario,
            "controllers": list(successes),
            "noise": {
                "measurement": {
                    "type": "gaussian",
                    "bound": [0.1, 0.1, 0.05, 0.1],
                    "outlier_prob": 0.0,
                }
            },
        },
    }
    (folder / "meta.json").write_text(json.dumps(meta))
    return folder


def write_filter(folder):
    """A filter study folder: SMF half the UKF error under mixed noise."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for filt, scale in (("smf", 1.0), ("ukf", 2.0)):
        row = {"filter": filt, "noise": "mixed", "n": 10}
        for m in ERROR_METRICS:
            row[m], row[f"{m}_lo"], row[f"{m}_hi"] = 0.01 * scale, 0.009 * scale, 0.011 * scale
        row.update(
            containment_rate=0.95 if filt == "smf" else math.nan,
            outliers_rejected=5.0,
            filter_resets=0.5,
            step_us_mean=100.0,
        )
        if filt == "smf":
            for m in ERROR_METRICS:
                row[f"improvement_{m}_pct"] = 50.0
        rows.append(row)
    pd.DataFrame(rows).to_parquet(folder / "filter_summary.parquet")
    meta = {
        "study": "filter",
        "config_hash": "fhash",
        "trials": 10,
        "versions": VERSIONS,
        "git_commit": "0123456789abcdef0123",
        "wall_time_s": 2.0,
        "config": {"name": "filter", "noise_types": ["mixed"]},
        "noise_given": {"mixed": {"kl_measurement": 3.177}},
    }
    (folder / "meta.json").write_text(json.dumps(meta))
    return folder


def quiet() -> Console:
    return Console(file=io.StringIO(), width=200)


def as_json(dirs) -> dict:
    return json.loads(report(dirs, "json", console=quiet()))


def test_success_cell_of_93_of_100_is_the_wilson_interval(tmp_path):
    d = write_nav(tmp_path / "g", "g", {"smf_mpc": [True] * 93 + [False] * 7})
    md = report([d], "markdown", console=quiet())
    assert "| smf_mpc | 93.0% [86.3, 96.6] |" in md


def test_outcome_counts_per_controller(tmp_path):
    extra = {
        "a": {"outcome": ["reached", "timeout", "collision", "out_of_bounds", "error", "collision"]}
    }
    d = write_nav(tmp_path / "s", "s", {"a": [True] + [False] * 5}, extra=extra)
    rec = as_json([d])["outcomes"][0]
    assert (
        rec["n"],
        rec["reached"],
        rec["collision"],
        rec["timeout"],
        rec["out_of_bounds"],
        rec["error"],
    ) == (6, 1, 2, 1, 1, 1)


def test_mcnemar_pairs_trials_by_index_and_gives_the_exact_p(tmp_path):
    # 9 trials only A succeeds, 1 only B, 10 both: p = 2 (1 + 10) / 2^10 = 0.021484375
    a = [True] * 9 + [False] + [True] * 10
    b = [False] * 9 + [True] + [True] * 10
    d = write_nav(tmp_path / "s", "s", {"smf_mpc": a, "ukf_mpc": b}, shuffle=True)
    rec = as_json([d])["paired"][0]
    assert (rec["a_only"], rec["b_only"], rec["pairs"]) == (9, 1, 20)
    assert rec["p_value"] == pytest.approx(0.021484375, abs=1e-15)
    assert rec["verdict"] == "smf_mpc better"


def test_mcnemar_without_significance_says_so(tmp_path):
    d = write_nav(tmp_path / "s", "s", {"x": [True, False, True], "y": [False, True, True]})
    rec = as_json([d])["paired"][0]
    assert (rec["a_only"], rec["b_only"], rec["p_value"]) == (1, 1, 1.0)
    assert rec["verdict"] == "no significant difference"


def test_kl_correlation_counts_a_repeated_setting_once(tmp_path):
    kls = [0.0, 0.706, 3.177]
    rates = [9, 7, 2]
    dirs = [
        write_nav(tmp_path / f"s{i}", f"s{i}", {"ukf_mpc": [True] * k + [False] * (10 - k)}, kl=kl)
        for i, (kl, k) in enumerate(zip(kls, rates, strict=True))
    ]
    # an ablation study re-running the last setting (same scene, noise, seed, kl) is no new point
    dirs.append(write_nav(tmp_path / "abl", "abl", {"ukf_mpc": [True] * 2 + [False] * 8}, kl=3.177))
    meta = json.loads((dirs[2] / "meta.json").read_text())
    abl = json.loads((dirs[3] / "meta.json").read_text())
    abl["config"]["noise"] = meta["config"]["noise"]
    (dirs[3] / "meta.json").write_text(json.dumps(abl))
    by = {r["controller"]: r for r in as_json(dirs)["kl_correlation"]}
    assert by["ukf_mpc"]["scenarios"] == 3
    assert by["ukf_mpc"]["pearson_r"] == pytest.approx(np.corrcoef(kls, np.array(rates) / 10)[0, 1])


def test_kl_correlation_matches_numpy_over_three_scenarios(tmp_path):
    kls = [0.0, 0.706, 3.177]
    ukf_rates = [9, 7, 2]  # of 10
    dirs = [
        write_nav(
            tmp_path / f"s{i}",
            f"s{i}",
            {"ukf_mpc": [True] * k + [False] * (10 - k), "smf_mpc": [True] * 10},
            kl=kl,
        )
        for i, (kl, k) in enumerate(zip(kls, ukf_rates, strict=True))
    ]
    out = as_json(dirs)
    by = {r["controller"]: r for r in out["kl_correlation"]}
    expected = np.corrcoef(kls, np.array(ukf_rates) / 10)[0, 1]
    assert by["ukf_mpc"]["pearson_r"] == pytest.approx(expected, abs=1e-12)
    assert by["ukf_mpc"]["scenarios"] == 3
    assert by["smf_mpc"]["pearson_r"] is None  # constant rates: undefined
    md = report(dirs, "markdown", console=quiet())
    assert f"| ukf_mpc | {expected:+.3f} | 3 |" in md
    assert "n/a (needs >= 3 scenarios with varying rates)" in md
    assert [r["kl_measurement"] for r in out["kl"]] == kls


def test_kl_correlation_needs_three_scenarios(tmp_path):
    dirs = [
        write_nav(tmp_path / f"s{i}", f"s{i}", {"a": [True] * (5 + i) + [False]}, kl=i)
        for i in range(2)
    ]
    rec = as_json(dirs)["kl_correlation"][0]
    assert rec["pearson_r"] is None and rec["scenarios"] == 2


def test_rmse_mean_and_t_interval_by_hand(tmp_path):
    # mean 2, half-width t(0.975, 2) * s / sqrt(3) = 4.302653 * 1 / 1.7320508 = 2.48414
    d = write_nav(tmp_path / "s", "s", {"a": [True] * 3}, extra={"a": {"rmse_px": [1.0, 2.0, 3.0]}})
    rec = next(r for r in as_json([d])["rmse"] if r["state"] == "px")
    assert rec["mean"] == pytest.approx(2.0)
    assert rec["ci_hi"] - rec["mean"] == pytest.approx(2.48414, abs=1e-5)
    assert "2.0000 ± 2.4841" in report([d], "markdown", console=quiet())


def test_path_quality_time_to_goal_uses_successful_trials_only(tmp_path):
    extra = {
        "a": {
            "time_to_goal_s": [10.0, 20.0, 99.0],
            "max_deviation_m": [0.1, 0.2, 0.6],
            "steer_saturation": [0.0, 0.1, 0.2],
        }
    }
    d = write_nav(tmp_path / "s", "s", {"a": [True, True, False]}, extra=extra)
    rec = as_json([d])["path"][0]
    assert rec["time_to_goal_s"] == pytest.approx(15.0)
    assert rec["max_deviation_m"] == pytest.approx(0.3)
    assert "| s | a | 0.300 |" in report([d], "markdown", console=quiet())
    assert "| 10.0 |" in report([d], "markdown", console=quiet())  # 10% steering saturation


def test_filter_tables_show_improvement_and_containment(tmp_path):
    d = write_filter(tmp_path / "f")
    out = as_json([d])
    assert out["filter_improvement"][0]["improvement_rmse_pos_pct"] == 50.0
    md = report([d], "markdown", console=quiet())
    assert "| mixed | 3.177 | +50.0% |" in md
    assert "| mixed | SMF | 0.0100 ± 0.0010 |" in md
    assert "| 95.0 |" in md


def test_markdown_has_every_title_and_is_deterministic(tmp_path):
    dirs = [
        write_nav(tmp_path / "g", "gaussian", {"smf_mpc": [True] * 4, "ukf_mpc": [True] * 4}),
        write_filter(tmp_path / "f"),
    ]
    md = report(dirs, "markdown", console=quiet())
    for title in (
        "Studies in this report",
        "Success rate per controller and scenario",
        "Trial outcomes per scenario and controller",
        "Paired comparisons per scenario",
        "Estimation RMSE per state",
        "Noise KL divergence",
        "Pearson r of success rate",
        "Path quality per scenario",
        "Filter study: SMF vs UKF estimation RMSE",
        "Filter study: position-error percentiles",
        "Filter study: SMF improvement",
    ):
        assert f"### {title}" in md
    assert "numpy 2.4.6" in md and "git commit 0123456789ab" in md
    assert md == report(dirs, "markdown", console=quiet())


def test_csv_parses_back_as_one_long_table(tmp_path):
    d = write_nav(tmp_path / "g", "g", {"a": [True, False], "b": [True, True]})
    text = report([d], "csv", console=quiet())
    df = pd.read_csv(io.StringIO(text))
    assert df.columns[0] == "table"
    success = df[df["table"] == "success"].set_index("controller")
    assert success.loc["a", "successes"] == 1 and success.loc["b", "n"] == 2


def test_json_is_keyed_by_table_name_with_null_for_missing(tmp_path):
    d = write_nav(tmp_path / "g", "g", {"a": [True, False]})
    out = as_json([d])
    assert {
        "studies",
        "success",
        "outcomes",
        "paired",
        "rmse",
        "kl",
        "kl_correlation",
        "path",
    } <= set(out)
    assert out["kl_correlation"][0]["pearson_r"] is None


def test_table_format_prints_rich_tables_and_returns_none(tmp_path):
    d = write_nav(tmp_path / "g", "g", {"a": [True]})
    console = Console(file=io.StringIO(), width=200)
    assert report([d], "table", console=console) is None
    text = console.file.getvalue()
    assert "Success rate per controller and scenario" in text
    assert "px [m]" in text  # units are literal text, not rich markup


def test_the_terminal_tables_keep_units_in_headers(tmp_path):
    d = write_nav(tmp_path / "g", "g", {"a": [True, False]})
    console = Console(file=io.StringIO(), width=250)
    report([d], "table", console=console)
    assert "min clearance [m]" in console.file.getvalue()
    assert "50.0% [9.5, 90.5]" in console.file.getvalue()


def test_sweep_rows_follow_sweep_json_order(tmp_path):
    sweep = tmp_path / "sweep"
    points = []
    for name, p, k in (("p=0.2", 0.2, 3), ("p=0.0", 0.0, 9), ("p=0.1", 0.1, 6)):
        write_nav(sweep / name, name, {"ukf_mpc": [True] * k + [False] * (10 - k)}, kl=10 * p)
        points.append({"name": name, "values": {"noise.measurement.outlier_prob": p}, "dir": name})
    (sweep / "sweep.json").write_text(
        json.dumps({"keys": ["noise.measurement.outlier_prob"], "points": points})
    )
    out = as_json([sweep])
    rows = out["sweep_success[sweep]"]
    assert [r["point"] for r in rows] == ["p=0.2", "p=0.0", "p=0.1"]
    assert [r["successes"] for r in rows] == [3, 9, 6]
    r = out["sweep_kl_correlation[sweep]"][0]
    assert r["pearson_r"] == pytest.approx(np.corrcoef([2.0, 0.0, 1.0], [0.3, 0.9, 0.6])[0, 1])
    assert r["points"] == 3
    md = report([sweep], "markdown", console=quiet())
    assert "| p=0.2 | 0.2 | 2.000 | 30.0% [10.8, 60.3] |" in md
    assert "success" not in out  # sweep points are not reported as scenarios


def test_discovers_studies_under_results_ordered_by_kl(tmp_path, monkeypatch):
    write_nav(tmp_path / "results" / "a_mixed", "mixed", {"a": [True]}, kl=3.0)
    write_nav(tmp_path / "results" / "b_gauss", "gaussian", {"a": [True]}, kl=0.0)
    write_filter(tmp_path / "results" / "nested" / "filter")
    monkeypatch.chdir(tmp_path)
    out = json.loads(report([], "json", console=quiet()))
    assert [r["scenario"] for r in out["kl"]] == ["gaussian", "mixed"]
    assert "filter_rmse" in out


def test_no_stored_studies_is_a_results_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ResultsError, match="^results: no stored studies"):
        report([], "markdown", console=quiet())


def test_corrupt_trials_parquet_names_the_file(tmp_path):
    d = write_nav(tmp_path / "g", "g", {"a": [True, False]})
    data = (d / "trials.parquet").read_bytes()
    (d / "trials.parquet").write_bytes(data[: len(data) // 2])
    with pytest.raises(ResultsError, match="trials.parquet"):
        report([d], "markdown", console=quiet())


def test_missing_trials_parquet_names_the_file(tmp_path):
    d = write_nav(tmp_path / "g", "g", {"a": [True]})
    (d / "trials.parquet").unlink()
    with pytest.raises(ResultsError, match="trials.parquet: file not found"):
        report([d], "markdown", console=quiet())


def test_unknown_format_and_folder_are_results_errors(tmp_path):
    d = write_nav(tmp_path / "g", "g", {"a": [True]})
    with pytest.raises(ResultsError, match="unknown format 'html'"):
        report([d], "html", console=quiet())
    with pytest.raises(ResultsError, match="no such folder"):
        report([tmp_path / "nope"], "markdown", console=quiet())
    (tmp_path / "empty").mkdir()
    with pytest.raises(ResultsError, match="no study found"):
        report([tmp_path / "empty"], "markdown", console=quiet())


def test_paired_verdicts_use_holm_adjusted_p_within_a_scenario(tmp_path):
    # A vs B: 9 discordant pairs all for A, raw p = 2 / 2^9 = 0.0039; A vs C and B vs C: 6 and
    # 3 discordant pairs. Holm over the scenario's 3 tests: sorted p times 3, 2, 1 (running max).
    a = [True] * 9 + [True] * 6 + [False] * 5
    b = [False] * 9 + [True] * 6 + [False] * 5
    c = [False] * 9 + [False] * 6 + [False] * 5
    d = write_nav(tmp_path / "s", "s", {"a": a, "b": b, "c": c})
    recs = {(r["controller_a"], r["controller_b"]): r for r in as_json([d])["paired"]}
    raw = {k: r["p_value"] for k, r in recs.items()}
    assert raw[("a", "b")] == pytest.approx(2 / 2**9)
    assert raw[("a", "c")] == pytest.approx(2 / 2**15)
    assert raw[("b", "c")] == pytest.approx(2 / 2**6)
    # by hand: a-c smallest (x3), then a-b (x2), then b-c (x1), each at least the previous
    assert recs[("a", "c")]["p_holm"] == pytest.approx(3 * 2 / 2**15)
    assert recs[("a", "b")]["p_holm"] == pytest.approx(2 * 2 / 2**9)
    assert recs[("b", "c")]["p_holm"] == pytest.approx(2 / 2**6)
    assert recs[("b", "c")]["verdict"] == "b better"  # 0.031 < 0.05 after adjustment


def test_a_raw_p_below_alpha_can_lose_significance_after_holm(tmp_path):
    # 4 controllers, 6 tests: a against each other one has 6 discordant pairs, raw p = 2 / 2^6;
    # the three tied smallest p get 6, 5, 4 times p, the running maximum makes all three 6 p
    a = [True] * 6 + [False] * 4
    others = [False] * 10
    d = write_nav(tmp_path / "s", "s", {"a": a, "b": others, "c": others, "d": others})
    recs = [r for r in as_json([d])["paired"] if r["controller_a"] == "a"]
    assert all(r["p_value"] == pytest.approx(2 / 2**6) for r in recs)  # 0.03125 < 0.05 raw
    assert all(r["p_holm"] == pytest.approx(6 * 2 / 2**6) for r in recs)  # 0.1875 after Holm
    assert all(r["verdict"] == "no significant difference" for r in recs)


def test_studies_with_errored_trials_are_marked_and_listed(tmp_path):
    extra = {"a": {"outcome": ["error", "reached", "error", "reached"], "success": False}}
    d1 = write_nav(tmp_path / "bad", "bad", {"a": [False] * 4, "b": [True] * 4}, extra=extra)
    d2 = write_nav(tmp_path / "good", "good", {"a": [True] * 4, "b": [True] * 4})
    md = report([d1, d2], "markdown", quiet())
    notes = [ln for ln in md.splitlines() if "studies with errored trials" in ln]
    assert len(notes) == 1 and "bad (2 of 8 trials)" in notes[0] and "good" not in notes[0]
    success_rows = [ln for ln in md.splitlines() if ln.startswith("| a | ")]
    assert "ERR2" in success_rows[0].split("|")[2] and "ERR" not in success_rows[0].split("|")[3]
    rec = {r["scenario"]: r for r in as_json([d1, d2])["success"] if r["controller"] == "a"}
    assert (rec["bad"]["errors"], rec["good"]["errors"]) == (2, 0)
    studies = {r["study"]: r for r in as_json([d1, d2])["studies"]}
    assert (studies["bad"]["errored_trials"], studies["good"]["errored_trials"]) == (2, 0)


def test_the_narrative_names_the_cells_a_controller_wins_in_the_shortest_true_way():
    from smfbench.report.narrative import _which

    every = ["a", "b", "c", "d", "e"]
    assert _which([], every) == ""
    assert _which(["b", "d"], every) == " (b, d)"
    assert _which(["a", "b", "c", "e"], every) == " (all but d)"
    assert _which(every, every) == " (all)"
    assert _which(["c", "d", "e"], every, named=["a", "b"]) == " (every other cell)"
    assert _which(["d", "e"], every, named=["a", "b"]) == " (d, e)"  # c in neither group
