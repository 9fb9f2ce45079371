"""The kinds of study a folder or a grid's cell can be (navigation, filter): how each loads its
config, checks it, sizes its fan-out, opens a folder behind the Study protocol, and what
`smfbench check` reads and re-runs of a stored one."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from smfbench.config import (
    FilterConfig,
    NavigationConfig,
    config_hash,
    load_filter,
    load_navigation,
    read_yaml,
)
from smfbench.store.results import check_writable, read_json
from smfbench.studies.filter_study import FilterStudy, run_filter_trial, summarise
from smfbench.studies.options import RunOptions
from smfbench.studies.preflight import check_filter, filter_bytes, navigation_bytes
from smfbench.studies.protocol import Study
from smfbench.studies.runner import NavigationStudy, check_study, finished_as_asked, run_trial


class NavigationKind:
    """Navigation cells: resumable trial by trial (part files), merged after the fan-out."""

    name = "navigation"  # meta.json's and map.json's study
    unit = "trials"  # what an interrupted grid counts
    model = NavigationConfig
    trials_file, summary_file = "trials.parquet", "summary.parquet"
    row_keys, summary_keys = ["controller", "trial"], ["controller"]

    def load(self, config: Path, overrides: list[str]):
        """The cell's NavigationConfig."""
        return load_navigation(config, overrides)

    def check(self, cfg, source: str) -> None:
        """Everything knowable before the first trial (runner.check_study)."""
        check_study(cfg, None, source)

    def task_bytes(self, cfg) -> int:
        """What the cell's tasks and results hold in the main process (preflight)."""
        return navigation_bytes(cfg.trials, len(cfg.controllers))

    def open(
        self, cfg, folder: Path, opts: RunOptions, config_path: str, overrides: list[str]
    ) -> Study | None:
        """The cell's study, its finished trials kept on --resume; None on --resume for a cell
        finished as asked (runner.finished_as_asked), kept as it is."""
        if finished_as_asked(cfg, folder, opts):
            return None
        return NavigationStudy(cfg, folder, opts, config_path, overrides)

    def summarise(self, folder: Path, trials: pd.DataFrame, stored: pd.DataFrame) -> pd.DataFrame:
        """The summary of stored trials, for the stored summary's controllers."""
        from smfbench.store.summary import summarise_trials

        return summarise_trials(trials, list(stored["controller"]))

    def rerun(self, cfg, stored: pd.DataFrame, k: int) -> tuple:
        """(run_trial, its tasks) re-running trials 0..k-1 of the stored controllers."""
        from smfbench.mpc.controllers import resolve_all

        ctrls = resolve_all(cfg, sorted(stored["controller"].unique()))
        return run_trial, [(cfg, ctrls, i, False, None) for i in range(k)]


class FilterKind:
    """Filter-study cells: resumable cell by cell, each written once its last trial is in."""

    name = "filter"
    unit = "cells"
    model = FilterConfig
    trials_file, summary_file = "filter_trials.parquet", "filter_summary.parquet"
    row_keys, summary_keys = ["filter", "noise", "trial"], ["filter", "noise"]

    def load(self, config: Path, overrides: list[str]):
        """The cell's FilterConfig."""
        return load_filter(config, overrides)

    def check(self, cfg, source: str) -> None:
        """Everything knowable before the first trial (preflight.check_filter)."""
        check_filter(cfg, source)

    def task_bytes(self, cfg) -> int:
        """What the cell's records hold in the main process until it is written (preflight)."""
        return filter_bytes(cfg.trials, len(cfg.noise_types), len(cfg.filters))

    def open(
        self, cfg, folder: Path, opts: RunOptions, config_path: str, overrides: list[str]
    ) -> Study | None:
        """The cell's study; None on --resume for a finished cell whose meta matches its config."""
        if opts.resume and _filter_cell_done(folder, cfg):
            return None
        check_writable(folder)
        return FilterStudy(cfg, folder, opts, config_path, overrides)

    def summarise(self, folder: Path, trials: pd.DataFrame, stored: pd.DataFrame) -> pd.DataFrame:
        """The summary of stored trials, each filter's estimator read from meta.json."""
        entries = read_json(folder / "meta.json").get("filters") or []
        kinds = {f["name"]: f["estimator"] for f in entries} or None  # filter -> smf | ukf
        return summarise(trials, kinds)

    def rerun(self, cfg, stored: pd.DataFrame, k: int) -> tuple:
        """(run_filter_trial, its tasks) re-running trials 0..k-1 of every noise type."""
        return run_filter_trial, [(cfg, n, i, False) for n in cfg.noise_types for i in range(k)]


def _filter_cell_done(folder: Path, cfg) -> bool:
    """Whether a filter cell is already complete for this config (its meta matches)."""
    meta_path = folder / "meta.json"
    if not (meta_path.exists() and (folder / "filter_summary.parquet").exists()):
        return False
    meta = read_json(meta_path)
    return meta.get("config_hash") == config_hash(cfg) and meta.get("trials") == cfg.trials


NAVIGATION, FILTER = NavigationKind(), FilterKind()
StudyKind = NavigationKind | FilterKind
KINDS: dict[str, StudyKind] = {k.name: k for k in (NAVIGATION, FILTER)}  # by meta.json's study


def study_kind(config: Path) -> StudyKind:
    """FILTER for a filter-study config (it has phases), else NAVIGATION."""
    return FILTER if "phases" in read_yaml(config) else NAVIGATION
