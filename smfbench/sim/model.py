"""Kinematic bicycle model (Euler), its Jacobian and a rigorous bound on its Taylor remainder."""

from __future__ import annotations

import math

import numpy as np

STATE_NAMES = ("px", "py", "theta", "v")
INPUT_NAMES = ("delta", "a")
N_STATE = 4
N_INPUT = 2
THETA = 2


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to (-pi, pi]."""
    return math.pi - np.mod(math.pi - a, 2.0 * math.pi)


def step(x: np.ndarray, u: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """One Euler step x+ = f(x, u); x: (..., 4), u: (..., 2) -> (..., 4). Heading is not wrapped."""
    px, py, th, v = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
    same = u.ndim == 1 or u.shape[:-1] == x.shape[:-1]  # the common cases, without broadcast_shapes
    out = np.empty(x.shape if same else np.broadcast_shapes(x.shape, u.shape[:-1] + (4,)))
    out[..., 0] = px + dt * v * np.cos(th)
    out[..., 1] = py + dt * v * np.sin(th)
    out[..., 2] = th + dt * v * np.tan(u[..., 0]) / wheelbase
    out[..., 3] = v + dt * u[..., 1]
    return out


def step_one(x: np.ndarray, u: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """step() for one state x (4,) and input u (2,): its operations, in its order, on scalars."""
    px, py, th, v = x.tolist()
    delta, a = u.tolist()
    dv = dt * v
    return np.array(
        [
            px + dv * np.cos(th),  # numpy's cos, sin and tan, as step() takes them
            py + dv * np.sin(th),
            th + dv * np.tan(delta) / wheelbase,
            v + dt * a,
        ]
    )


def rollout(x0: np.ndarray, u: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """States x_0..x_K (K+1, 4) of K Euler steps from x0 (4,) under inputs u (K, 2).

    The same floating-point operations as K calls of step(), as running sums (np.cumsum adds
    in order), vectorised over the K steps.
    """
    K = len(u)
    x = np.empty((K + 1, 4))
    x[0] = x0
    x[1:, 3] = dt * u[:, 1]
    v = np.cumsum(x[:, 3], out=x[:, 3])  # x[0, 3] = v_0
    dv = dt * v[:-1]
    x[1:, 2] = dv * np.tan(u[:, 0]) / wheelbase
    th = np.cumsum(x[:, 2], out=x[:, 2])
    x[1:, 0] = dv * np.cos(th[:-1])
    x[1:, 1] = dv * np.sin(th[:-1])
    np.cumsum(x[:, 0], out=x[:, 0])
    np.cumsum(x[:, 1], out=x[:, 1])
    return x


def jacobian_x(x: np.ndarray, u: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """df/dx at (x, u): (4, 4)."""
    _, _, th, v = x
    c, s = math.cos(th), math.sin(th)
    return np.array(
        [
            [1.0, 0.0, -dt * v * s, dt * c],
            [0.0, 1.0, dt * v * c, dt * s],
            [0.0, 0.0, 1.0, dt * math.tan(u[0]) / wheelbase],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def jacobian_u(x: np.ndarray, u: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """df/du at (x, u): (4, 2)."""
    v = x[3]
    sec2 = 1.0 / math.cos(u[0]) ** 2
    return np.array([[0.0, 0.0], [0.0, 0.0], [dt * v * sec2 / wheelbase, 0.0], [0.0, dt]])


def hessian_norm_bound(v_max: float, dt: float) -> float:
    """Exact sup over theta of the spectral norm of the px/py Hessians for |v| <= v_max."""
    v_max = abs(v_max)
    if v_max <= math.sqrt(2.0):
        return 2.0 * dt / math.sqrt(4.0 - v_max * v_max)
    return dt * v_max


def _sup_abs_cos_sin(lo: float, hi: float) -> tuple[float, float]:
    """sup |cos t| and sup |sin t| over t in [lo, hi]."""
    if hi - lo >= math.pi:
        return 1.0, 1.0

    def hits(offset: float) -> bool:
        # is there an integer k with lo <= offset + k*pi <= hi?
        k = math.ceil((lo - offset) / math.pi)
        return offset + k * math.pi <= hi

    cos_sup = 1.0 if hits(0.0) else max(abs(math.cos(lo)), abs(math.cos(hi)))
    sin_sup = 1.0 if hits(math.pi / 2) else max(abs(math.sin(lo)), abs(math.sin(hi)))
    return cos_sup, sin_sup


def remainder_bound(c: np.ndarray, P: np.ndarray, dt: float) -> np.ndarray:
    """Componentwise bound rho (4,) on |f(x) - f(c) - F (x - c)| over x in E(c, P).

    The tighter of the block bound B and the interval-Hessian bound C (MATH.md section 1);
    only px and py have a remainder.
    """
    a, b, d = float(P[2, 2]), float(P[2, 3]), float(P[3, 3])  # the (theta, v) block
    v_max = abs(float(c[3])) + math.sqrt(max(d, 0.0))
    # bound B: 0.5 * M(v_max) * lambda_max(P_theta_v)
    lam_max = 0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b)
    rho_b = 0.5 * hessian_norm_bound(v_max, dt) * lam_max
    # bound C: interval Hessian over theta in c_theta +- sqrt(P_thth)
    half = math.sqrt(max(a, 0.0))
    th = float(c[2])
    cos_sup, sin_sup = _sup_abs_cos_sin(th - half, th + half)
    # lower Cholesky factor [[l00, 0], [l10, l11]] of the block (semidefinite allowed)
    l00 = math.sqrt(max(a, 0.0))
    l10 = float(P[3, 2]) / l00 if l00 > 0.0 else 0.0
    l11 = math.sqrt(max(d - l10 * l10, 0.0))
    rho = np.zeros(4)
    for i, (ai, bi) in enumerate(
        ((dt * v_max * cos_sup, dt * sin_sup), (dt * v_max * sin_sup, dt * cos_sup))
    ):
        best = 0.0
        for s in (1.0, -1.0):
            # M = L' [[ai, s bi], [s bi, 0]] L, written out
            sb = s * bi
            m00 = l00 * (ai * l00 + sb * l10) + l10 * (sb * l00)
            m01 = l00 * (sb * l11)
            best = max(best, 0.5 * m00 + math.sqrt(0.25 * m00**2 + m01 * m01))
        rho[i] = min(rho_b, 0.5 * best)
    return rho


def remainder_bound_box(c: np.ndarray, half: np.ndarray, dt: float) -> np.ndarray:
    """Componentwise bound rho (4,) on |f(x) - f(c) - F (x - c)| over the box |x - c| <= half.

    The box version of remainder_bound (MATH.md 1): with z = (x - c)_{theta,v}, |z| <= (r_th, r_v)
    and xi on the segment [c, x] (inside the box), the tighter of the exact-Hessian-norm bound
    0.5 M(v_max) ||z||^2 and the interval-Hessian bound 0.5 T (v_max C r_th^2 + 2 S r_th r_v).
    """
    r_th, r_v = abs(float(half[2])), abs(float(half[3]))
    v_max = abs(float(c[3])) + r_v
    rho_b = 0.5 * hessian_norm_bound(v_max, dt) * (r_th * r_th + r_v * r_v)
    cos_sup, sin_sup = _sup_abs_cos_sin(float(c[2]) - r_th, float(c[2]) + r_th)
    rho = np.zeros(4)
    rho[0] = min(rho_b, 0.5 * dt * (v_max * cos_sup * r_th * r_th + 2.0 * sin_sup * r_th * r_v))
    rho[1] = min(rho_b, 0.5 * dt * (v_max * sin_sup * r_th * r_th + 2.0 * cos_sup * r_th * r_v))
    return rho
