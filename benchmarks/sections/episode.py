"""Section episode: where an episode's time goes (issue 30, item 1), per controller.

Each episode of the random-scene map is run twice in this process: once plain (its wall time)
and once with the product's functions wrapped from outside by perf_counter timers (a `Ledger`;
nothing is timed inside the product's step code). A wrapped function's own time is its wall time
minus that of the wrapped functions it calls, so the parts add up; the rest is the episode's
time outside every wrapped function (the loop itself, its lists and small arrays, the outcome
check). The trial's scene draw and A* path are made once per trial and shared by its
controllers, so each controller is charged an equal part of them.

A third run of each episode times every compiled kernel the product calls from Python (each
numba dispatcher an smfbench module holds, wrapped where the module holds it; a kernel's calls
into other kernels are inside its time): what the episode would cost with no Python at all,
the QP and the compiled work as they are (the `compiled floor`).
"""

from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager

from .common import CONFIGS, installed_direct_backends, target

CONTROLLERS = ("smf_mpc", "smf_zono_mpc", "ukf_mpc", "r_mpc", "smf_mpc_safe")
# the parts, in the order the table shows them: (key, heading)
PARTS = (
    ("scene", "scene draw"),
    ("astar", "A* path"),
    ("objects", "episode set-up"),
    ("estimator", "estimator"),
    ("reference", "reference"),
    ("linearise", "linearisation + condensing"),
    ("qp", "QP"),
    ("safety", "safety filter"),
    ("plant", "plant + noise"),
    ("recording", "recording"),
    ("containment", "containment check"),
    ("rest", "rest"),
)
# linearisation + condensing, split: (key, heading); "linearise" is the MPC step's own code
LINEARISATION = (
    ("lin_fused", "the frozen step's build in one call (mpc/fused.py)"),
    ("lin_rollout", "rollout + linearisation"),
    ("lin_margins", "margins (stage shapes / generators)"),
    ("lin_assembly", "QP assembly"),
    ("lin_condense", "condensing"),
    ("linearise", "the step's own Python"),
)
ALL_IN_QP_TARGET = 1.6  # issue 30: all-in time per control step / the QP's, unfiltered
ALL_IN_QP_TARGET_FILTERED = 2.0  # ... behind the safety filter


class Ledger:
    """Own time per part of the functions it wraps (callees that it also wraps subtracted)."""

    def __init__(self, clock=time.perf_counter) -> None:
        self.own_s: dict[str, float] = defaultdict(float)
        self._stack: list[float] = []  # per open call: the time of its wrapped callees
        self._clock = clock

    def wrap(self, part: str, fn):
        """fn, timed into `part`."""
        stack, own, clock = self._stack, self.own_s, self._clock

        def timed(*args, **kwargs):
            stack.append(0.0)
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = clock() - t0
                own[part] += elapsed - stack.pop()
                if stack:
                    stack[-1] += elapsed

        return timed

    def wrap_method(self, obj, name: str, part: str) -> None:
        """obj.name, timed into `part` (an attribute of this instance only)."""
        setattr(obj, name, self.wrap(part, getattr(obj, name)))


def _kernel_timers(led: Ledger) -> list[tuple[object, str, object]]:
    """Patches that time every numba dispatcher held by a loaded smfbench module into the part
    "kernels" (one timer per dispatcher, shared by the modules holding it)."""
    import sys

    from numba.core.registry import CPUDispatcher

    timers: dict[int, object] = {}
    patches = []
    for name, mod in list(sys.modules.items()):
        if not name.startswith("smfbench") or mod is None:
            continue
        for attr, value in list(vars(mod).items()):
            if isinstance(value, CPUDispatcher):
                timer = timers.setdefault(id(value), led.wrap("kernels", value))
                patches.append((mod, attr, timer))
    return patches


@contextmanager
def _patched(patches: list[tuple[object, str, object]]):
    """Set each (owner, attribute, value) for the block, then put the originals back."""
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in patches]
    try:
        for owner, name, value in patches:
            setattr(owner, name, value)
        yield
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)


