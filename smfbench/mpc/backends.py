"""The QP backend an MPC step solves with, by name: OSQP (mpc/qp.py), DAQP on the condensed QP
(mpc/dense.py) or any qpsolvers solver."""

from __future__ import annotations

from smfbench.mpc.dense import DAQPBackend
from smfbench.mpc.qp import OSQPBackend, QpsolversBackend, check_qp_solver


def make_backend(name: str, eps_abs: float, eps_rel: float, max_iter: int):
    """OSQP (direct, set up once), DAQP on the condensed QP (mpc/dense.py, hot-started) or a
    qpsolvers solver by name (a fresh sparse solve each time)."""
    if name == "osqp":
        return OSQPBackend(eps_abs, eps_rel, max_iter)
    if name == "daqp":
        check_qp_solver(name)
        return DAQPBackend(iter_limit=max_iter)
    return QpsolversBackend(name, eps_abs, eps_rel)
