"""Section hotspots: each optimised hot spot against its reference (old) implementation in
tests/reference_impl.py, on the inputs a control step gives them, in one process."""

from __future__ import annotations

import numpy as np

from .common import CONFIGS, best_us, reference_impl


def run() -> dict:
    """Best of 5 of 200 calls each, reference and new; `rows` is None without the references."""
    cases = _hotspot_cases()
    if cases is None:
        return {"rows": None, "targets": []}
    rows = []
    for name, new, old in cases:
        t_old, t_new = best_us(old, 200), best_us(new, 200)
        rows.append({"function": name, "reference_us": t_old, "new_us": t_new})
    return {"rows": rows, "targets": []}


def _hotspot_cases():
    """(name, new function, reference function) on the inputs a control step gives them."""
    ref = reference_impl()
    if ref is None:
        return None
    from smfbench.config import load_navigation
    from smfbench.estimators.smf import SetMembershipFilter
    from smfbench.mpc import margins
    from smfbench.mpc.controllers import resolve_all
    from smfbench.mpc.problem import MPCWeights, StepProblem
    from smfbench.sets import ellipsoid as ell
    from smfbench.sim.model import remainder_bound
    from smfbench.sim.noise import channel_model
    from smfbench.studies.episode import reference_path

    cfg = load_navigation(CONFIGS / "mixed.yaml")
    path = reference_path(cfg)
    w = MPCWeights.from_config(cfg)
    ctrl = resolve_all(cfg)[0]
    obs = np.asarray(cfg.scene.obstacles, float)
    rng = np.random.default_rng(0)
    x0 = np.array([2.0, 1.2, 0.6, 1.0])
    u_red = np.column_stack([rng.uniform(-0.2, 0.2, w.Nc), rng.uniform(-0.5, 0.5, w.Nc)])
    pb = StepProblem(w, ctrl, x0, np.zeros(2), np.zeros((w.N, 4)), obs, None)
    pts = pb.rollout(u_red)[1:, :2]
    P_pos = np.broadcast_to(np.diag([0.02, 0.01]) + 0.004, (w.N, 2, 2)).copy()
    P = np.diag([0.02, 0.02, 0.004, 0.01]) + 0.001
    F = np.eye(4)
    F[0, 2], F[1, 2], F[0, 3], F[1, 3] = -0.07, 0.07, 0.07, 0.07
    P_lin = F @ P @ F.T
    D = ell.box_outer_shape(remainder_bound(x0, P, w.dt))
    Qb = ell.box_outer_shape(np.array([0.01, 0.01, 0.005, 0.02]))
    y = x0 + np.array([0.05, -0.03, 0.01, 0.02])

    def smf_update(impl):
        def run():
            f = SetMembershipFilter(x0, [0.01, 0.01, 0.005, 0.02], [0.1, 0.1, 0.05, 0.1], 0.1, 0.5)
            f.shape = P.copy()
            if impl is None:
                f.update(y)
            else:
                impl(f, y)

        return run

    c = np.repeat(pts, len(obs), 0)
    o = np.tile(obs[:, :2], (w.N, 1))
    Pr = np.repeat(P_pos, len(obs), 0)
    rargs = (pts, P_pos, obs, w.r_vehicle, 1.0, 1.0, 0.05)
    hargs = (1.3, w.N, w.dt, cfg.mpc.v_ref, cfg.mpc.decel, 0.7)
    path_end = (path.length - 0.9, *hargs[1:])
    # the QP build of perf3 (against the perf2 versions): smf_mpc's step at the same plan
    from smfbench.mpc.sqp import SQPController, linearise

    proc = channel_model(cfg.noise.process)
    sq = SQPController(w, ctrl, obs, cfg.mpc, proc.b, proc.covariance())
    x_nom = pb.rollout(u_red)
    u_nom = pb.expand(u_red)
    A, B, f_nom = linearise(x_nom, u_nom, w.dt, w.wheelbase)
    pb.P_pos = sq.stage_shapes(P, x_nom, A)
    ref_k = np.column_stack([pts, np.zeros((w.N, 2))])
    aargs = (pb, x_nom, u_red, A, B, f_nom, ref_k)
    return [
        (
            "risk_terms (perf3 against perf2)",
            lambda: margins.risk_terms(*rargs),
            lambda: ref.risk_terms_perf2(*rargs),
        ),
        (
            "linearise (20 stages)",
            lambda: linearise(x_nom, u_nom, w.dt, w.wheelbase),
            lambda: ref.linearise(x_nom, u_nom, w.dt, w.wheelbase),
        ),
        (
            "SQPController._assemble, smf_mpc (perf3 against perf2)",
            lambda: sq._assemble_numpy(*aargs),
            lambda: ref.assemble_perf2(sq, *aargs),
        ),
        (
            "batch_ellipse_distance (100 points)",
            lambda: margins.batch_ellipse_distance(o, c, Pr),
            lambda: ref.batch_ellipse_distance(o, c, Pr),
        ),
        (
            "risk_terms (20 stages x 5 obstacles)",
            lambda: margins.risk_terms(*rargs),
            lambda: ref.risk_terms(*rargs),
        ),
        (
            "minkowski_sum volume, (F P F') + D (rank 2)",
            lambda: ell.minkowski_sum_diag(P_lin, np.diag(D)),
            lambda: ref.minkowski_sum(P_lin, D),
        ),
        (
            "minkowski_sum volume, P + Q_box (rank 4)",
            lambda: ell.minkowski_sum_diag(P_lin, np.diag(Qb)),
            lambda: ref.minkowski_sum(P_lin, Qb),
        ),
        (
            "ReferencePath.horizon (cruise)",
            lambda: path.horizon(*hargs),
            lambda: ref.horizon(path, *hargs),
        ),
        (
            "ReferencePath.horizon (tapering)",
            lambda: path.horizon(*path_end),
            lambda: ref.horizon(path, *path_end),
        ),
        ("StepProblem.rollout", lambda: pb.rollout(u_red), lambda: ref.rollout(pb, u_red)),
        (
            "remainder_bound",
            lambda: remainder_bound(x0, P, w.dt),
            lambda: ref.remainder_bound(x0, P, w.dt),
        ),
        ("SMF update (4 strips)", smf_update(None), smf_update(ref.smf_update)),
    ]
