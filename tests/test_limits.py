"""A study whose tasks and tables would not fit in memory is refused up front with the estimate
(issue 22, item 5); the estimate is a lower bound, checked against the code path it models."""

from __future__ import annotations

import tracemalloc

import pandas as pd
import pytest
from typer.testing import CliRunner

from smfbench.cli import app
from smfbench.errors import ConfigError
from smfbench.studies.preflight import (
    TASK_BYTES,
    check_memory,
    memory_bytes,
    navigation_bytes,
)
from smfbench.studies.runner import PartStore, TrialResult

from conftest import CONFIGS, ROOT

runner = CliRunner()


@pytest.mark.parametrize(
    ("verb", "src", "extra"),
    [
        ("run", "mixed.yaml", []),
        ("filter", "filter.yaml", []),
        ("sweep", "mixed.yaml", ["--set", "seed=1,2"]),
        ("map", "mixed.yaml", ["--x", "seed=1,2", "--y", "mpc.horizon=10,15"]),
    ],
)
def test_a_study_too_big_for_memory_is_refused_before_anything_runs(tmp_path, verb, src, extra):
    out = tmp_path / "out"
    res = runner.invoke(
        app, [verb, str(CONFIGS / src), "--trials", "1000000000", "-q", "--out", str(out), *extra]
    )
    assert res.exit_code == 2, res.output
    line = res.output.strip()
    assert len(line.splitlines()) == 1 and "Traceback" not in line
    assert src in line and "field 'trials'" in line and "GiB" in line, line
    assert not out.exists()  # and no task list of 1e9 tuples was built first (it would not fit)


def test_the_limit_is_the_machine_memory_and_the_estimate_grows_with_the_study():
    total = memory_bytes()
    assert total is not None and total > 2**28  # Linux says
    need = navigation_bytes(1000, 3)
    check_memory(need, "x.yaml", "1000 trials", limit=need)  # exactly fits: accepted
    with pytest.raises(ConfigError, match=r"x.yaml: field 'trials': 1000 trials need at least"):
        check_memory(need, "x.yaml", "1000 trials", limit=need - 1)
    assert navigation_bytes(2000, 3) == 2 * need
    assert navigation_bytes(1000, 6) > need


def test_the_per_trial_constants_cover_the_measured_merge(tmp_path):
    """Part files of 100 trials written as the runner writes them, merged as finalise merges
    them: the estimate is a lower bound of the traced peak per trial, and not a loose one."""
    stored = pd.read_parquet(ROOT / "results" / "mixed" / "trials.parquet")
    store = PartStore(tmp_path)
    store.dir.mkdir()
    n = 100
    for t in range(n):
        rows = stored[stored["trial"] == t % 100].assign(trial=t)
        store.write(TrialResult(t, rows.to_dict("records"), None))
    tracemalloc.start()
    try:
        todo = list(range(10**6, 10**6 + n))  # trial numbers past the small-int cache
        tasks = [(object, [], i, i < 3, None) for i in todo]  # as run_study builds them
        peak_tasks = tracemalloc.get_traced_memory()[0]
        merged = store.load("trial")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(merged) == 3 * n and len(tasks) == n
    per_trial = peak / n
    estimate = navigation_bytes(1, 3)
    print(f"merge peak {per_trial:.0f} B per trial of 3 controllers, estimate {estimate} B")
    assert estimate <= per_trial <= 1.5 * estimate
    assert TASK_BYTES <= peak_tasks / n <= 2 * TASK_BYTES


def test_the_filter_constants_cover_the_kept_records():
    """A filter study keeps every trial's records until it writes: 4 trials of the shipped
    config, traced, keep at least the estimate per (trial, noise) and not far more."""
    import gc

    from smfbench.config import load_filter
    from smfbench.studies.filter_study import filter_tasks, run_filter_trial
    from smfbench.studies.preflight import filter_bytes

    cfg = load_filter(CONFIGS / "filter.yaml", ["trials=4", "noise_types=[gaussian]"])
    tasks = filter_tasks(cfg)
    run_filter_trial(*tasks[0])  # kernels and caches loaded before the count
    gc.collect()
    tracemalloc.start()
    try:
        done = [run_filter_trial(*t) for t in tasks]
        gc.collect()
        kept = tracemalloc.get_traced_memory()[0] / len(tasks)
    finally:
        tracemalloc.stop()
    assert len(done) == 4
    estimate = filter_bytes(1, 1, len(cfg.filters))
    print(f"filter study: {kept:.0f} B kept per (trial, noise), estimate {estimate} B")
    assert estimate <= kept <= 2 * estimate