def _instrumented(led: Ledger):
    """The patches that route the episode's parts through the ledger."""
    from smfbench.mpc import sqp
    from smfbench.sim import motion, planner, scenes
    from smfbench.studies import episode as ep

    def make_estimator(*args, **kwargs):
        est = ep_make_estimator(*args, **kwargs)
        for name in ("predict", "update"):
            led.wrap_method(est, name, "estimator")
        if hasattr(est, "contains"):
            led.wrap_method(est, "contains", "containment")
        return est

    def make_solver(*args, **kwargs):
        solver = ep_make_solver(*args, **kwargs)
        led.wrap_method(solver, "control", "linearise")
        for name, part in (
            ("stage_shapes", "lin_margins"),
            ("stage_generators", "lin_margins"),
            ("_assemble", "lin_assembly"),
            ("_frozen_step_qp", "lin_fused"),
        ):
            if hasattr(solver, name):
                led.wrap_method(solver, name, part)
        backend = getattr(solver, "backend", None)
        if backend is not None:
            led.wrap_method(backend, "solve", "qp")
            if hasattr(backend, "condensed"):  # DAQP's condensing, inside its solve
                led.wrap_method(backend, "condensed", "lin_condense")
        return solver

    def make_safety_filter(*args, **kwargs):
        sf = ep_make_safety_filter(*args, **kwargs)
        if sf is not None:
            led.wrap_method(sf, "filter", "safety")
        return sf

    ep_make_estimator, ep_make_solver = ep.make_estimator, ep.make_solver
    ep_make_safety_filter = ep.make_safety_filter
    w = led.wrap
    return [
        (scenes, "plan", w("astar", scenes.plan)),
        (ep, "trial_scene", w("scene", ep.trial_scene)),
        (ep, "make_estimator", w("objects", make_estimator)),
        (ep, "make_solver", w("objects", make_solver)),
        (ep, "make_safety_filter", w("objects", make_safety_filter)),
        (ep, "estimate_set", w("safety", ep.estimate_set)),  # the set handed to the filter
        (ep, "draw_trial_noise", w("plant", ep.draw_trial_noise)),
        (ep, "adversarial_error", w("plant", ep.adversarial_error)),
        (ep, "_PLANT_STEP", w("plant", ep._PLANT_STEP)),
        (motion, "step", w("plant", motion.step)),
        (sqp.kernels, "rollout_linearise", w("lin_rollout", sqp.kernels.rollout_linearise)),
        (ep, "_log_state", w("recording", ep._log_state)),
        (ep, "_record", w("recording", ep._record)),
        (ep, "_safety_columns", w("recording", ep._safety_columns)),
        (planner.ReferencePath, "project", w("reference", planner.ReferencePath.project)),
        (planner.ReferencePath, "horizon", w("reference", planner.ReferencePath.horizon)),
        (planner.ReferencePath, "track", w("reference", planner.ReferencePath.track)),
    ]


