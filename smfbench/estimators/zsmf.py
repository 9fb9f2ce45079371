"""Nonlinear zonotopic set-membership filter: the SMF of smf.py on zonotopes instead of ellipsoids.

predict: centre through f, generators through the Jacobian, the rigorous Taylor remainder as a box
from the set's interval hull (model.remainder_bound_box), the process box added as generators.
update: each measured component is a strip |y_i - x_i| <= b_i (heading residual wrapped),
intersected with the member of Alamo et al.'s family with the smallest interval hull (or the
F-radius minimising one; zonotope.py), then the order is reduced (Girard by default).
Outliers and resets through the same policies as smf.py (estimators/outliers.py, DESIGN.md 3.4).
"""

from __future__ import annotations

import math

import numpy as np

from smfbench.dispatch import direct
from smfbench.estimators import zkernels as zk
from smfbench.estimators.outliers import make_policy
from smfbench.sets import zonotope as zono
from smfbench.sets.zonotope import Zonotope
from smfbench.sim import motion
from smfbench.sim.model import THETA, jacobian_x, remainder_bound_box, step, wrap_angle

_MIN_BOUND = 1e-6  # a zero-width strip would collapse the set: floor the bound the filter uses
_HEADROOM = 4.0  # predict reduces only past order + this many extra generators per dimension
_NO_SKIP = np.zeros(4, bool)  # the kernel's skip mask when none is skipped (never written)
# the per-step kernels without numba's type dispatch (dispatch.direct)
_ZSMF_TIME_UPDATE = direct(zk, "zsmf_time_update")
_ZSMF_MOTION_TIME_UPDATE = direct(zk, "zsmf_motion_time_update")
_ZSMF_APPLY_MEASUREMENT = direct(zk, "zsmf_apply_measurement")
_ZONOTOPE_CONTAINS = direct(zk, "zonotope_contains")
_OUTER_ELLIPSOID = direct(zk, "outer_ellipsoid")
_ZONOTOPE_HULL = direct(zk, "zonotope_hull")


