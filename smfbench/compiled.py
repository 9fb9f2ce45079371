"""Compile (or load from numba's cache) every numba kernel once, in this process.

The kernels (smfbench/estimators/kernels.py, smfbench/mpc/kernels.py, smfbench/sim/kernels.py)
compile on first call and cache to __pycache__. Each compiles to one signature, so processes
compiling at once only ever write the same cache files (atomically); warming up first (the
Makefile's install step, the test session before its xdist workers start) just avoids paying the
compile time in every process.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import numpy as np

_LOADED: set[str] = set()
_PACKAGE = Path(__file__).resolve().parent
KERNEL_SOURCES = (
    "estimators/kernels.py",
    "estimators/zkernels.py",
    "mpc/condensed.py",
    "mpc/kernels.py",
    "mpc/zkernels.py",
    "mpc/skernels.py",
    "sim/kernels.py",
)
_STAMP = _PACKAGE / "__pycache__" / "numba_kernels.sha256"


def refresh_cache() -> bool:
    """Drop numba's cached kernels if any kernel source changed since they were compiled.

    numba invalidates a cached function when its own file changes, not when a kernel it calls
    from another file does (mpc/zkernels.py inlines estimators/kernels.py): a stale entry would
    silently run the old code. Called where one process runs before any worker (the install
    step, the test session); returns whether the cache was dropped.
    """
    digest = hashlib.sha256()
    for rel in KERNEL_SOURCES:
        digest.update(rel.encode() + b"\0" + (_PACKAGE / rel).read_bytes())
    now = digest.hexdigest()
    if _STAMP.is_file() and _STAMP.read_text().strip() == now:
        return False
    for cached in [*_PACKAGE.rglob("*.nbi"), *_PACKAGE.rglob("*.nbc")]:
        cached.unlink(missing_ok=True)
    _STAMP.parent.mkdir(exist_ok=True)
    tmp = _STAMP.with_suffix(".tmp")
    tmp.write_text(now + "\n")
    tmp.replace(_STAMP)
    return True


def ensure_loaded(mpc: bool = True) -> None:
    """warm_up once per process (the estimator kernels only unless mpc): a study calls it before
    its first timed step, so that no trial's timing includes compiling or loading the cache."""
    key = "all" if mpc else "estimators"
    if key in _LOADED or "all" in _LOADED:
        return
    warm_up(mpc)
    _LOADED.add(key)


def warm_up(mpc: bool = True) -> float:
    """Run every kernel once through the code that calls it (the MPC's too unless mpc is
    False); return the seconds it took."""
    from smfbench.config import NavigationConfig
    from smfbench.estimators import kernels as ek
    from smfbench.estimators.smf import SetMembershipFilter
    from smfbench.estimators.ukf import UnscentedKalmanFilter, bicycle_fx
    from smfbench.estimators.zsmf import ZonotopeSMF
    from smfbench.mpc import kernels as mk
    from smfbench.mpc import zkernels as zk
    from smfbench.mpc.controllers import resolve_all
    from smfbench.mpc.problem import MPCWeights, StepProblem
    from smfbench.mpc.sqp import SQPController
    from smfbench.sim.planner import ReferencePath

    t0 = time.perf_counter()
    x0 = np.array([0.0, 0.0, 0.7, 0.5])
    u = np.array([0.1, 0.2])
    b_w, b_e = np.array([0.01, 0.01, 0.005, 0.02]), np.array([0.1, 0.1, 0.05, 0.1])
    for minkowski in ("volume", "trace"):
        f = SetMembershipFilter(x0, b_w, b_e, 0.1, 0.5, minkowski=minkowski)
        f.predict(u)
        f.update(x0 + 0.01)
    g = UnscentedKalmanFilter(
        x0, np.diag(b_w**2), np.diag(b_e**2), bicycle_fx(0.1, 0.5), gate_prob=0.99
    )
    g.predict(u)
    g.update(x0 + 0.01)
    ek.cholesky_jitter(np.diag(b_w))
    z = ZonotopeSMF(x0, b_w, b_e, 0.1, 0.5)  # estimators/zkernels.py
    z.predict(u)
    z.update(x0 + 0.01)
    path = ReferencePath(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]))
    path.horizon(0.1, 20, 0.1, 0.8, 0.5, 0.2)  # sim/kernels.py
    path.project(x0[:2], 0.1)
    if not mpc:
        return time.perf_counter() - t0
    cfg = NavigationConfig()
    w = MPCWeights.from_config(cfg)
    obs = np.asarray(cfg.scene.obstacles, float)
    P = np.diag([0.02, 0.02, 0.004, 0.01])
    for ctrl in resolve_all(cfg):
        sq = SQPController(w, ctrl, obs, cfg.mpc, b_w, np.diag(b_w**2))
        u_red = np.zeros((w.Nc, 2))
        pb = StepProblem(w, ctrl, x0, np.zeros(2), np.zeros((w.N, 4)), obs, None)
        u_nom = u_red[sq.st.u_of_stage]
        x_nom, A, B = mk.rollout_linearise(x0, u_nom, np.tan(u_nom[:, 0]), w.dt, w.wheelbase)
        pb.P_pos = sq.stage_shapes(P, x_nom, A)
        qp = sq._assemble(pb, x_nom, u_red, A, B, x_nom[1:], np.zeros((w.N, 4)))
    _warm_condensed(sq.st, qp)
    mk.risk_terms(x_nom[1:, :2].copy(), pb.P_pos, obs, 0.3, 1.0, 1.0, 0.05)
    # the open-loop and zonotopic margins (mpc/zkernels.py)
    zk.propagate_smf_shapes(P, x_nom, A, b_w, w.dt)
    G0 = np.array([[0.1, 0.0, 0.02, 0.01], [0.0, 0.1, 0.01, 0.0], [0.0, 0.0, 0.05, 0.0]])
    G0 = np.vstack([G0, [0.0, 0.0, 0.0, 0.1]])
    G_pos = zk.propagate_zonotope_generators(G0, x_nom, A, b_w, w.dt)
    zk.zonotope_risk_terms(x_nom[1:, :2].copy(), G_pos, obs, 0.3, 1.0, 1.0, 0.05)
    # the safety filter's certificate (mpc/skernels.py)
    from smfbench.mpc.safety import SafetyFilter

    sf = SafetyFilter(cfg.safety, cfg.model, cfg.scene, b_w, "smf", "zonotope")
    sf.certify(x0, np.ascontiguousarray(G0), u)
    sk_sets = sf.backup_after(x0, u)
    from smfbench.mpc import skernels as sk

    sk.propagate_sets(
        x0, np.ascontiguousarray(G0), sk_sets, sk.SetDynamics(b_w, w.dt, w.wheelbase, 16)
    )
    return time.perf_counter() - t0


def _warm_condensed(st, qp) -> None:
    """The condensed QP's kernels (mpc/condensed.py), through the DAQP backend when daqp is
    installed, else directly."""
    from smfbench.mpc import condensed as ck
    from smfbench.mpc.dense import DAQPBackend

    be = DAQPBackend()
    try:
        be.solve(st, *qp)
    except ImportError:
        be.condensed(st, *qp)
        ck.expand_solution(be._layout_ix, be._ws, be._slack, np.zeros(st.nu))
    ck.same_weights(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1))


if __name__ == "__main__":
    dropped = refresh_cache()
    print(f"numba kernels ready in {warm_up():.1f} s" + (" (cache rebuilt)" if dropped else ""))
