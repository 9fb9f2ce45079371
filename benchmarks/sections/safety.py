"""Section safety: time per control step of each filtered controller against its unfiltered
self, with OSQP and with DAQP (the stored maps with filtered controllers solve with DAQP)."""

from __future__ import annotations

import numpy as np

from .common import CONFIGS, SAFETY_RATIO_TARGET, median_p95, pct, target

PAIRS = (
    ("smf_zono_mpc", "smf_zono_mpc_safe"),
    ("smf_mpc", "smf_mpc_safe"),
    ("ukf_mpc", "ukf_mpc_safe"),
)


def run(episodes: int) -> dict:
    """Trials 0..episodes-1 of map_random's scenes at bias x1 (the cell where the filter
    overrides), per QP backend."""
    tables, targets = [], []
    for qp in ("osqp", "daqp"):
        rows, tg = step_times(episodes, qp, PAIRS, "safety", SAFETY_RATIO_TARGET)
        tables.append({"qp": qp, "rows": rows})
        targets += tg
    return {
        "episodes": episodes,
        "repeats": REPEATS,
        "interleaved": True,
        "tables": tables,
        "targets": targets,
    }


REPEATS = 5  # each episode run this often; a step's time is its fastest run


def step_times(
    episodes: int,
    qp: str,
    pairs,
    label: str,
    limit: float | None,
    repeats: int = REPEATS,
    specs: dict | None = None,
) -> tuple[list[dict], list[dict]]:
    """Rows (whole step median / p95 per controller, ratio to its pair's first) and one target
    per pair (second / first <= limit; none if limit is None) on map_random's scenes at bias x1
    with QP backend qp. specs: the controller spec of a name that is no preset.

    The pair's two controllers take turns, run by run: each trial's episode of the one, then
    of the other, `repeats` times. An episode is the same computation every time (bit for bit),
    so each step's fastest run is its time with the least of what a loaded machine adds
    (preemption, another process's caches), and a load that comes and goes for seconds falls
    on both controllers alike."""
    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve
    from smfbench.studies.episode import run_episode, trial_scene

    cfg = load_navigation(
        CONFIGS / "map_random.yaml", ["noise.measurement.type=bias", f"mpc.qp_solver={qp}"]
    )
    rows, targets = [], []
    for first, second in pairs:
        total: dict[str, list[float]] = {first: [], second: []}
        filt: dict[str, list[float]] = {first: [], second: []}
        for trial in range(episodes):
            tcfg, tpath, _ = trial_scene(cfg, trial)
            runs: dict[str, list] = {first: [], second: []}
            fruns: dict[str, list] = {first: [], second: []}
            for _ in range(repeats):
                for name in (first, second):
                    ctrl = resolve((specs or {}).get(name, name), tcfg)
                    _, _, log = run_episode(tcfg, ctrl, trial, tpath)
                    n = len(log.solve_ms)
                    step = sum(
                        np.asarray(v, float) for v in (log.est_ms[:n], log.build_ms, log.solve_ms)
                    )
                    sf = np.asarray(log.safety_ms, float) if log.safety_ms else None
                    runs[name].append(step + sf if sf is not None else step)
                    if sf is not None:
                        fruns[name].append(sf)
            for name in (first, second):
                total[name] += np.min(runs[name], axis=0).tolist()
                if fruns[name]:
                    filt[name] += np.min(fruns[name], axis=0).tolist()
        medians = {name: pct(total[name], 50) for name in (first, second)}
        for name in (first, second):
            rows.append(
                {
                    "controller": name,
                    "variant": name == second,
                    "steps": len(total[name]),
                    "step_ms": median_p95(total[name]),
                    "filter_ms": median_p95(filt[name]) if filt[name] else None,
                    "ratio": medians[name] / medians[first],
                }
            )
        if limit is None:
            continue
        targets.append(
            target(
                f"{second}: time per control step / {first}'s ({label}, {qp})",
                medians[second] / medians[first],
                limit,
            )
        )
    return rows, targets
