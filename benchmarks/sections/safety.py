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
    return {"episodes": episodes, "tables": tables, "targets": targets}


def step_times(
    episodes: int, qp: str, pairs, label: str, limit: float
) -> tuple[list[dict], list[dict]]:
    """Rows (whole step median / p95 per controller, ratio to its pair's first) and one target
    per pair (second / first <= limit) on map_random's scenes at bias x1 with QP backend qp."""
    from smfbench.config import load_navigation
    from smfbench.mpc.controllers import resolve
    from smfbench.studies.episode import run_episode, trial_scene

    cfg = load_navigation(
        CONFIGS / "map_random.yaml", ["noise.measurement.type=bias", f"mpc.qp_solver={qp}"]
    )
    rows, targets = [], []
    for first, second in pairs:
        medians = {}
        for name in (first, second):
            total, filt = [], []
            for trial in range(episodes):
                tcfg, tpath, _ = trial_scene(cfg, trial)
                _, _, log = run_episode(tcfg, resolve(name, tcfg), trial, tpath)
                n = len(log.solve_ms)
                parts = [np.asarray(v, float) for v in (log.est_ms[:n], log.build_ms, log.solve_ms)]
                step = parts[0] + parts[1] + parts[2]
                if log.safety_ms:
                    sf = np.asarray(log.safety_ms, float)
                    step = step + sf
                    filt += sf.tolist()
                total += step.tolist()
            medians[name] = pct(total, 50)
            rows.append(
                {
                    "controller": name,
                    "variant": name == second,
                    "steps": len(total),
                    "step_ms": median_p95(total),
                    "filter_ms": median_p95(filt) if filt else None,
                    "ratio": medians[name] / medians[first],
                }
            )
        targets.append(
            target(
                f"{second}: time per control step / {first}'s ({label}, {qp})",
                medians[second] / medians[first],
                limit,
            )
        )
    return rows, targets