def run(episodes: int) -> dict:
    """Trials 0..episodes-1 of configs/map_safety.yaml (map_random's scenes and noise) for each
    controller of CONTROLLERS, QP by daqp (as `make map-random`) when installed, 1 process."""
    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve_all
    from smfbench.studies import episode as ep

    cfg0 = load_navigation(CONFIGS / "map_safety.yaml")
    qp = "daqp" if "daqp" in installed_direct_backends() else "osqp"
    cfg = cfg0.model_copy(
        update={
            "controllers": list(CONTROLLERS),
            "mpc": cfg0.mpc.model_copy(update={"qp_solver": qp}),
        }
    )
    ctrls = resolve_all(cfg)
    n = len(ctrls)
    scene_s = astar_s = 0.0
    plain = defaultdict(float)
    own: dict[str, dict[str, float]] = {c.name: defaultdict(float) for c in ctrls}
    total = defaultdict(float)
    cpu = defaultdict(float)  # the instrumented episodes' CPU time (below 1x wall: preempted)
    steps = defaultdict(int)
    kernels = defaultdict(float)  # the compiled kernels' time (the third run)
    tcfg, path, _ = ep.trial_scene(cfg, 0)
    for ctrl in ctrls:  # warm-up, not counted: kernels loaded, first-call costs paid
        ep.run_episode(tcfg, ctrl, 0, path)
    for trial in range(episodes):
        tcfg, path, _ = ep.trial_scene(cfg, trial)
        for ctrl in ctrls:  # plain: the episode's wall time with nothing wrapped
            t0 = time.perf_counter()
            ep.run_episode(tcfg, ctrl, trial, path)
            plain[ctrl.name] += time.perf_counter() - t0
        led = Ledger()
        with _patched(_instrumented(led)):
            tcfg, path, _ = ep.trial_scene(cfg, trial)
            setup = dict(led.own_s)
            scene_s += setup.get("scene", 0.0)
            astar_s += setup.get("astar", 0.0)
            for ctrl in ctrls:
                led.own_s.clear()
                c0, t0 = time.thread_time(), time.perf_counter()
                _, _, log = ep.run_episode(tcfg, ctrl, trial, path)
                elapsed = time.perf_counter() - t0
                cpu[ctrl.name] += time.thread_time() - c0
                total[ctrl.name] += elapsed
                steps[ctrl.name] += len(log.solve_ms)
                for part, s in led.own_s.items():
                    own[ctrl.name][part] += s
        kled = Ledger()
        with _patched(_kernel_timers(kled)):
            tcfg, path, _ = ep.trial_scene(cfg, trial)
            trial_kernels = kled.own_s["kernels"] / n  # the A* path's, shared
            for ctrl in ctrls:
                kled.own_s.clear()
                ep.run_episode(tcfg, ctrl, trial, path)
                kernels[ctrl.name] += kled.own_s["kernels"] + trial_kernels
    rows, targets = [], []
    for ctrl in ctrls:
        name = ctrl.name
        parts = dict(own[name])
        split = {key: parts.pop(key, 0.0) for key, _ in LINEARISATION}
        parts["linearise"] = sum(split.values())
        parts["scene"] = scene_s / n
        parts["astar"] = astar_s / n
        parts["rest"] = total[name] - sum(own[name].values())
        all_in_s = total[name] + parts["scene"] + parts["astar"]
        k = max(steps[name], 1)
        all_in_ms = 1e3 * all_in_s / k
        qp_ms = 1e3 * parts.get("qp", 0.0) / k
        ratio = all_in_ms / qp_ms if qp_ms > 0 else float("nan")
        kernels_ms = 1e3 * kernels[name] / k
        floor = (qp_ms + kernels_ms) / qp_ms if qp_ms > 0 else float("nan")
        filtered = ctrl.safety != "none"
        rows.append(
            {
                "controller": name,
                "filtered": filtered,
                "steps": steps[name],
                "all_in_ms_per_step": all_in_ms,
                "qp_ms_per_step": qp_ms,
                "all_in_over_qp": ratio,
                "kernels_ms_per_step": kernels_ms,
                "floor_over_qp": floor,
                "instrumented_over_plain": total[name] / plain[name],
                "cpu_over_wall": cpu[name] / total[name],
                "share": {key: parts.get(key, 0.0) / all_in_s for key, _ in PARTS},
                "linearisation_share": {key: split[key] / all_in_s for key, _ in LINEARISATION},
            }
        )
        limit = ALL_IN_QP_TARGET_FILTERED if filtered else ALL_IN_QP_TARGET
        targets.append(
            target(f"{name}: all-in time per control step / its QP's (episode)", ratio, limit)
        )
    return {
        "episodes": episodes,
        "qp": qp,
        "noise": cfg.noise.measurement.type,
        "controllers": n,
        "parts": [list(p) for p in PARTS],
        "linearisation_parts": [list(p) for p in LINEARISATION],
        "scene_ms_per_trial": 1e3 * scene_s / max(episodes, 1),
        "astar_ms_per_trial": 1e3 * astar_s / max(episodes, 1),
        "rows": rows,
        "targets": targets,
    }
