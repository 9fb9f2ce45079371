"""The tube of a set-based MPC (`margin: tube`, docs/tube.md): per stage, the zonotope the truth
lies in around the plan, whose position support tightens that stage's constraints.

Stage 1 is rigorous: R_1 = f(X_k, u_0) (+) W, the zonotopic SMF's own time update of its set X_k
(a first-order map about the centre, the Euler step's remainder over the set's box, the process
box). Its position part does not depend on u_0 (the step moves the position by dt v (cos, sin)),
so it holds for whatever input the QP picks.

Stages 2..j* are for liveness, not proofs: the gap D = truth - plan under an ancillary feedback
u = u_plan + K (x_hat - x_plan) evolves as
    D_{j+1} = (A_j + B_j K_j) D_j (+) (-B_j K_j) E (+) W (+) box(rho_j),
with (A_j, B_j) the SQP linearisation, E the estimation error future measurements allow (the
set's interval hull clipped to the measurement strips) and rho_j the remainder over D_j's box
about the nominal state. The receding-horizon controller never applies this feedback, so these
stages size a margin; they bound nothing. After j* the tube is held (D_j = D_{j*}).

K_j acts in the vehicle frame at the nominal heading: the acceleration on the speed and the
along-track error, the steering on the heading error (the lateral error then grows linearly,
not quadratically, with the heading held).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from smfbench.estimators.kernels import _NJIT
from smfbench.estimators.zkernels import (
    _box_generators,
    _pairwise_sum,
    _row_abs_sums,
    reduce_girard,
    remainder_bound_box,
)
from smfbench.mpc.zkernels import _same_stage


class TubeGains(NamedTuple):
    """The ancillary feedback: a = -(k_v e_v + k_s e_along), delta = -k_theta e_theta."""

    k_v: float = 1.0  # 1/s on the speed error
    k_s: float = 0.5  # 1/s^2 on the along-track error
    k_theta: float = 0.5  # rad per rad of heading error


@njit(**_NJIT)
def feedback_gain(theta: float, gains: TubeGains) -> np.ndarray:
    """K (2, 4): [delta, a] from the state error [px, py, theta, v] at heading theta."""
    K = np.zeros((2, 4))
    K[0, 2] = -gains.k_theta
    K[1, 0] = -gains.k_s * math.cos(theta)
    K[1, 1] = -gains.k_s * math.sin(theta)
    K[1, 3] = -gains.k_v
    return K


@njit(**_NJIT)
def tube_generators(
    G0: np.ndarray,
    x_nom: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    b_w: np.ndarray,
    e_half: np.ndarray,
    gains: TubeGains,
    j_star: int,
    limit: int,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per stage j = 1..N: the tube's position generators (N, 2, m) (zero-padded) and the
    feedback's input reach (N, 2), |K_j D_j| summed over D_j's generators (0 at stage 1).

    G0 (4, m0): the set's generators; x_nom (N+1, 4), A (N, 4, 4), B (N, 4, 2): the
    linearisation; b_w (4,): the process bound; e_half (4,): the error box E's half-widths;
    limit: the reduction's generator count (Girard).
    """
    N = A.shape[0]
    G_w = _box_generators(b_w)
    G_e = _box_generators(e_half)
    D = G0
    out = []  # the stages computed; a held stage reads the last of them (src)
    src = np.empty(N, np.int64)
    reach = np.zeros((N, 2))
    m_max = 0
    for k in range(N):
        if k == 0 or k < j_star:
            rho = remainder_bound_box(x_nom[k], _row_abs_sums(D, False), dt)
            G_r = _box_generators(rho)
            if k == 0:  # R_1 = f(X_k, u_0) (+) W: no feedback on the first step
                M = np.hstack((A[0] @ D, G_r, G_w))
            else:
                K = feedback_gain(x_nom[k, 2], gains)
                BK = B[k] @ K
                KD = K @ D
                for i in range(2):
                    s = 0.0
                    for j in range(D.shape[1]):
                        s += abs(KD[i, j])
                    reach[k, i] = s
                M = np.hstack(((A[k] + BK) @ D, -(BK @ G_e), G_r, G_w))
            D = reduce_girard(M, limit)
            out.append(D[:2].copy())
            m_max = max(m_max, D.shape[1])
        elif k > 0:
            reach[k] = reach[k - 1]
        src[k] = len(out) - 1
    pos = np.zeros((N, 2, m_max))
    for k in range(N):
        g = out[src[k]]
        pos[k, :, : g.shape[1]] = g
    return pos, reach