class ZonotopeSMF:
    """Zonotope Z(center, generators) meant to contain the true state whenever the noise is bounded.

    `center` is also the point estimate: it is the centre of Z and of its interval hull.
    `shape` is an ellipsoid containing Z (zonotope.outer_ellipsoid), for code that reads P.
    """

    def __init__(
        self,
        y0: np.ndarray,
        process_bound: np.ndarray,
        measurement_bound: np.ndarray,
        dt: float,
        wheelbase: float,
        order: float = 4.0,
        reduction: str = "girard",
        strip_gain: str = "hull",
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
        self.order = order
        self.reduction = reduction
        self.strip_gain = strip_gain
        self.tighten = tighten
        self.reset_after = reset_after
        self.b_meas = np.maximum(np.asarray(measurement_bound, float), _MIN_BOUND)
        if not motion_model:
            _, G_proc = zono.from_box(np.zeros(4), np.asarray(process_bound, float))
            self.G_proc = np.ascontiguousarray(G_proc)  # C order for the kernel (same values)
        self.outliers_rejected = 0
        self.resets = 0
        self.last_outlier = False
        self.policy = make_policy(outliers, reset_after, omne_window)
        self._initialise(np.asarray(y0, float))

    def _initialise(self, y: np.ndarray) -> None:
        c = y.astype(float).copy()
        c[THETA] = wrap_angle(c[THETA])
        self.center, self.generators = zono.from_box(c, self.b_meas)
        self._refresh()

    def _refresh(self) -> None:
        if not (np.isfinite(self.center).all() and np.isfinite(self.generators).all()):
            raise FloatingPointError("zonotope SMF became non-finite")
        self._shape = None

    @property
    def shape(self) -> np.ndarray:
        """An ellipsoid shape (4, 4) containing the zonotope (computed when read; compiled,
        zkernels.outer_ellipsoid, bit for bit zonotope.outer_ellipsoid: tests/test_kernels.py)."""
        if self._shape is None:
            G = self.generators
            if G.dtype == np.float64 and G.ndim == 2 and G.shape[0] == 4 and np.isfinite(G).all():
                self._shape = _OUTER_ELLIPSOID(np.ascontiguousarray(G))
            else:
                self._shape = zono.outer_ellipsoid(G)
        return self._shape

    def predict(self, u: np.ndarray) -> None:
        """Time update, through the outlier policy (which may remember the set first)."""
        self.policy.predict(self, u)

    def update(self, y: np.ndarray) -> None:
        """Measurement update with the outlier policy's rejection and reset rule (DESIGN.md 3.4)."""
        self.policy.update(self, np.asarray(y, float))

    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        """A copy of (centre (4,), generators (4, m))."""
        return self.center.copy(), self.generators.copy()

    def restore(self, snap: tuple[np.ndarray, np.ndarray]) -> None:
        """Make a snapshot the current set."""
        self.center, self.generators = snap[0].copy(), snap[1].copy()
        self._refresh()

    def reinitialise(self, y: np.ndarray) -> None:
        """Restart from the measurement: the measurement box."""
        self._initialise(np.asarray(y, float))

    def _kernel_order(self) -> bool | None:
        """The generators' memory order the kernels are told (True: C, False: F), or None where
        they cannot take the set: not a float64 (4, m) array in either order, or a centre that
        is not (4,)."""
        G = self.generators
        c_order = bool(G.flags.c_contiguous)
        if (
            G.dtype == np.float64
            and G.ndim == 2
            and G.shape[0] == 4
            and (c_order or G.flags.f_contiguous)
            and self.center.shape == (4,)
        ):
            return c_order
        return None

    def time_update(self, u: np.ndarray) -> None:
        """Time update: Z+ = f(c) + F (Z - c) + box(rho) + box(b_w); under the motion model
        f(c) + F (Z - c) + F_eps box(b_eps) + box(rho over the joint box), then the speed floor
        (motion.time_update_zonotope).

        With Girard's reduction both models run compiled (zkernels.zsmf_time_update and
        zsmf_motion_time_update, bit for bit _time_update_numpy, the generators' memory order
        too); another reduction and a non-finite input run the numpy code.
        """
        G = self.generators
        u = np.ascontiguousarray(u, float)
        c_order = self._kernel_order()
        if c_order is not None and self.reduction == "girard" and u.shape == (2,):
            kernel = self._motion_kernel if self.motion_model else self._additive_kernel
            if kernel(G, c_order, u):
                return
        self._time_update_numpy(u)

    def _additive_kernel(self, G: np.ndarray, c_order: bool, u: np.ndarray) -> bool:
        """The additive model's time update by zkernels.zsmf_time_update; False where it
        leaves the step to numpy."""
        c_new, G_new, reduced, status = _ZSMF_TIME_UPDATE(
            np.ascontiguousarray(self.center, float),
            np.ascontiguousarray(G),
            c_order,
            u,
            np.ascontiguousarray(self.G_proc, float),
            self.dt,
            self.wheelbase,
            float(np.tan(u[0])),  # numpy's tan, as step() takes it
            (self.order + _HEADROOM) * 4,
            max(int(math.floor(self.order * 4 + 1e-9)), 4),  # reduce_order's limit
        )
        if status == zk.FALLBACK:
            return False
        self.center = c_new  # reduce_order's (compact's) F order, else np.hstack's C order
        self.generators = np.asfortranarray(G_new) if reduced else G_new
        if status == zk.NON_FINITE:
            self._refresh()  # raises
        self._shape = None
        return True

    def _motion_kernel(self, G: np.ndarray, c_order: bool, u: np.ndarray) -> bool:
        """The motion model's time update by zkernels.zsmf_motion_time_update (the generators
        in the memory order numpy's leaves them); False where it leaves the step to numpy."""
        c_new, G_new, new_c_order, status = _ZSMF_MOTION_TIME_UPDATE(
            np.ascontiguousarray(self.center, float),
            np.ascontiguousarray(G),
            c_order,
            u,
            self.b_eps,
            self.dt,
            self.wheelbase,
            (self.order + _HEADROOM) * 4,
            max(int(math.floor(self.order * 4 + 1e-9)), 4),  # reduce_order's limit
        )
        if status == zk.FALLBACK:
            return False
        self.center = c_new
        self.generators = G_new if new_c_order else np.asfortranarray(G_new)
        if status == zk.NON_FINITE:
            self._refresh()  # raises
        self._shape = None
        return True

    def _time_update_numpy(self, u: np.ndarray) -> None:
        """time_update in numpy (any model and reduction; the tests' reference)."""
        c, G = self.center, self.generators
        if self.motion_model:
            c_new, G_new = motion.time_update_zonotope(c, G, u, self.b_eps, self.dt, self.wheelbase)
            if G_new.shape[1] > (self.order + _HEADROOM) * 4:
                G_new = zono.reduce_order(c_new, G_new, self.order, self.reduction)
            self.center, self.generators = c_new, G_new
            self._refresh()
            return
        F = jacobian_x(c, u, self.dt, self.wheelbase)
        rho = remainder_bound_box(c, zono.radius(G), self.dt)
        _, G_rem = zono.from_box(np.zeros(4), rho)
        G_new = np.hstack([F @ G, G_rem, self.G_proc])
        if G_new.shape[1] > (self.order + _HEADROOM) * 4:
            G_new = zono.reduce_order(c, G_new, self.order, self.reduction)
        c_new = step(c, u, self.dt, self.wheelbase)
        c_new[THETA] = wrap_angle(c_new[THETA])
        self.center, self.generators = c_new, G_new
        self._refresh()

    def apply_measurement(self, y: np.ndarray, skip: frozenset[int] = frozenset()) -> list[int]:
        """Intersect with the strips of y (4,) but `skip`, then reduce; return the rejected.

        The hull gain with Girard's reduction runs compiled (zkernels.zsmf_apply_measurement,
        bit for bit _apply_measurement_numpy); other options, and a non-finite measurement or
        state, run the numpy code.
        """
        y = np.asarray(y, float)
        G = self.generators
        c_order = self._kernel_order()
        if (
            c_order is not None
            and self.strip_gain == "hull"
            and self.reduction == "girard"
            and y.shape == (4,)
        ):
            skip_mask = np.array([i in skip for i in range(4)]) if skip else _NO_SKIP
            c, G_red, rejected, status = _ZSMF_APPLY_MEASUREMENT(
                np.ascontiguousarray(self.center, float),
                np.ascontiguousarray(G),
                c_order,
                np.ascontiguousarray(y, float),
                skip_mask,
                np.ascontiguousarray(self.b_meas, float),
                bool(self.tighten),
                max(int(math.floor(self.order * G.shape[0] + 1e-9)), G.shape[0]),
            )
            if status != zk.FALLBACK:
                self.center = c
                self.generators = np.asfortranarray(G_red)  # reduce_order's (compact's) F order
                if status == zk.NON_FINITE:
                    self._refresh()  # raises
                self._shape = None
                return rejected.tolist()
        return self._apply_measurement_numpy(y, skip)

    def _apply_measurement_numpy(
        self, y: np.ndarray, skip: frozenset[int] = frozenset()
    ) -> list[int]:
        """apply_measurement in numpy (any gain and reduction; the tests' reference)."""
        y = np.asarray(y, float)
        c, G = self.center, self.generators
        r = zono.radius(G)
        rejected, accepted = [], []
        for i in range(4):
            if i in skip:
                continue
            delta = y[i] - c[i]
            if i == THETA:
                delta = wrap_angle(delta)
            (rejected if abs(delta) > self.b_meas[i] + r[i] else accepted).append(i)
        h = np.zeros(4)
        for i in accepted:
            delta = y[i] - c[i]
            if i == THETA:
                delta = wrap_angle(delta)
            h[:] = 0.0
            h[i] = 1.0
            res = zono.strip_intersection(
                c, G, h, c[i] + delta, self.b_meas[i], self.tighten, gain=self.strip_gain
            )
            if res is None:
                rejected.append(i)
                continue
            c, G = res
        c = c.copy()
        c[THETA] = wrap_angle(c[THETA])
        self.center = c
        self.generators = zono.reduce_order(c, G, self.order, self.reduction)
        self._refresh()
        return rejected

    def uncertainty_set(self, kappa_sigma: float = 1.0) -> Zonotope:
        """The current zonotope Z(center, generators), guaranteed (kappa_sigma: unused)."""
        return Zonotope(self.center, self.generators)

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether the state x (4,) lies in the current zonotope (heading difference wrapped).

        The interval hull and least-norm tests compiled (zkernels.zonotope_contains, the same
        verdicts as Zonotope.contains: tests/test_kernels.py); what they leave undecided, and a
        generator matrix in neither memory order, the numpy test decides."""
        G = self.generators
        c_order = self._kernel_order()
        x = np.asarray(x)
        if c_order is not None and x.shape == (4,):
            verdict = _ZONOTOPE_CONTAINS(
                np.ascontiguousarray(self.center, float),
                np.ascontiguousarray(G),
                c_order,
                np.ascontiguousarray(x, float),
                float(tol),
            )
            if verdict != zk.UNDECIDED:
                return verdict == zk.INSIDE
        return self._contains_numpy(x, tol)

    def _contains_numpy(self, x: np.ndarray, tol: float = 1e-9) -> bool:
        """contains in numpy (Zonotope.contains; the tests' reference)."""
        return self.uncertainty_set().contains(x, tol)

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        """The zonotope's interval hull [lo, hi] (4,), (4,) (heading about the wrapped centre;
        compiled, zkernels.zonotope_hull, bit for bit Zonotope.interval_hull)."""
        c_order = self._kernel_order()
        if c_order is not None:
            hull = _ZONOTOPE_HULL(
                np.ascontiguousarray(self.center, float),
                np.ascontiguousarray(self.generators),
                c_order,
            )
            return hull[0], hull[1]
        return self.uncertainty_set().interval_hull()
