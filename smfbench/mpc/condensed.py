"""The condensed MPC QP (DESIGN.md 12): the states eliminated through the linearised dynamics.

From the sparse QP of MPCStructure (values in COO order), the dynamics rows
x_{k+1} - A_k x_k - B_k u_{j(k)} = c_k give x = T u + t stage by stage (compiled), and the QP
becomes dense in the 2 Nc inputs: 1/2 u'Hu + f'u + const, with every other row in u:
lo - g0 <= G u (+ slack) <= hi - g0. The slacks stay as they are in the sparse problem: each
obstacle row r carries one slack s_r (coefficient c_r, cost q_r s_r + 1/2 P_r s_r^2, s_r >= 0),
so at the optimum s_r = max(0, rhs_r - G_r u) / c_r, a penalty w_r v + v^2 / (2 rho_r) on the
row's violation v with w_r = q_r / c_r, rho_r = c_r^2 / P_r. A solver that takes soft rows with
those weights (DAQP) then solves exactly the sparse problem OSQP solves (docs/condensed_qp.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from smfbench.estimators.kernels import _NJIT


@njit(**_NJIT)
def condense(
    Prow: np.ndarray,
    Pcol: np.ndarray,
    Pv: np.ndarray,
    q: np.ndarray,
    Arow: np.ndarray,
    Acol: np.ndarray,
    Av: np.ndarray,
    lo: np.ndarray,
    dims: np.ndarray,
) -> tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    int,
]:
    """Condense the sparse QP (P upper-triangular, COO) onto the inputs.

    dims = [N, nu, ns, n_dyn, m]. Returns T (4N, nu), t (4N) (x = T u + t); H (nu, nu), f (nu)
    (the cost in u, slacks aside); G (m - n_dyn, nu), g0 (m - n_dyn) (row r of the sparse A
    without its slack is G u + g0); the slack per row (index, or -1) and its coefficient; the
    slack costs Ps (ns, the diagonal of P) and qs (ns); and an error code (0: the pattern is the
    one MPCStructure builds: unit diagonal in the dynamics, stage-diagonal state cost, no cost
    coupling between states, inputs and slacks, at most one slack per row).
    """
    N, nu, ns, n_dyn, m = dims[0], dims[1], dims[2], dims[3], dims[4]
    nx = 4 * N
    mr = m - n_dyn
    err = 0
    # ---- the dynamics rows: D_prev (stage k's block on x_k) and D_u; unit diagonal on x_{k+1}
    Dprev = np.zeros((N, 4, 4))
    Du = np.zeros((nx, nu))
    G = np.zeros((mr, nu))
    g0 = np.zeros(mr)
    srow = np.full(mr, -1, np.int64)
    scoef = np.zeros(mr)
    # rows of G in x, kept to the end (they need T): (row, x index, value)
    nA = Arow.shape[0]
    gx_r = np.empty(nA, np.int64)
    gx_c = np.empty(nA, np.int64)
    gx_v = np.empty(nA)
    n_gx = 0
    for e in range(nA):
        r, c, a = Arow[e], Acol[e], Av[e]
        if r < n_dyn:
            k = r // 4
            if c < nx:
                kc = c // 4
                if kc == k:
                    if c != r or a != 1.0:
                        err = 1
                elif kc == k - 1:
                    Dprev[k, r - 4 * k, c - 4 * kc] = a
                else:
                    err = 1
            elif c < nx + nu:
                Du[r, c - nx] = a
            else:
                err = 1
        else:
            i = r - n_dyn
            if c < nx:
                gx_r[n_gx], gx_c[n_gx], gx_v[n_gx] = i, c, a
                n_gx += 1
            elif c < nx + nu:
                G[i, c - nx] += a
            else:
                if srow[i] >= 0:
                    err = 1
                srow[i] = c - nx - nu
                scoef[i] = a
    # ---- x_{k+1} = c_k - D_prev,k x_k - D_u,k u  (x_1 from x_0 known: c_0 carries it); block
    # k depends on the inputs before nz[k] only (causality: the loops below skip the zeros)
    nz = np.zeros(N, np.int64)
    for r in range(nx):
        for j in range(nu - 1, -1, -1):
            if Du[r, j] != 0.0:
                nz[r // 4] = max(nz[r // 4], j + 1)
                break
    for k in range(1, N):
        nz[k] = max(nz[k], nz[k - 1])
    T = np.zeros((nx, nu))
    t = np.empty(nx)
    for k in range(N):
        nk = nz[k]
        for i in range(4):
            r = 4 * k + i
            t[r] = lo[r]
            for j in range(nk):
                T[r, j] = -Du[r, j]
            if k > 0:
                for h in range(4):
                    d = Dprev[k, i, h]
                    if d != 0.0:
                        p = 4 * (k - 1) + h
                        t[r] -= d * t[p]
                        for j in range(nz[k - 1]):
                            T[r, j] -= d * T[p, j]
    for e in range(n_gx):
        i, c, a = gx_r[e], gx_c[e], gx_v[e]
        g0[i] += a * t[c]
        for j in range(nz[c // 4]):
            G[i, j] += a * T[c, j]
    # ---- the cost: stage blocks Q_k (symmetric), P_uu, the slack diagonal
    Qb = np.zeros((N, 4, 4))
    H = np.zeros((nu, nu))
    Ps = np.zeros(ns)
    for e in range(Prow.shape[0]):
        r, c, p = Prow[e], Pcol[e], Pv[e]
        if r < nx and c < nx:
            k = r // 4
            if c // 4 != k:
                err = 2
            Qb[k, r - 4 * k, c - 4 * k] += p
            if r != c:
                Qb[k, c - 4 * k, r - 4 * k] += p
        elif nx <= r < nx + nu and nx <= c < nx + nu:
            H[r - nx, c - nx] += p
            if r != c:
                H[c - nx, r - nx] += p
        elif r >= nx + nu and r == c:
            Ps[r - nx - nu] = p
        else:
            err = 2
    f = np.zeros(nu)
    for j in range(nu):
        f[j] = q[nx + j]
    QT = np.empty((4, nu))
    for k in range(N):
        b = 4 * k
        nk = nz[k]
        for i in range(4):
            for j in range(nk):
                s = 0.0
                for h in range(4):
                    s += Qb[k, i, h] * T[b + h, j]
                QT[i, j] = s
        for i in range(4):  # f += T_k' (Q_k t_k + q_k)
            s = q[b + i]
            for h in range(4):
                s += Qb[k, i, h] * t[b + h]
            for j in range(nk):
                f[j] += T[b + i, j] * s
        for a in range(nk):  # H += T_k' Q_k T_k
            for j in range(a, nk):
                s = 0.0
                for i in range(4):
                    s += T[b + i, a] * QT[i, j]
                H[a, j] += s
    for a in range(nu):
        for j in range(a + 1, nu):
            H[j, a] = H[a, j]
    qs = np.empty(ns)
    for j in range(ns):
        qs[j] = q[nx + nu + j]
    return T, t, H, f, G, g0, srow, scoef, Ps, qs, err


@njit(**_NJIT)
def condense_select(
    Prow: np.ndarray,
    Pcol: np.ndarray,
    Pv: np.ndarray,
    q: np.ndarray,
    Arow: np.ndarray,
    Acol: np.ndarray,
    Av: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    dims: np.ndarray,
    sel: np.ndarray,
    n_bounds: int,
    n_soft: int,
    inf: float,
):
    """condense, then the rows sel (indices into G, in the solver's order: n_bounds simple
    bounds first, the last n_soft soft rows with one slack each) in a solver's form.

    Returns H, f, A (the general rows of sel), bu, bl (sel's bounds clipped to +-inf), the soft
    rows' weights w (linear) and rho (reciprocal quadratic), T, t, the soft rows' G, b_lo and
    slack coefficients, their slack indices, and condense's error code (3: a simple bound that
    is not a unit row on its input, a soft row without a slack)."""
    T, t, H, f, G, g0, srow, scoef, Ps, qs, err = condense(
        Prow, Pcol, Pv, q, Arow, Acol, Av, lo, dims
    )
    n_dyn, nu = dims[3], dims[1]
    ms = sel.shape[0]
    bu = np.empty(ms)
    bl = np.empty(ms)
    for i in range(ms):
        r = sel[i]
        bl[i] = max(lo[n_dyn + r] - g0[r], -inf)
        bu[i] = min(hi[n_dyn + r] - g0[r], inf)
        if i < n_bounds:
            for j in range(nu):
                if G[r, j] != (1.0 if j == i else 0.0):
                    err = 3
    A = np.empty((ms - n_bounds, nu))
    for i in range(n_bounds, ms):
        A[i - n_bounds] = G[sel[i]]
    Gs = np.empty((n_soft, nu))
    bs = np.empty(n_soft)
    cs = np.empty(n_soft)
    slack = np.empty(n_soft, np.int64)
    w = np.empty(n_soft)
    rho = np.empty(n_soft)
    for i in range(n_soft):
        r = sel[ms - n_soft + i]
        Gs[i] = G[r]
        bs[i] = lo[n_dyn + r] - g0[r]
        c = scoef[r]
        if srow[r] < 0 or c == 0.0:
            err = 3
            c = 1.0
        cs[i] = c
        slack[i] = max(srow[r], 0)
        w[i] = qs[slack[i]] / c
        rho[i] = c * c / Ps[slack[i]]
    return H, f, A, bu, bl, w, rho, T, t, Gs, bs, cs, slack, err


@njit(**_NJIT)
def expand_solution(
    T: np.ndarray,
    t: np.ndarray,
    u: np.ndarray,
    Gs: np.ndarray,
    bs: np.ndarray,
    cs: np.ndarray,
    slack: np.ndarray,
    ns: int,
) -> np.ndarray:
    """The sparse QP's z = [x, u, s] from the inputs u: x = T u + t and each slack at its
    optimum max(0, (b_r - G_r u) / c_r) on its soft row r (Gs, bs = lo - g0, cs of those rows,
    slack their slack indices; the other slacks 0). An empty z if u is not finite."""
    nx, nu = T.shape
    for j in range(nu):
        if not np.isfinite(u[j]):
            return np.empty(0)
    z = np.zeros(nx + nu + ns)
    for i in range(nx):
        acc = t[i]
        for j in range(nu):
            acc += T[i, j] * u[j]
        z[i] = acc
    for j in range(nu):
        z[nx + j] = u[j]
    for i in range(Gs.shape[0]):
        acc = bs[i]
        for j in range(nu):
            acc -= Gs[i, j] * u[j]
        z[nx + nu + slack[i]] = max(acc / cs[i], 0.0)
    return z


@njit(**_NJIT)
def same_weights(w: np.ndarray, rho: np.ndarray, w0: np.ndarray, rho0: np.ndarray) -> bool:
    """Whether the soft rows' weights (w, rho) equal (w0, rho0)."""
    if w.shape[0] != w0.shape[0]:
        return False
    same = True
    for i in range(w.shape[0]):
        same = same and w[i] == w0[i] and rho[i] == rho0[i]
    return same
