"""Compiled (numba) kernels of the predictive safety filter's certificate (mpc/safety.py).

backup_inputs: the fixed backup manoeuvre from a nominal state; propagate_certify: the
zonotope's rigorous time update (estimators/zsmf.ZonotopeSMF.time_update: centre through f,
generators through the Jacobian at the centre, the Taylor-remainder box over the interval hull,
the process box; Girard's reduction) through a sequence of inputs, every position set checked
against the obstacles (exact zonogon-to-disc distance, mpc/zkernels._clearance) and the
workspace. safety.propagate_numpy / safety.certify_numpy are the numpy references
(tests/test_safety.py compares them). No fastmath, no parallel; float64 C-contiguous arrays.
The scalars travel in three named tuples (numba takes them as arguments): SetDynamics (how a
set moves), Geometry (what it must stay clear of), Backup (the braking manoeuvre).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from smfbench.estimators import kernels as ek
from smfbench.estimators.kernels import _NJIT
from smfbench.estimators.zkernels import (
    _box_generators,
    _row_abs_sums,
    reduce_girard,
    remainder_bound_box,
)
from smfbench.mpc.zkernels import _clearance, vertices_2d

CERTIFIED = -1  # propagate_certify's verdict when every set passed
_REST_SPEED = 1e-9  # |nominal v| below this is rest


class SetDynamics(NamedTuple):
    """How a set moves: the process bound b_w (4,) additive or (5,) the motion model's eps,
    the step dt (s), the wheelbase L (m) and Girard's generator limit."""

    b_w: np.ndarray
    dt: float
    L: float
    limit: int


class Geometry(NamedTuple):
    """What a position set must keep clear of: obstacles (J, 3) as (x, y, r), the vehicle
    radius (m), the clearance margin (m) and the workspace [x0, x1, y0, y1]."""

    obstacles: np.ndarray
    r_vehicle: float
    margin: float
    workspace: np.ndarray


class Backup(NamedTuple):
    """The backup manoeuvre's limits: step dt (s), accel_max (m/s^2), steering rate_max (rad a
    step), rest_steps held at the target speed, at most max_steps inputs."""

    dt: float
    accel_max: float
    rate_max: float
    rest_steps: int
    max_steps: int


@njit(**_NJIT)
def backup_inputs(v0: float, delta0: float, bk: Backup, v_target: float = 0.0) -> np.ndarray:
    """The backup's inputs (M, 2) from nominal speed v0 with steering delta0 last applied.

    Each step: the steering moves towards 0 by at most bk.rate_max, the acceleration is
    clip(-(v - v_target)/dt, -a_max, a_max) of the nominal speed v (full braking, the last
    braking step lands on v = v_target; a speed below it is brought up); once
    |v - v_target| <= 1e-9 the backup holds rest_steps more steps there. v_target 0 is rest;
    the safety filter's hold uses -+ the set's speed radius (its whole speed interval at rest on
    one side). At most bk.max_steps inputs.
    """
    dt, accel_max, rate_max, rest_steps, max_steps = bk
    out = np.empty((max_steps, 2))
    v, delta = v0, delta0
    rest = 0
    n = 0
    while n < max_steps:
        if abs(v - v_target) <= _REST_SPEED:
            if rest >= rest_steps:
                break
            rest += 1
        step = delta if abs(delta) <= rate_max else math.copysign(rate_max, delta)
        delta = delta - step
        a = -(v - v_target) / dt
        a = a if a <= accel_max else accel_max
        a = a if a >= -accel_max else -accel_max
        out[n, 0], out[n, 1] = delta, a
        v = v + dt * a
        n += 1
    return out[:n].copy()


@njit(**_NJIT)
def certify_inputs(u: np.ndarray, v_hat: float, bk: Backup, v_target: float) -> np.ndarray:
    """The inputs (1 + M, 2) a certificate propagates: u (2,), then backup_inputs after it, from
    the nominal speed v_hat + dt u_1 and the steering u_0 (SafetyFilter.backup_after's)."""
    backup = backup_inputs(v_hat + bk.dt * u[1], u[0], bk, v_target)
    out = np.empty((backup.shape[0] + 1, 2))
    out[0, 0], out[0, 1] = u[0], u[1]
    out[1:] = backup
    return out


