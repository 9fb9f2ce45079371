"""Nonlinear ellipsoidal set-membership filter (DESIGN.md section 3, MATH.md sections 1-3)."""

from __future__ import annotations

import math

import numpy as np

from smfbench.dispatch import direct
from smfbench.estimators import kernels
from smfbench.estimators.outliers import make_policy
from smfbench.sets import ellipsoid as ell
from smfbench.sets.ellipsoid import Ellipsoid
from smfbench.sim import motion
from smfbench.sim.model import THETA, jacobian_x, remainder_bound, step, wrap_angle

_MIN_BOUND = 1e-6  # a zero-width strip would collapse the set: floor the bound the filter uses
# the per-step kernels without numba's type dispatch (dispatch.direct)
_SMF_TIME_UPDATE = direct(kernels, "smf_time_update")
_SMF_MOTION_TIME_UPDATE = direct(kernels, "smf_motion_time_update")
_SMF_SEQUENTIAL_UPDATE = direct(kernels, "smf_sequential_update")
_ELLIPSOID_CONTAINS = direct(kernels, "ellipsoid_contains")
_ELLIPSOID_HULL = direct(kernels, "ellipsoid_hull")


class SetMembershipFilter:
    """Ellipsoid E(center, shape) meant to contain the true state whenever the noise is bounded."""

    def __init__(
        self,
        y0: np.ndarray,
        process_bound: np.ndarray,
        measurement_bound: np.ndarray,
        dt: float,
        wheelbase: float,
        minkowski: str = "volume",
        measurement_update: str = "sequential",
        tighten: bool = True,
        reset_after: int = 5,
        outliers: str = "reset",
        omne_window: int = 5,
        motion_model: bool = False,
    ) -> None:
        self.dt = dt
        self.motion_model = motion_model  # process_bound is then the eps box (sim/motion.py)
        self.b_eps = np.ascontiguousarray(process_bound, float) if motion_model else None
        self.wheelbase = wheelbase
        self.minkowski = minkowski
        self.measurement_update = measurement_update
        self.tighten = tighten
        self.reset_after = reset_after
        self.b_meas = np.maximum(np.asarray(measurement_bound, float), _MIN_BOUND)
        if not motion_model:
            self.Q_box = ell.box_outer_shape(np.asarray(process_bound, float))
            self._q_diag = np.diag(self.Q_box).copy()
        self.R_box = ell.box_outer_shape(self.b_meas)
        self.outliers_rejected = 0
        self.resets = 0
        self.last_outlier = False
        self.policy = make_policy(outliers, reset_after, omne_window)
        self._initialise(np.asarray(y0, float))

    def _initialise(self, y: np.ndarray) -> None:
        self.center = y.astype(float).copy()
        self.center[THETA] = wrap_angle(self.center[THETA])
        self.shape = self.R_box.copy()

    def predict(self, u: np.ndarray) -> None:
        """Time update, through the outlier policy (which may remember the set first)."""
        self.policy.predict(self, u)

    def update(self, y: np.ndarray) -> None:
        """Measurement update with the outlier policy's rejection and reset rule (DESIGN.md 3.4)."""
        self.policy.update(self, np.asarray(y, float))

    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        """A copy of (centre (4,), shape (4, 4))."""
        return self.center.copy(), self.shape.copy()

    def restore(self, snap: tuple[np.ndarray, np.ndarray]) -> None:
        """Make a snapshot the current set."""
        self.center, self.shape = snap[0].copy(), snap[1].copy()

    def reinitialise(self, y: np.ndarray) -> None:
        """Restart from the measurement: c = y, P = the box's outer ellipsoid."""
        self._initialise(y)

    def time_update(self, u: np.ndarray) -> None:
        """Time update: centre through f; shape ((F P F') (+) D) (+) Q_box; under the motion
        model ((F P F') (+) D) (+) Q_eps and the speed floor (compiled kernels:
        kernels.smf_time_update, kernels.smf_motion_time_update; a case they do not restate
        runs the numpy code, _time_update_numpy)."""
        if self.minkowski in ("volume", "trace"):
            volume = self.minkowski == "volume"
            if self.motion_model:
                c, P, status = _SMF_MOTION_TIME_UPDATE(
                    _f64(self.center),
                    _f64(self.shape),
                    _f64(u),
                    self.b_eps,
                    float(self.dt),
                    float(self.wheelbase),
                    volume,
                )
            else:
                c, P, status = _SMF_TIME_UPDATE(
                    _f64(self.center),
                    _f64(self.shape),
                    _f64(u),
                    float(self.dt),
                    float(self.wheelbase),
                    self._q_diag,
                    volume,
                    float(np.tan(u[0])),  # numpy's tan, as step() takes it
                )
            if status == kernels.OK:
                self.center, self.shape = c, P
                return
            if status == kernels.NON_FINITE:
                raise FloatingPointError("SMF shape matrix became non-finite")
        self._time_update_numpy(u)  # the general Minkowski sum, or the numpy code's own error

    def _time_update_numpy(self, u: np.ndarray) -> None:
        """time_update in numpy (the kernels' fallback and the tests' reference)."""
        if self.motion_model:
            self._time_update_motion(u)
            return
        c, P = self.center, self.shape
        F = jacobian_x(c, u, self.dt, self.wheelbase)
        rho = remainder_bound(c, P, self.dt)
        P_lin = F @ P @ F.T
        P_new = ell.minkowski_sum_diag(P_lin, ell.box_outer_diag(rho), self.minkowski)
        P_new = ell.minkowski_sum_diag(P_new, self._q_diag, self.minkowski)
        c_new = step(c, u, self.dt, self.wheelbase)
        c_new[THETA] = _wrap(c_new[THETA])
        self.center, self.shape = c_new, _sanitise(P_new)

    def _time_update_motion(self, u: np.ndarray) -> None:
        """The motion model's time update in numpy (kernels.smf_motion_time_update's fallback
        and the tests' reference): ((F P F') (+) D) (+) Q_eps, D the remainder box over the joint
        box of (the ellipsoid's interval hull, eps), Q_eps the outer ellipsoid of the linearised
        eps box (motion.noise_shape), then the speed floor."""
        c, P = self.center, self.shape
        F = jacobian_x(c, u, self.dt, self.wheelbase)
        half = np.sqrt(np.maximum(np.diag(P), 0.0))
        rho = motion.remainder_box(c, half, u, self.b_eps, self.dt, self.wheelbase)
        P_new = ell.minkowski_sum_diag(F @ P @ F.T, ell.box_outer_diag(rho), self.minkowski)
        Q = motion.noise_shape(c, u, self.b_eps, self.dt, self.wheelbase)
        if np.any(Q != 0.0):
            P_new = ell.minkowski_sum(P_new, Q, self.minkowski)
        c_new, P_new = motion.speed_floor_ellipsoid(
            motion.nominal(c, u, self.dt, self.wheelbase), _sanitise(P_new), self.minkowski
        )
        self.center, self.shape = c_new, _sanitise(P_new)

    def apply_measurement(self, y: np.ndarray, skip: frozenset[int] = frozenset()) -> list[int]:
        """Intersect with the strips of y (4,) but `skip`; return the rejected components.

        The sequential strips run in a compiled kernel; the fusion path runs in numpy.
        """
        if self.measurement_update == "fusion":
            return self._apply_measurement_numpy(y, skip)
        mask = np.zeros(4, np.bool_)
        for i in skip:
            mask[i] = True
        c, P, rejected, status = _SMF_SEQUENTIAL_UPDATE(
            _f64(self.center), _f64(self.shape), _f64(y), self.b_meas, mask, bool(self.tighten)
        )
        if status == kernels.NON_FINITE:
            raise FloatingPointError("SMF shape matrix became non-finite")
        self.center, self.shape = c, P
        return rejected.tolist()

    def _apply_measurement_numpy(
        self, y: np.ndarray, skip: frozenset[int] = frozenset()
    ) -> list[int]:
        """apply_measurement in numpy (the fusion path and the tests' reference)."""
        c, P = self.center, self.shape
        rejected = []
        accepted = []
        for i in range(4):
            if i in skip:
                continue
            delta = y[i] - c[i]
            if i == THETA:
                delta = _wrap(delta)
            if abs(delta) > self.b_meas[i] + np.sqrt(P[i, i]):
                rejected.append(i)
            else:
                accepted.append(i)
        if self.measurement_update == "fusion" and not rejected and not skip:
            y_near = y.copy()
            y_near[THETA] = c[THETA] + wrap_angle(y[THETA] - c[THETA])
            res = ell.fuse_box(c, P, y_near, self.b_meas)
            if res.status == ell.EMPTY:
                rejected, accepted = [0, 1, 2, 3], []
            else:
                c, P = res.c, res.P
        else:
            for i in accepted:
                delta = y[i] - c[i]
                if i == THETA:
                    delta = _wrap(delta)
                res = ell.strip_update_axis(c, P, i, c[i] + delta, self.b_meas[i], self.tighten)
                if res.status == ell.EMPTY:
                    rejected.append(i)
                    continue
                c, P = res.c, res.P
        c = c.copy()
        c[THETA] = _wrap(c[THETA])
        self.center, self.shape = c, _sanitise(P)
        return rejected

    def uncertainty_set(self, kappa_sigma: float = 1.0) -> Ellipsoid:
        """The current ellipsoid E(center, shape), guaranteed (kappa_sigma: unused)."""
        return Ellipsoid(self.center, self.shape)

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether the state x (4,) lies in the current ellipsoid (heading difference wrapped).

        Compiled (kernels.ellipsoid_contains, the same verdicts as Ellipsoid.contains:
        tests/test_kernels.py); a singular shape or a non-finite input takes the numpy test."""
        P, x = self.shape, np.asarray(x)
        if P.dtype == np.float64 and P.shape == (4, 4) and x.shape == self.center.shape == (4,):
            verdict = _ELLIPSOID_CONTAINS(_f64(self.center), _f64(P), _f64(x), float(tol))
            if verdict != kernels.UNDECIDED:
                return verdict == kernels.INSIDE
        return self._contains_numpy(x, tol)

    def _contains_numpy(self, x: np.ndarray, tol: float = 1e-9) -> bool:
        """contains in numpy (Ellipsoid.contains; the tests' reference)."""
        return self.uncertainty_set().contains(x, tol)

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        """The ellipsoid's interval hull c -+ sqrt(diag P) (4,), (4,) (exact; compiled,
        kernels.ellipsoid_hull, bit for bit Ellipsoid.interval_hull)."""
        P = self.shape
        if P.dtype == np.float64 and P.shape == (4, 4) and self.center.shape == (4,):
            hull = _ELLIPSOID_HULL(_f64(self.center), _f64(P))
            return hull[0], hull[1]
        return self.uncertainty_set().interval_hull()


def _f64(a: np.ndarray) -> np.ndarray:
    """a as a C-contiguous float64 array: the one signature each kernel is compiled for."""
    return np.ascontiguousarray(a, dtype=np.float64)


def _wrap(a: float) -> float:
    """wrap_angle of one angle in Python floats: the same fmod and sign fix as np.mod."""
    return math.pi - (math.pi - float(a)) % (2.0 * math.pi)


def _sanitise(P: np.ndarray) -> np.ndarray:
    """Symmetrise and keep positive definite (tiny jitter only if a Cholesky factor fails)."""
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(P)):
        raise FloatingPointError("SMF shape matrix became non-finite")
    if ell.cholesky_lower(P) is not None:
        return P
    jitter = 1e-12 * max(np.trace(P) / 4.0, 1e-12)
    for _ in range(7):
        P = P + jitter * np.eye(4)
        if ell.cholesky_lower(P) is not None:
            return P
        jitter *= 10.0
    return P + jitter * np.eye(4)  # the eighth jitter, as the loop of eight tries left it
