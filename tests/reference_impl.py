"""The implementations before the speed-up of issue 10, kept verbatim as the tests' reference.

Every optimised function is compared with its version here on random cases (tests/test_speedups.py)
and timed against it (benchmarks/bench.py, section hotspots). Nothing in smfbench imports this.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from smfbench.mpc import margins
from smfbench.sets import ellipsoid as ell
from smfbench.sets import zonotope as zono
from smfbench.sim.model import THETA, hessian_norm_bound, wrap_angle

# ---------------------------------------------------------------- mpc/margins.py

_NEWTON_ITERS = 40


def sym2_eig(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decomposition of symmetric 2x2 matrices P (M, 2, 2): values (M, 2), axes (M, 2, 2)."""
    a, b, d = P[:, 0, 0], P[:, 0, 1], P[:, 1, 1]
    mean = 0.5 * (a + d)
    rad = np.sqrt(0.25 * (a - d) ** 2 + b * b)
    lam = np.stack([mean + rad, mean - rad], axis=1)
    ang = 0.5 * np.arctan2(2.0 * b, a - d)  # direction of the major axis
    c, s = np.cos(ang), np.sin(ang)
    U = np.stack([np.stack([c, -s], axis=1), np.stack([s, c], axis=1)], axis=1)  # columns = axes
    return np.maximum(lam, 1e-18), U