@njit(**_NJIT)
def _time_update(
    c: np.ndarray, G: np.ndarray, u: np.ndarray, G_w: np.ndarray, dt: float, L: float, limit: int
) -> tuple[np.ndarray, np.ndarray]:
    """ZonotopeSMF.time_update: (f(c, u), reduce([F G, box(rho), box(b_w)])), theta wrapped."""
    n, m = G.shape
    th, v = c[2], c[3]
    cs, sn = math.cos(th), math.sin(th)
    tn = math.tan(u[0])
    half = np.empty(n)
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += abs(G[i, j])
        half[i] = s
    rho = remainder_bound_box(c, half, dt)
    G_r = _box_generators(rho)
    mw = G_w.shape[1]
    mr = G_r.shape[1]
    out = np.zeros((n, m + mr + mw))
    for j in range(m):  # F @ G with F = model.jacobian_x(c, u)
        g0, g1, g2, g3 = G[0, j], G[1, j], G[2, j], G[3, j]
        out[0, j] = g0 - dt * v * sn * g2 + dt * cs * g3
        out[1, j] = g1 + dt * v * cs * g2 + dt * sn * g3
        out[2, j] = g2 + dt * tn / L * g3
        out[3, j] = g3
    for j in range(mr):
        for i in range(n):
            out[i, m + j] = G_r[i, j]
    for j in range(mw):
        for i in range(n):
            out[i, m + mr + j] = G_w[i, j]
    c_new = np.empty(n)
    dv = dt * v
    c_new[0] = c[0] + dv * cs
    c_new[1] = c[1] + dv * sn
    c_new[2] = ek.wrap(th + dv * tn / L)
    c_new[3] = v + dt * u[1]
    return c_new, reduce_girard(out, limit)


MOTION_EPS = 5  # b_w of this length is the motion model's eps box (sim/motion.py), else additive


@njit(**_NJIT)
def _motion_remainder(
    c: np.ndarray, half: np.ndarray, u: np.ndarray, b: np.ndarray, dt: float, L: float
) -> np.ndarray:
    """sim.motion.remainder_box: rho (4,) over the joint box of (x, eps)."""
    r_th, r_v = abs(half[2]), abs(half[3])
    b_s, b_psi, b_d, b_v = abs(b[0]), abs(b[1]), abs(b[2]), abs(b[4])
    V = abs(c[3]) + r_v
    S1 = 1.0 + b_s
    r_phi = r_th + b_psi
    C, S = ek._sup_abs_cos_sin(c[2] - r_phi, c[2] + r_phi)
    rho = np.zeros(4)
    rho[0] = (
        0.5
        * dt
        * (
            V * S1 * C * r_phi * r_phi
            + 2.0 * S1 * S * r_phi * r_v
            + 2.0 * V * S * r_phi * b_s
            + 2.0 * C * r_v * b_s
        )
    )
    rho[1] = (
        0.5
        * dt
        * (
            V * S1 * S * r_phi * r_phi
            + 2.0 * S1 * C * r_phi * r_v
            + 2.0 * V * C * r_phi * b_s
            + 2.0 * S * r_v * b_s
        )
    )
    d_sup = abs(u[0]) + b_d
    if d_sup >= 0.5 * math.pi:  # the config keeps delta_max + b_delta below pi/2
        rho[:] = math.inf
        return rho
    cd = math.cos(d_sup)
    sec2 = 1.0 / (cd * cd)
    rho[2] = dt * sec2 / L * (r_v * b_d + V * math.tan(d_sup) * b_d * b_d)
    rho[3] = dt * r_v * b_v
    return rho


