"""Section backends: every installed QP backend on the identical recorded QP sequences of the
mixed study (time, iterations, cost gap to OSQP, violation)."""

from __future__ import annotations

import time

import numpy as np

from .common import CONFIGS, DENSE_MEDIAN_MS, DENSE_P95_MS, median_p95, pct, target


def run(episodes: int) -> dict:
    """Every installed QP backend on the identical recorded QP sequences of the mixed study.

    The sequences are recorded with OSQP in the loop; each backend then solves each episode's
    sequence in order with its own fresh state (its warm or hot starts as in a study), the
    backends taking turns episode by episode in one process (interleaved QP by QP, each would
    run on caches the others had just filled) so that load drifts hit them alike. Time per
    solve is the CPU (process) time of the backend's solve() (for daqp: condensing, DAQP's
    update and solve, the states and slacks recovered), less disturbed by other processes than
    wall time (given too); the cost gap is (J - J_osqp) / max(1, |J_osqp|) on the sparse QP.
    """
    from smfbench.config import load_navigation

    cfg = load_navigation(CONFIGS / "mixed.yaml")
    seqs = record_qps(cfg, episodes)
    makers = qp_backends(cfg.mpc)
    n_qp = sum(len(s) for per in seqs.values() for s in per)
    rows, targets = [], []
    for name, per in seqs.items():
        res = {
            b: {"ms": [], "wall": [], "dq": [], "it": [], "J": [], "viol": [], "fail": 0}
            for b in makers
        }
        for seq in per:
            for b, mk in makers.items():
                be, r, zs = mk(), res[b], []
                if hasattr(be, "cpu_clock"):
                    be.cpu_clock = True  # DAQP's own part timed in CPU time
                for st, *args in seq:  # solves only: the costs after, not to stir the caches
                    c0 = time.process_time()
                    sol = be.solve(st, *args)
                    r["ms"].append(1e3 * (time.process_time() - c0))
                    r["wall"].append(sol.solve_ms)
                    r["it"].append(sol.iterations)
                    if hasattr(be, "last_solver_cpu_ms"):
                        r["dq"].append(be.last_solver_cpu_ms)
                    zs.append(sol.z if sol.found else None)
                for (st, *args), z in zip(seq, zs, strict=True):
                    J, v = _qp_cost_violation(st, z, *args) if z is not None else (np.nan, np.nan)
                    r["fail"] += z is None
                    r["J"].append(J)
                    r["viol"].append(v)
        J0 = np.asarray(res["osqp"]["J"], float)
        for b, r in res.items():
            gap = (np.asarray(r["J"], float) - J0) / np.maximum(1.0, np.abs(J0))
            ok = np.isfinite(gap)
            rows.append(
                {
                    "controller": name,
                    "backend": b,
                    "qps": len(r["ms"]),
                    "cpu_ms": median_p95(r["ms"]),
                    "daqp_cpu_ms": median_p95(r["dq"]) if r["dq"] else None,
                    "wall_ms": median_p95(r["wall"]),
                    "iterations": median_p95(r["it"]),
                    "cost_gap": [float(np.median(gap[ok])), float(np.max(gap[ok]))],
                    "max_violation": float(np.nanmax(r["viol"])),
                    "failed": int(r["fail"]),
                }
            )
            if b == "daqp":
                targets.append(
                    target(
                        f"{name}: daqp solve CPU median [ms] (backends)",
                        pct(r["ms"], 50),
                        DENSE_MEDIAN_MS,
                        "{:.3f}",
                    )
                )
                targets.append(
                    target(
                        f"{name}: daqp solve CPU p95 [ms] (backends)",
                        pct(r["ms"], 95),
                        DENSE_P95_MS,
                        "{:.3f}",
                    )
                )
    return {"episodes": episodes, "qps": n_qp, "rows": rows, "targets": targets}


def record_qps(cfg, episodes: int) -> dict[str, list[list[tuple]]]:
    """The QP sequences of closed-loop episodes (trials 0..episodes-1 of each controller, OSQP
    in the loop): per controller, per episode, every (structure, Pv, q, Av, lo, hi) in order."""
    from smfbench.mpc.controllers import resolve_all
    from smfbench.mpc.problem import MPCWeights
    from smfbench.sim.noise import channel_model
    from smfbench.studies.episode import make_solver, reference_path, run_episode

    cfg = cfg.model_copy(update={"mpc": cfg.mpc.model_copy(update={"qp_solver": "osqp"})})
    path = reference_path(cfg)
    w = MPCWeights.from_config(cfg)
    obstacles = np.asarray(cfg.scene.obstacles, float)
    proc, meas = channel_model(cfg.noise.process), channel_model(cfg.noise.measurement)
    out: dict[str, list[list[tuple]]] = {}
    for ctrl in resolve_all(cfg):
        out[ctrl.name] = []
        for trial in range(episodes):
            solver = make_solver(cfg, ctrl, w, obstacles, proc, meas)
            seq: list[tuple] = []
            real = solver.backend.solve

            def solve(st, *args, real=real, seq=seq):
                seq.append((st, *(np.array(a, copy=True) for a in args)))
                return real(st, *args)

            solver.backend.solve = solve
            run_episode(cfg, ctrl, trial, path, solver=solver)
            out[ctrl.name].append(seq)
    return out


def qp_backends(mp) -> dict:
    """Every installed backend by name: a factory of a fresh one (one per episode, as a study
    builds them): osqp and daqp direct, the other qpsolvers solvers through QpsolversBackend."""
    import qpsolvers

    from smfbench.mpc.backends import make_backend

    names = ["osqp"]
    try:
        import daqp  # noqa: F401

        names.append("daqp")
    except ImportError:
        pass
    names += sorted(set(qpsolvers.available_solvers) - {"osqp", "daqp"})
    return {n: (lambda n=n: make_backend(n, mp.eps_abs, mp.eps_rel, mp.max_iter)) for n in names}


def _qp_cost_violation(st, z, Pv, q, Av, lo, hi) -> tuple[float, float]:
    """The sparse QP's cost 1/2 z'Pz + q'z and its largest bound violation at z."""
    P = st.P.csc(Pv)
    Pz = P @ z + P.T @ z - P.diagonal() * z  # P stored upper-triangular
    Az = st.A.csc(Av) @ z
    viol = max(float(np.max(lo - Az)), float(np.max(Az - hi)), 0.0)
    return 0.5 * float(z @ Pz) + float(q @ z), viol
