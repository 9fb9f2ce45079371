"""The product's claim on the stored 100-trial results: wherever both noise channels of a stored
study are truly bounded, every set-membership estimator contained the true state at every step
of every trial. `smfbench check` guards these tables (checksums, summaries recomputed, the first
trials re-run bit for bit); the live closed-loop tests (test_study.py, test_zsmf.py,
test_filter_study.py) assert the same at a smaller trial count."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
# |e_i| <= b_i at every step (outlier_prob acts on `mixed` only: smfbench/sim/noise.py)
BOUNDED = ("none", "uniform", "bias", "drift", "adversarial")


def _bounded(channel: dict) -> bool:
    return channel.get("type") in BOUNDED


def _navigation_studies() -> list[tuple[Path, dict]]:
    out = []
    for meta_path in sorted(RESULTS.rglob("meta.json")):
        meta = json.loads(meta_path.read_text())
        if meta.get("study") == "navigation":
            out.append((meta_path.parent, meta))
    return out


def _bounded_navigation() -> list[tuple[Path, list[str]]]:
    """(study folder, its SMF-estimator controllers) for every study with both channels bounded."""
    out = []
    for folder, meta in _navigation_studies():
        noise = meta["config"]["noise"]
        if _bounded(noise["process"]) and _bounded(noise["measurement"]):
            smf = [c["name"] for c in meta["controllers"] if c["estimator"] == "smf"]
            if smf:
                out.append((folder, smf))
    return out


def _rest_ties(folder: Path) -> bool:
    """Under the motion model with the adversarial measurement error (exactly -b_v on the speed)
    the zonotopic SMF at exact rest (v = 0, speed radius ~1e-16) skips the speed strip when
    |y_v - c_v| exceeds b_v + r_v by a rounding error (~1e-16, replayed in docs/safety.md):
    counted as an outlier, harmless (the set already holds v = 0; containment stays 1.0, no
    reset). Only there are skipped strips allowed in a bounded study."""
    noise = json.loads((folder / "meta.json").read_text())["config"]["noise"]
    return (
        noise["process"].get("model") == "motion" and noise["measurement"]["type"] == "adversarial"
    )


def test_the_stored_results_hold_bounded_noise_studies_with_smf_controllers():
    """The claim below is not vacuous: the stored bounded studies are the ones we expect."""
    names = {str(f.relative_to(RESULTS)) for f, _ in _bounded_navigation()}
    assert "uniform" in names and "drift" in names
    assert any(n.startswith("zonotope_uniform_bound/") for n in names)
    assert any(n.startswith("sweep_adversarial_bound/") for n in names)
    assert sum(n.startswith("map_random/") for n in names) == 12  # 4 bounded families x 3


@pytest.mark.parametrize(
    "folder,controllers",
    _bounded_navigation(),
    ids=lambda v: str(v.relative_to(RESULTS)) if isinstance(v, Path) else ",".join(v),
)
def test_every_smf_estimator_contained_the_truth_at_every_stored_step(folder, controllers):
    t = pd.read_parquet(folder / "trials.parquet")
    for name in controllers:
        rows = t[(t["controller"] == name) & (t["outcome"] != "error")]
        assert len(rows) == json.loads((folder / "meta.json").read_text())["trials"]
        assert (rows["containment_rate"] == 1.0).all(), (name, rows["containment_rate"].min())
        assert (rows["filter_resets"] == 0).all()
        if not _rest_ties(folder):
            assert (rows["outliers_rejected"] == 0).all()
    steps = folder / "steps.parquet"
    if steps.exists():  # the saved trajectories: the truth inside the set at each saved step
        s = pd.read_parquet(steps)
        assert s[s["controller"].isin(controllers)]["inside"].all()


def test_the_stored_filter_study_smf_contained_the_truth_under_uniform_noise_in_all_trials():
    t = pd.read_parquet(RESULTS / "filter" / "filter_trials.parquet")
    uni = t[(t["filter"] == "smf") & (t["noise"] == "uniform")]
    assert len(uni) == 100 and (uni["containment_rate"] == 1.0).all()


MOTION_MAP = RESULTS / "map_safety_motion"
MOTION_FILTER = RESULTS / "filter_families_motion" / "filter_trials.parquet"


@pytest.mark.skipif(not (MOTION_MAP / "map.json").exists(), reason="map_safety_motion not stored")
def test_no_set_based_filtered_controller_collides_or_lapses_under_motion_noise():
    """Issue 32's claim on the stored map: under process noise that scales with motion, in every
    bounded cell, the set-based controllers behind the safety filter neither collide (from the
    true trajectories) nor lapse, in every trial."""
    checked = 0
    for meta_path in sorted(MOTION_MAP.glob("*/meta.json")):
        meta = json.loads(meta_path.read_text())
        noise = meta["config"]["noise"]
        assert noise["process"]["model"] == "motion"
        if not (_bounded(noise["process"]) and _bounded(noise["measurement"])):
            continue
        t = pd.read_parquet(meta_path.parent / "trials.parquet")
        for name in ("smf_zono_mpc_safe", "smf_mpc_safe"):
            rows = t[t["controller"] == name]
            assert len(rows) == meta["trials"]
            assert not (rows["outcome"] == "collision").any(), (meta_path.parent.name, name)
            assert (rows["safety_uncertified"] == 0).all(), (meta_path.parent.name, name)
            assert rows["safety_lapse_step"].isna().all()
            checked += 1
    assert checked == 2 * 12  # 4 bounded families x 3 bounds


@pytest.mark.skipif(not MOTION_FILTER.exists(), reason="filter_families_motion not stored")
def test_both_smfs_contained_the_truth_in_every_bounded_family_under_motion_noise():
    t = pd.read_parquet(MOTION_FILTER)
    for family in ("uniform", "bias", "drift"):
        for name in ("smf", "smf_zonotope"):
            rows = t[(t["filter"] == name) & (t["noise"] == family)]
            assert len(rows) == 100 and (rows["containment_rate"] == 1.0).all(), (family, name)


def test_every_stored_cause_replay_reproduced_its_trial():
    """docs/causes.md: every replay behind a stored causes table reproduced the stored trial's
    outcome and deciding step (the studies are stored under the arithmetic the check re-runs
    them with: a replay is the same computation)."""
    tables = sorted(RESULTS.rglob("causes.parquet"))
    assert tables  # map_random's cells hold them
    for path in tables:
        t = pd.read_parquet(path)
        assert len(t) and t["reproduced"].all(), path.parent.name
        assert (t["outcome"] == t["replay_outcome"]).all()
        assert (t["steps"] == t["replay_steps"]).all()
