"""Braking reachability: can the model still come to rest short of an obstacle from a state?

Full braking, a_k = -min(a_max, v_k / T), gives the pointwise smallest speed sequence any
admissible input allows (v_{k+1} = v_k + T a_k with a_k >= -a_max and v >= 0), so it gives the
shortest arc length to rest; the Euler position update moves T v_k along the heading. The
steering is free within |delta| <= delta_max and |delta_k - delta_{k-1}| <= delta_rate_max: it
is searched over a fan of programs, each ramping from the last applied steering angle at the
rate limit to a target angle and holding it (`n_programs` targets evenly spaced over
[-delta_max, delta_max], straight ahead included when n_programs is odd). A state can stop if
one program reaches rest with the vehicle disc outside every obstacle at every step.
"""

from __future__ import annotations

import math

import numpy as np

N_PROGRAMS = 41


def braking_paths(
    x: np.ndarray,
    delta_prev: float,
    dt: float,
    wheelbase: float,
    accel_max: float,
    delta_max: float,
    delta_rate_max: float,
    n_programs: int = N_PROGRAMS,
) -> np.ndarray:
    """Positions (n_programs, K+1, 2) of the full-braking manoeuvres from x (4,) until rest."""
    px, py, th, v = (float(c) for c in x)
    v = max(v, 0.0)
    speeds = [v]
    while speeds[-1] > 0.0:
        speeds.append(max(speeds[-1] - dt * accel_max, 0.0))
    K = len(speeds) - 1
    targets = np.linspace(-delta_max, delta_max, n_programs)
    out = np.empty((n_programs, K + 1, 2))
    for i, target in enumerate(targets):
        d = min(max(float(delta_prev), -delta_max), delta_max)
        p = np.array([px, py])
        h = th
        out[i, 0] = p
        for k in range(K):
            d += min(max(target - d, -delta_rate_max), delta_rate_max)
            vk = speeds[k]
            p = p + dt * vk * np.array([math.cos(h), math.sin(h)])
            h = h + dt * vk * math.tan(d) / wheelbase
            out[i, k + 1] = p
    return out


def can_stop(
    x: np.ndarray,
    delta_prev: float,
    obstacles: np.ndarray,
    r_vehicle: float,
    dt: float,
    wheelbase: float,
    accel_max: float,
    delta_max: float,
    delta_rate_max: float,
    n_programs: int = N_PROGRAMS,
) -> bool:
    """Whether some full-braking steering program brings x (4,) to rest clear of every disc."""
    obstacles = np.asarray(obstacles, float).reshape(-1, 3)
    if len(obstacles) == 0:
        return True
    paths = braking_paths(
        x, delta_prev, dt, wheelbase, accel_max, delta_max, delta_rate_max, n_programs
    )
    d = np.linalg.norm(paths[:, :, None, :] - obstacles[None, None, :, :2], axis=3)
    clear = d - obstacles[None, None, :, 2] - r_vehicle  # (programs, K+1, J)
    return bool((clear.min(axis=(1, 2)) >= 0.0).any())
