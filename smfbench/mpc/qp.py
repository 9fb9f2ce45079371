"""The sparse MPC QP: fixed sparsity pattern, vectorised value assembly, OSQP set up once.

Decision vector z = [x_1..x_N (4N), u_0..u_{Nc-1} (2 Nc), s_{k,j} (N * n_obs)]; inputs are held
after the control horizon (u_k = u_{Nc-1} for k >= Nc). OSQP minimises 1/2 z'Pz + q'z s.t.
l <= Az <= u; P is stored upper-triangular.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

INF = np.inf


@dataclass
class QPSolution:
    """Outcome of one QP solve (qpsolvers' Solution idea: found, values, build and solve time)."""

    found: bool
    z: np.ndarray | None
    status: str
    solve_ms: float
    iterations: int = 0


class _Pattern:
    """COO entries (rows, cols) of a fixed pattern and the permutation to CSC data order."""

    def __init__(self, rows: list[np.ndarray], cols: list[np.ndarray], shape: tuple[int, int]):
        self.rows = np.concatenate(rows).astype(np.int64)
        self.cols = np.concatenate(cols).astype(np.int64)
        key = self.rows * shape[1] + self.cols
        if np.unique(key).size != key.size:
            raise ValueError("duplicate entries in a QP sparsity pattern")
        probe = sp.csc_matrix(
            (np.arange(1, key.size + 1, dtype=float), (self.rows, self.cols)), shape=shape
        )
        probe.sort_indices()
        self.order = probe.data.astype(np.int64) - 1  # csc.data[i] = coo_values[order[i]]
        self.indices = probe.indices.copy()
        self.indptr = probe.indptr.copy()
        self.shape = shape

    def csc(self, coo_values: np.ndarray) -> sp.csc_matrix:
        """A CSC matrix with this pattern (explicit zeros kept)."""
        return sp.csc_matrix((coo_values[self.order], self.indices, self.indptr), shape=self.shape)

    def data(self, coo_values: np.ndarray) -> np.ndarray:
        """CSC data vector (for OSQP's update(Px=..., Ax=...))."""
        return coo_values[self.order]


class MPCStructure:
    """Index layout of the MPC QP and the sparsity patterns of P and A."""

    def __init__(self, N: int, Nc: int, n_obs: int) -> None:
        self.N, self.Nc, self.n_obs = N, Nc, n_obs
        self.nx, self.nu, self.ns = 4 * N, 2 * Nc, N * n_obs
        self.nz = self.nx + self.nu + self.ns
        self.x0 = 0
        self.u0 = self.nx
        self.s0 = self.nx + self.nu
        self.u_of_stage = np.minimum(np.arange(N), Nc - 1)  # which u variable acts at stage k
        self._build_P_pattern()
        self._build_A_pattern()

    def ix(self, k: int | np.ndarray) -> np.ndarray:
        """First z index of x_k, k = 1..N."""
        return 4 * (np.asarray(k) - 1)

    def iu(self, j: int | np.ndarray) -> np.ndarray:
        """First z index of u_j, j = 0..Nc-1."""
        return self.nx + 2 * np.asarray(j)

    def _build_P_pattern(self) -> None:
        N, Nc = self.N, self.Nc
        base = self.ix(np.arange(1, N + 1))
        # state blocks: (0,0) (0,1) (1,1) (2,2) (3,3); the (0,1) entry carries the risk term
        r = [base, base, base + 1, base + 2, base + 3]
        c = [base, base + 1, base + 1, base + 2, base + 3]
        iu = self.iu(np.arange(Nc))
        r += [iu, iu + 1]
        c += [iu, iu + 1]
        if Nc > 1:
            r += [iu[:-1], iu[:-1] + 1]
            c += [iu[1:], iu[1:] + 1]
        s = self.s0 + np.arange(self.ns)
        r.append(s)
        c.append(s)
        self.P = _Pattern(r, c, (self.nz, self.nz))

    def _build_A_pattern(self) -> None:
        N, Nc, n_obs = self.N, self.Nc, self.n_obs
        rows, cols = [], []
        # dynamics: row block k (k = 0..N-1): x_{k+1} - A_k x_k - B_k u_{j(k)} = c_k
        k = np.arange(N)
        r0 = 4 * k
        xk1 = self.ix(k + 1)
        for i in range(4):
            rows.append(r0 + i)
            cols.append(xk1 + i)
        self.dyn_A_entries = [
            (0, 0),
            (0, 2),
            (0, 3),
            (1, 1),
            (1, 2),
            (1, 3),
            (2, 2),
            (2, 3),
            (3, 3),
        ]
        kk = k[1:]
        xk = self.ix(kk)
        for i, j in self.dyn_A_entries:
            rows.append(4 * kk + i)
            cols.append(xk + j)
        uj = self.iu(self.u_of_stage)
        rows += [r0 + 2, r0 + 3]
        cols += [uj, uj + 1]
        self.n_dyn = 4 * N
        row = self.n_dyn
        # input box: u_j (2 Nc rows)
        self.row_ubox = row
        rows.append(row + np.arange(self.nu))
        cols.append(self.u0 + np.arange(self.nu))
        row += self.nu
        # steering rate: delta_j - delta_{j-1} (delta_{-1} is the applied input), Nc rows
        self.row_rate = row
        jj = np.arange(Nc)
        rows.append(row + jj)
        cols.append(self.iu(jj))
        if Nc > 1:
            rows.append(row + jj[1:])
            cols.append(self.iu(jj[1:] - 1))
        row += Nc
        # speed bounds v_k, k = 1..N
        self.row_speed = row
        rows.append(row + np.arange(N))
        cols.append(self.ix(np.arange(1, N + 1)) + 3)
        row += N
        # obstacles: n' p_k + s_kj >= rhs, one row per (stage, obstacle)
        self.row_obs = row
        if n_obs:
            kj = np.arange(self.ns)
            kstage = kj // n_obs + 1
            px = self.ix(kstage)
            rows += [row + kj, row + kj, row + kj]
            cols += [px, px + 1, self.s0 + kj]
        row += self.ns
        # slacks >= 0
        self.row_slack = row
        rows.append(row + np.arange(self.ns))
        cols.append(self.s0 + np.arange(self.ns))
        row += self.ns
        self.m = row
        self.A = _Pattern(rows, cols, (self.m, self.nz))
        self._build_shifts()

    def _build_shifts(self) -> None:
        """Index maps z[shift_z] and y[shift_y]: a solution moved one stage ahead, last repeated."""
        N, Nc, J = self.N, self.Nc, self.n_obs
        nxt = np.minimum(np.arange(N) + 1, N - 1)
        nxu = np.minimum(np.arange(Nc) + 1, Nc - 1)
        per_x = (4 * nxt[:, None] + np.arange(4)).ravel()
        per_u = (2 * nxu[:, None] + np.arange(2)).ravel()
        per_s = (J * nxt[:, None] + np.arange(J)).ravel()
        self.shift_z = np.concatenate([per_x, self.u0 + per_u, self.s0 + per_s])
        self.shift_y = np.concatenate(
            [
                per_x,  # dynamics rows, 4 per stage
                self.row_ubox + per_u,
                self.row_rate + nxu,
                self.row_speed + nxt,
                self.row_obs + per_s,
                self.row_slack + per_s,
            ]
        )


@functools.lru_cache(maxsize=64)
def mpc_structure(N: int, Nc: int, n_obs: int) -> MPCStructure:
    """The MPCStructure of (N, Nc, n_obs), built once a process (0.5 ms: its sparsity patterns)
    and shared by every episode's controller; nothing changes one after it is built."""
    return MPCStructure(N, Nc, n_obs)


class OSQPBackend:
    """OSQP set up once per episode; afterwards only update() and warm-started solves.

    The updates and solves call the osqp extension's solver (OSQP._solver) directly: the same
    calls with the same arrays as OSQP.update and OSQP.solve, without their Python bookkeeping
    (the derivative cache, the info namespace). With use_extension False, or an osqp without
    _solver, they go through OSQP.update and OSQP.solve (the tests' reference).
    """

    use_extension = True

    def __init__(
        self,
        eps_abs: float,
        eps_rel: float,
        max_iter: int,
        shift_warm_start: bool = False,
        **settings,
    ) -> None:
        self.settings = dict(
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            verbose=False,
            warm_starting=True,
            polishing=False,
            check_termination=10,
        )
        self.settings.update(settings)  # other OSQP settings (benchmarks/bench.py, section osqp)
        # warm start from the last x, y moved one stage ahead (meant for one SQP iteration a step)
        self.shift_warm_start = shift_warm_start
        self.solver = None
        self.setups = 0
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self._ext = None  # the osqp extension's solver behind self.solver (its update and solve)
        self._inf = math.inf

    def solve(self, st: MPCStructure, Pv, q, Av, lo, hi) -> QPSolution:
        """Solve with the values given in COO order of the fixed patterns."""
        import osqp

        t0 = time.perf_counter()
        if self.solver is None:
            self.solver = osqp.OSQP()
            self.solver.setup(P=st.P.csc(Pv), q=q, A=st.A.csc(Av), l=lo, u=hi, **self.settings)
            self.setups += 1
            self._inf = self.solver.constant("OSQP_INFTY")
            self._ext = getattr(self.solver, "_solver", None) if self.use_extension else None
        else:
            if self._ext is None:
                self.solver.update(q=q, l=lo, u=hi, Px=st.P.data(Pv), Ax=st.A.data(Av))
            else:  # OSQP.update's calls to the extension, without its bookkeeping for derivatives
                inf = self._inf
                self._ext.update_data_vec(q=q, l=np.maximum(lo, -inf), u=np.minimum(hi, inf))
                self._ext.update_data_mat(P_x=st.P.data(Pv), P_i=None, A_x=st.A.data(Av), A_i=None)
            if self.shift_warm_start and self._last is not None:
                self.solver.warm_start(x=self._last[0][st.shift_z], y=self._last[1][st.shift_y])
        if self._ext is None:
            res = self.solver.solve(raise_error=False)
            info, x, y = res.info, res.x, res.y
        else:  # OSQP.solve's call, reading the info and solution it would have copied
            self._ext.solve()
            info, sol = self._ext.info, self._ext.solution
            x, y = sol.x, sol.y
        ms = 1e3 * (time.perf_counter() - t0)
        status = str(info.status)
        found = info.status_val in (1, 2) and x is not None and np.all(np.isfinite(x))
        if self.shift_warm_start:
            self._last = (x.copy(), y.copy()) if found else None
        return QPSolution(found, x if found else None, status, ms, int(info.iter))


def qp_nonzeros(N: int, Nc: int, n_obs: int) -> int:
    """Stored nonzeros of P and A of the MPC QP (equals MPCStructure's patterns, tested)."""
    ns = N * n_obs
    nnz_P = 5 * N + 2 * Nc + 2 * (Nc - 1) + ns
    nnz_A = 16 * N - 9 + 3 * Nc + max(Nc - 1, 0) + 4 * ns
    return nnz_P + nnz_A


def check_qp_solver(name: str) -> None:
    """Raise ConfigError unless the QP solver `name` is installed and importable."""
    from smfbench.errors import ConfigError

    if name in ("osqp", "daqp"):  # the direct backends (daqp: the condensed QP, mpc/dense.py)
        try:
            __import__(name)
        except ImportError as exc:
            raise ConfigError(
                f"field 'mpc.qp_solver': {name!r} cannot be imported ({exc}); "
                f"install it with `pip install {name}`"
            ) from None
        return
    import qpsolvers

    if name not in qpsolvers.available_solvers:
        raise ConfigError(
            f"field 'mpc.qp_solver': {name!r} is not installed or not importable (available: "
            f"{', '.join(sorted({'osqp', *qpsolvers.available_solvers}))}); install it with "
            f"`pip install qpsolvers[{name}]` or `pip install {name}`"
        )


class QpsolversBackend:
    """Any solver qpsolvers offers: a fresh solve through its unified API each time."""

    def __init__(self, name: str, eps_abs: float, eps_rel: float) -> None:
        check_qp_solver(name)
        self.name = name
        self.eps = eps_abs
        self.setups = 0

    def solve(self, st: MPCStructure, Pv, q, Av, lo, hi) -> QPSolution:
        """Solve from scratch; rows with l == u become equalities, the rest G z <= h."""
        import qpsolvers

        t0 = time.perf_counter()
        P = st.P.csc(Pv)
        P = (P + sp.triu(P, 1).T).tocsc()
        A = st.A.csc(Av).tocsr()
        eq = lo == hi
        up = ~eq & np.isfinite(hi)
        dn = ~eq & np.isfinite(lo)
        G = sp.vstack([A[up], -A[dn]]).tocsc()
        h = np.concatenate([hi[up], -lo[dn]])
        try:
            z = qpsolvers.solve_qp(P, q, G, h, A[eq].tocsc(), lo[eq], solver=self.name)
        except Exception as exc:  # noqa: BLE001 - a solver failure is a counted event
            return QPSolution(False, None, f"error: {exc}", 1e3 * (time.perf_counter() - t0))
        ms = 1e3 * (time.perf_counter() - t0)
        ok = z is not None and np.all(np.isfinite(z))
        return QPSolution(bool(ok), z if ok else None, "solved" if ok else "failed", ms)
