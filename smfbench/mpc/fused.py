"""The SQP step's QP values built in one compiled call, for a process whose numpy computes its
float64 functions as libm does (the portable arithmetic, smfbench/arithmetic.py).

SQPController.control builds a step's QP through seven kernels with numpy between them: the
tangent of the held steering before the rollout, the arctan2 of the stages' ellipse axes and
the two powers of the risk term (kernels.risk_prepare), each an ulp off libm's on an AVX-512
processor's own dispatch (SVML). Where numpy's are libm's, those calls can be the kernels' own
(math.tan, math.atan2, math.pow: the same bits, tests/test_fused.py), and the whole build, from
the nominal inputs to the QP values in COO order, is one call: the same operations in the same
order as the seven kernels (it calls them), without the Python between them.

It covers the frozen set's step (propagation: frozen): of an ellipsoid or covariance shape
(the paper's SMF-MPC, UKF-MPC and R-MPC), of a zonotope's generators (the zonotopic SMF-MPC)
and of the tube (margin: tube, its propagation and input rows). The open-loop propagation keeps
the kernels one by one.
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
    all_finite,
    assemble,
    clamped_bases,
    reference_about,
    risk_clearances,
    risk_geometry,
    rollout_linearise,
)
from smfbench.mpc.tube import InputRows, TubeGains, tube_input_rows, tube_stage_generators
from smfbench.mpc.zkernels import held_stages, upper_halves, zonotope_areas, zonotope_clearances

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


@njit(inline="always", **_NJIT)
def _nominal(
    x0: np.ndarray,
    u_red: np.ndarray,
    u_of_stage: np.ndarray,
    P_est: np.ndarray,
    ref: np.ndarray,
    dt: float,
    wheelbase: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """u_nom = u_red[u_of_stage] (N, 2), then rollout_linearise with tan(u_nom[:, 0]): x_nom,
    A, B; every stage's position shape P_est[:2, :2] (N, 2, 2) and reference_about(ref)."""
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
    return u_nom, x_nom, A, B, P_pos, reference_about(ref, x_nom)


@njit(inline="always", **_NJIT)
def _stage_points(x_nom: np.ndarray) -> np.ndarray:
    """The stages' nominal positions x_nom[1:, :2] (N, 2), C-contiguous."""
    N = x_nom.shape[0] - 1
    points = np.empty((N, 2))
    for k in range(N):
        points[k, 0], points[k, 1] = x_nom[k + 1, 0], x_nom[k + 1, 1]
    return points


@njit(inline="always", **_NJIT)
def _cubes(bases: np.ndarray) -> np.ndarray:
    """bases ** 3 (numpy's: pow)."""
    out = np.empty(bases.shape[0])
    for i in range(bases.shape[0]):
        out[i] = math.pow(bases[i], 3.0)
    return out


@njit(inline="always", **_NJIT)
def _risk_weights(area: np.ndarray, weight: float, gamma: float) -> np.ndarray:
    """K = w V^gamma (N,) of the stages' set areas V (numpy's power rule, numpy_power)."""
    K = np.empty(area.shape[0])
    for k in range(area.shape[0]):
        K[k] = weight * numpy_power(area[k], gamma)
    return K


