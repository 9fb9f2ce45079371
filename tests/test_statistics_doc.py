"""docs/statistics.md holds the tables scripts/statistics_tables.py computes (not typed)."""

from __future__ import annotations

import importlib.util

import pytest

from conftest import ROOT


def _tables():
    spec = importlib.util.spec_from_file_location(
        "statistics_tables", ROOT / "scripts" / "statistics_tables.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_statistics_doc_holds_the_computed_tables():
    doc = (ROOT / "docs" / "statistics.md").read_text(encoding="utf-8")
    mod = _tables()
    for table in (mod.sample_size_table(), mod.bound_table(), mod.rule_table()):
        assert table in doc


def test_the_sample_size_table_reads_the_issue_figures():
    table = _tables().sample_size_table()
    assert "| 1.0% | 299 | 473 |" in table and "| 0.10% | 2,995 | 4,742 |" in table


def test_the_statistics_doc_holds_the_cost_table_of_the_stored_frontier():
    """The plan's cost on the stored 100-trial grid (simulate_chains, its seed fixed)."""
    folder = ROOT / "results" / "frontier_random"
    if not (folder / "map.json").exists():
        pytest.skip("frontier_random not stored")
    doc = (ROOT / "docs" / "statistics.md").read_text(encoding="utf-8")
    assert _tables().cost_table(folder) in doc