@njit(**_NJIT)
def hull_half_widths(G: np.ndarray, b_meas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The set's interval hull's half-widths (4,) and E's: the hull clipped to the measurement
    strips.

    np.abs(G).sum(axis=1) and np.minimum of it with b_meas for G (4, m) C-contiguous (rows
    summed pairwise, as numpy does), b_meas (4,); a NaN on either side gives NaN, as
    np.minimum."""
    hull = _row_abs_sums(G, True)
    out = np.empty(hull.shape[0])
    for i in range(hull.shape[0]):
        h, b = hull[i], b_meas[i]
        out[i] = h if (h < b or h != h) else b
    return hull, out


@njit(**_NJIT)
def tube_stage_generators(
    G0: np.ndarray,
    b_meas: np.ndarray,
    x_nom: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    b_w: np.ndarray,
    gains: TubeGains,
    j_star: int,
    limit: int,
    dt: float,
    v_min: float,
    speed_eps: float,
) -> tuple[np.ndarray, np.ndarray, float]:
    """One control step's tube: hull_half_widths of the set G0 (4, m) against b_meas, then
    tube_generators with E's half-widths (their two results), and the plan's speed floor
    min(v_min, -(r_v + speed_eps)) (Python's min: v_min unless the other is smaller), r_v the
    hull's speed half-width: a plan may stop every speed the set allows."""
    hull, e_half = hull_half_widths(G0, b_meas)
    pos, reach = tube_generators(G0, x_nom, A, B, b_w, e_half, gains, j_star, limit, dt)
    floor = -(hull[3] + speed_eps)
    return pos, reach, (floor if floor < v_min else v_min)


@njit(**_NJIT)
def tightened_input_box(reach: np.ndarray, bound: np.ndarray, keep: float, Nc: int) -> np.ndarray:
    """The input box's half-widths (2 Nc,) under the tube's feedback: the bound (2,) less the
    reach (N, 2) of stage j (the held last input: the most of stages Nc - 1 .. N - 1), never
    below keep times the bound; np.maximum(bound - r, keep * bound).ravel() of that r."""
    out = np.empty(2 * Nc)
    for i in range(2):
        floor = keep * bound[i]
        for j in range(Nc):
            r = reach[j, i]
            if j == Nc - 1:  # reach[Nc - 1:].max(axis=0): NaN wins, as numpy's max
                for k in range(Nc, reach.shape[0]):
                    v = reach[k, i]
                    if v > r or v != v:
                        r = v if r == r else r
            d = bound[i] - r
            out[2 * j + i] = d if (d > floor or d != d) else floor
    return out


@njit(**_NJIT)
def rate_reachable_box(b: np.ndarray, delta_prev: float, rate: float) -> np.ndarray:
    """The input box's half-widths b (2 Nc,: steering, acceleration per input) with each
    steering box widened, where the steering rate limit cannot reach it from the last input
    delta_prev, to the nearest steering the limit allows (a new array; b where it can reach):
    without it a tightened box the previous steering lies beyond makes the QP infeasible."""
    out = b.copy()
    lo = hi = delta_prev  # the steerings stage j can have, given the boxes before it
    for j in range(b.shape[0] // 2):
        lo, hi = lo - rate, hi + rate
        half = out[2 * j]
        if lo > half:  # the box lies below every reachable steering: widen it to lo
            half = lo + 1e-9
        elif hi < -half:
            half = -hi + 1e-9
        out[2 * j] = half
        lo, hi = max(lo, -half), min(hi, half)
    return out


@njit(**_NJIT)
def reachable_speed_rows(
    b: np.ndarray, u_of_stage: np.ndarray, v0: float, v_lo: float, v_hi: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """The speed rows' bounds (N,) of stages 1..N under the input box b (2 Nc,): [v_lo, v_hi]
    relaxed only as far as the box's accelerations force from the speed v0 (sqp's
    reachable_speed_bounds with the tightened accelerations, summed stage by stage)."""
    N = u_of_stage.shape[0]
    lo = np.empty(N)
    hi = np.empty(N)
    reach = 0.0
    for k in range(N):
        reach += dt * b[2 * u_of_stage[k] + 1]
        lo[k] = min(v_lo, v0 + reach - 1e-9)
        hi[k] = max(v_hi, v0 - reach + 1e-9)
    return lo, hi


class InputRows(NamedTuple):
    """The episode's constants of tube_input_rows: where the QP's input box and speed rows sit
    and what bounds them."""

    bound: np.ndarray  # (2,) the steering and acceleration bounds
    keep: float  # an input box is never tightened below this share of its bound
    rate: float  # the steering rate limit per step
    v_max: float  # the speed rows' upper bound
    dt: float
    row_ubox: int  # the first input box row
    row_speed: int  # the first speed row
    Nc: int  # the inputs the plan has
    u_of_stage: np.ndarray  # (N,) int: the input each stage holds


@njit(**_NJIT)
def tube_input_rows(
    reach: np.ndarray,
    delta_prev: float,
    v0: float,
    v_lo: float,
    lo: np.ndarray,
    hi: np.ndarray,
    rows: InputRows,
) -> None:
    """The tube's input rows of the QP written into lo, hi in place: the input box tightened
    by the feedback's reach (tightened_input_box), made reachable by the steering rate
    (rate_reachable_box), and the speed rows relaxed by the accelerations it allows
    (reachable_speed_rows), from the speed v0 with the floor v_lo."""
    b = tightened_input_box(reach, rows.bound, rows.keep, rows.Nc)
    b = rate_reachable_box(b, delta_prev, rows.rate)
    for i in range(2 * rows.Nc):
        lo[rows.row_ubox + i] = -b[i]
        hi[rows.row_ubox + i] = b[i]
    s_lo, s_hi = reachable_speed_rows(b, rows.u_of_stage, v0, v_lo, rows.v_max, rows.dt)
    for k in range(s_lo.shape[0]):
        lo[rows.row_speed + k] = s_lo[k]
        hi[rows.row_speed + k] = s_hi[k]


@njit(**_NJIT)
def position_reach(pos: np.ndarray, normals: np.ndarray) -> float:
    """The largest support of the stages' position zonotopes (N, 2, m) over the directions
    normals (D, 2): np.abs(np.einsum("dk,jkm->jdm", normals, pos)).sum(axis=2).max() (each
    support summed pairwise, as numpy's C-ordered sum; NaN if any is NaN, as numpy's max)."""
    N, m = pos.shape[0], pos.shape[2]
    row = np.empty(m)
    best = -np.inf
    for j in range(N):
        if j > 0 and _same_stage(pos, j):
            continue  # a held stage (equal generators, a NaN never): the supports taken before
        for d in range(normals.shape[0]):
            for i in range(m):
                row[i] = abs(normals[d, 0] * pos[j, 0, i] + normals[d, 1] * pos[j, 1, i])
            s = _pairwise_sum(row, m)
            if s > best or s != s:
                best = s if best == best else best
    return best
