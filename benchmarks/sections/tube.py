"""Section tube: time per control step of the tube controllers against the zonotopic SMF-MPC
they extend (issue 33: at most 1.5x), on map_random's scenes at bias x1 with DAQP (the QP of
the stored map); and, for what the tube's own propagation costs, against the zonotopic SMF-MPC
with the tube preset's workspace constraint (the nearer wall of each axis: 2 N more soft QP
rows)."""

from __future__ import annotations

from smfbench.config.schema import ControllerSpec

from .common import TUBE_RATIO_TARGET
from .safety import REPEATS, step_times

PAIRS = (
    ("smf_zono_mpc", "smf_tube_mpc"),
    ("smf_zono_mpc_safe", "smf_tube_mpc_safe"),
)
WITH_WALLS = "smf_zono_mpc + workspace"  # smf_zono_mpc with mpc.workspace_constraint on
SPECS = {
    WITH_WALLS: ControllerSpec(name=WITH_WALLS, preset="smf_zono_mpc", workspace_constraint=True)
}


def run(episodes: int) -> dict:
    """Trials 0..episodes-1, one process."""
    rows, targets = step_times(episodes, "daqp", PAIRS, "tube", TUBE_RATIO_TARGET)
    walls, _ = step_times(
        episodes, "daqp", ((WITH_WALLS, "smf_tube_mpc"),), "tube", None, specs=SPECS
    )
    return {
        "episodes": episodes,
        "repeats": REPEATS,
        "interleaved": True,
        "rows": rows,
        "walls": walls,
        "targets": targets,
    }