@njit(**_NJIT)
def _time_update_motion(
    c: np.ndarray, G: np.ndarray, u: np.ndarray, b: np.ndarray, dt: float, L: float, limit: int
) -> tuple[np.ndarray, np.ndarray]:
    """sim.motion.time_update_zonotope then Girard's reduction: f(c) + F (Z - c) + F_eps box(b)
    + box(rho over the joint box), the speed floor max(v, 0) (exact at or below 0, else
    DeepZ's relaxation), theta wrapped."""
    n, m = G.shape
    th, v = c[2], c[3]
    cs, sn = math.cos(th), math.sin(th)
    tn = math.tan(u[0])
    half = np.empty(n)
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += abs(G[i, j])
        half[i] = s
    rho = _motion_remainder(c, half, u, b, dt, L)
    out = np.zeros((n, m + 5 + 4 + 1))
    for j in range(m):  # F @ G with F = model.jacobian_x(c, u)
        g0, g1, g2, g3 = G[0, j], G[1, j], G[2, j], G[3, j]
        out[0, j] = g0 - dt * v * sn * g2 + dt * cs * g3
        out[1, j] = g1 + dt * v * cs * g2 + dt * sn * g3
        out[2, j] = g2 + dt * tn / L * g3
        out[3, j] = g3
    dv = dt * v
    cd = math.cos(u[0])
    out[0, m], out[1, m] = dv * cs * abs(b[0]), dv * sn * abs(b[0])  # F_eps diag(b)
    out[0, m + 1], out[1, m + 1] = -dv * sn * abs(b[1]), dv * cs * abs(b[1])
    out[2, m + 2] = dv / (cd * cd * L) * abs(b[2])
    out[3, m + 3] = dt * u[1] * abs(b[3])
    out[3, m + 4] = dv * abs(b[4])
    for i in range(n):
        out[i, m + 5 + i] = rho[i]
    c_new = np.empty(n)
    c_new[0] = c[0] + dv * cs
    c_new[1] = c[1] + dv * sn
    c_new[2] = ek.wrap(th + dv * tn / L)
    c_new[3] = v + dt * u[1]
    r_v = 0.0
    for j in range(out.shape[1]):
        r_v += abs(out[3, j])
    lo, hi = c_new[3] - r_v, c_new[3] + r_v
    if lo < 0.0:  # the speed floor
        if hi <= 0.0:
            c_new[3] = 0.0
            for j in range(out.shape[1]):
                out[3, j] = 0.0
        else:
            lam = hi / (hi - lo)
            mu = -lam * lo / 2.0
            c_new[3] = lam * c_new[3] + mu
            for j in range(out.shape[1] - 1):
                out[3, j] = lam * out[3, j]
            out[3, out.shape[1] - 1] = mu
    return c_new, reduce_girard(out, limit)


