"""The Makefile's map targets expand to the axes the stored maps were run with."""

from __future__ import annotations

import json
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from smfbench.studies.axes import parse_axis

ROOT = Path(__file__).resolve().parents[1]
# target -> (its config under configs/, its stored folder under results/)
TARGETS = {
    "maps": ("map_filter", "map_filter"),
    "map-random": ("map_random", "map_random"),
    "map-safety": ("map_safety", "map_safety"),
    "map-safety-motion": ("map_safety", "map_safety_motion"),
}


def _map_commands() -> dict[str, list[str]]:
    """target -> the argv of its `smfbench map` command, from `make -n` (nothing is run)."""
    out = {}
    for target in TARGETS:
        text = subprocess.run(
            ["make", "-n", "--no-print-directory", target],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.replace("\\\n", " ")
        config = TARGETS[target][0]
        (line,) = {ln for ln in text.splitlines() if f" map configs/{config}.yaml" in ln}
        out[target] = shlex.split(line)
    return out


@pytest.mark.skipif(shutil.which("make") is None, reason="needs GNU make")
def test_map_targets_name_both_axes_with_values():
    for target, argv in _map_commands().items():
        for flag in ("--x", "--y"):
            key, values = parse_axis(argv[argv.index(flag) + 1], flag)
            assert key and len(values) >= 2, (target, flag, values)


@pytest.mark.skipif(shutil.which("make") is None, reason="needs GNU make")
def test_map_targets_match_the_stored_maps():
    checked = 0
    for target, argv in _map_commands().items():
        stored = ROOT / "results" / TARGETS[target][1] / "map.json"
        if not stored.exists():
            continue
        meta = json.loads(stored.read_text())
        for flag, axis in (("--x", "x"), ("--y", "y")):
            key, values = parse_axis(argv[argv.index(flag) + 1], flag)
            assert key == meta[axis]["key"], (target, flag)
            assert values == meta[axis]["values"], (target, flag)
        sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
        assert sorted(sets) == sorted(meta.get("overrides", [])), target
        checked += 1
    assert checked >= 1  # results/map_filter is stored
