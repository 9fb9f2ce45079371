"""compiled.warm_up compiles the kernels a study runs, before its first timed step: after the
warm-up of a study's groups its trials compile nothing, and the groups it does not run stay
cold. Checked in a fresh process (one whose kernels nothing else has called)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from smfbench.compiled import DAQP, ESTIMATORS, NAVIGATION, SAFETY, TUBE, navigation_kernels
from smfbench.config import load_navigation
from smfbench.mpc.controllers import resolve_all

from conftest import CONFIGS, ROOT

# One worker's life: a filter trial, then a plain navigation trial, then filtered ones, each
# after ensure_loaded of its own groups (as filter_study and episode call it); the compiled
# signatures of every kernel read before and after each run.
SCRIPT = """
import importlib, json
from smfbench import compiled
from smfbench.config import load_filter, load_navigation
from smfbench.mpc.controllers import resolve_all
from smfbench.studies.episode import reference_path, run_episode, trial_scene
from smfbench.studies.filter_study import run_filter_trial

def signatures():
    out = {}
    for rel in compiled.KERNEL_SOURCES:
        mod = importlib.import_module("smfbench." + rel.removesuffix(".py").replace("/", "."))
        for name, f in vars(mod).items():
            if hasattr(f, "signatures") and f.py_func.__module__ == mod.__name__:
                out[f"{rel}:{name}"] = [str(s) for s in f.signatures]
    return out

log = {}
fcfg = load_filter(CONFIGS + "/filter.yaml", ["trials=1", "steps=20", "phases=[{steps: [1, 20]}]"])
compiled.ensure_loaded([compiled.ESTIMATORS])
log["filter_warm"] = signatures()
run_filter_trial(fcfg, "uniform", 0, False)
log["filter_run"] = signatures()

cfg = load_navigation(CONFIGS + "/mixed.yaml", ["controllers=[smf_mpc]", "scene.max_time_s=3"])
ctrl = resolve_all(cfg)[0]
compiled.ensure_loaded(compiled.navigation_kernels(cfg, [ctrl]))
log["plain_warm"] = signatures()
run_episode(cfg, ctrl, 0, reference_path(cfg))
log["plain_run"] = signatures()

sets = ["noise.measurement.type=bias", "controllers=[smf_mpc_safe,ukf_mpc_safe,smf_zono_mpc_safe]"]
cfg = load_navigation(CONFIGS + "/map_safety.yaml", sets)
ctrls = resolve_all(cfg)
compiled.ensure_loaded(compiled.navigation_kernels(cfg, ctrls))
log["safe_warm"] = signatures()
overrides = 0
for ctrl in ctrls:
    for trial in range(3):
        tcfg, path, _ = trial_scene(cfg, trial)
        rec, _, _ = run_episode(tcfg, ctrl, trial, path)
        overrides += rec["safety_overrides"]
log["safe_run"] = signatures()
log["overrides"] = overrides

sets = ["noise.measurement.type=bias", "controllers=[smf_tube_mpc]", "scene.max_time_s=3"]
cfg = load_navigation(CONFIGS + "/map_random.yaml", sets)
ctrls = resolve_all(cfg)
compiled.ensure_loaded(compiled.navigation_kernels(cfg, ctrls))
log["tube_warm"] = signatures()
tcfg, path, _ = trial_scene(cfg, 0)
run_episode(tcfg, ctrls[0], 0, path)
log["tube_run"] = signatures()
print(json.dumps(log))
"""

# the filter's kernels called from Python (backup_inputs runs inside certify_inputs)
FILTER_CALLS = (
    "certify_inputs",
    "propagate_certify",
    "first_certified",
    "widest_certified",
    "robust_target",
)


def _compiled(sigs: dict, source: str) -> dict:
    return {k: v for k, v in sigs.items() if k.startswith(source) and v}


def test_a_study_compiles_nothing_after_the_warm_up_of_its_kernel_groups():
    script = SCRIPT.replace("CONFIGS", repr(str(CONFIGS)))
    # through numba's dispatcher (SMFBENCH_DIRECT=0): an argument of another type than the warm
    # kernel's signature compiles a new one, which this test sees (dispatch.direct's call sites
    # need the one signature)
    env = {**os.environ, "SMFBENCH_DIRECT": "0"}
    proc = subprocess.run(
        [sys.executable, "-c", script],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    log = json.loads(proc.stdout.strip().splitlines()[-1])
    # the filter study: the estimators' kernels only, and its trial compiles none more
    assert log["filter_run"] == log["filter_warm"]
    for cold in ("mpc/kernels.py", "mpc/skernels.py", "mpc/condensed.py", "sim/kernels.py"):
        assert not _compiled(log["filter_warm"], cold), cold
    # a navigation study without the safety filter (OSQP): not the filter's, not the condensed QP's
    assert log["plain_run"] == log["plain_warm"]
    assert _compiled(log["plain_warm"], "mpc/kernels.py")
    assert not _compiled(log["plain_warm"], "mpc/skernels.py")
    assert not _compiled(log["plain_warm"], "mpc/condensed.py")
    # filtered controllers that override: every kernel the filter calls was compiled before
    assert log["overrides"] > 0
    assert log["safe_run"] == log["safe_warm"]
    for name in FILTER_CALLS:
        assert log["safe_warm"][f"mpc/skernels.py:{name}"], name
    # one signature each: widest_certified with certified_only given at every call (the
    # override's True, the hold's False), so that dispatch.direct may call it
    for name in FILTER_CALLS:
        assert len(log["safe_run"][f"mpc/skernels.py:{name}"]) == 1, name
    # the tube's kernels: cold until a tube controller runs, then compiled by its warm-up
    assert not _compiled(log["safe_warm"], "mpc/tube.py")
    assert log["tube_run"] == log["tube_warm"]
    for name in ("tube_stage_generators", "tube_input_rows", "position_reach"):
        assert _compiled(log["tube_warm"], f"mpc/tube.py:{name}"), name
    assert all(len(v) == 1 for k, v in _compiled(log["tube_warm"], "mpc/tube.py").items()), log
    # one signature per kernel in a worker, everything above run (dispatch.direct's rule; a
    # private helper is typed once per constant its compiled callers pass, on a cold cache)
    many = {k: v for k, v in log["tube_run"].items() if len(v) > 1 and ":_" not in k}
    assert not many, many


def test_the_kernel_groups_follow_the_controllers_and_the_qp_backend():
    cfg = load_navigation(CONFIGS / "mixed.yaml")
    assert navigation_kernels(cfg, resolve_all(cfg)) == {ESTIMATORS, NAVIGATION}
    safe = load_navigation(CONFIGS / "map_safety.yaml", ["mpc.qp_solver=daqp"])
    ctrls = resolve_all(safe)
    assert navigation_kernels(safe, ctrls) == {ESTIMATORS, NAVIGATION, DAQP, SAFETY}
    plain = [c for c in ctrls if c.safety == "none"]
    assert navigation_kernels(safe, plain) == {ESTIMATORS, NAVIGATION, DAQP}
    tube = load_navigation(CONFIGS / "map_random.yaml", ["controllers=[smf_tube_mpc]"])
    assert navigation_kernels(tube, resolve_all(tube)) == {ESTIMATORS, NAVIGATION, TUBE}
