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


# condense's steps, shared by condense and condense_structured; inlined (numba's inline:
# 2 us a QP faster than called, measured), which leaves every operation and its order as is
@njit(inline="always", **_NJIT)
def _state_map(
    Du: np.ndarray, Dprev: np.ndarray, lo: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x_{k+1} = c_k - D_prev,k x_k - D_u,k u as x = T u + t (x_1 from x_0 known: c_0 carries
    it), and nz (N,): block k depends on the inputs before nz[k] only (causality: the loops
    skip the zeros). Du (4N, nu), Dprev (N, 4, 4), c = lo[:4N]."""
    nx, nu = Du.shape
    N = nx // 4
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
    return T, t, nz


@njit(inline="always", **_NJIT)
def _stage_costs(
    Qb: np.ndarray,
    T: np.ndarray,
    t: np.ndarray,
    nz: np.ndarray,
    q: np.ndarray,
    H: np.ndarray,
    f: np.ndarray,
) -> None:
    """H += sum_k T_k' Q_k T_k and f += sum_k T_k' (Q_k t_k + q_k), then H's lower triangle
    from its upper (Qb (N, 4, 4) the stage blocks, q the sparse cost's linear term)."""
    nu = H.shape[0]
    QT = np.empty((4, nu))
    for k in range(Qb.shape[0]):
        b = 4 * k
        nk = nz[k]
        for i in range(4):  # QT = Q_k T_k: each entry's sum over h in order, j innermost
            q0, q1, q2, q3 = Qb[k, i, 0], Qb[k, i, 1], Qb[k, i, 2], Qb[k, i, 3]
            for j in range(nk):
                s = 0.0 + q0 * T[b, j]
                QT[i, j] = ((s + q1 * T[b + 1, j]) + q2 * T[b + 2, j]) + q3 * T[b + 3, j]
        for i in range(4):  # f += T_k' (Q_k t_k + q_k)
            s = q[b + i]
            for h in range(4):
                s += Qb[k, i, h] * t[b + h]
            for j in range(nk):
                f[j] += T[b + i, j] * s
        for a in range(nk):  # H += T_k' Q_k T_k (each entry's sum over i in order)
            t0, t1, t2, t3 = T[b, a], T[b + 1, a], T[b + 2, a], T[b + 3, a]
            for j in range(a, nk):
                s = 0.0 + t0 * QT[0, j]
                H[a, j] += ((s + t1 * QT[1, j]) + t2 * QT[2, j]) + t3 * QT[3, j]
    for a in range(nu):
        for j in range(a + 1, nu):
            H[j, a] = H[a, j]


@njit(inline="always", **_NJIT)
def _solver_form(
    layout: np.ndarray,
    H: np.ndarray,
    f: np.ndarray,
    T: np.ndarray,
    t: np.ndarray,
    G: np.ndarray,
    g0: np.ndarray,
    row_of: np.ndarray,
    coef: np.ndarray,
    soft_slack: np.ndarray,
    no_slack: np.ndarray,
    qs: np.ndarray,
    Ps: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    inf: float,
    ws: np.ndarray,
    slack: np.ndarray,
    err: int,
) -> int:
    """The condensed QP in the solver's form, into the workspace (workspace_layout's views) and
    slack: H, f, T, t; the layout's rows in the solver's order (row i is G[row_of[i]] u +
    g0[row_of[i]]): the bounds clipped to +-inf, the general rows' G; each soft row's G, b_lo,
    slack coefficient coef, slack soft_slack and weights w = qs / c, rho = c^2 / Ps. The error
    code after err: 4 for a lower bound above its upper, 3 for a simple bound that is not a unit
    row on its input or a soft row without its slack (no_slack) or with coefficient 0 (then
    taken as 1), the last found."""
    ms, nb, n_soft, nu, n_dyn = layout[2], layout[3], layout[4], layout[6], layout[8]
    p = _HEAD + 2 * (layout[0] + layout[1])
    oH, of, oA, obu, obl, ow, orho, oT, ot, oG, obs, ocs, _ = workspace_offsets(layout)
    for i in range(nu):
        for j in range(nu):
            ws[oH + i * nu + j] = H[i, j]
        ws[of + i] = f[i]
    for i in range(ms):
        r, g = layout[p + i], row_of[i]
        b_lo = max(lo[n_dyn + r] - g0[g], -inf)
        b_hi = min(hi[n_dyn + r] - g0[g], inf)
        ws[obl + i] = b_lo
        ws[obu + i] = b_hi
        if b_lo > b_hi:
            err = 4
        if i < nb:
            for j in range(nu):
                if G[g, j] != (1.0 if j == i else 0.0):
                    err = 3
        else:
            for j in range(nu):
                ws[oA + (i - nb) * nu + j] = G[g, j]
    for i in range(T.shape[0]):
        for j in range(nu):
            ws[oT + i * nu + j] = T[i, j]
        ws[ot + i] = t[i]
    for i in range(n_soft):
        pos = ms - n_soft + i
        r, g = layout[p + pos], row_of[pos]
        for j in range(nu):
            ws[oG + i * nu + j] = G[g, j]
        ws[obs + i] = lo[n_dyn + r] - g0[g]
        c = coef[i]
        if no_slack[i] or c == 0.0:
            err = 3
            c = 1.0
        ws[ocs + i] = c
        slack[i] = soft_slack[i]
        ws[ow + i] = qs[slack[i]] / c
        ws[orho + i] = c * c / Ps[slack[i]]
    return err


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
    T, t, nz = _state_map(Du, Dprev, lo)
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
    _stage_costs(Qb, T, t, nz, q, H, f)
    qs = np.empty(ns)
    for j in range(ns):
        qs[j] = q[nx + nu + j]
    return T, t, H, f, G, g0, srow, scoef, Ps, qs, err


# the header of a workspace layout (workspace_layout): its sizes, then the index arrays
_HEAD = 10  # nP, nA, ms, n_bounds, n_soft, N, nu, ns, n_dyn, m


def workspace_layout(
    Prow: np.ndarray,
    Pcol: np.ndarray,
    Arow: np.ndarray,
    Acol: np.ndarray,
    dims: np.ndarray,
    sel: np.ndarray,
    n_bounds: int,
    n_soft: int,
) -> tuple[np.ndarray, dict[str, tuple[int, tuple[int, ...]]]]:
    """One int64 array with everything condense_into needs besides the values (the patterns,
    the dimensions, the rows sel in the solver's order: n_bounds simple bounds first, the last
    n_soft soft rows with one slack each), and where each output lies in the float workspace
    (name -> (offset, shape)), in workspace_offsets' order."""
    N, nu, ns, n_dyn, m = (int(v) for v in dims)
    head = [len(Prow), len(Arow), len(sel), n_bounds, n_soft, N, nu, ns, n_dyn, m]
    layout = np.concatenate([np.array(head), Prow, Pcol, Arow, Acol, sel]).astype(np.int64)
    ms, nx = len(sel), 4 * N
    shapes = {
        "H": (nu, nu),
        "f": (nu,),
        "A": (ms - n_bounds, nu),
        "bu": (ms,),
        "bl": (ms,),
        "w": (n_soft,),
        "rho": (n_soft,),
        "T": (nx, nu),
        "t": (nx,),
        "Gs": (n_soft, nu),
        "bs": (n_soft,),
        "cs": (n_soft,),
    }
    where, off = {}, 0
    for name, shape in shapes.items():
        where[name] = (off, shape)
        off += int(np.prod(shape))
    return layout, where


@njit(**_NJIT)
def workspace_offsets(
    layout: np.ndarray,
) -> tuple[int, int, int, int, int, int, int, int, int, int, int, int, int]:
    """The offsets of H, f, A, bu, bl, w, rho, T, t, Gs, bs, cs in the float workspace (as
    workspace_layout lays them out), and its size."""
    ms, nb, n_soft, N, nu = layout[2], layout[3], layout[4], layout[5], layout[6]
    sizes = (
        nu * nu,
        nu,
        (ms - nb) * nu,
        ms,
        ms,
        n_soft,
        n_soft,
        4 * N * nu,
        4 * N,
        n_soft * nu,
        n_soft,
        n_soft,
    )
    o = [0] * 13
    for i in range(12):
        o[i + 1] = o[i] + sizes[i]
    return o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7], o[8], o[9], o[10], o[11], o[12]


@njit(**_NJIT)
def condense_into(
    layout: np.ndarray,
    Pv: np.ndarray,
    q: np.ndarray,
    Av: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    inf: float,
    ws: np.ndarray,
    slack: np.ndarray,
) -> int:
    """condense, then the rows of the layout in a solver's form, written into the float
    workspace ws (workspace_layout's views: H, f, A the general rows, bu, bl the bounds clipped
    to +-inf, the soft rows' weights w (linear) and rho (reciprocal quadratic), T, t, the soft
    rows' G, b_lo and slack coefficients) and slack (n_soft,: their slack indices). Returns
    condense's error code, or 3 (a simple bound that is not a unit row on its input, a soft row
    without a slack), or 4 (a lower bound above its upper: infeasible as it stands)."""
    nP, nA, ms, n_soft = layout[0], layout[1], layout[2], layout[4]
    p = _HEAD
    Prow, Pcol = layout[p : p + nP], layout[p + nP : p + 2 * nP]
    p += 2 * nP
    Arow, Acol = layout[p : p + nA], layout[p + nA : p + 2 * nA]
    p += 2 * nA
    sel = layout[p : p + ms]
    dims = layout[5:10]
    T0, t0, H0, f0, G, g0, srow, scoef, Ps, qs, err = condense(
        Prow, Pcol, Pv, q, Arow, Acol, Av, lo, dims
    )
    soft = sel[ms - n_soft :]  # the soft rows' sparse rows: their slack and its coefficient
    coef, soft_slack, no_slack = scoef[soft], np.maximum(srow[soft], 0), srow[soft] < 0
    return _solver_form(
        layout,
        H0,
        f0,
        T0,
        t0,
        G,
        g0,
        sel,
        coef,
        soft_slack,
        no_slack,
        qs,
        Ps,
        lo,
        hi,
        inf,
        ws,
        slack,
        err,
    )  # G and g0 by sparse row


@njit(**_NJIT)
def expand_solution(
    layout: np.ndarray, ws: np.ndarray, slack: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """The sparse QP's z = [x, u, s] from the inputs u and condense_into's workspace: x = T u + t
    and each soft row's slack at its optimum max(0, (b_r - G_r u) / c_r) (the other slacks 0).
    An empty z if u is not finite."""
    n_soft, N, nu, ns = layout[4], layout[5], layout[6], layout[7]
    nx = 4 * N
    _, _, _, _, _, _, _, oT, ot, oG, obs, ocs, _ = workspace_offsets(layout)
    for j in range(nu):
        if not np.isfinite(u[j]):
            return np.empty(0)
    z = np.zeros(nx + nu + ns)
    for i in range(nx):
        acc = ws[ot + i]
        for j in range(nu):
            acc += ws[oT + i * nu + j] * u[j]
        z[i] = acc
    for j in range(nu):
        z[nx + j] = u[j]
    for i in range(n_soft):
        acc = ws[obs + i]
        for j in range(nu):
            acc -= ws[oG + i * nu + j] * u[j]
        z[nx + nu + slack[i]] = max(acc / ws[ocs + i], 0.0)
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


# the header of a structured plan (structured_plan): the lengths of its entry lists
_PLAN_LISTS = ("diag", "dprev", "du", "gin", "gx", "qb", "h", "ps", "soft")


def structured_plan(layout: np.ndarray) -> np.ndarray | None:
    """condense_into's parse of the patterns, done once for a layout (workspace_layout): each
    sparse entry's place, in entry order, as condense_structured reads it, or None when the
    patterns are not MPCStructure's (a structural error condense would report; a row in the
    solver's order twice; a soft row without its one slack): condense_into then runs.

    The lists: diag (A entries on the dynamics' unit diagonal), dprev (entry, flat (k, i, h) of
    D_prev), du (entry, flat (r, j) of D_u), gin (entry, position in the solver's order, input
    j), gx (entry, position, state index), qb (entry, k, i, h of Q_k), h (entry, i, j of H), ps
    (entry, slack), soft (each soft row's slack entry and slack). A row outside the solver's
    order is left out: condense_into computes it, and nothing reads it."""
    nP, nA, ms, nb, n_soft = (int(v) for v in layout[:5])
    N, nu, _, n_dyn, _ = (int(v) for v in layout[5:10])
    p = _HEAD
    Prow, Pcol = layout[p : p + nP].tolist(), layout[p + nP : p + 2 * nP].tolist()
    p += 2 * nP
    Arow, Acol = layout[p : p + nA].tolist(), layout[p + nA : p + 2 * nA].tolist()
    sel = layout[p + 2 * nA : p + 2 * nA + ms].tolist()
    nx = 4 * N
    pos = {r: i for i, r in enumerate(sel)}
    if len(pos) != ms or ms - n_soft < nb:
        return None
    lists: dict[str, list[tuple[int, ...]]] = {name: [] for name in _PLAN_LISTS}
    slack_of: dict[int, tuple[int, int]] = {}
    for e, (r, c) in enumerate(zip(Arow, Acol, strict=True)):
        if r < n_dyn:
            k = r // 4
            if c < nx and c // 4 == k:
                if c != r:
                    return None
                lists["diag"].append((e,))
            elif c < nx and c // 4 == k - 1:
                lists["dprev"].append((e, 16 * k + 4 * (r - 4 * k) + (c - 4 * (k - 1))))
            elif nx <= c < nx + nu:
                lists["du"].append((e, r * nu + c - nx))
            else:
                return None
        else:
            i = r - n_dyn
            if c >= nx + nu:
                if i in slack_of:
                    return None
                slack_of[i] = (e, c - nx - nu)
            elif i in pos:
                lists["gx" if c < nx else "gin"].append((e, pos[i], c if c < nx else c - nx))
    for e, (r, c) in enumerate(zip(Prow, Pcol, strict=True)):
        if r < nx and c < nx:
            k = r // 4
            if c // 4 != k:
                return None
            lists["qb"].append((e, k, r - 4 * k, c - 4 * k))
        elif nx <= r < nx + nu and nx <= c < nx + nu:
            lists["h"].append((e, r - nx, c - nx))
        elif r >= nx + nu and r == c:
            lists["ps"].append((e, r - nx - nu))
        else:
            return None
    for i in range(n_soft):
        r = sel[ms - n_soft + i]
        if r not in slack_of:
            return None
        lists["soft"].append(slack_of[r])
    head = [len(lists[name]) for name in _PLAN_LISTS]
    body = [v for name in _PLAN_LISTS for item in lists[name] for v in item]
    return np.array(head + body, np.int64)


@njit(**_NJIT)
def condense_structured(
    layout: np.ndarray,
    plan: np.ndarray,
    Pv: np.ndarray,
    q: np.ndarray,
    Av: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    inf: float,
    ws: np.ndarray,
    slack: np.ndarray,
) -> int:
    """condense_into for a layout with a structured plan (structured_plan): its outputs and
    error code to the bit, each value summed in condense's order (the same _state_map and
    _stage_costs), without parsing the patterns each step and with only the rows the solver
    gets condensed."""
    ms, n_soft = layout[2], layout[4]
    N, nu, ns = layout[5], layout[6], layout[7]
    nx = 4 * N
    # the plan's lists (structured_plan's order and widths)
    n_diag, n_dprev, n_du, n_gin, n_gx, n_qb, n_h, n_ps = (
        plan[0],
        plan[1],
        plan[2],
        plan[3],
        plan[4],
        plan[5],
        plan[6],
        plan[7],
    )
    p_diag = 9
    p_dprev = p_diag + n_diag
    p_du = p_dprev + 2 * n_dprev
    p_gin = p_du + 2 * n_du
    p_gx = p_gin + 3 * n_gin
    p_qb = p_gx + 3 * n_gx
    p_h = p_qb + 4 * n_qb
    p_ps = p_h + 3 * n_h
    p_soft = p_ps + 2 * n_ps
    err = 0
    for a in range(n_diag):
        if Av[plan[p_diag + a]] != 1.0:
            err = 1
    Dprev = np.zeros((N, 4, 4))
    Dflat = Dprev.reshape(16 * N)
    for a in range(n_dprev):
        Dflat[plan[p_dprev + 2 * a + 1]] = Av[plan[p_dprev + 2 * a]]
    Du = np.zeros((nx, nu))
    Duflat = Du.reshape(nx * nu)
    for a in range(n_du):
        Duflat[plan[p_du + 2 * a + 1]] = Av[plan[p_du + 2 * a]]
    T, t, nz = _state_map(Du, Dprev, lo)
    # ---- the rows in the solver's order (G and g0 by position in it), summed as condense sums
    # them: the inputs' entries, then the states' through T
    G = np.zeros((ms, nu))
    g0 = np.zeros(ms)
    for a in range(n_gin):
        e, i, j = plan[p_gin + 3 * a], plan[p_gin + 3 * a + 1], plan[p_gin + 3 * a + 2]
        G[i, j] += Av[e]
    for a in range(n_gx):
        e, i, c = plan[p_gx + 3 * a], plan[p_gx + 3 * a + 1], plan[p_gx + 3 * a + 2]
        v = Av[e]
        g0[i] += v * t[c]
        for j in range(nz[c // 4]):
            G[i, j] += v * T[c, j]
    # ---- the cost (condense's): Q_k blocks, P_uu into H, the slack diagonal
    Qb = np.zeros((N, 4, 4))
    H = np.zeros((nu, nu))
    Ps = np.zeros(ns)
    for a in range(n_qb):
        e, k = plan[p_qb + 4 * a], plan[p_qb + 4 * a + 1]
        i, h = plan[p_qb + 4 * a + 2], plan[p_qb + 4 * a + 3]
        Qb[k, i, h] += Pv[e]
        if i != h:
            Qb[k, h, i] += Pv[e]
    for a in range(n_h):
        e, i, j = plan[p_h + 3 * a], plan[p_h + 3 * a + 1], plan[p_h + 3 * a + 2]
        H[i, j] += Pv[e]
        if i != j:
            H[j, i] += Pv[e]
    for a in range(n_ps):
        Ps[plan[p_ps + 2 * a + 1]] = Pv[plan[p_ps + 2 * a]]
    f = np.empty(nu)
    for j in range(nu):
        f[j] = q[nx + j]
    _stage_costs(Qb, T, t, nz, q, H, f)
    soft = plan[p_soft : p_soft + 2 * n_soft]  # each soft row's slack entry and slack
    coef, soft_slack = Av[soft[0::2]], soft[1::2]
    no_slack = np.zeros(n_soft, np.bool_)  # structured_plan gave every soft row its slack
    rows = np.arange(ms)  # G and g0 by position in the solver's order
    return _solver_form(
        layout,
        H,
        f,
        T,
        t,
        G,
        g0,
        rows,
        coef,
        soft_slack,
        no_slack,
        q[nx + nu :],
        Ps,
        lo,
        hi,
        inf,
        ws,
        slack,
        err,
    )
