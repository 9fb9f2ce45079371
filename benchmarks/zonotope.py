"""Zonotopic SMF: tightness vs time per order and reduction, against the ellipsoid SMF and the UKF.

Usage: python benchmarks/zonotope.py [--trials N] [--noise uniform] [--orders 2,3,4,6,8]
       [--zonoopt]
Runs the filter study's manoeuvre on pre-drawn noise (common random numbers: every filter sees
trial i's noise) and prints a markdown table: mean interval-hull half-width in px and py,
position RMSE, true-state containment and the time of one predict + update (containment checks
not timed). With --zonoopt it also times the ZonoOpt package's operations against ours.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smfbench.config import load_filter  # noqa: E402
from smfbench.estimators.factory import make_estimator  # noqa: E402
from smfbench.sim.noise import draw_trial_noise  # noqa: E402
from smfbench.store.metrics import error_summary, estimation_errors  # noqa: E402
from smfbench.studies.filter_study import (  # noqa: E402
    channels_for,
    open_loop_inputs,
    simulate_truth,
)


def run(cfg, kind, smf, noise, trials):
    """Mean half-widths, RMSE, containment and us per predict+update over trials."""
    proc, meas = channels_for(cfg, noise)
    u = open_loop_inputs(cfg)
    hw, rmse, inside, us = [], [], [], []
    for trial in range(trials):
        w, e = draw_trial_noise(proc, meas, cfg.seed, trial, cfg.steps)
        truth, y = simulate_truth(np.asarray(cfg.start, float), u, w, e, cfg.model.dt, 0.5)
        est = make_estimator(kind, y[0], cfg.model, proc, meas, smf, cfg.ukf)
        centers = np.empty((cfg.steps, 4))
        elapsed = 0.0
        for k in range(cfg.steps):
            t0 = time.perf_counter()
            est.predict(u[k])
            est.update(y[k + 1])
            elapsed += time.perf_counter() - t0
            centers[k] = est.center
            if kind == "smf":
                lo, hi = est.interval_hull()
                hw.append(0.5 * (hi[:2] - lo[:2]))
                inside.append(est.contains(truth[k + 1]))
        us.append(1e6 * elapsed / cfg.steps)
        rmse.append(error_summary(estimation_errors(truth[1:], centers))["rmse_pos"])
    h = np.mean(hw, axis=0) if hw else [np.nan, np.nan]
    cont = 100.0 * np.mean(inside) if inside else np.nan
    return h[0], h[1], float(np.mean(rmse)), cont, float(np.median(us))


def bench_zonoopt(lines: list[str]) -> None:
    """ZonoOpt vs numpy: support function, map + sum, and a strip cut, per call."""
    import scipy.sparse as sp
    import zonoopt as zo

    from smfbench.sets import zonotope as zono

    rng = np.random.default_rng(0)
    c, G = rng.normal(size=4), rng.normal(size=(4, 12))
    A, ell = rng.normal(size=(4, 4)), rng.normal(size=4)
    h = np.eye(4)[0]
    z = zo.Zono(sp.csc_matrix(G), c)

    def per_call(fn, n=500):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        return 1e6 * (time.perf_counter() - t0) / n

    H, b = sp.csc_matrix(h[None, :]), np.array([c[0] + 0.1])

    def cut():
        return zo.halfspace_intersection(z, H, b)

    cz = cut()
    lines += [
        "",
        "| operation (4-D, 12 generators) | ZonoOpt [us] | numpy [us] | agree |",
        "|---|---|---|---|",
        f"| support function | {per_call(lambda: z.support(ell)):.1f} | "
        f"{per_call(lambda: zono.support(c, G, ell)):.1f} | "
        f"{abs(z.support(ell) - zono.support(c, G, ell)) < 1e-9} |",
        f"| linear map + Minkowski sum | "
        f"{per_call(lambda: zo.minkowski_sum(zo.affine_map(z, sp.csc_matrix(A)), z)):.1f} | "
        f"{per_call(lambda: zono.minkowski_sum(*zono.linear_map(A, c, G), c, G)):.1f} | - |",
        f"| half-space / strip cut | {per_call(cut):.1f} (exact, a constrained zonotope) | "
        f"{per_call(lambda: zono.strip_intersection(c, G, h, c[0], 0.3)):.1f} (outer zonotope)"
        " | - |",
        f"| support of the cut set | {per_call(lambda: cz.support(ell), 100):.1f} (an LP/QP) | "
        f"{per_call(lambda: zono.support(c, G, ell)):.1f} | - |",
    ]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--noise", default="uniform")
    ap.add_argument("--orders", default="2,3,4,6,8")
    ap.add_argument("--zonoopt", action="store_true")
    ap.add_argument("--strip", default="hull")
    ap.add_argument("--reductions", default="girard,combastel")
    args = ap.parse_args()
    cfg = load_filter(ROOT / "configs" / "filter.yaml")
    lines = [
        f"## Zonotopic SMF: order vs tightness and time ({args.noise} noise, "
        f"{args.trials} trials x {cfg.steps} steps, strip gain {args.strip}, 1 process)",
        "",
        "| filter | order | reduction | half-width px [m] | half-width py [m] | RMSE pos [m] |"
        " contained [%] | predict+update median [us] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rows = [("smf", "ellipsoid", None, None), ("ukf", "-", None, None)]
    for order in (float(o) for o in args.orders.split(",")):
        for red in args.reductions.split(","):
            rows.append(("smf", "zonotope", order, red))
    for kind, rep, order, red in rows:
        upd = {"representation": rep if rep != "-" else "ellipsoid"}
        if order is not None:
            upd.update(zonotope_order=order, zonotope_reduction=red, zonotope_strip=args.strip)
        smf = cfg.smf.model_copy(update=upd)
        hx, hy, rmse, cont, us = run(cfg, kind, smf, args.noise, args.trials)
        name = "ukf" if kind == "ukf" else f"smf ({rep})"
        lines.append(
            f"| {name} | {order if order else '-'} | {red or '-'} | {hx:.4f} | {hy:.4f} | "
            f"{rmse:.4f} | {cont:.1f} | {us:.0f} |"
        )
    if args.zonoopt:
        bench_zonoopt(lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
