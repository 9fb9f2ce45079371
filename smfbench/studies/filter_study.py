"""The filter study (paper section 5.1): SMF vs UKF on an open-loop 7-phase manoeuvre."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from smfbench.compiled import ESTIMATORS, ensure_loaded
from smfbench.config import FilterConfig
from smfbench.config.schema import DEFAULT_FILTERS
from smfbench.estimators.factory import make_estimator
from smfbench.estimators.registry import is_set, provenance
from smfbench.sim import motion
from smfbench.sim.model import step
from smfbench.sim.noise import draw_trial_noise
from smfbench.store.metrics import error_summary, estimation_errors, halfwidths, step_columns
from smfbench.store.stats import mean_ci
from smfbench.studies.channels import channels_for
from smfbench.studies.failures import error_message
from smfbench.studies.options import RunOptions

if TYPE_CHECKING:  # pandas is imported where used: a worker runs its trials without it
    import pandas as pd

FILTER_FILES = ("filter_trials.parquet", "filter_summary.parquet", "filter_steps.parquet")
ERROR_METRICS = (
    "rmse_px",
    "rmse_py",
    "rmse_theta",
    "rmse_v",
    "rmse_pos",
    "median_pos_err_m",
    "p95_pos_err_m",
)
METRICS = (
    *ERROR_METRICS,
    "containment_rate",
    "halfwidth_px_m",
    "halfwidth_py_m",
    "outliers_rejected",
    "filter_resets",
)


def open_loop_inputs(cfg: FilterConfig) -> np.ndarray:
    """The manoeuvre's inputs u_0..u_{steps-1} (steps, 2); phase steps are 1-based input indices."""
    u = np.zeros((cfg.steps, 2))
    for ph in cfg.phases:
        first, last = ph.steps
        j = np.arange(last - first + 1)
        rows = slice(first - 1, last)
        u[rows, 0] = ph.delta_offset + ph.delta_amplitude * np.sin(
            2 * math.pi * j / ph.delta_period
        )
        u[rows, 1] = ph.accel
    return u


