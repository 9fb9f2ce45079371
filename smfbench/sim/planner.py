"""Reference path: grid A* around inflated circles, shortcut smoothing, arc-length tracking."""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable

import numpy as np
from scipy import ndimage

from smfbench.dispatch import direct
from smfbench.sim import kernels

Workspace = tuple[tuple[float, float], tuple[float, float]]

_SQRT2 = math.sqrt(2.0)
# the per-step kernels without numba's type dispatch (dispatch.direct)
_PATH_PROJECT = direct(kernels, "path_project")
_PATH_HORIZON = direct(kernels, "path_horizon")
_PATH_TRACK = direct(kernels, "path_track")


def segment_clearance(a: np.ndarray, b: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Distance (..., k) from segments a -> b (..., 2) to circle centres (k, 2), in m."""
    a = np.asarray(a, dtype=float)[..., None, :]
    d = np.asarray(b, dtype=float)[..., None, :] - a
    w = np.asarray(centres, dtype=float) - a
    dd = np.sum(d * d, axis=-1)
    t = np.clip(np.sum(w * d, axis=-1) / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(w - t[..., None] * d, axis=-1)


def _segments_clear(a: np.ndarray, b: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> bool:
    """True if the segments a -> b (..., 2) keep distance >= radii (k,) from every centre (k, 2)."""
    if centres.shape[0] == 0:
        return True
    return bool(np.all(segment_clearance(a, b, centres) >= radii))


def _check_inputs(
    start: np.ndarray, goal: np.ndarray, obstacles: np.ndarray, inflate: float, workspace: Workspace
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float, float, float]:
    """Validate the problem; return start, goal (2,), centres (k, 2), radii (k,) m, bounds m."""
    s = np.asarray(start, dtype=float).reshape(-1)[:2]
    g = np.asarray(goal, dtype=float).reshape(-1)[:2]
    obs = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    (xmin, xmax), (ymin, ymax) = (map(float, workspace[0]), map(float, workspace[1]))
    if s.size != 2 or g.size != 2 or not (np.isfinite(s).all() and np.isfinite(g).all()):
        raise ValueError("start and goal must be finite points (2,)")
    if not (np.isfinite(obs).all() and np.all(obs[:, 2] >= 0.0)):
        raise ValueError("obstacles must be finite rows (ox, oy, r) with r >= 0")
    if not (math.isfinite(inflate) and inflate >= 0.0):
        raise ValueError(f"inflate must be finite and >= 0, got {inflate!r}")
    if not (xmin < xmax and ymin < ymax):
        raise ValueError(f"workspace must be ((xmin, xmax), (ymin, ymax)), min < max: {workspace}")
    centres, radii = obs[:, :2], obs[:, 2] + inflate
    for name, p in (("start", s), ("goal", g)):
        if not (xmin <= p[0] <= xmax and ymin <= p[1] <= ymax):
            raise ValueError(f"{name} {p.tolist()} lies outside the workspace {workspace}")
        inside = np.flatnonzero(np.linalg.norm(centres - p, axis=1) < radii)
        if inside.size:
            j = int(inside[0])
            raise ValueError(
                f"{name} {p.tolist()} lies inside obstacle {j} {obs[j].tolist()} "
                f"inflated by {inflate:g} m"
            )
    return s, g, centres, radii, xmin, xmax, ymin, ymax


def _moves(cols: int) -> list[tuple[int, float]]:
    """The 8 moves (flat offset, cost in cells) of a grid with `cols` columns, in A*'s order."""
    return [
        (1, 1.0),
        (-1, 1.0),
        (cols, 1.0),
        (-cols, 1.0),
        (cols + 1, _SQRT2),
        (cols - 1, _SQRT2),
        (-cols + 1, _SQRT2),
        (-cols - 1, _SQRT2),
    ]


def _astar(
    free: list[bool],
    h: list[float],
    i0: int,
    i1: int,
    cols: int,
    edge_ok: Callable[[int, int], bool],
) -> list[int]:
    """8-connected A* over the flat cells of a bordered grid; costs and heuristic h in cells
    (kernels.astar compiled; this is the tests' reference)."""
    moves = _moves(cols)
    g = {i0: 0.0}
    parent = {i0: -1}
    closed = bytearray(len(free))
    heap = [(h[i0], 0.0, i0)]
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        _, gi, i = pop(heap)
        if closed[i]:
            continue
        if i == i1:
            path = [i]
            while parent[path[-1]] >= 0:
                path.append(parent[path[-1]])
            return path[::-1]
        closed[i] = 1
        special = i == i0
        for di, cost in moves:
            j = i + di
            if not free[j] or closed[j]:
                continue
            if (special or j == i1) and not edge_ok(i, j):
                continue
            gj = gi + cost
            if gj < g.get(j, math.inf):
                g[j] = gj
                parent[j] = i
                push(heap, (gj + h[j], gj, j))
    return []


def _grid_search(
    free: np.ndarray,
    h: np.ndarray,
    i0: int,
    i1: int,
    cols: int,
    edge_ok: Callable[[int, int], bool],
) -> np.ndarray:
    """_astar's path (cells, int64; empty if none) by the compiled kernels.astar, given the
    only edge tests _astar makes: the moves out of the start cell and into the goal cell."""
    moves = _moves(cols)
    start_ok = np.array([bool(free[i0 + d]) and edge_ok(i0, i0 + d) for d, _ in moves])
    goal_ok = np.array(
        [i1 - d != i0 and bool(free[i1 - d]) and edge_ok(i1 - d, i1) for d, _ in moves]
    )
    return kernels.astar(free, h, i0, i1, cols, start_ok, goal_ok)


def _shortcut(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Greedy shortcut of a feasible polyline (m, 2): jump to the farthest clear waypoint."""
    out = [0]
    i, m = 0, len(points)
    while i < m - 1:
        later = points[i + 1 :]
        if centres.shape[0]:
            ok = np.all(
                segment_clearance(np.broadcast_to(points[i], later.shape), later, centres) >= radii,
                axis=-1,
            )
        else:
            ok = np.ones(len(later), dtype=bool)
        ok[0] = True  # consecutive waypoints of the grid path are clear by construction
        i = i + 1 + int(np.flatnonzero(ok)[-1])
        out.append(i)
    return points[out]


def shortest_path(
    start: np.ndarray,
    goal: np.ndarray,
    obstacles: np.ndarray,
    inflate: float,
    workspace: Workspace,
    resolution: float = 0.05,
) -> np.ndarray:
    """Polyline (m, 2), m, from exactly start (2,) to goal (2,) with clearance >= r + inflate."""
    s, g, centres, radii, xmin, xmax, ymin, ymax = _check_inputs(
        start, goal, obstacles, inflate, workspace
    )
    if not (math.isfinite(resolution) and resolution > 0.0):
        raise ValueError(f"resolution must be finite and > 0, got {resolution!r}")
    if _segments_clear(s, g, centres, radii):
        return np.stack([s, g])
    # Cell centres, centred in the workspace; a one-cell blocked border avoids bounds checks.
    nx = max(1, int(math.floor((xmax - xmin) / resolution + 1e-9)))
    ny = max(1, int(math.floor((ymax - ymin) / resolution + 1e-9)))
    xs = xmin + 0.5 * (xmax - xmin - nx * resolution) + (np.arange(nx) + 0.5) * resolution
    ys = ymin + 0.5 * (ymax - ymin - ny * resolution) + (np.arange(ny) + 0.5) * resolution
    # Pad the blocking radius so that every edge (length <= sqrt(2) h) joining two free centres
    # keeps clearance >= r + inflate: min distance on the edge >= sqrt(R_pad^2 - h^2 / 2) = R.
    pad = np.sqrt(radii**2 + 0.5 * resolution**2) - radii
    free2 = np.zeros((ny + 2, nx + 2), dtype=bool)
    blocked = np.zeros((ny, nx), dtype=bool)
    for (ox, oy), rad in zip(centres, radii + pad, strict=True):  # cell (r, c) at (xs[c], ys[r])
        blocked |= (xs[None, :] - ox) ** 2 + (ys[:, None] - oy) ** 2 <= rad**2
    free2[1:-1, 1:-1] = ~blocked
    cols = nx + 2

    def cell(p: np.ndarray) -> tuple[int, int]:
        c = int(np.clip(np.rint((p[0] - xs[0]) / resolution), 0, nx - 1))
        r = int(np.clip(np.rint((p[1] - ys[0]) / resolution), 0, ny - 1))
        return r + 1, c + 1

    (r0, c0), (r1, c1) = cell(s), cell(g)
    free2[r0, c0] = free2[r1, c1] = True  # both points are outside the inflated obstacles
    i0, i1 = r0 * cols + c0, r1 * cols + c1
    if i0 == i1:
        raise ValueError(f"no path from {s.tolist()} to {g.tolist()}: both lie in one cell")
    no_path = f"no path from start {s.tolist()} to goal {g.tolist()}: the obstacles block it"
    labels, _ = ndimage.label(free2, structure=np.ones((3, 3), dtype=int))
    if labels[r0, c0] != labels[r1, c1]:
        raise ValueError(no_path)

    def centre(i: int) -> np.ndarray:
        r, c = divmod(i, cols)
        return np.array([xs[c - 1], ys[r - 1]])

    def edge_ok(i: int, j: int) -> bool:
        """Edges touching the start or goal cell use the exact start/goal point."""
        a = s if i == i0 else g if i == i1 else centre(i)
        b = g if j == i1 else s if j == i0 else centre(j)
        return _segments_clear(a, b, centres, radii)

    cell_row, cell_col = np.arange(ny + 2)[:, None], np.arange(cols)[None, :]
    heur = np.hypot(cell_row - r1, cell_col - c1).ravel()  # Euclidean, in cells
    cells = _grid_search(free2.ravel(), heur, i0, i1, cols, edge_ok)
    if len(cells) == 0:
        raise ValueError(no_path)
    rows_, cols_ = np.divmod(np.asarray(cells), cols)
    pts = np.column_stack([xs[cols_ - 1], ys[rows_ - 1]])
    pts[0], pts[-1] = s, g
    return _shortcut(pts, centres, radii)


class ReferencePath:
    """Arc-length parametrised polyline (m, 2) in m: points, headings, projection, speed profile."""

    def __init__(self, points: np.ndarray) -> None:
        """Build from waypoints (m, 2), m >= 2; repeated consecutive points are dropped."""
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2 or not np.isfinite(p).all():
            raise ValueError(f"a reference path needs finite points (m >= 2, 2), got {p.shape}")
        keep = np.ones(len(p), dtype=bool)
        keep[1:] = np.any(np.diff(p, axis=0) != 0.0, axis=1)
        p = p[keep]
        if len(p) < 2:
            raise ValueError("a reference path needs at least two distinct points")
        self.points = p
        self._d = np.diff(p, axis=0)  # (m-1, 2)
        self._seg = np.hypot(self._d[:, 0], self._d[:, 1])  # (m-1,) segment lengths, m
        self._s = np.concatenate([[0.0], np.cumsum(self._seg)])  # (m,) arc length at nodes, m
        theta = np.arctan2(self._d[:, 1], self._d[:, 0])
        self._theta = np.where(theta == -np.pi, np.pi, theta)  # (m-1,) in (-pi, pi], rad
        self.length = float(self._s[-1])
        # the kernels' first arguments (kernels.path_horizon, path_track): nodes, segments, length
        self._arrays = (self.points, self._d, self._seg, self._s, self._theta, self.length)

    def _locate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Segment index and clipped arc length for s (...), m; at a node the segment ahead."""
        sa = np.asarray(s, dtype=float)
        if not np.isfinite(sa).all():
            raise ValueError("arc length s must be finite")
        sc = np.clip(sa, 0.0, self.length)
        idx = np.clip(np.searchsorted(self._s, sc, side="right") - 1, 0, len(self._seg) - 1)
        return idx, sc

    def point(self, s: float | np.ndarray) -> np.ndarray:
        """Position (2,) or (n, 2), m, at arc length s (scalar or (n,)), clipped to [0, length]."""
        idx, sc = self._locate(s)
        t = (sc - self._s[idx]) / self._seg[idx]
        return self.points[idx] + t[..., None] * self._d[idx]

    def heading(self, s: float | np.ndarray) -> float | np.ndarray:
        """Tangent angle in (-pi, pi], rad, at arc length s; at a corner, the segment ahead."""
        idx, _ = self._locate(s)
        th = self._theta[idx]
        return float(th) if np.ndim(th) == 0 else th

    def project(
        self, p: np.ndarray, s_hint: float | None = None, window: float = 2.0, back: float = 0.5
    ) -> float:
        """Arc length, m, of the path point closest to p (2,); in [s_hint-back, s_hint+window]."""
        q = np.asarray(p, dtype=float).reshape(2)
        q0, q1 = q.tolist()
        if not (math.isfinite(q0) and math.isfinite(q1)) or not (
            s_hint is None or math.isfinite(s_hint)
        ):
            raise ValueError(f"project needs a finite point and hint, got p={q}, s_hint={s_hint}")
        lo, hi = (0.0, self.length) if s_hint is None else self._window(s_hint, window, back)
        return _PATH_PROJECT(self.points, self._d, self._seg, self._s, self.length, q0, q1, lo, hi)

    def _window(self, s_hint: float, window: float, back: float) -> tuple[float, float]:
        """The arc lengths [s_hint - back, s_hint + window] a projection searches, clipped to
        the path."""
        lo = min(max(float(s_hint) - back, 0.0), self.length)
        return lo, min(max(float(s_hint) + window, lo), self.length)

    def speed(self, s: float | np.ndarray, v_ref: float, decel: float) -> float | np.ndarray:
        """Speed, m/s: min(v_ref, sqrt(2 decel (length - s))), 0 at and beyond the end."""
        if not (math.isfinite(v_ref) and math.isfinite(decel) and v_ref >= 0.0 and decel > 0.0):
            raise ValueError(f"need v_ref >= 0 and decel > 0, got v_ref={v_ref}, decel={decel}")
        sa = np.asarray(s, dtype=float)
        if not np.isfinite(sa).all():
            raise ValueError("arc length s must be finite")
        rest = np.maximum(self.length - sa, 0.0)
        v = np.minimum(v_ref, np.sqrt(2.0 * decel * rest))
        return float(v) if np.ndim(v) == 0 else v

    def horizon(
        self,
        s0: float,
        n: int,
        dt: float,
        v_ref: float,
        decel: float,
        theta0: float | None = None,
    ) -> np.ndarray:
        """Reference states (n+1, 4) [px m, py m, theta rad, v m/s] for stages 0..n from s0."""
        _check_horizon(s0, n, dt, v_ref, decel, theta0)
        # the arc-length recursion, the positions and the headings: kernels.path_horizon
        out, wrapped = _PATH_HORIZON(
            *self._arrays,
            float(s0),
            int(n),
            float(dt),
            float(v_ref),
            2.0 * decel,
            0.0 if theta0 is None else float(theta0),
            theta0 is not None,
        )
        return _unwrapped(out, theta0) if wrapped else out

    def track(
        self,
        p: np.ndarray,
        s_hint: float,
        n: int,
        dt: float,
        v_ref: float,
        decel: float,
        theta0: float,
        window: float = 2.0,
        back: float = 0.5,
    ) -> tuple[float, np.ndarray]:
        """project(p, s_hint, window, back) and then horizon(that, n, dt, v_ref, decel, theta0)
        in one compiled call (kernels.path_track): the arc length and the states (n+1, 4)."""
        q0, q1 = np.asarray(p, dtype=float).reshape(2).tolist()
        s_hint, theta0 = float(s_hint), float(theta0)
        if not (math.isfinite(q0) and math.isfinite(q1) and math.isfinite(s_hint)):
            raise ValueError(f"track needs a finite point and hint, got p={p}, s_hint={s_hint}")
        _check_horizon(s_hint, n, dt, v_ref, decel, theta0)
        s, out, wrapped = _PATH_TRACK(
            *self._arrays,
            q0,
            q1,
            *self._window(s_hint, window, back),
            int(n),
            float(dt),
            float(v_ref),
            2.0 * decel,
            theta0,
        )
        return s, (_unwrapped(out, theta0) if wrapped else out)


def _check_horizon(
    s0: float, n: int, dt: float, v_ref: float, decel: float, theta0: float | None
) -> None:
    """horizon's checks of its arguments (ValueError)."""
    if n < 0 or not (math.isfinite(dt) and dt > 0.0 and math.isfinite(s0)):
        raise ValueError(f"need n >= 0, dt > 0 and a finite s0, got n={n}, dt={dt}, s0={s0}")
    if theta0 is not None and not math.isfinite(theta0):
        raise ValueError(f"theta0 must be finite, got {theta0}")
    if not (math.isfinite(v_ref) and math.isfinite(decel) and v_ref >= 0.0 and decel > 0.0):
        raise ValueError(f"need v_ref >= 0 and decel > 0, got v_ref={v_ref}, decel={decel}")


def _unwrapped(out: np.ndarray, theta0: float | None) -> np.ndarray:
    """path_horizon's states whose headings jump by pi or more between stages: unwrapped, then
    on theta0's branch (as horizon puts them)."""
    theta = np.unwrap(out[:, 2])
    if theta0 is not None:
        theta = theta + 2.0 * math.pi * np.round((float(theta0) - theta[0]) / (2.0 * math.pi))
    out[:, 2] = theta
    return out