@njit(inline="always", **_NJIT)
def _qp_values(
    tpl: QPTemplate,
    nominal: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    u_prev: np.ndarray,
    x0: np.ndarray,
    v_min: float,
    scalars: np.ndarray,
    margin_mode: int,
    G_pos: np.ndarray,
    risk: tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    finish_args: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """kernels.assemble of the step (nominal: _nominal's; speed = [v0, v_min, v_max]): Pv, q,
    Av, lo, hi."""
    u_nom, x_nom, A, B, P_pos, ref_k = nominal
    speed = np.empty(3)
    speed[0], speed[1], speed[2] = x0[3], v_min, scalars[4]
    lin = Linearisation(ref_k, x_nom, u_nom, A, B, u_prev, speed)
    margin = MarginInputs(margin_mode, scalars[2], P_pos, G_pos)
    rk = RiskInputs(risk[0], risk[1], risk[2], risk[3], risk[4], finish_args)
    return assemble(tpl, lin, margin, rk)


@njit(inline="always", **_NJIT)
def _zonotope_risk(
    risk_on: bool,
    x_nom: np.ndarray,
    G_pos: np.ndarray,
    risk_obstacles: np.ndarray,
    scalars: np.ndarray,
) -> tuple[tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray], bool]:
    """zkernels.zonotope_risk_prepare's inputs of the risk term for the stages' generators
    G_pos (N, 2, m) (held_stages, arctan2 of upper_halves, zonotope_clearances, w V^gamma,
    clamped_cubes), and whether they are all finite (SQPController._assemble's check)."""
    if not risk_on:
        return (False, np.zeros(0), np.zeros((0, 2)), np.zeros(0), np.zeros(0)), True
    r_vehicle, weight, gamma, eps = scalars[5], scalars[6], scalars[7], scalars[8]
    held = held_stages(G_pos)
    H0, H1 = upper_halves(G_pos, held)
    ang = np.empty(H0.shape)
    for f in range(H0.shape[0]):
        for j in range(H0.shape[1]):
            ang[f, j] = math.atan2(H1[f, j], H0[f, j])
    points = _stage_points(x_nom)
    dist, g = zonotope_clearances(points, G_pos, ang, risk_obstacles, held)
    K = _risk_weights(zonotope_areas(G_pos, held), weight, gamma)
    sc3 = _cubes(clamped_bases(dist, risk_obstacles, r_vehicle, eps))
    return (True, dist, g, K, sc3), all_finite(dist, g, K, sc3)


@njit(inline="always", **_NJIT)
def _ellipse_risk(
    risk_on: bool,
    x_nom: np.ndarray,
    P_pos: np.ndarray,
    risk_obstacles: np.ndarray,
    scalars: np.ndarray,
) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """kernels.risk_prepare's inputs of the risk term for the stages' ellipses P_pos (N, 2, 2)
    (risk_geometry, arctan2, risk_clearances, w V^gamma, sc3 = bases^3)."""
    if not risk_on:
        return False, np.zeros(0), np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    r_vehicle, weight, gamma, eps = scalars[5], scalars[6], scalars[7], scalars[8]
    y, x, area = risk_geometry(P_pos)
    atan_pos = np.empty(y.shape[0])
    for k in range(y.shape[0]):
        atan_pos[k] = math.atan2(y[k], x[k])
    points = _stage_points(x_nom)
    dist, g, bases = risk_clearances(points, P_pos, atan_pos, risk_obstacles, r_vehicle, eps)
    return True, dist, g, _risk_weights(area, weight, gamma), _cubes(bases)