def simulate_truth(
    x0: np.ndarray,
    u: np.ndarray,
    w: np.ndarray,
    e: np.ndarray,
    dt: float,
    wheelbase: float,
    motion_model: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """True states x_0..x_K (K+1, 4) and measurements y_k = x_k + e_k (K+1, 4); w is the
    additive process noise, or with motion_model the odometry noise eps (K, 5) of sim/motion.py."""
    K = len(u)
    x = np.empty((K + 1, 4))
    x[0] = x0
    for k in range(K):
        if motion_model:
            x[k + 1] = motion.step(x[k], u[k], w[k], dt, wheelbase)
        else:
            x[k + 1] = step(x[k], u[k], dt, wheelbase) + w[k]
    return x, x + e


@dataclass
class FilterTrial:
    """One (noise, trial): a record per filter, and the step tables if asked for."""

    noise: str
    trial: int
    records: list[dict]
    steps: list[pd.DataFrame]


def run_filter_trial(
    cfg: FilterConfig, noise_type: str, trial: int, save_steps: bool
) -> FilterTrial:
    """Run both filters on one pre-drawn noise sequence (common random numbers)."""
    proc, meas = channels_for(cfg, noise_type)
    u = open_loop_inputs(cfg)
    w, e = draw_trial_noise(proc, meas, cfg.seed, trial, cfg.steps)
    truth, y = simulate_truth(
        np.asarray(cfg.start, float), u, w, e, cfg.model.dt, cfg.model.wheelbase, proc.motion
    )
    records, tables = [], []
    for name, kind, smf, ukf in cfg.filter_entries():
        try:
            rec, table = _run_filter(
                cfg, name, kind, smf, ukf, noise_type, trial, truth, y, u, proc, meas, save_steps
            )
        except Exception as exc:  # noqa: BLE001 - one failed trial must not stop the study
            rec, table = (
                {"filter": name, "noise": noise_type, "trial": trial, "seed": cfg.seed},
                None,
            )
            rec["error"] = error_message(exc)
        records.append(rec)
        if table is not None:
            tables.append(table)
    return FilterTrial(noise_type, trial, records, tables)


def _run_filter(cfg, name, kind, smf, ukf, noise_type, trial, truth, y, u, proc, meas, save_steps):
    """One filter entry on one trial's measurements: its record and its step table."""
    ensure_loaded([ESTIMATORS])  # the numba kernels, before the first timed step of this process
    est = make_estimator(kind, y[0], cfg.model, proc, meas, smf, ukf)
    contains = is_set(kind)  # a set estimator: the containment rate
    K = cfg.steps
    centers = np.empty((K + 1, 4))
    shapes = np.empty((K + 1, 4, 4))
    outlier = np.zeros(K + 1, bool)
    inside = np.zeros(K + 1, bool)
    hulls = np.full((K + 1, 2, 4), np.nan)
    set_based = hasattr(est, "interval_hull")
    centers[0], shapes[0] = est.center, est.shape
    if set_based:
        hulls[0] = est.interval_hull()
    inside[0] = contains and est.contains(truth[0])
    elapsed = 0.0  # predict + update only: logging and the containment check are not timed
    for k in range(K):
        t0 = time.perf_counter()
        est.predict(u[k])
        est.update(y[k + 1])
        elapsed += time.perf_counter() - t0
        centers[k + 1], shapes[k + 1] = est.center, est.shape
        outlier[k + 1] = est.last_outlier
        if set_based:
            hulls[k + 1] = est.interval_hull()
        if contains:
            inside[k + 1] = est.contains(truth[k + 1])
    err = estimation_errors(truth[1:], centers[1:])
    rec = {"filter": name, "noise": noise_type, "trial": trial, "seed": cfg.seed}
    rec.update(error_summary(err))
    rec["containment_rate"] = float(inside.mean()) if contains else None
    rec.update(halfwidths(hulls[1:]) if set_based else halfwidths(None))
    rec["outliers_rejected"] = int(est.outliers_rejected)
    rec["filter_resets"] = int(est.resets)
    rec["step_us_mean"] = 1e6 * elapsed / K
    rec["error"] = None
    table = (
        _step_table(name, noise_type, trial, truth, y, centers, shapes, u, outlier, hulls)
        if save_steps
        else None
    )
    return rec, table


def _step_table(filter_name, noise_type, trial, truth, y, centers, shapes, u, outlier, hulls):
    data = {
        "filter": filter_name,
        "noise": noise_type,
        "trial": trial,
        "step": np.arange(len(truth)),
    }
    data.update(step_columns(truth, y, centers, shapes, u, hulls))
    data["outlier"] = outlier
    import pandas as pd

    return pd.DataFrame(data)


def summarise(trials: pd.DataFrame, kinds: dict[str, str] | None = None) -> pd.DataFrame:
    """A row per (filter, noise): mean and 95% interval of each metric, SMF improvement in %.

    `kinds` maps filter name -> estimator (default: the config's default filters). The
    improvement of every set estimator is taken over the first covariance estimator of the config.
    """
    import pandas as pd

    kinds = kinds or {f: f for f in DEFAULT_FILTERS}
    rows = []
    for (flt, noise), grp in trials.groupby(["filter", "noise"], sort=True):
        row = {"filter": flt, "noise": noise, "n": len(grp)}
        for m in METRICS + ("step_us_mean",):
            vals = grp[m].dropna().to_numpy(float) if m in grp else np.zeros(0)
            if vals.size == 0:
                row[m], row[f"{m}_lo"], row[f"{m}_hi"] = None, None, None
                continue
            row[m], row[f"{m}_lo"], row[f"{m}_hi"] = mean_ci(vals)
        rows.append(row)
    out = pd.DataFrame(rows)
    ukf_names = [n for n, k in kinds.items() if not is_set(k)]
    smf_names = [n for n, k in kinds.items() if is_set(k)]
    if not ukf_names:
        return out
    for noise in out["noise"].unique():
        ukf = out[(out["filter"] == ukf_names[0]) & (out["noise"] == noise)]
        for name in smf_names:
            smf = out[(out["filter"] == name) & (out["noise"] == noise)]
            if smf.empty or ukf.empty:
                continue
            for m in ERROR_METRICS:
                u_val, s_val = ukf[m].iloc[0], smf[m].iloc[0]
                known = pd.notna(u_val) and pd.notna(s_val) and float(u_val) > 0
                imp = 100.0 * (float(u_val) - float(s_val)) / float(u_val) if known else None
                out.loc[smf.index, f"improvement_{m}_pct"] = imp
    return out


def run_filter_study(
    cfg: FilterConfig, out_dir, opts: RunOptions | None = None, config_path: str | None = None
) -> pd.DataFrame:
    """Run every (noise, trial), write the four outputs atomically, return the summary
    (meta.json's overrides: opts.config_overrides(), which cfg was loaded with)."""
    from pathlib import Path

    from smfbench.store.lock import folder_lock
    from smfbench.store.results import check_writable
    from smfbench.studies.preflight import check_filter
    from smfbench.studies.protocol import run_studies

    opts = opts or RunOptions()
    out_dir = Path(out_dir)
    check_filter(cfg, config_path or cfg.name)
    with folder_lock(out_dir):
        check_writable(out_dir)
        study = FilterStudy(cfg, out_dir, opts, config_path, opts.config_overrides())
        (summary,) = run_studies([study], "filter study", opts)
        return summary


class FilterStudy:
    """A filter study folder behind the Study protocol (studies/protocol.py): every (noise,
    trial) kept in memory, written as soon as the last one is in. The caller checked the
    config and holds the folder's lock."""

    run_one = staticmethod(run_filter_trial)

    def __init__(
        self,
        cfg: FilterConfig,
        out_dir,
        opts: RunOptions,
        config_path: str | None,
        overrides: list[str],
    ) -> None:
        self.cfg, self.out_dir, self.opts = cfg, out_dir, opts
        self.config_path, self.overrides = config_path, overrides
        self.need = len(cfg.noise_types) * cfg.trials
        self.got: list[FilterTrial] = []
        self.written = False

    def tasks(self) -> list[tuple]:
        """run_filter_trial's arguments for every (noise, trial)."""
        return filter_tasks(self.cfg, self.opts.save_steps)

    def store(self, result: FilterTrial) -> bool:
        """Keep one (noise, trial); True once all are in."""
        self.got.append(result)
        return len(self.got) == self.need

    def finalise(self, wall_s: float) -> pd.DataFrame:
        """The four outputs (write_filter_study); the summary."""
        from smfbench.studies.parallel import resolve_jobs

        info = {"wall_time_s": wall_s, "jobs": resolve_jobs(self.opts.jobs)}
        info["backend"] = self.opts.backend
        summary = write_filter_study(
            self.cfg,
            self.out_dir,
            self.got,
            self.opts.save_steps,
            info,
            self.config_path,
            self.overrides,
        )
        self.got, self.written = [], True
        return summary

    def progress(self) -> tuple[int, int]:
        """(1 once written, else 0; of 1): an interrupted map counts filter cells."""
        return int(self.written), 1


def filter_tasks(cfg: FilterConfig, save_steps: int = 0) -> list[tuple]:
    """Every (noise, trial) of the study as arguments of run_filter_trial."""
    return [(cfg, noise, i, i < save_steps) for noise in cfg.noise_types for i in range(cfg.trials)]


def write_filter_study(
    cfg: FilterConfig,
    out_dir,
    done: list[FilterTrial],
    save_steps: int,
    run_info: dict,
    config_path: str | None = None,
    overrides: list[str] | None = None,
) -> pd.DataFrame:
    """Write the finished trials' four outputs atomically; return the summary."""
    from pathlib import Path

    import pandas as pd

    from smfbench.config import config_hash
    from smfbench.estimators.told import noise_given, ukf_given
    from smfbench.store.results import (
        cpu,
        file_checksums,
        git_commit,
        versions,
        write_json,
        write_parquet,
    )
    from smfbench.studies.runner import verify_rows

    out_dir = Path(out_dir)
    trials = pd.DataFrame([r for ft in done for r in ft.records])
    trials = trials.sort_values(["filter", "noise", "trial"], kind="stable").reset_index(drop=True)
    summary = summarise(trials, {name: kind for name, kind, _, _ in cfg.filter_entries()})
    write_parquet(trials, out_dir / "filter_trials.parquet", ["filter", "noise", "trial"])
    names = [name for name, *_ in cfg.filter_entries()]
    expected = [(f, n, i) for f in names for n in cfg.noise_types for i in range(cfg.trials)]
    verify_rows(out_dir / "filter_trials.parquet", ["filter", "noise", "trial"], expected)
    write_parquet(summary, out_dir / "filter_summary.parquet", ["filter", "noise"])
    step_tables = [t for ft in done for t in ft.steps]
    if step_tables:
        write_parquet(
            pd.concat(step_tables, ignore_index=True),
            out_dir / "filter_steps.parquet",
            ["filter", "noise", "trial", "step"],
        )
    else:  # a step table left by an earlier run of this folder would not match these trials
        (out_dir / "filter_steps.parquet").unlink(missing_ok=True)
    given = {noise: noise_given(*channels_for(cfg, noise), cfg.ukf) for noise in cfg.noise_types}
    meta = {
        "study": "filter",
        "config_path": config_path,
        "overrides": [o for o in (overrides or []) if not o.startswith("trials=")],
        "config": cfg.model_dump(mode="json"),
        "config_hash": config_hash(cfg),
        "versions": versions(),
        "cpu": cpu(),
        "git_commit": git_commit(),
        **run_info,
        "trials": cfg.trials,
        "save_steps": min(save_steps, cfg.trials),
        "noise_given": given,
        "ukf_noise": {k: v["ukf"] for k, v in given.items()},
        "smf_bounds": {k: v["smf"] for k, v in given.items()},
        "filters": [
            {"name": name, "estimator": kind, "smf": smf.model_dump(), "ukf": ukf.model_dump()}
            for name, kind, smf, ukf in cfg.filter_entries()
        ],
    }
    if any(u.model_dump() != cfg.ukf.model_dump() for _, k, _, u in cfg.filter_entries()):
        # what each UKF entry was told, per noise (`ukf_noise` is the study's ukf: section)
        meta["ukf_noise_by_filter"] = {
            name: {n: ukf_given(*channels_for(cfg, n), ukf) for n in cfg.noise_types}
            for name, kind, _, ukf in cfg.filter_entries()
            if not is_set(kind)  # a covariance estimator is told the UKF's Q and R
        }
    used = provenance(kind for _, kind, _, _ in cfg.filter_entries())
    if used:  # estimators from other packages: which entry point, distribution and version
        meta["estimator_plugins"] = used
    meta["files"] = file_checksums(out_dir, FILTER_FILES)
    write_json(meta, out_dir / "meta.json")
    return summary
