"""benchmarks/: every section of bench.py has a formatter in render.py, and last_run.md is
rendered from the sections' JSON alone (the figures formatted, the targets gathered in order)."""

from __future__ import annotations

import json
import sys

from conftest import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))

import bench  # noqa: E402
import render  # noqa: E402

RUN = {
    "processor": "x86_64",
    "cores": 2,
    "python": "3.11.7",
    "date": "2026-12-20 22:00",
    "load": 0.5,
    "probe_s": 0.35,
    "sections": ["planner", "test"],
}
PLANNER = {
    "resolution_m": 0.05,
    "best_s": 0.1234,
    "targets": [{"name": "scene path planned [s]", "value": 0.1234, "limit": 0.2, "fmt": "{:.3f}"}],
}
MAKETEST = {
    "wall_s": 200.0,
    "returncode": 0,
    "last_line": "ok",
    "targets": [
        {"name": "make test without CI [s]", "value": 200.0, "limit": 180.0, "fmt": "{:.0f}"}
    ],
}


def test_every_section_has_a_formatter_and_runs_in_the_documented_set():
    assert set(bench.SECTIONS) == set(bench.ALL_SECTIONS) == set(render.FORMATTERS)
    assert set(bench.DEFAULT_SECTIONS.split(",")) <= set(bench.ALL_SECTIONS)


def test_last_run_md_is_rendered_from_the_json_of_the_sections_run(tmp_path):
    run_dir = tmp_path / "last_run"
    run_dir.mkdir()
    for name, data in (("run", RUN), ("planner", PLANNER), ("test", MAKETEST)):
        (run_dir / f"{name}.json").write_text(json.dumps(data))
    text = render.write(run_dir)
    assert (tmp_path / "last_run.md").read_text() == text
    lines = text.splitlines()
    assert lines[0] == "# smfbench benchmarks"
    assert lines[2] == (
        "x86_64, 2 cores, Python 3.11.7, 2026-12-20 22:00, load average at start 0.50, "
        "machine-speed probe 0.35 s"
    )
    # a run that recorded its arithmetic (smfbench/arithmetic.py) says which
    assert render.header({**RUN, "arithmetic": "portable"})[2].endswith(", arithmetic portable")
    assert "Shortest path of the mixed scene at 0.05 m: **0.123 s** (best of 3)." in lines
    assert "**200.0 s** wall, exit code 0; last line: `ok`" in lines
    assert lines[-4:] == [
        "|---|---|---|---|",
        "| scene path planned [s] | 0.123 | <= 0.200 | met |",
        "| make test without CI [s] | 200 | <= 180 | not met |",
        "",
    ]


def test_episode_ledger_charges_each_part_its_own_time_only():
    """Nested wrapped calls on a fake clock (one tick per read): the outer part is charged its
    time minus the inner call's, and the parts add up to the outer call's wall time."""
    from sections.episode import Ledger

    ticks = iter(range(100))
    led = Ledger(clock=lambda: float(next(ticks)))
    inner = led.wrap("inner", lambda: None)  # reads the clock twice: 1 tick

    def outer_fn():
        inner()
        inner()
        return 7

    outer = led.wrap("outer", outer_fn)  # 0 at entry, inner 1-2 and 3-4, 5 at exit
    assert outer() == 7
    assert dict(led.own_s) == {"inner": 2.0, "outer": 3.0}
    assert sum(led.own_s.values()) == 5.0
