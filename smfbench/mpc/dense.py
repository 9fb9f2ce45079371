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

import functools
import time

import numpy as np

from smfbench.dispatch import direct
from smfbench.mpc import condensed
from smfbench.mpc.condensed import structured_plan, workspace_layout
from smfbench.mpc.qp import MPCStructure, QPSolution

DAQP_INF = 1e30  # DAQP's infinity (a bound at or beyond it is absent)
SOFT = 8  # DAQP's sense flag of a soft constraint
# the per-step kernels without numba's type dispatch (dispatch.direct)
condense_into = direct(condensed, "condense_into")
condense_structured = direct(condensed, "condense_structured")
expand_solution = direct(condensed, "expand_solution")
same_weights = direct(condensed, "same_weights")
_EXIT = {
    1: "optimal",
    2: "soft optimal",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "initial working set overdetermined",
}


@functools.lru_cache(maxsize=64)
def daqp_layout(
    st: MPCStructure,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict, np.ndarray | None]:
    """DAQP's constraint order for a structure, once a process (st is mpc_structure's, shared
    by every episode; nothing changes it): the sparse rows in that order (input box as simple
    bounds, rate, speed, obstacles as soft rows), their sense template, and condense_into's
    layout with its workspace offsets (workspace_layout), and its structured plan
    (structured_plan: condense_structured's, or None). Never written: the sense is copied to be
    set."""
    d = st.n_dyn
    box = np.arange(st.row_ubox, st.row_ubox + st.nu) - d
    rate = np.arange(st.row_rate, st.row_rate + st.Nc)
    hard = np.concatenate([rate, np.arange(st.row_speed, st.row_speed + st.N)]) - d
    obs = np.arange(st.row_obs, st.row_obs + st.ns) - d
    rows = np.concatenate([box, hard, obs]).astype(np.int64)
    sense = np.zeros(len(rows), np.int32)
    sense[len(rows) - st.ns :] = SOFT
    dims = np.array([st.N, st.nu, st.ns, st.n_dyn, st.m], np.int64)
    layout_ix, where = workspace_layout(
        st.P.rows, st.P.cols, st.A.rows, st.A.cols, dims, rows, st.nu, st.ns
    )
    plan = structured_plan(layout_ix)
    return rows, sense, layout_ix, where, plan  # writable: the kernels take C arrays, not read-only


class DAQPBackend:
    """Condense the sparse QP onto the inputs and solve it with a hot-started daqp.Model."""

    def __init__(self, iter_limit: int = 1000, hot_start: bool = True) -> None:
        self.iter_limit = iter_limit
        self.hot_start = hot_start
        # the CPU time of DAQP's part (last_solver_cpu_ms), for benchmarks/bench.py only: a
        # CPU-time clock read costs 0.1-5 ms in some sandboxes, more than the solve itself
        self.cpu_clock = False
        self.model = None
        self.setups = 0
        self._st: MPCStructure | None = None
        self.last_solver_ms = self.last_solver_cpu_ms = 0.0

    def _layout(self, st: MPCStructure) -> None:
        """The structure's DAQP layout (daqp_layout) and this backend's workspace for it."""
        self._rows, self._sense, self._layout_ix, where, self._plan = daqp_layout(st)
        size = sum(int(np.prod(shape)) for _, shape in where.values())
        self._ws = np.empty(size)
        self._slack = np.empty(st.ns, np.int64)
        views = {
            name: self._ws[off : off + int(np.prod(shape))].reshape(shape)
            for name, (off, shape) in where.items()
        }
        self._out = tuple(views[k] for k in ("H", "f", "A", "bu", "bl", "w", "rho"))
        self._st = st

    def condensed(self, st: MPCStructure, Pv, q, Av, lo, hi) -> tuple:
        """The condensed QP in DAQP's form: H, f, A (general rows), bu, bl (simple bounds, then
        the rows), the soft rows' weights w, rho (views into the workspace, valid until the
        next call) and condense_into's code (0, or 4: a lower bound above its upper)."""
        if self._st is not st:
            self._layout(st)
        if self._plan is not None:  # condense_into's outputs, without parsing the patterns
            args = (self._layout_ix, self._plan, Pv, q, Av, lo, hi, DAQP_INF, self._ws, self._slack)
            err = condense_structured(*args)
        else:
            err = condense_into(self._layout_ix, Pv, q, Av, lo, hi, DAQP_INF, self._ws, self._slack)
        if err and err != 4:
            raise ValueError(f"the QP is not MPCStructure's (condense error {err})")
        return (*self._out, err)

    def solve(self, st: MPCStructure, Pv, q, Av, lo, hi) -> QPSolution:
        """Solve with the values given in COO order of the fixed patterns."""
        import daqp

        t0 = time.perf_counter()
        H, f, A, bu, bl, w, rho, err = self.condensed(st, Pv, q, Av, lo, hi)
        t1 = time.perf_counter()
        c1 = time.thread_time() if self.cpu_clock else 0.0
        if err:  # a lower bound above its upper (DAQP does not check it): infeasible as it stands
            self.last_solver_ms = self.last_solver_cpu_ms = 0.0
            ms = 1e3 * (time.perf_counter() - t0)
            return QPSolution(False, None, "infeasible (a lower bound above its upper)", ms)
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
            if not same_weights(w, rho, self._w, self._rho):
                self._set_weights(w, rho, m)
        x, _, flag, info = self.model.solve()
        iters = int(info["iterations"])
        if flag < 0 and hot:
            self.model.update(sense=self._sense.copy())  # once more from an empty working set
            x, _, flag, info = self.model.solve()
            iters += int(info["iterations"])
        self.last_solver_ms = 1e3 * (time.perf_counter() - t1)  # DAQP's update and solve
        if self.cpu_clock:  # this thread's CPU: DAQP runs in it
            self.last_solver_cpu_ms = 1e3 * (time.thread_time() - c1)
        z = expand_solution(self._layout_ix, self._ws, self._slack, x) if flag > 0 else None
        found = z is not None and z.size > 0
        if not found:
            self.model = None
        ms = 1e3 * (time.perf_counter() - t0)
        return QPSolution(found, z if found else None, _EXIT.get(int(flag), str(flag)), ms, iters)

    def _set_weights(self, w: np.ndarray, rho: np.ndarray, m: int) -> None:
        """Soft weights of the obstacle rows (the other rows are hard: their weights unused)."""
        n_soft = len(w)
        wl = np.zeros(m)
        rl = np.ones(m)
        wl[m - n_soft :] = w
        rl[m - n_soft :] = rho
        self.model.soft_weights(rho_l=rl, w_l=wl)
        self._w, self._rho = w.copy(), rho.copy()
