"""The SQP step's QP values built in one compiled call, for a process whose numpy computes its
float64 functions as libm does (the portable arithmetic, smfbench/arithmetic.py).

SQPController.control builds a step's QP through seven kernels with numpy between them: the
tangent of the held steering before the rollout, the arctan2 of the stages' ellipse axes and
the two powers of the risk term (kernels.risk_prepare), each an ulp off libm's on an AVX-512
processor's own dispatch (SVML). Where numpy's are libm's, those calls can be the kernels' own
(math.tan, math.atan2, math.pow: the same bits, tests/test_fused.py), and the whole build, from
the nominal inputs to the QP values in COO order, is one call: the same operations in the same
order as the seven kernels (it calls them), without the Python between them.

It covers the frozen set's step (propagation: frozen) of an ellipsoid or covariance shape: the
paper's SMF-MPC, UKF-MPC and R-MPC. A zonotope's generators, the tube, the walls and the
open-loop propagation keep the kernels one by one.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smfbench import ARITHMETIC
from smfbench.estimators.kernels import _NJIT
from smfbench.mpc.kernels import (
    Linearisation,
    MarginInputs,
    QPTemplate,
    RiskInputs,
    assemble,
    reference_about,
    risk_clearances,
    risk_geometry,
    rollout_linearise,
)

# whether SQPController builds a frozen step's QP here: only where numpy's float64 functions
# are libm's (a test or a benchmark may switch it off to compare the two builds)
ENABLED = ARITHMETIC == "portable"


@njit(inline="always", **_NJIT)
def numpy_power(x: float, g: float) -> float:
    """x ** g as numpy computes it for an array and a float exponent: its fast paths for 2,
    0.5 and -1 (square, sqrt, reciprocal), else pow (libm's, in a portable process)."""
    if g == 2.0:
        return x * x
    if g == 0.5:
        return math.sqrt(x)
    if g == -1.0:
        return 1.0 / x
    return math.pow(x, g)


@njit(**_NJIT)
def frozen_step_qp(
    x0: np.ndarray,
    u_red: np.ndarray,
    u_of_stage: np.ndarray,
    P_est: np.ndarray,
    u_prev: np.ndarray,
    ref: np.ndarray,
    tpl: QPTemplate,
    scalars: np.ndarray,
    margin_mode: int,
    risk_on: bool,
    risk_obstacles: np.ndarray,
    finish_args: np.ndarray,
    no_G: np.ndarray,
) -> tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]:
    """One SQP iteration's QP from the estimate x0 (4,) with the frozen shape P_est (4, 4), the
    reduced plan u_red (Nc, 2) held by u_of_stage (N,), the last input u_prev (2,) and the
    reference ref (N, 4): (x_nom (N + 1, 4), A (N, 4, 4), P_pos (N, 2, 2), Pv, q, Av, lo, hi).

    scalars = [dt, wheelbase, margin value, v_min, v_max, r_vehicle, risk weight, risk gamma,
    risk eps]. As SQPController.control then _assemble compute them: u_nom = u_red[u_of_stage],
    rollout_linearise with tan(u_nom[:, 0]), every stage's position shape P_est[:2, :2],
    reference_about, risk_prepare (risk_geometry, arctan2, risk_clearances, w V^gamma and
    sc3 = bases^3) and assemble."""
    dt, wheelbase, margin_value, v_min, v_max = (
        scalars[0],
        scalars[1],
        scalars[2],
        scalars[3],
        scalars[4],
    )
    r_vehicle, weight, gamma, eps = scalars[5], scalars[6], scalars[7], scalars[8]
    N = u_of_stage.shape[0]
    u_nom = np.empty((N, 2))
    tan_u = np.empty(N)
    for k in range(N):
        u_nom[k, 0] = u_red[u_of_stage[k], 0]
        u_nom[k, 1] = u_red[u_of_stage[k], 1]
        tan_u[k] = math.tan(u_nom[k, 0])
    x_nom, A, B = rollout_linearise(x0, u_nom, tan_u, dt, wheelbase)
    P_pos = np.empty((N, 2, 2))
    for k in range(N):
        for i in range(2):
            for j in range(2):
                P_pos[k, i, j] = P_est[i, j]
    ref_k = reference_about(ref, x_nom)
    if risk_on:
        points = np.empty((N, 2))
        for k in range(N):
            points[k, 0], points[k, 1] = x_nom[k + 1, 0], x_nom[k + 1, 1]
        y, x, area = risk_geometry(P_pos)
        atan_pos = np.empty(N)
        for k in range(N):
            atan_pos[k] = math.atan2(y[k], x[k])
        dist, g, bases = risk_clearances(points, P_pos, atan_pos, risk_obstacles, r_vehicle, eps)
        K = np.empty(N)
        for k in range(N):
            K[k] = weight * numpy_power(area[k], gamma)
        sc3 = np.empty(bases.shape[0])
        for i in range(bases.shape[0]):
            sc3[i] = math.pow(bases[i], 3.0)  # numpy's ** 3: pow
    else:
        dist, g = np.zeros(0), np.zeros((0, 2))
        K, sc3 = np.zeros(0), np.zeros(0)
    speed = np.empty(3)
    speed[0], speed[1], speed[2] = x0[3], v_min, v_max
    lin = Linearisation(ref_k, x_nom, u_nom, A, B, u_prev, speed)
    margin = MarginInputs(margin_mode, margin_value, P_pos, no_G)
    rk = RiskInputs(risk_on, dist, g, K, sc3, finish_args)
    Pv, q, Av, lo, hi = assemble(tpl, lin, margin, rk)
    return x_nom, A, P_pos, Pv, q, Av, lo, hi
