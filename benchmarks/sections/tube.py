"""Section tube: time per control step of the tube controllers against the zonotopic SMF-MPC
they extend (issue 33: at most 1.5x), on map_random's scenes at bias x1 with DAQP (the QP of
the stored map)."""

from __future__ import annotations

from .common import TUBE_RATIO_TARGET
from .safety import REPEATS, step_times

PAIRS = (
    ("smf_zono_mpc", "smf_tube_mpc"),
    ("smf_zono_mpc_safe", "smf_tube_mpc_safe"),
)


def run(episodes: int) -> dict:
    """Trials 0..episodes-1, one process."""
    rows, targets = step_times(episodes, "daqp", PAIRS, "tube", TUBE_RATIO_TARGET)
    return {"episodes": episodes, "repeats": REPEATS, "rows": rows, "targets": targets}