@njit(**_NJIT)
def _step_set(
    c: np.ndarray, G: np.ndarray, u: np.ndarray, dyn: SetDynamics, G_w: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One rigorous set step: the motion model's if b_w holds its 5 eps bounds, else the
    additive one (_time_update with the process box's generators G_w)."""
    b_w, dt, L, limit = dyn
    if b_w.shape[0] == MOTION_EPS:
        return _time_update_motion(c, G, u, b_w, dt, L, limit)
    return _time_update(c, G, u, G_w, dt, L, limit)


@njit(**_NJIT)
def _rest_for_ever(c: np.ndarray, G: np.ndarray, inputs: np.ndarray, j: int) -> bool:
    """Under the motion model: the set is at rest (v = 0 on all of it) and every input after
    inputs[j] brakes (a <= 0), so no state of it moves again (sim/motion.py)."""
    if c[3] != 0.0:
        return False
    for q in range(G.shape[1]):
        if G[3, q] != 0.0:
            return False
    for k in range(j + 1, inputs.shape[0]):  # noqa: SIM110 (numba: no generator in all())
        if inputs[k, 1] > 0.0:
            return False
    return True


@njit(**_NJIT)
def _position_vertices(G: np.ndarray) -> np.ndarray:
    """The vertices of the position zonogon Z(0, G[:2]) (mpc/zkernels.vertices_2d)."""
    m = G.shape[1]
    G2 = np.empty((2, m))
    ang = np.empty(m)
    for j in range(m):
        g0, g1 = G[0, j], G[1, j]
        G2[0, j], G2[1, j] = g0, g1
        if g1 < 0 or (g1 == 0 and g0 < 0):
            g0, g1 = -g0, -g1
        ang[j] = math.atan2(g1, g0)
    return vertices_2d(G2, ang)


@njit(**_NJIT)
def _position_clear(c: np.ndarray, G: np.ndarray, geo: Geometry) -> bool:
    """Whether the position zonogon c[:2] + Z(0, G[:2]) keeps the vehicle disc clear of every
    obstacle by more than the margin and lies inside the workspace [x0, x1, y0, y1]."""
    obstacles, r_vehicle, margin, workspace = geo
    m = G.shape[1]
    r0 = 0.0
    r1 = 0.0
    for j in range(m):
        r0 += abs(G[0, j])
        r1 += abs(G[1, j])
    if c[0] - r0 < workspace[0] or c[0] + r0 > workspace[1]:
        return False
    if c[1] - r1 < workspace[2] or c[1] + r1 > workspace[3]:
        return False
    V = np.empty((0, 2))
    have_v = False
    dummy = np.empty((1, 2))
    for k in range(obstacles.shape[0]):
        need = obstacles[k, 2] + r_vehicle + margin
        d0, d1 = obstacles[k, 0] - c[0], obstacles[k, 1] - c[1]
        e0 = max(abs(d0) - r0, 0.0)  # distance to the interval hull: a lower bound
        e1 = max(abs(d1) - r1, 0.0)
        if math.sqrt(e0 * e0 + e1 * e1) > need:
            continue
        if not have_v:
            V = _position_vertices(G)
            have_v = True
        if not _clearance(V, d0, d1, dummy, 0) > need:
            return False
    return True


@njit(**_NJIT)
def propagate_certify(
    c: np.ndarray, G: np.ndarray, inputs: np.ndarray, dyn: SetDynamics, geo: Geometry
) -> int:
    """CERTIFIED if every set R_1..R_M of Z(c, G) through inputs (M, 2) passes _position_clear,
    else the index j (0-based: R_{j+1}) of the first that does not. Under the motion model
    (b_w: its 5 eps bounds) the sets must also come to rest (_rest_for_ever): certified at the
    first set at rest, which then holds for ever; never at rest: max(M - 1, 0)."""
    motion = dyn.b_w.shape[0] == MOTION_EPS
    G_w = _box_generators(dyn.b_w)
    cj, Gj = c.copy(), G.copy()
    for j in range(inputs.shape[0]):
        cj, Gj = _step_set(cj, Gj, inputs[j], dyn, G_w)
        for i in range(4):
            if not (math.isfinite(cj[i])):
                return j
        if not _position_clear(cj, Gj, geo):
            return j
        if motion and _rest_for_ever(cj, Gj, inputs, j):
            return CERTIFIED
    if motion:
        return max(inputs.shape[0] - 1, 0)
    return CERTIFIED


@njit(**_NJIT)
def _position_slack(c: np.ndarray, G: np.ndarray, geo: Geometry) -> float:
    """The position zonogon's smallest slack: its interval hull's distance inside each workspace
    edge, and the exact zonogon-to-disc distance minus (r_obstacle + r_vehicle + margin) for
    every obstacle (positive: _position_clear passes). Obstacles whose interval-hull lower bound
    is already above the running minimum are not computed exactly (they cannot lower it)."""
    obstacles, r_vehicle, margin, workspace = geo
    m = G.shape[1]
    r0 = 0.0
    r1 = 0.0
    for j in range(m):
        r0 += abs(G[0, j])
        r1 += abs(G[1, j])
    best = min(
        c[0] - r0 - workspace[0],
        workspace[1] - c[0] - r0,
        c[1] - r1 - workspace[2],
        workspace[3] - c[1] - r1,
    )
    V = np.empty((0, 2))
    have_v = False
    dummy = np.empty((1, 2))
    for k in range(obstacles.shape[0]):
        need = obstacles[k, 2] + r_vehicle + margin
        d0, d1 = obstacles[k, 0] - c[0], obstacles[k, 1] - c[1]
        e0 = max(abs(d0) - r0, 0.0)
        e1 = max(abs(d1) - r1, 0.0)
        if math.sqrt(e0 * e0 + e1 * e1) - need >= best:
            continue
        if not have_v:
            V = _position_vertices(G)
            have_v = True
        slack = _clearance(V, d0, d1, dummy, 0) - need
        if slack < best:
            best = slack
    return best


@njit(**_NJIT)
def propagate_slack(
    c: np.ndarray,
    G: np.ndarray,
    inputs: np.ndarray,
    dyn: SetDynamics,
    geo: Geometry,
    stop_below: float = -math.inf,
) -> tuple[float, float]:
    """The smallest _position_slack of the sets of Z(c, G) through inputs (M, 2): (that of R_1,
    the smallest over R_2..R_M; inf if M = 1). Both positive: propagate_certify certifies (up to
    slacks of exactly 0). R_1's position does not depend on inputs[0] (the input moves the
    heading and speed first), so the safety filter ranks candidate inputs by the second.
    -inf for a non-finite set. Returns as soon as a slack after R_1's falls below stop_below
    (the second value is then that slack: an upper bound of the smallest). Under the motion
    model the propagation ends at the first set at rest (_rest_for_ever); never at rest: the
    second value is -inf (not certified)."""
    motion = dyn.b_w.shape[0] == MOTION_EPS
    G_w = _box_generators(dyn.b_w)
    cj, Gj = c.copy(), G.copy()
    first = math.inf
    rest = math.inf
    for j in range(inputs.shape[0]):
        cj, Gj = _step_set(cj, Gj, inputs[j], dyn, G_w)
        for i in range(4):
            if not (math.isfinite(cj[i])):
                return -math.inf, -math.inf
        slack = _position_slack(cj, Gj, geo)
        if not math.isfinite(slack):
            return -math.inf, -math.inf
        if j == 0:
            first = slack
        elif slack < rest:
            rest = slack
        if j > 0 and slack < stop_below:
            return first, rest
        if motion and _rest_for_ever(cj, Gj, inputs, j):
            return first, rest
    if motion:
        return first, -math.inf
    return first, rest


@njit(**_NJIT)
def propagate_sets(
    c: np.ndarray, G: np.ndarray, inputs: np.ndarray, dyn: SetDynamics
) -> tuple[np.ndarray, np.ndarray]:
    """The sets R_1..R_M of propagate_certify: centres (M, 4), generators (M, 4, m) padded with
    zero columns to a common m (for the tests and the plots); under the motion model all M,
    with no stop at rest."""
    M = inputs.shape[0]
    G_w = _box_generators(dyn.b_w)
    cs = np.empty((M, 4))
    gens = []
    cj, Gj = c.copy(), G.copy()
    width = 0
    for j in range(M):
        cj, Gj = _step_set(cj, Gj, inputs[j], dyn, G_w)
        cs[j] = cj
        gens.append(Gj)
        width = max(width, Gj.shape[1])
    out = np.zeros((M, 4, width))
    for j in range(M):
        g = gens[j]
        for i in range(4):
            for q in range(g.shape[1]):
                out[j, i, q] = g[i, q]
    return cs, out


@njit(**_NJIT)
def _with_backup(c: np.ndarray, u: np.ndarray, bk: Backup, v_target: float = 0.0) -> np.ndarray:
    """The inputs (M + 1, 2) of a certificate: u, then the backup after it (safety.backup_after)."""
    backup = backup_inputs(c[3] + bk.dt * u[1], u[0], bk, v_target)
    out = np.empty((backup.shape[0] + 1, 2))
    out[0, 0], out[0, 1] = u[0], u[1]
    out[1:] = backup
    return out


@njit(**_NJIT)
def first_certified(
    c: np.ndarray,
    Gs: np.ndarray,
    cands: np.ndarray,
    dyn: SetDynamics,
    geo: Geometry,
    bk: Backup,
    v_target: float = 0.0,
) -> tuple[int, int]:
    """(candidate, set) of the first candidate (K, 2), in order, certified from one of the sets
    Z(c, Gs[s]) (S, 4, m), tried in order, each with its backup to v_target; (-1, -1) if none:
    the loop of SafetyFilter.hold."""
    for i in range(cands.shape[0]):
        inputs = _with_backup(c, cands[i], bk, v_target)
        for s in range(Gs.shape[0]):
            verdict = propagate_certify(c, Gs[s], inputs, dyn, geo)
            if verdict == CERTIFIED:
                return i, s
    return -1, -1


@njit(**_NJIT)
def widest_certified(
    c: np.ndarray,
    Gs: np.ndarray,
    cands: np.ndarray,
    dyn: SetDynamics,
    geo: Geometry,
    bk: Backup,
    v_target: float = 0.0,
    certified_only: bool = True,
) -> tuple[int, float]:
    """(The candidate (K, 2) certified from one of the sets Z(c, Gs[s]) whose slack after R_1
    is the largest (propagate_slack; the first of equals), that slack): SafetyFilter.override's
    loop; (-1, -inf) if none. certified_only=False: the largest slack after R_1 whether
    certified or not (the least violated tube, for when none is certified). A candidate's
    propagation stops once it cannot beat the best so far."""
    best_i = -1
    best = -math.inf
    for i in range(cands.shape[0]):
        inputs = _with_backup(c, cands[i], bk, v_target)
        for s in range(Gs.shape[0]):
            if certified_only:
                floor = best if best_i >= 0 and best > 0.0 else 0.0
            else:
                floor = best if best_i >= 0 else -math.inf
            first, rest = propagate_slack(c, Gs[s], inputs, dyn, geo, floor)
            passes = (first > 0.0 and rest > 0.0) or not certified_only
            if passes and rest > -math.inf and (best_i < 0 or rest > best):
                best_i, best = i, rest
    return best_i, best


_VELTKAMP = 134217729.0  # 2^27 + 1: Dekker's split of a double into two 26-bit halves
_DBL_MIN = 2.2250738585072014e-308


@njit(**_NJIT)
def _exact_product(x: float, y: float) -> tuple[float, float]:
    """x * y as hi + lo exactly (Dekker's split and product, no fma: CPython's dl_mul)."""
    t = x * _VELTKAMP
    xh = t - (t - x)
    xl = x - xh
    t = y * _VELTKAMP
    yh = t - (t - y)
    yl = y - yh
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@njit(**_NJIT)
def python_hypot(x: float, y: float) -> float:
    """CPython's math.hypot(x, y) to the bit (its vector_norm since 3.10: the squares summed
    exactly in double length after a power-of-two scaling, one correction of the square root;
    libm's hypot differs from it in about 0.5% of inputs). tests/test_safety_kernels.py checks
    it against math.hypot on random, tiny, huge and special values."""
    ax, ay = abs(x), abs(y)
    mx = 0.0
    if ax > mx:
        mx = ax
    if ay > mx:
        mx = ay
    if math.isinf(ax) or math.isinf(ay):
        return math.inf
    if math.isnan(ax) or math.isnan(ay):
        return math.nan
    if mx == 0.0:
        return mx
    outer = 1.0
    if math.frexp(mx)[1] < -1023:  # subnormal: scaled to normal first, as CPython does
        ax, ay, mx, outer = ax / _DBL_MIN, ay / _DBL_MIN, mx / _DBL_MIN, _DBL_MIN
    scale = math.ldexp(1.0, -math.frexp(mx)[1])
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (ax, ay):
        hi, lo = _exact_product(v * scale, v * scale)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _exact_product(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return outer * (h / scale)


@njit(**_NJIT)
def _hull_gap(
    cx: float, cy: float, r0: float, r1: float, obstacles: np.ndarray, workspace: np.ndarray
) -> float:
    """The smallest gap (m) of the box [cx -+ r0] x [cy -+ r1] to the workspace edges and to the
    obstacles' discs, with Python's min and max (the first of equals; a NaN never replaces)."""
    gap = cx - r0 - workspace[0]
    for v in (workspace[1] - cx - r0, cy - r1 - workspace[2], workspace[3] - cy - r1):
        if v < gap:
            gap = v
    for k in range(obstacles.shape[0]):
        e0 = abs(obstacles[k, 0] - cx) - r0
        e1 = abs(obstacles[k, 1] - cy) - r1
        if e0 < 0.0:
            e0 = 0.0
        if e1 < 0.0:
            e1 = 0.0
        v = python_hypot(e0, e1) - obstacles[k, 2]
        if v < gap:
            gap = v
    return gap


@njit(**_NJIT)
def robust_target(
    c: np.ndarray,
    G: np.ndarray,
    obstacles: np.ndarray,
    workspace: np.ndarray,
    near: float,
    probe: float,
    retreat: float,
    reverse_speed: float,
) -> float:
    """SafetyFilter.robust_target of Z(c, G) (c (4,), G (4, m)) to the bit: 0 when the interval
    hull's smallest gap (_hull_gap) is at least `near` (r_vehicle + hold_range_m); else -r_v if
    moving the hull back along the heading by `probe` widens that gap at least as much as moving
    it forward, +r_v otherwise, r_v = min(sum |G_3| + retreat, reverse_speed)."""
    radii = _row_abs_sums(G, True)  # np.abs(G[i]).sum(): each row summed pairwise
    r_v = radii[3] + retreat
    if reverse_speed < r_v:
        r_v = reverse_speed
    r0, r1 = radii[0], radii[1]
    cx, cy, th = c[0], c[1], c[2]
    if _hull_gap(cx, cy, r0, r1, obstacles, workspace) >= near:
        return 0.0
    dx, dy = probe * math.cos(th), probe * math.sin(th)
    ahead = _hull_gap(cx + dx, cy + dy, r0, r1, obstacles, workspace)
    behind = _hull_gap(cx - dx, cy - dy, r0, r1, obstacles, workspace)
    return -r_v if behind >= ahead else r_v
