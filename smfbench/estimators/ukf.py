"""Unscented Kalman filter with an angle-aware mean (DESIGN.md section 4, MATH.md section 5)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg.lapack import dgesv, dpotrf

from smfbench.dispatch import direct
from smfbench.estimators import kernels
from smfbench.sets.box import Box
from smfbench.sim import motion
from smfbench.sim.model import THETA, step, wrap_angle

# the per-step kernels without numba's type dispatch (dispatch.direct)
_UKF_PREDICT = direct(kernels, "ukf_predict")
_UKF_UPDATE = direct(kernels, "ukf_update")
_MOTION_UKF_PREDICT = direct(kernels, "motion_ukf_predict")


class UnscentedKalmanFilter:
    """Van der Merwe scaled-sigma-point UKF for x+ = fx(x, u) + w, y = x + e."""

    def __init__(
        self,
        y0: np.ndarray,
        Q: np.ndarray,
        R: np.ndarray,
        fx: Callable[[np.ndarray, np.ndarray], np.ndarray],
        alpha: float = 0.5,
        beta: float = 2.0,
        kappa: float = 0.0,
        angle_index: int | None = THETA,
        gate_prob: float | None = None,
    ) -> None:
        n = len(y0)
        self.n = n
        self.fx = fx
        self.Q = np.asarray(Q, float)
        self.R = np.asarray(R, float)
        self.angle_index = angle_index
        lam = alpha * alpha * (n + kappa) - n
        if n + lam <= 0:
            raise ValueError(f"UKF needs n + lambda > 0; got alpha={alpha}, kappa={kappa}")
        self.scale = n + lam
        self.Wm = np.full(2 * n + 1, 0.5 / self.scale)
        self.Wc = self.Wm.copy()
        self.Wm[0] = lam / self.scale
        self.Wc[0] = self.Wm[0] + 1.0 - alpha * alpha + beta
        self._Wm1 = self.Wm[1:]  # weights of the offsets from the reference point
        self.center = np.asarray(y0, float).copy()
        if angle_index is not None:
            self.center[angle_index] = wrap_angle(self.center[angle_index])
        self.shape = self.R.copy() if np.any(self.R) else 1e-6 * np.eye(n)
        self.outliers_rejected = 0
        self.resets = 0
        self.last_outlier = False
        # chi-square(1) quantile: a component whose normalised innovation squared exceeds it is
        # skipped (y = x + e is linear, so dropping its rows is the joint update without it)
        self.gate = None if gate_prob is None else _chi2_1_quantile(gate_prob)
        # the compiled kernels run the bicycle model of bicycle_fx; any other fx runs in numpy
        self._bicycle = getattr(fx, "bicycle", None) if n == 4 else None
        # the measurement update does not depend on fx: compiled for every 4-state filter that
        # keeps this class's sigma points, mean, residuals and update (a subclass changing one
        # keeps its numpy code)
        base = UnscentedKalmanFilter
        own = ("_sigma_points", "_mean", "_residuals", "_update_numpy", "_update_rows")
        self._compiled_update = (
            n == 4
            and len(self.R) == n
            and all(getattr(type(self), name) is getattr(base, name) for name in own)
        )
        self._angle = -1 if angle_index is None else int(angle_index)
        self.Q = np.ascontiguousarray(self.Q)
        self.R = np.ascontiguousarray(self.R)

    def _sigma_points(self, x: np.ndarray, P: np.ndarray) -> np.ndarray:
        St = cholesky_jitter(self.scale * P).T
        n = self.n
        X = np.empty((2 * n + 1, n))  # (2n+1, n): columns of S as offsets
        X[0] = x
        np.add(x, St, out=X[1 : n + 1])
        np.subtract(x, St, out=X[n + 1 :])
        return X

    def _mean(self, Y: np.ndarray) -> np.ndarray:
        """Weighted mean in reference-point form, wrapping only the angle."""
        d = Y[1:] - Y[0]
        a = self.angle_index
        if a is not None:
            d[:, a] = wrap_angle(d[:, a])
        m = Y[0] + self._Wm1 @ d
        if a is not None:
            m[a] = wrap_angle(m[a])
        return m

    def _residuals(self, Y: np.ndarray, m: np.ndarray) -> np.ndarray:
        r = Y - m
        if self.angle_index is not None:
            r[:, self.angle_index] = wrap_angle(r[:, self.angle_index])
        return r

    def predict(self, u: np.ndarray) -> None:
        """Propagate the sigma points through fx; covariance plus Q (compiled for bicycle_fx)."""
        if self._bicycle is None:
            self._predict_numpy(u)
            return
        dt, wheelbase = self._bicycle
        self.center, self.shape = _UKF_PREDICT(
            _f64(self.center),
            _f64(self.shape),
            _f64(u),
            self.Q,
            self.Wm,
            self.Wc,
            float(self.scale),
            self._angle,
            dt,
            wheelbase,
            float(np.tan(u[0])),  # numpy's tan, as step() takes it
        )

    def _predict_numpy(self, u: np.ndarray) -> None:
        """predict in numpy (any fx; the tests' reference)."""
        X = self._sigma_points(self.center, self.shape)
        Y = self.fx(X, u)
        m = self._mean(Y)
        r = self._residuals(Y, m)
        P = (r.T * self.Wc) @ r + self.Q
        self.center, self.shape = m, 0.5 * (P + P.T)

    def update(self, y: np.ndarray) -> None:
        """Measurement update with y = x + e; sigma points redrawn from the prediction."""
        if not self._compiled_update:
            self._update_numpy(y)
            return
        x, P, n_rej = _UKF_UPDATE(
            _f64(self.center),
            _f64(self.shape),
            _f64(y),
            self.R,
            self.Wm,
            self.Wc,
            float(self.scale),
            self._angle,
            0.0 if self.gate is None else self.gate,
            self.gate is not None,
        )
        if self.gate is not None:
            self.last_outlier = n_rej > 0
            self.outliers_rejected += n_rej
        self.center, self.shape = x, P

    def _update_numpy(self, y: np.ndarray) -> None:
        """update in numpy (any fx; the tests' reference)."""
        X = self._sigma_points(self.center, self.shape)
        z_mean = self._mean(X)
        rx = self._residuals(X, self.center)
        rz = self._residuals(X, z_mean)
        Pzz = (rz.T * self.Wc) @ rz + self.R
        Pxz = (rx.T * self.Wc) @ rz
        innovation = np.asarray(y, float) - z_mean
        if self.angle_index is not None:
            innovation[self.angle_index] = wrap_angle(innovation[self.angle_index])
        if self.gate is not None:
            nis = innovation**2 / np.diag(Pzz)
            keep = nis <= self.gate
            self.last_outlier = not bool(keep.all())
            self.outliers_rejected += int((~keep).sum())
            if not keep.all():
                self._update_rows(keep, Pzz, Pxz, innovation)
                return
        K = _solve_right(Pzz, Pxz)
        x = self.center + K @ innovation
        if self.angle_index is not None:
            x[self.angle_index] = wrap_angle(x[self.angle_index])
        P = self.shape - K @ Pzz @ K.T
        self.center, self.shape = x, 0.5 * (P + P.T)

    def _update_rows(self, keep: np.ndarray, Pzz, Pxz, innovation) -> None:
        """The joint update with only the measurement components `keep` (bool (m,))."""
        if not keep.any():
            return
        S = Pzz[np.ix_(keep, keep)]
        C = Pxz[:, keep]
        K = _solve_right(S, C)
        x = self.center + K @ innovation[keep]
        if self.angle_index is not None:
            x[self.angle_index] = wrap_angle(x[self.angle_index])
        P = self.shape - K @ S @ K.T
        self.center, self.shape = x, 0.5 * (P + P.T)

    def uncertainty_set(self, kappa_sigma: float) -> Box:
        """The kappa-sigma box of the current covariance (a heuristic, not guaranteed)."""
        return Box.k_sigma(self.center, self.shape, kappa_sigma)


def _f64(a: np.ndarray) -> np.ndarray:
    """a as a C-contiguous float64 array: the one signature each kernel is compiled for."""
    return np.ascontiguousarray(a, dtype=np.float64)


def _chi2_1_quantile(p: float) -> float:
    """The chi-square(1) quantile at p: 2 gammaincinv(1/2, p), what scipy.stats.chi2.ppf(p, 1)
    computes (bit for bit, tested), without importing scipy.stats (0.6 s a process)."""
    from scipy.special import gammaincinv

    return float(2 * gammaincinv(0.5, p))


def _solve_right(M: np.ndarray, C: np.ndarray) -> np.ndarray:
    """K = C M^-1, as np.linalg.solve(M.T, C.T).T (LAPACK dgesv called directly)."""
    _, _, K_T, info = dgesv(M.T, C.T)
    if info != 0:
        raise np.linalg.LinAlgError("Singular matrix")
    return np.ascontiguousarray(K_T).T  # the memory layout of the old K: the same matmul kernels


def cholesky_jitter(A: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor with escalating jitter, else an eigenvalue-clipped factor."""
    A = 0.5 * (A + A.T)
    L, info = dpotrf(A, lower=1, clean=1)  # np.linalg.cholesky's factor, without its overhead
    if info == 0:
        return L
    n = A.shape[0]
    base = 1e-12 * max(np.trace(A) / n, 1e-300)
    for k in range(0, 6):
        L, info = dpotrf(A + base * 10.0**k * np.eye(n), lower=1, clean=1)
        if info == 0:
            return L
    w, V = np.linalg.eigh(A)
    return V * np.sqrt(np.clip(w, base, None))


def bicycle_fx(dt: float, wheelbase: float) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The process model as fx(X (k, 4), u (2,)) for the UKF."""

    def fx(X: np.ndarray, u: np.ndarray) -> np.ndarray:
        return step(X, np.broadcast_to(u, X.shape[:-1] + (2,)), dt, wheelbase)

    fx.bicycle = (float(dt), float(wheelbase))  # the UKF runs this model in its kernels
    return fx


class MotionUKF(UnscentedKalmanFilter):
    """The UKF on the motion model (sim/motion.py): sigma points through the nominal plant (eps =
    0, the speed floor kept), plus the state-dependent covariance Q(x, u) = F_eps Cov(eps)
    F_eps' at the mean (motion.ukf_process_covariance), floored where it vanishes (at rest)."""

    def __init__(
        self,
        y0: np.ndarray,
        eps_cov: np.ndarray,
        R: np.ndarray,
        dt: float,
        wheelbase: float,
        floor: float = 1e-10,
        **kwargs,
    ) -> None:
        super().__init__(y0, np.zeros((4, 4)), R, motion_fx(dt, wheelbase), **kwargs)
        self.eps_cov = np.ascontiguousarray(eps_cov, float)
        self.dt, self.wheelbase, self.floor = float(dt), float(wheelbase), float(floor)

    def predict(self, u: np.ndarray) -> None:
        """Q(x_hat, u) from the current mean, then the unscented prediction (compiled:
        kernels.motion_ukf_predict; _predict_motion_numpy is its reference)."""
        self.center, self.shape, self.Q = _MOTION_UKF_PREDICT(
            _f64(self.center),
            _f64(self.shape),
            _f64(u),
            self.eps_cov,
            self.floor,
            self.Wm,
            self.Wc,
            float(self.scale),
            self._angle,
            self.dt,
            self.wheelbase,
        )

    def _predict_motion_numpy(self, u: np.ndarray) -> None:
        """predict in numpy (the tests' reference)."""
        Q = motion.ukf_process_covariance(self.center, u, self.eps_cov, self.dt, self.wheelbase)
        self.Q = Q + np.diag(np.where(np.diag(Q) > 0.0, 0.0, self.floor))
        self._predict_numpy(u)


def motion_fx(dt: float, wheelbase: float) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The motion model's nominal step (eps = 0, speed floor) as fx(X (k, 4), u (2,))."""

    def fx(X: np.ndarray, u: np.ndarray) -> np.ndarray:
        return motion.step_many(np.asarray(X, float).reshape(-1, 4), u, dt, wheelbase)

    return fx