@njit(inline="always", **_NJIT)
def _zonotope_qp_values(
    tpl: QPTemplate,
    nominal: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    u_prev: np.ndarray,
    x0: np.ndarray,
    v_min: float,
    scalars: np.ndarray,
    margin_mode: int,
    G_pos: np.ndarray,
    risk_on: bool,
    risk_obstacles: np.ndarray,
    finish_args: np.ndarray,
) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """_zonotope_risk, then _qp_values of the stages' generators G_pos: (finite, Pv, q, Av,
    lo, hi); not finite, the QP values are empty (the numpy code takes the step)."""
    risk, finite = _zonotope_risk(risk_on, nominal[1], G_pos, risk_obstacles, scalars)
    if not finite:
        z = np.zeros(0)
        return False, z, z, z, z, z
    Pv, q, Av, lo, hi = _qp_values(
        tpl, nominal, u_prev, x0, v_min, scalars, margin_mode, G_pos, risk, finish_args
    )
    return True, Pv, q, Av, lo, hi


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
    risk eps]. As SQPController.control then _assemble compute them: _nominal, then
    risk_prepare (risk_geometry, arctan2, risk_clearances, w V^gamma and sc3 = bases^3) and
    assemble."""
    nominal = _nominal(x0, u_red, u_of_stage, P_est, ref, scalars[0], scalars[1])
    x_nom, A, P_pos = nominal[1], nominal[2], nominal[4]
    risk = _ellipse_risk(risk_on, x_nom, P_pos, risk_obstacles, scalars)
    Pv, q, Av, lo, hi = _qp_values(
        tpl, nominal, u_prev, x0, scalars[3], scalars, margin_mode, no_G, risk, finish_args
    )
    return x_nom, A, P_pos, Pv, q, Av, lo, hi


@njit(**_NJIT)
def frozen_zonotope_step_qp(
    x0: np.ndarray,
    u_red: np.ndarray,
    u_of_stage: np.ndarray,
    P_est: np.ndarray,
    G_est: np.ndarray,
    u_prev: np.ndarray,
    ref: np.ndarray,
    tpl: QPTemplate,
    scalars: np.ndarray,
    margin_mode: int,
    risk_on: bool,
    risk_obstacles: np.ndarray,
    finish_args: np.ndarray,
) -> tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    bool,
]:
    """frozen_step_qp for a zonotopic set with generators G_est (4, m) (P_est its outer
    ellipsoid's shape): every stage's position generators G_est[:2] (N, 2, m), and the risk
    of zkernels.zonotope_risk_prepare (held_stages, arctan2 of upper_halves,
    zonotope_clearances, w V^gamma and clamped_cubes); margin_mode the zonotope support's when
    the margin is support. Returns (x_nom, A, P_pos, G_pos, Pv, q, Av, lo, hi, finite): finite
    False (risk inputs not all finite) means the QP values are not to be used
    (SQPController._assemble takes its numpy code then)."""
    nominal = _nominal(x0, u_red, u_of_stage, P_est, ref, scalars[0], scalars[1])
    x_nom, A, P_pos = nominal[1], nominal[2], nominal[4]
    N, m = P_pos.shape[0], G_est.shape[1]
    G_pos = np.empty((N, 2, m))
    for k in range(N):
        for i in range(2):
            for j in range(m):
                G_pos[k, i, j] = G_est[i, j]
    finite, Pv, q, Av, lo, hi = _zonotope_qp_values(
        tpl,
        nominal,
        u_prev,
        x0,
        scalars[3],
        scalars,
        margin_mode,
        G_pos,
        risk_on,
        risk_obstacles,
        finish_args,
    )
    return x_nom, A, P_pos, G_pos, Pv, q, Av, lo, hi, finite


@njit(**_NJIT)
def tube_step_qp(
    x0: np.ndarray,
    u_red: np.ndarray,
    u_of_stage: np.ndarray,
    P_est: np.ndarray,
    G_est: np.ndarray,
    u_prev: np.ndarray,
    ref: np.ndarray,
    tpl: QPTemplate,
    scalars: np.ndarray,
    margin_mode: int,
    risk_on: bool,
    risk_obstacles: np.ndarray,
    finish_args: np.ndarray,
    tube_in: tuple[np.ndarray, np.ndarray, TubeGains, int, int, float],
    rows: InputRows,
) -> tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    float,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    bool,
]:
    """frozen_zonotope_step_qp with the tube's generators (margin: tube): the stages' position
    generators and the feedback's input reach from tube.tube_stage_generators (tube_in =
    (b_meas, the process box, gains, stages, order limit, speed eps); from the weights' v_min,
    the plan's speed floor it returns), then the QP's input rows tightened by that reach
    (tube.tube_input_rows with rows, in place). Returns (x_nom, A, P_pos, G_pos, reach, v_min,
    Pv, q, Av, lo, hi, finite), as the kernels one by one give them."""
    nominal = _nominal(x0, u_red, u_of_stage, P_est, ref, scalars[0], scalars[1])
    x_nom, A, B, P_pos = nominal[1], nominal[2], nominal[3], nominal[4]
    b_meas, b_w, gains, stages, limit, speed_eps = tube_in
    G_pos, reach, v_min = tube_stage_generators(
        G_est, b_meas, x_nom, A, B, b_w, gains, stages, limit, scalars[0], scalars[3], speed_eps
    )
    finite, Pv, q, Av, lo, hi = _zonotope_qp_values(
        tpl,
        nominal,
        u_prev,
        x0,
        v_min,
        scalars,
        margin_mode,
        G_pos,
        risk_on,
        risk_obstacles,
        finish_args,
    )
    if finite:
        tube_input_rows(reach, u_prev[0], x0[3], v_min, lo, hi, rows)
    return x_nom, A, P_pos, G_pos, reach, v_min, Pv, q, Av, lo, hi, finite
