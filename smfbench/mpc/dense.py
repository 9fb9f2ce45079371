"""The dense backend (issue 21): the condensed QP (mpc/condensed.py) solved by DAQP.

One daqp.Model per episode, set up at the first step and updated after; DAQP keeps the previous
solve's working set, so each step is hot-started from the last one. The input box rows are
DAQP's simple bounds, the rate and speed rows hard rows, the obstacle rows soft rows with
per-row linear and quadratic weights equal to the slack costs: the problem is exactly the sparse
one OSQP solves (docs/condensed_qp.md). A failed hot-started solve is retried once from an empty
working set; a second failure is a counted QP failure, as for OSQP, and the next step sets the
model up afresh.
"""

from __future__ import annotations

import time

import numpy as np

from smfbench.mpc.condensed import condense, expand_solution
from smfbench.mpc.qp import MPCStructure, QPSolution

DAQP_INF = 1e30  # DAQP's infinity (a bound at or beyond it is absent)
SOFT = 8  # DAQP's sense flag of a soft constraint
_EXIT = {1: "optimal", 2: "soft optimal", -1: "infeasible", -2: "cycling", -3: "unbounded",
         -4: "iteration limit", -5: "nonconvex", -6: "initial working set overdetermined"}


class DAQPBackend:
    """Condense the sparse QP onto the inputs and solve it with a hot-started daqp.Model."""

    def __init__(self, iter_limit: int = 1000, hot_start: bool = True) -> None:
        self.iter_limit = iter_limit
        self.hot_start = hot_start
        self.model = None
        self.setups = 0
        self._st: MPCStructure | None = None

    def _layout(self, st: MPCStructure) -> None:
        """DAQP's constraint order: input box (simple bounds), rate, speed, obstacles (soft)."""
        d = st.n_dyn
        box = np.arange(st.row_ubox, st.row_ubox + st.nu) - d
        hard = np.concatenate(
            [np.arange(st.row_rate, st.row_rate + st.Nc), np.arange(st.row_speed, st.row_speed + st.N)]
        ) - d
        self._obs = np.arange(st.row_obs, st.row_obs + st.ns) - d
        self._gen = np.concatenate([hard, self._obs])
        self._rows = np.concatenate([box, self._gen])
        self._box = box
        self._sense = np.zeros(len(self._rows), np.int32)
        self._sense[len(self._rows) - st.ns :] = SOFT
        self._dims = np.array([st.N, st.nu, st.ns, st.n_dyn, st.m], np.int64)
        self._st = st
        self._unchecked = True

    def condensed(self, st: MPCStructure, Pv, q, Av, lo, hi):
        """The condensed QP in DAQP's form: H, f, A (general rows), bu, bl (bounds, then rows),
        the soft rows' weights (w, rho) and what expand_solution needs."""
        if self._st is not st:
            self._layout(st)
        T, t, H, f, G, g0, srow, scoef, Ps, qs, err = condense(
            st.P.rows, st.P.cols, Pv, q, st.A.rows, st.A.cols, Av, lo, self._dims
        )
        if err:
            raise ValueError(f"the QP is not MPCStructure's (condense error {err})")
        if self._unchecked:
            self._check_simple_bounds(G)
            self._unchecked = False
        d = st.n_dyn
        b_lo = lo[d:] - g0
        b_hi = hi[d:] - g0
        bl = np.maximum(b_lo[self._rows], -DAQP_INF)
        bu = np.minimum(b_hi[self._rows], DAQP_INF)
        obs = self._obs
        slack = srow[obs]
        c = scoef[obs]
        w = qs[slack] / c
        rho = c * c / Ps[slack]
        return H, f, G[self._gen], bu, bl, w, rho, (T, t, G[obs], b_lo[obs], c, slack)

    def _check_simple_bounds(self, G: np.ndarray) -> None:
        if not np.array_equal(G[self._box], np.eye(len(self._box))):
            raise ValueError("the input box rows are not unit rows on the inputs")

    def solve(self, st: MPCStructure, Pv, q, Av, lo, hi) -> QPSolution:
        """Solve with the values given in COO order of the fixed patterns."""
        import daqp

        t0 = time.perf_counter()
        H, f, A, bu, bl, w, rho, back = self.condensed(st, Pv, q, Av, lo, hi)
        m = len(bu)
        hot = self.model is not None and self.hot_start
        if self.model is None:
            self.model = daqp.Model()
            self.model.settings = {"iter_limit": self.iter_limit}
            self.model.setup(H, f, A, bu, bl, self._sense.copy())
            self._set_weights(w, rho, m)
            self.setups += 1
        else:
            if self.hot_start:
                self.model.update(H=H, f=f, A=A, bupper=bu, blower=bl)
            else:
                self.model.update(H=H, f=f, A=A, bupper=bu, blower=bl, sense=self._sense.copy())
            if not (np.array_equal(w, self._w) and np.array_equal(rho, self._rho)):
                self._set_weights(w, rho, m)
        x, _, flag, info = self.model.solve()
        iters = int(info["iterations"])
        if flag < 0 and hot:
            self.model.update(sense=self._sense.copy())  # once more from an empty working set
            x, _, flag, info = self.model.solve()
            iters += int(info["iterations"])
        found = flag > 0 and np.all(np.isfinite(x))
        z = expand_solution(*back[:2], np.asarray(x, float), *back[2:], st.ns) if found else None
        if not found:
            self.model = None
        ms = 1e3 * (time.perf_counter() - t0)
        return QPSolution(bool(found), z, _EXIT.get(int(flag), str(flag)), ms, iters)

    def _set_weights(self, w: np.ndarray, rho: np.ndarray, m: int) -> None:
        """Soft weights of the obstacle rows (the other rows are hard: their weights unused)."""
        n_soft = len(w)
        wl = np.zeros(m)
        rl = np.ones(m)
        wl[m - n_soft :] = w
        rl[m - n_soft :] = rho
        self.model.soft_weights(rho_l=rl, w_l=wl)
        self._w, self._rho = w.copy(), rho.copy()
