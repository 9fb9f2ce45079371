"""The workspace as constraints of the MPC (`mpc.workspace_constraint`, docs/tube.md): each edge
as a disc so large that, outside it, the planned centre keeps to the inside of the edge; the QP
then tightens it like an obstacle (the controller's margin along its normal), with the same slack.

A disc of radius R centred R beyond an edge's middle departs from the edge by at most
D^2 / (2 R) over the edge's half-length D; it is moved inwards by that much, so outside it the
centre is inside the edge everywhere along it. The workspace bounds the vehicle's centre (an exit
is the centre leaving it), so a wall's clearance is the scene's safety margin, not the vehicle
radius: its stored radius is R - r_vehicle (the QP adds r_vehicle + safety_margin to a radius).

The QP gets the nearer wall of each axis (nearer_walls); mpc/sqp.py checks the farther two at
its solution and takes all four when one would bind (docs/tube.md).
"""

from __future__ import annotations

import numpy as np

WALL_RADIUS_M = 1.0e4


def wall_discs(workspace, r_vehicle: float) -> np.ndarray:
    """The four edges of workspace [[x0, x1], [y0, y1]] as discs (4, 3): centre x, y, radius."""
    (x0, x1), (y0, y1) = workspace
    R = WALL_RADIUS_M
    xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    span = max(x1 - x0, y1 - y0)
    sag = 1.01 * span * span / (2.0 * R)  # > the disc's largest departure from its edge
    r = R - float(r_vehicle)
    return np.array(
        [
            [x1 + R - sag, ym, r],
            [x0 - R + sag, ym, r],
            [xm, y1 + R - sag, r],
            [xm, y0 - R + sag, r],
        ]
    )


def nearer_walls(walls: np.ndarray, p: np.ndarray) -> tuple[int, int]:
    """The rows of wall_discs' walls (4, 3) nearer to the position p: (0 or 1, 2 or 3), the
    x edge then the y edge on p's side of the workspace's middle (x1, y1 on the middle)."""
    return (0 if p[0] >= walls[2, 0] else 1), (2 if p[1] >= walls[0, 1] else 3)