def batch_ellipse_distance(
    o: np.ndarray, c: np.ndarray, P: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance (M,) from points o (M, 2) to ellipses E(c, P) and its gradient w.r.t. c (M, 2)."""
    lam, U = sym2_eig(P)
    diff = o - c
    dt = np.einsum("mji,mj->mi", U, diff)  # U' (o - c)
    quad = np.sum(dt * dt / lam, axis=1)
    outside = quad > 1.0
    mu = np.zeros(len(o))
    for _ in range(_NEWTON_ITERS):
        den = lam + mu[:, None]
        t = lam * dt * dt
        phi = np.sum(t / den**2, axis=1) - 1.0
        dphi = -2.0 * np.sum(t / den**3, axis=1)
        step = np.where(outside, -phi / np.minimum(dphi, -1e-300), 0.0)
        mu = mu + step
        if np.all(np.abs(step) <= 1e-13 * (1.0 + mu)):
            break
    den = lam + mu[:, None]
    dist = np.where(outside, mu * np.linalg.norm(dt / den, axis=1), 0.0)
    zt = lam * dt / den
    xstar = c + np.einsum("mij,mj->mi", U, zt)
    g_out = (xstar - o) / np.maximum(dist, 1e-300)[:, None]
    centre_dist = np.linalg.norm(diff, axis=1)
    g_in = -diff / np.maximum(centre_dist, 1e-12)[:, None]
    grad = np.where(outside[:, None], g_out, g_in)
    return dist, grad


def risk_terms(points, P_pos, obstacles, r_vehicle, weight, gamma, eps):
    """Convexified risk w V^gamma / (d + eps) at the plan: value (N,), gradient, PSD Hessian."""
    N, J = len(points), len(obstacles)
    V = math.pi * np.sqrt(np.maximum(np.linalg.det(P_pos), 0.0))  # (N,)
    K = weight * V**gamma
    c = np.repeat(points, J, axis=0)
    o = np.tile(obstacles[:, :2], (N, 1))
    dist, g = batch_ellipse_distance(o, c, np.repeat(P_pos, J, axis=0))
    s = dist - r_vehicle - np.tile(obstacles[:, 2], N)
    s_clamp = np.maximum(s, -0.5 * eps)
    sc = s_clamp + eps
    Kr = np.repeat(K, J)
    ds = s - s_clamp
    d2 = 2.0 * Kr / sc**3
    d1 = -Kr / sc**2 + d2 * ds
    val = Kr / sc + (-Kr / sc**2) * ds + 0.5 * d2 * ds * ds
    grad = (d1[:, None] * g).reshape(N, J, 2).sum(axis=1)
    hess = (d2[:, None, None] * g[:, :, None] * g[:, None, :]).reshape(N, J, 2, 2).sum(axis=1)
    return val.reshape(N, J).sum(axis=1), grad, hess


def normals(points: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """Unit vectors (N, J, 2) from each obstacle centre to each planned position (N, 2)."""
    d = points[:, None, :] - obstacles[None, :, :2]
    norm = np.linalg.norm(d, axis=2, keepdims=True)
    fallback = np.array([1.0, 0.0])
    return np.where(norm > 1e-9, d / np.maximum(norm, 1e-12), fallback)


def support_margins(P_pos: np.ndarray, n: np.ndarray, scale: float) -> np.ndarray:
    """scale * sqrt(n' P_pos,k n) for stages k and obstacles j."""
    quad = np.einsum("kji,kil,kjl->kj", n, P_pos, n)
    return scale * np.sqrt(np.maximum(quad, 0.0))


def _trace_sum(P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    t1, t2 = np.trace(P1), np.trace(P2)
    if t2 <= 0.0:
        return P1
    if t1 <= 0.0:
        return P2
    p = math.sqrt(t1 / t2)
    return (1.0 + 1.0 / p) * P1 + (1.0 + p) * P2


def propagate_smf_shapes(P0, x_nom, A, process_bound, dt):
    """Open-loop SMF time update of the shape along the plan: P_1..P_N (N, 4, 4)."""
    Q = ell.box_outer_shape(process_bound)
    N = len(A)
    out = np.empty((N, 4, 4))
    P = P0
    for k in range(N):
        P1 = A[k] @ P @ A[k].T
        rho = remainder_bound(x_nom[k], P, dt)
        P = _trace_sum(_trace_sum(P1, ell.box_outer_shape(rho)), Q)
        out[k] = P
    return out


def propagate_covariance(P0: np.ndarray, A: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Open-loop linearised covariance propagation along the plan: P_1..P_N (N, 4, 4)."""
    N = len(A)
    out = np.empty((N, 4, 4))
    P = P0
    for k in range(N):
        P = A[k] @ P @ A[k].T + Q
        out[k] = P
    return out


# ---------------------------------------------------------------- sim/model.py


def step(x: np.ndarray, u: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """One Euler step x+ = f(x, u); x: (..., 4), u: (..., 2) -> (..., 4)."""
    px, py, th, v = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
    out = np.empty(np.broadcast_shapes(x.shape, u.shape[:-1] + (4,)))
    out[..., 0] = px + dt * v * np.cos(th)
    out[..., 1] = py + dt * v * np.sin(th)
    out[..., 2] = th + dt * v * np.tan(u[..., 0]) / wheelbase
    out[..., 3] = v + dt * u[..., 1]
    return out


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


def _sup_abs_cos_sin(lo: float, hi: float) -> tuple[float, float]:
    if hi - lo >= math.pi:
        return 1.0, 1.0

    def hits(offset: float) -> bool:
        k = math.ceil((lo - offset) / math.pi)
        return offset + k * math.pi <= hi

    cos_sup = 1.0 if hits(0.0) else max(abs(math.cos(lo)), abs(math.cos(hi)))
    sin_sup = 1.0 if hits(math.pi / 2) else max(abs(math.sin(lo)), abs(math.sin(hi)))
    return cos_sup, sin_sup


def _chol2(A: np.ndarray) -> np.ndarray:
    l00 = math.sqrt(max(A[0, 0], 0.0))
    l10 = A[1, 0] / l00 if l00 > 0.0 else 0.0
    l11 = math.sqrt(max(A[1, 1] - l10 * l10, 0.0))
    return np.array([[l00, 0.0], [l10, l11]])


def remainder_bound(c: np.ndarray, P: np.ndarray, dt: float) -> np.ndarray:
    """Componentwise bound rho (4,) on the Taylor remainder over E(c, P) (min of B and C)."""
    P_tv = P[2:4, 2:4]
    v_max = abs(c[3]) + math.sqrt(max(P[3, 3], 0.0))
    a, b, d = P_tv[0, 0], P_tv[0, 1], P_tv[1, 1]
    lam_max = 0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b)
    rho_b = 0.5 * hessian_norm_bound(v_max, dt) * lam_max
    half = math.sqrt(max(a, 0.0))
    cos_sup, sin_sup = _sup_abs_cos_sin(c[2] - half, c[2] + half)
    L = _chol2(P_tv)
    rho = np.zeros(4)
    for i, (ai, bi) in enumerate(
        ((dt * v_max * cos_sup, dt * sin_sup), (dt * v_max * sin_sup, dt * cos_sup))
    ):
        best = 0.0
        for s in (1.0, -1.0):
            B = np.array([[ai, s * bi], [s * bi, 0.0]])
            M = L.T @ B @ L
            m00, m01, m11 = M[0, 0], M[0, 1], M[1, 1]
            best = max(best, 0.5 * (m00 + m11) + math.sqrt(0.25 * (m00 - m11) ** 2 + m01 * m01))
        rho[i] = min(rho_b, 0.5 * best)
    return rho


# ---------------------------------------------------------------- sets/ellipsoid.py

_ZERO_TRACE = 1e-32
_ZERO_EIG = 1e-12


def _generalised_eigenvalues(P2: np.ndarray, P1: np.ndarray) -> np.ndarray:
    try:
        L = np.linalg.cholesky(P1)
    except np.linalg.LinAlgError as exc:
        raise ValueError("P1 must be positive definite") from exc
    L_inv = np.linalg.inv(L)
    return np.maximum(np.linalg.eigvalsh(L_inv @ P2 @ L_inv.T), 0.0)


def minkowski_weight(P1: np.ndarray, P2: np.ndarray, method: str = "volume") -> float:
    """Weight p > 0 of P_p = (1 + 1/p) P1 + (1 + p) P2, trace- or volume-optimal."""
    if method == "trace":
        t1, t2 = float(np.trace(P1)), float(np.trace(P2))
        if not (t1 > 0.0 and t2 > 0.0):
            raise ValueError("trace weight needs P1 and P2 with positive trace")
        return math.sqrt(t1 / t2)
    if method != "volume":
        raise ValueError(f"unknown Minkowski weight method {method!r} (use 'volume' or 'trace')")
    lam = _generalised_eigenvalues(P2, P1)
    l_max = float(lam[-1])
    if not l_max > 0.0:
        raise ValueError("volume weight needs a nonzero P2")
    ls = [float(v) for v in lam if v > l_max * _ZERO_EIG]
    n_zero = lam.size - len(ls)

    def h(p: float) -> float:
        return sum((p * p * li - 1.0) / (1.0 + p * li) for li in ls) - n_zero

    lo = 1.0 / math.sqrt(l_max)
    if h(lo) >= 0.0:
        return lo
    hi = 2.0 * lo
    while h(hi) <= 0.0:
        lo, hi = hi, 2.0 * hi
    return float(brentq(h, lo, hi, xtol=lo * 1e-15, rtol=8.9e-16))


def minkowski_sum(P1: np.ndarray, P2: np.ndarray, method: str = "volume") -> np.ndarray:
    """Shape (n, n) of an outer bound of E(0, P1) (+) E(0, P2), P1, P2: (n, n) PSD."""
    P1 = np.asarray(P1, dtype=float)
    P2 = np.asarray(P2, dtype=float)
    if method not in ("volume", "trace"):
        raise ValueError(f"unknown Minkowski weight method {method!r} (use 'volume' or 'trace')")
    t1, t2 = float(np.trace(P1)), float(np.trace(P2))
    if not t2 > _ZERO_TRACE * max(t1, 0.0):
        return P1.copy()
    if not t1 > _ZERO_TRACE * t2:
        return P2.copy()
    if method == "volume":
        try:
            p = minkowski_weight(P1, P2, "volume")
        except ValueError:
            try:
                p = 1.0 / minkowski_weight(P2, P1, "volume")
            except ValueError:
                p = minkowski_weight(P1, P2, "trace")
    else:
        p = minkowski_weight(P1, P2, "trace")
    S = (1.0 + 1.0 / p) * P1 + (1.0 + p) * P2
    return 0.5 * (S + S.T)


# ---------------------------------------------------------------- estimators/smf.py


def smf_predict(f, u: np.ndarray) -> None:
    """SetMembershipFilter.predict as it was (f is a SetMembershipFilter, changed in place)."""
    c, P = f.center, f.shape
    F = jacobian_x(c, u, f.dt, f.wheelbase)
    rho = remainder_bound(c, P, f.dt)
    P_lin = F @ P @ F.T
    P_new = minkowski_sum(P_lin, ell.box_outer_shape(rho), f.minkowski)
    P_new = minkowski_sum(P_new, f.Q_box, f.minkowski)
    c_new = step(c, u, f.dt, f.wheelbase)
    c_new[THETA] = wrap_angle(c_new[THETA])
    f.center, f.shape = c_new, _sanitise(P_new)


def smf_update(f, y: np.ndarray) -> None:
    """SetMembershipFilter.update as it was (f is a SetMembershipFilter, changed in place)."""
    from smfbench.estimators.outliers import POSITION as _POSITION

    y = np.asarray(y, float)
    c, P = f.center, f.shape
    rejected = []
    accepted = []
    for i in range(4):
        delta = y[i] - c[i]
        if i == THETA:
            delta = wrap_angle(delta)
        if abs(delta) > f.b_meas[i] + np.sqrt(P[i, i]):
            rejected.append(i)
        else:
            accepted.append(i)
    if f.measurement_update == "fusion" and not rejected:
        y_near = y.copy()
        y_near[THETA] = c[THETA] + wrap_angle(y[THETA] - c[THETA])
        res = ell.fuse_box(c, P, y_near, f.b_meas)
        if res.status == ell.EMPTY:
            rejected, accepted = [0, 1, 2, 3], []
        else:
            c, P = res.c, res.P
    else:
        h = np.zeros(4)
        for i in accepted:
            delta = y[i] - c[i]
            if i == THETA:
                delta = wrap_angle(delta)
            h[:] = 0.0
            h[i] = 1.0
            res = ell.strip_update(c, P, h, c[i] + delta, f.b_meas[i], f.tighten)
            if res.status == ell.EMPTY:
                rejected.append(i)
                continue
            c, P = res.c, res.P
    c = c.copy()
    c[THETA] = wrap_angle(c[THETA])
    f.center, f.shape = c, _sanitise(P)
    f.outliers_rejected += len(rejected)
    f.last_outlier = bool(rejected)
    run = getattr(f, "_rejected_run", 0)  # the reset policy's run counter, kept on f here
    if any(i in _POSITION for i in rejected):
        run += 1
        if run >= f.reset_after:
            f._initialise(y)
            f.resets += 1
            run = 0
    else:
        run = 0
    f._rejected_run = run


def _sanitise(P: np.ndarray) -> np.ndarray:
    """estimators/smf.py _sanitise before issue 10's second pass (np.linalg.cholesky)."""
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(P)):
        raise FloatingPointError("SMF shape matrix became non-finite")
    jitter = 1e-12 * max(np.trace(P) / 4.0, 1e-12)
    for _ in range(8):
        try:
            np.linalg.cholesky(P)
            return P
        except np.linalg.LinAlgError:
            P = P + jitter * np.eye(4)
            jitter *= 10.0
    return P


def ensure_pd(P: np.ndarray) -> np.ndarray:
    """sets/ellipsoid.py _ensure_pd before issue 10's second pass."""
    P = 0.5 * (P + P.T)
    try:
        np.linalg.cholesky(P)
        return P
    except np.linalg.LinAlgError:
        w, U = np.linalg.eigh(P)
        floor = max(float(w[-1]) * ell._PD_FLOOR, 1e-300)
        P = (U * np.maximum(w, floor)) @ U.T
        return 0.5 * (P + P.T)


# ---------------------------------------------------------------- estimators/ukf.py


def cholesky_jitter(A: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor with escalating jitter, else an eigenvalue-clipped factor."""
    A = 0.5 * (A + A.T)
    n = A.shape[0]
    base = 1e-12 * max(np.trace(A) / n, 1e-300)
    for k in range(-1, 6):
        try:
            return np.linalg.cholesky(A if k < 0 else A + base * 10.0**k * np.eye(n))
        except np.linalg.LinAlgError:
            continue
    w, V = np.linalg.eigh(A)
    return V * np.sqrt(np.clip(w, base, None))


def ukf_sigma_points(f, x: np.ndarray, P: np.ndarray) -> np.ndarray:
    """UnscentedKalmanFilter._sigma_points as it was."""
    S = cholesky_jitter(f.scale * P)
    return np.vstack([x, x + S.T, x - S.T])


def ukf_mean(f, Y: np.ndarray) -> np.ndarray:
    """UnscentedKalmanFilter._mean as it was."""
    d = Y[1:] - Y[0]
    a = f.angle_index
    if a is not None:
        d[:, a] = wrap_angle(d[:, a])
    m = Y[0] + f.Wm[1:] @ d
    if a is not None:
        m[a] = wrap_angle(m[a])
    return m


def ukf_residuals(f, Y: np.ndarray, m: np.ndarray) -> np.ndarray:
    """UnscentedKalmanFilter._residuals as it was."""
    r = Y - m
    if f.angle_index is not None:
        r[:, f.angle_index] = wrap_angle(r[:, f.angle_index])
    return r


def ukf_predict(f, u: np.ndarray, dt: float, wheelbase: float) -> None:
    """UnscentedKalmanFilter.predict with the old bicycle_fx (f changed in place)."""
    X = ukf_sigma_points(f, f.center, f.shape)
    Y = step(X, np.broadcast_to(u, X.shape[:-1] + (2,)), dt, wheelbase)
    m = ukf_mean(f, Y)
    r = ukf_residuals(f, Y, m)
    P = (r.T * f.Wc) @ r + f.Q
    f.center, f.shape = m, 0.5 * (P + P.T)


def ukf_update(f, y: np.ndarray) -> None:
    """UnscentedKalmanFilter.update as it was (f changed in place)."""
    X = ukf_sigma_points(f, f.center, f.shape)
    z_mean = ukf_mean(f, X)
    rx = ukf_residuals(f, X, f.center)
    rz = ukf_residuals(f, X, z_mean)
    Pzz = (rz.T * f.Wc) @ rz + f.R
    Pxz = (rx.T * f.Wc) @ rz
    K = np.linalg.solve(Pzz.T, Pxz.T).T
    innovation = np.asarray(y, float) - z_mean
    if f.angle_index is not None:
        innovation[f.angle_index] = wrap_angle(innovation[f.angle_index])
    if f.gate is not None:
        nis = innovation**2 / np.diag(Pzz)
        keep = nis <= f.gate
        f.last_outlier = not bool(keep.all())
        f.outliers_rejected += int((~keep).sum())
        if not keep.all():
            if not keep.any():
                return
            S = Pzz[np.ix_(keep, keep)]
            C = Pxz[:, keep]
            K = np.linalg.solve(S.T, C.T).T
            x = f.center + K @ innovation[keep]
            if f.angle_index is not None:
                x[f.angle_index] = wrap_angle(x[f.angle_index])
            P = f.shape - K @ S @ K.T
            f.center, f.shape = x, 0.5 * (P + P.T)
            return
    x = f.center + K @ innovation
    if f.angle_index is not None:
        x[f.angle_index] = wrap_angle(x[f.angle_index])
    P = f.shape - K @ Pzz @ K.T
    f.center, f.shape = x, 0.5 * (P + P.T)


# ---------------------------------------------------------------- sim/planner.py


def horizon(path, s0, n, dt, v_ref, decel, theta0=None) -> np.ndarray:
    """ReferencePath.horizon as it was: reference states (n+1, 4) for stages 0..n from s0."""
    if n < 0 or not (math.isfinite(dt) and dt > 0.0 and math.isfinite(s0)):
        raise ValueError(f"need n >= 0, dt > 0 and a finite s0, got n={n}, dt={dt}, s0={s0}")
    if theta0 is not None and not math.isfinite(theta0):
        raise ValueError(f"theta0 must be finite, got {theta0}")
    s = np.empty(n + 1)
    s[0] = min(max(float(s0), 0.0), path.length)
    for k in range(n):
        s[k + 1] = min(s[k] + dt * path.speed(s[k], v_ref, decel), path.length)
    theta = np.unwrap(path.heading(s))
    if theta0 is not None:
        theta += 2.0 * math.pi * np.round((float(theta0) - theta[0]) / (2.0 * math.pi))
    return np.column_stack([path.point(s), theta, path.speed(s, v_ref, decel)])


def project(path, p, s_hint=None, window=2.0, back=0.5) -> float:
    """ReferencePath.project as it was."""
    q = np.asarray(p, dtype=float).reshape(2)
    if not (np.isfinite(q).all() and (s_hint is None or math.isfinite(s_hint))):
        raise ValueError(f"project needs a finite point and hint, got p={q}, s_hint={s_hint}")
    lo, hi = 0.0, path.length
    if s_hint is not None:
        lo = min(max(float(s_hint) - back, 0.0), path.length)
        hi = min(max(float(s_hint) + window, lo), path.length)
    a, b = path._s[:-1], path._s[1:]
    use = (b >= lo) & (a <= hi)
    t = np.sum((q - path.points[:-1]) * path._d, axis=1) / path._seg**2
    s_seg = np.clip(a + t * path._seg, np.maximum(a, lo), np.minimum(b, hi))
    s_seg = s_seg[use]
    dist = np.linalg.norm(path.point(s_seg) - q, axis=1)
    return float(s_seg[int(np.argmin(dist))])


# ---------------------------------------------------------------- mpc/problem.py, mpc/sqp.py


def rollout(pb, u_red: np.ndarray) -> np.ndarray:
    """StepProblem.rollout as it was: states x_0..x_N (N+1, 4) by N scalar model steps."""
    u = pb.expand(u_red)
    x = np.empty((pb.w.N + 1, 4))
    x[0] = pb.x0
    for k in range(pb.w.N):
        x[k + 1] = step(x[k], u[k], pb.w.dt, pb.w.wheelbase)
    return x


def linearise(x_nom: np.ndarray, u_nom: np.ndarray, dt: float, L: float):
    """Jacobians A_k (N, 4, 4), B_k (N, 4, 2) and f(x_k, u_k) (N, 4) along a nominal plan."""
    th, v = x_nom[:-1, 2], x_nom[:-1, 3]
    delta = u_nom[:, 0]
    N = len(u_nom)
    c, s = np.cos(th), np.sin(th)
    A = np.tile(np.eye(4), (N, 1, 1))
    A[:, 0, 2] = -dt * v * s
    A[:, 0, 3] = dt * c
    A[:, 1, 2] = dt * v * c
    A[:, 1, 3] = dt * s
    A[:, 2, 3] = dt * np.tan(delta) / L
    B = np.zeros((N, 4, 2))
    B[:, 2, 0] = dt * v / (L * np.cos(delta) ** 2)
    B[:, 3, 1] = dt
    return A, B, x_nom[1:]


def reachable_speed_bounds(v0: float, w) -> tuple[np.ndarray, np.ndarray]:
    """Speed bounds (N,) per stage, relaxed only as far as the acceleration bound forces."""
    k = np.arange(1, w.N + 1)
    reach = k * w.dt * w.accel_max
    lo = np.minimum(w.v_min, v0 + reach - 1e-9)
    hi = np.maximum(w.v_max, v0 - reach + 1e-9)
    return lo, hi


def required_distance(pb, n: np.ndarray) -> np.ndarray:
    """StepProblem.required_distance as it was, with the reference margins."""
    c = pb.ctrl
    if c.margin == "support":
        m = support_margins(pb.P_pos, n, 1.0)
    elif c.margin == "sigma":
        m = support_margins(pb.P_pos, n, c.kappa_sigma)
    elif c.margin == "constant":
        m = np.full(n.shape[:2], float(c.margin_constant))
    else:
        m = np.zeros(n.shape[:2])
    return pb.obstacles[None, :, 2] + pb.w.r_vehicle + pb.w.safety_margin + m


def assemble(sq, pb, x_nom, u_red, A, B, f_nom, ref):
    """SQPController._assemble as it was: QP values in the COO order of the fixed patterns."""
    w, st = sq.w, sq.st
    N, Nc, J = w.N, w.Nc, st.n_obs
    Qs = w.stage_Q()
    u_count = np.ones(w.Nc)
    u_count[-1] = w.N - w.Nc + 1
    rd_count = np.ones(w.Nc)
    rd_count[:-1] += 1.0
    h00 = 2.0 * Qs[:, 0]
    h01 = np.zeros(N)
    h11 = 2.0 * Qs[:, 1]
    qx = -2.0 * Qs * ref
    p_nom = x_nom[1:, :2]
    if sq.ctrl.risk and J:
        _, g, H = risk_terms(
            p_nom,
            pb.P_pos,
            sq.obstacles,
            w.r_vehicle,
            sq.ctrl.risk_weight,
            sq.ctrl.risk_gamma,
            sq.ctrl.risk_eps,
        )
        h00 = h00 + H[:, 0, 0]
        h01 = h01 + H[:, 0, 1]
        h11 = h11 + H[:, 1, 1]
        qx[:, :2] += g - np.einsum("kij,kj->ki", H, p_nom)
    Pv = [h00, h01, h11, 2.0 * Qs[:, 2], 2.0 * Qs[:, 3]]
    Pv.append(2.0 * (w.R[0] * u_count + w.Rd[0] * rd_count))
    Pv.append(2.0 * (w.R[1] * u_count + w.Rd[1] * rd_count))
    if Nc > 1:
        Pv += [np.full(Nc - 1, -2.0 * w.Rd[0]), np.full(Nc - 1, -2.0 * w.Rd[1])]
    Pv.append(np.full(st.ns, 2.0 * w.slack_quadratic))
    qu = np.zeros((Nc, 2))
    qu[0] = -2.0 * w.Rd * pb.u_prev
    q = np.concatenate([qx.ravel(), qu.ravel(), np.full(st.ns, w.slack_linear)])
    ones_N = np.ones(N)
    Av = [ones_N] * 4
    for i, j in st.dyn_A_entries:
        Av.append(-A[1:, i, j])
    Av += [-B[:, 2, 0], -B[:, 3, 1]]
    Av.append(np.ones(st.nu))
    Av.append(np.ones(Nc))
    if Nc > 1:
        Av.append(-np.ones(Nc - 1))
    Av.append(ones_N)
    n = normals(p_nom, sq.obstacles) if J else np.zeros((N, 0, 2))
    if J:
        Av += [n[:, :, 0].ravel(), n[:, :, 1].ravel(), np.ones(st.ns)]
    Av.append(np.ones(st.ns))
    u_nom = pb.expand(u_red)
    rhs = f_nom - np.einsum("kij,kj->ki", B, u_nom)
    rhs[1:] -= np.einsum("kij,kj->ki", A[1:], x_nom[1:-1])
    dyn = rhs.ravel()
    ubox = np.tile([w.delta_max, w.accel_max], Nc)
    rate_lo = np.full(Nc, -w.delta_rate_max)
    rate_hi = np.full(Nc, w.delta_rate_max)
    rate_lo[0] += pb.u_prev[0]
    rate_hi[0] += pb.u_prev[0]
    obs_lo = (
        (np.einsum("kjd,jd->kj", n, sq.obstacles[:, :2]) + required_distance(pb, n)).ravel()
        if J
        else np.zeros(0)
    )
    v_lo, v_hi = reachable_speed_bounds(pb.x0[3], w)
    lo = np.concatenate([dyn, -ubox, rate_lo, v_lo, obs_lo, np.zeros(st.ns)])
    hi = np.concatenate(
        [dyn, ubox, rate_hi, v_hi, np.full(st.ns, math.inf), np.full(st.ns, math.inf)]
    )
    return np.concatenate(Pv), q, np.concatenate(Av), lo, hi


# ---- before perf3 (the QP build): verbatim but for the names; bit-for-bit references


def batch_ellipse_distance_perf2(
    o: np.ndarray, c: np.ndarray, P: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """margins.batch_ellipse_distance before perf3 (np.all, flatnonzero, column_stack)."""
    a, b, d = P[:, 0, 0], P[:, 0, 1], P[:, 1, 1]
    mean = 0.5 * (a + d)
    rad = np.sqrt(0.25 * (a - d) ** 2 + b * b)
    l1 = np.maximum(mean + rad, 1e-18)  # major
    l2 = np.maximum(mean - rad, 1e-18)  # minor
    ang = 0.5 * np.arctan2(2.0 * b, a - d)  # direction of the major axis
    cs, sn = np.cos(ang), np.sin(ang)
    dx, dy = o[:, 0] - c[:, 0], o[:, 1] - c[:, 1]
    d1 = cs * dx + sn * dy  # U' (o - c)
    d2 = cs * dy - sn * dx
    outside = d1 * d1 / l1 + d2 * d2 / l2 > 1.0
    mu = np.zeros(len(o))
    idx = np.flatnonzero(outside)
    if idx.size:
        L1, L2 = l1[idx], l2[idx]
        T1, T2 = L1 * d1[idx] ** 2, L2 * d2[idx] ** 2
        m = np.maximum(np.sqrt(T1 + T2) - L1, 0.0)  # S(m) >= 1: at or below the root
        for _ in range(_NEWTON_ITERS):
            w1, w2 = 1.0 / (L1 + m), 1.0 / (L2 + m)
            s1, s2 = T1 * w1 * w1, T2 * w2 * w2
            S = s1 + s2
            step = S * (np.sqrt(S) - 1.0) / (s1 * w1 + s2 * w2)
            m = m + step
            if np.all(np.abs(step) <= 1e-13 * (1.0 + m)):
                break
        mu[idx] = m
    w1, w2 = d1 / (l1 + mu), d2 / (l2 + mu)  # x* - o = -mu U w
    wn = np.hypot(w1, w2)
    dist = np.where(outside, mu * wn, 0.0)
    wn_safe = np.where(outside, wn, 1.0)
    centre = np.where(outside, 1.0, np.maximum(np.hypot(dx, dy), 1e-12))
    gx = np.where(outside, (sn * w2 - cs * w1) / wn_safe, -dx / centre)
    gy = np.where(outside, -(sn * w1 + cs * w2) / wn_safe, -dy / centre)
    return dist, np.column_stack([gx, gy])


def risk_terms_perf2(
    points: np.ndarray,
    P_pos: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    weight: float,
    gamma: float,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """margins.risk_terms before perf3 (np.tile for the obstacles)."""
    N, J = len(points), len(obstacles)
    det = P_pos[:, 0, 0] * P_pos[:, 1, 1] - P_pos[:, 0, 1] * P_pos[:, 1, 0]
    V = math.pi * np.sqrt(np.maximum(det, 0.0))  # (N,)
    K = weight * V**gamma
    c = np.repeat(points, J, axis=0)
    o = np.tile(obstacles[:, :2], (N, 1))
    dist, g = batch_ellipse_distance_perf2(o, c, np.repeat(P_pos, J, axis=0))
    s = dist - r_vehicle - np.tile(obstacles[:, 2], N)
    s_clamp = np.maximum(s, -0.5 * eps)
    sc = s_clamp + eps
    Kr = np.repeat(K, J)
    # below the clamp, phi continues as its second-order expansion: convex, decreasing, C2
    ds = s - s_clamp  # <= 0, nonzero only below the clamp
    d2 = 2.0 * Kr / sc**3
    d1 = -Kr / sc**2 + d2 * ds
    val = Kr / sc + (-Kr / sc**2) * ds + 0.5 * d2 * ds * ds
    grad = (d1[:, None] * g).reshape(N, J, 2).sum(axis=1)
    hess = (d2[:, None, None] * g[:, :, None] * g[:, None, :]).reshape(N, J, 2, 2).sum(axis=1)
    return val.reshape(N, J).sum(axis=1), grad, hess


def zonotope_risk_terms_perf2(
    points: np.ndarray,
    G_pos: np.ndarray,
    obstacles: np.ndarray,
    r_vehicle: float,
    weight: float,
    gamma: float,
    eps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """margins.zonotope_risk_terms before perf3 (np.tile for the obstacles)."""
    N, J = len(points), len(obstacles)
    frozen = bool(np.all(G_pos == G_pos[:1]))
    V = np.array([zono.area_2d(G_pos[0 if frozen else k]) for k in range(N)])
    K = weight * V**gamma
    dist = np.empty(N * J)
    g = np.empty((N * J, 2))
    c = np.repeat(points, J, axis=0)
    o = np.tile(obstacles[:, :2], (N, 1))
    if frozen:
        dist, g = margins.zonotope_clearance(o, c, G_pos[0])
    else:
        for k in range(N):
            rows = slice(k * J, (k + 1) * J)
            dist[rows], g[rows] = margins.zonotope_clearance(o[rows], c[rows], G_pos[k])
    s = dist - r_vehicle - np.tile(obstacles[:, 2], N)
    s_clamp = np.maximum(s, -0.5 * eps)
    sc = s_clamp + eps
    Kr = np.repeat(K, J)
    ds = s - s_clamp  # <= 0, nonzero only below the clamp
    d2 = 2.0 * Kr / sc**3
    d1 = -Kr / sc**2 + d2 * ds
    val = Kr / sc + (-Kr / sc**2) * ds + 0.5 * d2 * ds * ds
    grad = (d1[:, None] * g).reshape(N, J, 2).sum(axis=1)
    hess = (d2[:, None, None] * g[:, :, None] * g[:, None, :]).reshape(N, J, 2, 2).sum(axis=1)
    return val.reshape(N, J).sum(axis=1), grad, hess


def assemble_perf2(self, pb, x_nom, u_red, A, B, f_nom, ref):
    """SQPController._assemble before perf3 (templates, fancy-indexed A_k entries)."""
    w, st = self.w, self.st
    N, J, ns = w.N, st.n_obs, st.ns
    # ---- cost: 1/2 z'Pz + q'z
    Pv = self._Pv.copy()
    q = self._q.copy()
    qx = self._neg2Qs * ref  # (N, 4)
    p_nom = x_nom[1:, :2]
    if self.ctrl.risk and J:
        _, g, H = (risk_terms_perf2 if pb.G_pos is None else zonotope_risk_terms_perf2)(
            p_nom,
            pb.P_pos if pb.G_pos is None else pb.G_pos,
            self.obstacles,
            w.r_vehicle,
            self.ctrl.risk_weight,
            self.ctrl.risk_gamma,
            self.ctrl.risk_eps,
        )
        Pv[:N] += H[:, 0, 0]
        Pv[N : 2 * N] += H[:, 0, 1]
        Pv[2 * N : 3 * N] += H[:, 1, 1]
        qx[:, :2] += g - np.einsum("kij,kj->ki", H, p_nom)
    q[: 4 * N] = qx.ravel()
    q[4 * N : 4 * N + 2] = -2.0 * w.Rd * pb.u_prev
    # ---- constraints
    Av = self._Av.copy()
    Av[self._av_dyn] = (-A[1:, self._dyn_i, self._dyn_j]).T.ravel()
    b0 = self._av_b
    Av[b0 : b0 + N] = -B[:, 2, 0]
    Av[b0 + N : b0 + 2 * N] = -B[:, 3, 1]
    lo, hi = self._lo.copy(), self._hi.copy()
    if J:
        n = margins.normals(p_nom, self.obstacles)
        k0 = self._av_n
        Av[k0 : k0 + ns] = n[:, :, 0].ravel()
        Av[k0 + ns : k0 + 2 * ns] = n[:, :, 1].ravel()
        o = self.obstacles
        n_o = n[:, :, 0] * o[:, 0] + n[:, :, 1] * o[:, 1]
        lo[st.row_obs : st.row_obs + ns] = (n_o + pb.required_distance(n)).ravel()
    # dynamics right-hand side: f(x_k, u_k) - A_k x_k - B_k u_k (x_0 known: A_0 x_0 cancels)
    u_nom = pb.expand(u_red)
    rhs = f_nom.copy()
    rhs[:, 2] -= B[:, 2, 0] * u_nom[:, 0]
    rhs[:, 3] -= B[:, 3, 1] * u_nom[:, 1]
    rhs[1:] -= np.einsum("kij,kj->ki", A[1:], x_nom[1:-1])
    m_dyn = st.n_dyn
    lo[:m_dyn] = hi[:m_dyn] = rhs.ravel()
    lo[st.row_rate] += pb.u_prev[0]
    hi[st.row_rate] += pb.u_prev[0]
    v0 = pb.x0[3]
    lo[self._row_v] = np.minimum(w.v_min, v0 + self._reach - 1e-9)
    hi[self._row_v] = np.maximum(w.v_max, v0 - self._reach + 1e-9)
    return Pv, q, Av, lo, hi


# ---------------------------------------------------------------- the numpy code before numba
# (perf4: the compiled kernels of smfbench/estimators/kernels.py and smfbench/mpc/kernels.py;
# tests/test_kernels.py). The numpy functions these call (minkowski_sum_diag, remainder_bound,
# strip_update_axis, risk_terms, rollout, linearise, ...) stay in smfbench unchanged.


def smf_time_update_perf3(f, u: np.ndarray) -> None:
    """SetMembershipFilter.time_update before the kernels (f changed in place)."""
    from smfbench.estimators.smf import _sanitise as sanitise
    from smfbench.estimators.smf import _wrap
    from smfbench.sim.model import jacobian_x as jac
    from smfbench.sim.model import remainder_bound as rb
    from smfbench.sim.model import step as model_step

    c, P = f.center, f.shape
    F = jac(c, u, f.dt, f.wheelbase)
    rho = rb(c, P, f.dt)
    P_lin = F @ P @ F.T
    P_new = ell.minkowski_sum_diag(P_lin, ell.box_outer_diag(rho), f.minkowski)
    P_new = ell.minkowski_sum_diag(P_new, f._q_diag, f.minkowski)
    c_new = model_step(c, u, f.dt, f.wheelbase)
    c_new[THETA] = _wrap(c_new[THETA])
    f.center, f.shape = c_new, sanitise(P_new)


def smf_apply_measurement_perf3(f, y: np.ndarray, skip: frozenset[int] = frozenset()) -> list[int]:
    """SetMembershipFilter.apply_measurement before the kernels (f changed in place)."""
    from smfbench.estimators.smf import _sanitise as sanitise
    from smfbench.estimators.smf import _wrap

    c, P = f.center, f.shape
    rejected = []
    accepted = []
    for i in range(4):
        if i in skip:
            continue
        delta = y[i] - c[i]
        if i == THETA:
            delta = _wrap(delta)
        if abs(delta) > f.b_meas[i] + np.sqrt(P[i, i]):
            rejected.append(i)
        else:
            accepted.append(i)
    if f.measurement_update == "fusion" and not rejected and not skip:
        y_near = y.copy()
        y_near[THETA] = c[THETA] + wrap_angle(y[THETA] - c[THETA])
        res = ell.fuse_box(c, P, y_near, f.b_meas)
        if res.status == ell.EMPTY:
            rejected, accepted = [0, 1, 2, 3], []
        else:
            c, P = res.c, res.P
    else:
        for i in accepted:
            delta = y[i] - c[i]
            if i == THETA:
                delta = _wrap(delta)
            res = ell.strip_update_axis(c, P, i, c[i] + delta, f.b_meas[i], f.tighten)
            if res.status == ell.EMPTY:
                rejected.append(i)
                continue
            c, P = res.c, res.P
    c = c.copy()
    c[THETA] = _wrap(c[THETA])
    f.center, f.shape = c, sanitise(P)
    return rejected


def ukf_predict_perf3(f, u: np.ndarray) -> None:
    """UnscentedKalmanFilter.predict before the kernels (f changed in place)."""
    X = f._sigma_points(f.center, f.shape)
    Y = f.fx(X, u)
    m = f._mean(Y)
    r = f._residuals(Y, m)
    P = (r.T * f.Wc) @ r + f.Q
    f.center, f.shape = m, 0.5 * (P + P.T)


def ukf_update_perf3(f, y: np.ndarray) -> None:
    """UnscentedKalmanFilter.update before the kernels (f changed in place)."""
    from smfbench.estimators.ukf import _solve_right

    X = f._sigma_points(f.center, f.shape)
    z_mean = f._mean(X)
    rx = f._residuals(X, f.center)
    rz = f._residuals(X, z_mean)
    Pzz = (rz.T * f.Wc) @ rz + f.R
    Pxz = (rx.T * f.Wc) @ rz
    innovation = np.asarray(y, float) - z_mean
    if f.angle_index is not None:
        innovation[f.angle_index] = wrap_angle(innovation[f.angle_index])
    if f.gate is not None:
        nis = innovation**2 / np.diag(Pzz)
        keep = nis <= f.gate
        f.last_outlier = not bool(keep.all())
        f.outliers_rejected += int((~keep).sum())
        if not keep.all():
            if not keep.any():
                return
            S = Pzz[np.ix_(keep, keep)]
            C = Pxz[:, keep]
            K = _solve_right(S, C)
            x = f.center + K @ innovation[keep]
            if f.angle_index is not None:
                x[f.angle_index] = wrap_angle(x[f.angle_index])
            P = f.shape - K @ S @ K.T
            f.center, f.shape = x, 0.5 * (P + P.T)
            return
    K = _solve_right(Pzz, Pxz)
    x = f.center + K @ innovation
    if f.angle_index is not None:
        x[f.angle_index] = wrap_angle(x[f.angle_index])
    P = f.shape - K @ Pzz @ K.T
    f.center, f.shape = x, 0.5 * (P + P.T)


def assemble_perf3(self, pb, x_nom, u_red, A, B, f_nom, ref):
    """SQPController._assemble before the kernels (perf3, numpy)."""
    w, st = self.w, self.st
    N, J, ns = w.N, st.n_obs, st.ns
    Pv = self._Pv.copy()
    q = self._q.copy()
    qx = self._neg2Qs * ref  # (N, 4)
    p_nom = x_nom[1:, :2]
    if self.ctrl.risk and J:
        _, g, H = (margins.risk_terms if pb.G_pos is None else margins.zonotope_risk_terms)(
            p_nom,
            pb.P_pos if pb.G_pos is None else pb.G_pos,
            self.obstacles,
            w.r_vehicle,
            self.ctrl.risk_weight,
            self.ctrl.risk_gamma,
            self.ctrl.risk_eps,
        )
        Pv[:N] += H[:, 0, 0]
        Pv[N : 2 * N] += H[:, 0, 1]
        Pv[2 * N : 3 * N] += H[:, 1, 1]
        qx[:, :2] += g - np.einsum("kij,kj->ki", H, p_nom)
    q[: 4 * N] = qx.ravel()
    q[4 * N : 4 * N + 2] = -2.0 * w.Rd * pb.u_prev
    Av = self._Av.copy()
    Av[self._av_dyn] = (-A.reshape(N, 16)[1:, self._dyn_flat]).T.ravel()
    b0 = self._av_b
    Av[b0 : b0 + N] = -B[:, 2, 0]
    Av[b0 + N : b0 + 2 * N] = -B[:, 3, 1]
    lo, hi = self._lo.copy(), self._hi.copy()
    if J:
        n = margins.normals(p_nom, self.obstacles)
        k0 = self._av_n
        Av[k0 : k0 + ns] = n[:, :, 0].ravel()
        Av[k0 + ns : k0 + 2 * ns] = n[:, :, 1].ravel()
        o = self.obstacles
        n_o = n[:, :, 0] * o[:, 0] + n[:, :, 1] * o[:, 1]
        lo[st.row_obs : st.row_obs + ns] = (n_o + (self._clear + pb.margins(n))).ravel()
    u_nom = u_red[st.u_of_stage]
    rhs = f_nom.copy()
    rhs[:, 2] -= B[:, 2, 0] * u_nom[:, 0]
    rhs[:, 3] -= B[:, 3, 1] * u_nom[:, 1]
    rhs[1:] -= np.einsum("kij,kj->ki", A[1:], x_nom[1:-1])
    m_dyn = st.n_dyn
    lo[:m_dyn] = hi[:m_dyn] = rhs.ravel()
    lo[st.row_rate] += pb.u_prev[0]
    hi[st.row_rate] += pb.u_prev[0]
    v0 = pb.x0[3]
    lo[self._row_v] = np.minimum(w.v_min, v0 + self._reach - 1e-9)
    hi[self._row_v] = np.maximum(w.v_max, v0 - self._reach + 1e-9)
    return Pv, q, Av, lo, hi


# ---------------------------------------------------------------- the episode before sim/kernels.py


def project_numpy(
    path, p: np.ndarray, s_hint: float | None = None, window: float = 2.0, back: float = 0.5
) -> float:
    """ReferencePath.project before the kernel (sim/kernels.py)."""
    q = np.asarray(p, dtype=float).reshape(2)
    if not (np.isfinite(q).all() and (s_hint is None or math.isfinite(s_hint))):
        raise ValueError(f"project needs a finite point and hint, got p={q}, s_hint={s_hint}")
    lo, hi = 0.0, path.length
    if s_hint is not None:
        lo = min(max(float(s_hint) - back, 0.0), path.length)
        hi = min(max(float(s_hint) + window, lo), path.length)
    a, b = path._s[:-1], path._s[1:]
    use = (b >= lo) & (a <= hi)
    t = np.sum((q - path.points[:-1]) * path._d, axis=1) / path._seg**2
    s_seg = np.clip(a + t * path._seg, np.maximum(a, lo), np.minimum(b, hi))
    s_seg = s_seg[use]
    dist = np.linalg.norm(path.point(s_seg) - q, axis=1)
    return float(s_seg[int(np.argmin(dist))])


def horizon_numpy(
    path,
    s0: float,
    n: int,
    dt: float,
    v_ref: float,
    decel: float,
    theta0: float | None = None,
) -> np.ndarray:
    """ReferencePath.horizon before the kernel (sim/kernels.py): float recursion, then numpy."""
    if n < 0 or not (math.isfinite(dt) and dt > 0.0 and math.isfinite(s0)):
        raise ValueError(f"need n >= 0, dt > 0 and a finite s0, got n={n}, dt={dt}, s0={s0}")
    if theta0 is not None and not math.isfinite(theta0):
        raise ValueError(f"theta0 must be finite, got {theta0}")
    if not (math.isfinite(v_ref) and math.isfinite(decel) and v_ref >= 0.0 and decel > 0.0):
        raise ValueError(f"need v_ref >= 0 and decel > 0, got v_ref={v_ref}, decel={decel}")
    # the arc-length recursion in floats (the same operations as speed(), term by term)
    length, two_decel = path.length, 2.0 * decel
    sk = min(max(float(s0), 0.0), length)
    s_list, v_list = [sk], []
    for _ in range(n + 1):
        vk = min(v_ref, math.sqrt(two_decel * max(length - sk, 0.0)))
        v_list.append(vk)
        if len(s_list) <= n:
            sk = min(sk + dt * vk, length)
            s_list.append(sk)
    s = np.array(s_list)
    idx = np.clip(np.searchsorted(path._s, s, side="right") - 1, 0, len(path._seg) - 1)
    out = np.empty((n + 1, 4))
    t = (s - path._s[idx]) / path._seg[idx]
    out[:, :2] = path.points[idx] + t[:, None] * path._d[idx]
    theta = path._theta[idx]
    if n and np.any(np.abs(np.diff(theta)) >= math.pi):
        theta = np.unwrap(theta)
    if theta0 is not None:  # put stage 0 on the branch of the vehicle's heading
        theta = theta + 2.0 * math.pi * np.round((float(theta0) - theta[0]) / (2.0 * math.pi))
    out[:, 2] = theta
    out[:, 3] = v_list
    return out


def decide(positions: list, cfg) -> tuple[str | None, int | None]:
    """episode._decide as it was: classify() of the newest true position, or None to go on."""
    from smfbench.studies.episode import classify

    outcome, _ = classify(np.asarray(positions[-1:]), cfg)
    if outcome == "timeout":
        return None, None
    return outcome, len(positions) - 1


def project_input(u: np.ndarray, u_prev: np.ndarray, w) -> np.ndarray:
    """sqp.project_input as it was: min and max on numpy scalars."""
    lo = max(-w.delta_max, u_prev[0] - w.delta_rate_max)
    hi = min(w.delta_max, u_prev[0] + w.delta_rate_max)
    return np.array([min(max(u[0], lo), hi), min(max(u[1], -w.accel_max), w.accel_max)])


def hull_gap(sf, cx: float, cy: float, r0: float, r1: float) -> float:
    """SafetyFilter._hull_gap as it was (Python floats, math.hypot): the smallest gap of the
    box [cx -+ r0] x [cy -+ r1] to the workspace edges and the obstacles' discs."""
    x0, x1, y0, y1 = (float(v) for v in sf.workspace)
    gap = min(cx - r0 - x0, x1 - cx - r0, cy - r1 - y0, y1 - cy - r1)
    for ox, oy, r in sf.obstacles.tolist():
        e0, e1 = max(abs(ox - cx) - r0, 0.0), max(abs(oy - cy) - r1, 0.0)
        gap = min(gap, math.hypot(e0, e1) - r)
    return gap


def robust_target(sf, c: np.ndarray, G: np.ndarray) -> float:
    """SafetyFilter.robust_target as it was, in Python (skernels.robust_target's oracle)."""
    from smfbench.mpc.safety import HOLD_PROBE_M

    r_v = min(float(np.abs(G[3]).sum()) + sf.p.hold_retreat, sf.p.reverse_speed)
    r0, r1 = float(np.abs(G[0]).sum()), float(np.abs(G[1]).sum())
    cx, cy, th = float(c[0]), float(c[1]), float(c[THETA])
    if hull_gap(sf, cx, cy, r0, r1) >= sf.r_vehicle + sf.p.hold_range_m:
        return 0.0
    dx, dy = HOLD_PROBE_M * math.cos(th), HOLD_PROBE_M * math.sin(th)
    ahead = hull_gap(sf, cx + dx, cy + dy, r0, r1)
    behind = hull_gap(sf, cx - dx, cy - dy, r0, r1)
    return -r_v if behind >= ahead else r_v
