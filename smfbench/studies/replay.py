"""Replay a stored trial with every diagnostic logged; the causes table of a stored study.

A trial is bit for bit reproducible from its study's stored config and seed, so nothing more is
stored: the replay re-runs it with a StepProbe and checks that it reproduces the stored outcome
and deciding step before anything is concluded from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smfbench.config import NavigationConfig
from smfbench.errors import ResultsError
from smfbench.estimators import registry
from smfbench.store.loading import CAUSES_FILE
from smfbench.studies.causes import Cause, trial_cause
from smfbench.studies.diagnostics import StepProbe


@dataclass
class Replay:
    """One replayed trial: its config on its scene, path, record, log, probe and cause."""

    folder: Path
    cfg: NavigationConfig  # the trial's concrete config (its drawn scene)
    controller: str
    trial: int
    path: object  # ReferencePath
    record: dict
    log: object  # EpisodeLog
    probe: StepProbe
    cause: Cause | None
    sigma_scale: float = 1.0  # the drawn set: the SMF's shape, or k^2 times the UKF covariance
    stored: dict | None = None  # the stored trial's outcome and deciding step

    @property
    def reproduced(self) -> bool:
        """Whether the replay gives the stored outcome at the stored step (True if none)."""
        s = self.stored
        return s is None or (
            s["outcome"] == self.record["outcome"] and s["steps"] == int(self.record["steps"])
        )

    def mismatch(self) -> str:
        """One line on how the replay differs from the stored trial ('' when it does not)."""
        if self.reproduced:
            return ""
        return (
            f"the replay of trial {self.trial} of {self.controller} gives "
            f"{self.record['outcome']} at step {self.record['steps']}, the stored trial "
            f"{self.stored['outcome']} at step {self.stored['steps']}"
        )

    def steps(self):
        """The per-step diagnostics table (a row per control step)."""
        return self.probe.table(np.asarray(self.log.true))


def study_config(folder: Path) -> NavigationConfig:
    """The stored navigation config of a study folder."""
    from smfbench.store.results import read_json

    meta = read_json(Path(folder) / "meta.json")
    if meta.get("study") != "navigation":
        raise ResultsError(
            f"{folder}/meta.json: not a navigation study (study: {meta.get('study')})"
        )
    try:
        return NavigationConfig.model_validate(meta["config"])
    except Exception as exc:  # noqa: BLE001 - schema drift is a results problem
        msg = f"{folder}/meta.json: stored config no longer validates ({exc})"
        raise ResultsError(msg.splitlines()[0]) from None


def replay(folder: Path, controller: str, trial: int, stored: dict | None = None) -> Replay:
    """Re-run `controller` on `trial` of the stored study in `folder` with full diagnostics.

    `stored` is the trial's stored row (outcome, steps), read from trials.parquet if omitted;
    the Replay says whether it reproduced them (`reproduced`, `mismatch()`).
    """
    from smfbench.mpc.controllers import resolve_all
    from smfbench.store.results import read_parquet

    folder = Path(folder)
    cfg = study_config(folder)
    if stored is None:
        trials = read_parquet(folder / "trials.parquet")
        row = trials[(trials["controller"] == controller) & (trials["trial"] == trial)]
        if row.empty:
            names = ", ".join(sorted(trials["controller"].unique()))
            raise ResultsError(
                f"{folder}/trials.parquet: no trial {trial} of controller {controller!r} "
                f"(controllers: {names}; trials 0..{int(trials['trial'].max())})"
            )
        stored = row.iloc[0].to_dict()
    if stored.get("outcome") == "error":
        raise ResultsError(f"{folder}: trial {trial} of {controller} is stored as an error")
    from smfbench.errors import ConfigError

    try:
        ctrl = resolve_all(cfg, [controller])[0]
    except ConfigError as exc:
        raise ResultsError(f"{folder}/meta.json: {exc}") from None
    rp = diagnose(cfg, ctrl, trial, folder)
    rp.stored = {"outcome": str(stored["outcome"]), "steps": int(stored["steps"])}
    return rp


def replay_falsify(
    folder: Path,
    controller: str,
    scene: int,
    setting: int = 0,
    optimizer: str = "cma",
    run: int = 0,
) -> Replay:
    """Re-run the worst sequence a stored falsification found for `controller` on `scene`
    (its setting, optimizer and run) with full diagnostics, read back as recorded noise."""
    from smfbench.errors import ConfigError
    from smfbench.mpc.controllers import resolve_all
    from smfbench.store.results import read_parquet
    from smfbench.studies.falsify import FALSIFY_FILE, falsify_meta, recorded_config

    folder = Path(folder)
    meta = falsify_meta(folder)
    settings = meta.get("settings") or []
    if not 0 <= setting < len(settings):
        raise ResultsError(
            f"{folder}: --setting {setting}: the falsification has settings 0..{len(settings) - 1}"
        )
    searches = read_parquet(folder / FALSIFY_FILE)
    row = searches[
        (searches["setting"] == setting)
        & (searches["controller"] == controller)
        & (searches["scene"] == scene)
        & (searches["optimizer"] == optimizer)
        & (searches["run"] == run)
    ]
    if row.empty:
        raise ResultsError(
            f"{folder}/{FALSIFY_FILE}: no search of {controller!r} on scene {scene} (setting "
            f"{setting}, optimizer {optimizer}, run {run}); controllers: "
            f"{', '.join(meta.get('controller_order') or [])}; scenes 0.."
            f"{meta.get('scenes', 0) - 1}"
        )
    cfg = NavigationConfig.model_validate(settings[setting]["config"])
    rec_cfg = recorded_config(folder, cfg, setting, optimizer, run, controller)
    try:
        ctrl = resolve_all(rec_cfg, [controller])[0]
    except ConfigError as exc:
        raise ResultsError(f"{folder}/meta.json: {exc}") from None
    rp = diagnose(rec_cfg, ctrl, scene, folder)
    r = row.iloc[0]
    rp.stored = {"outcome": str(r["worst_outcome"]), "steps": int(r["worst_steps"])}
    return rp


def diagnose(cfg: NavigationConfig, ctrl, trial: int, folder: Path | None = None) -> Replay:
    """Run controller `ctrl` on `trial` of the study config `cfg` with a StepProbe; its cause."""
    from smfbench.studies.episode import run_episode
    from smfbench.studies.runner import trial_setup

    tcfg, path, _ = trial_setup(cfg, trial)
    probe = StepProbe.for_config(tcfg)
    record, _, log = run_episode(tcfg, ctrl, trial, path, probe=probe)
    true = np.asarray(log.true)
    cause = trial_cause(record["outcome"], int(record["steps"]), probe, true, path, tcfg)
    scale = 1.0 if registry.is_set(ctrl.estimator) else float(ctrl.kappa_sigma) ** 2
    folder = Path(folder) if folder is not None else Path(cfg.name)
    return Replay(folder, tcfg, ctrl.name, trial, path, record, log, probe, cause, scale)


TIMELINE_COLUMNS = (
    "step",
    "true_v",
    "goal_distance_m",
    "obstacle",
    "slack_stage1_m",
    "slack_horizon_m",
    "margin_m",
    "error_normal_m",
    "next_clearance_m",
    "qp_status",
    "fallback",
)


def timeline(rp: Replay, rows: int = 12):
    """A short table of the steps that led to the outcome: around the cause step, then up to
    the deciding step, at most `rows` rows evenly spaced over that span."""
    steps = rp.steps()
    if steps.empty:
        return steps
    last = int(steps["step"].iloc[-1])
    first = max(0, min(rp.cause.step if rp.cause else last, last - 40) - 5)
    span = steps[steps["step"] >= first]
    idx = np.unique(np.linspace(0, len(span) - 1, min(rows, len(span))).round().astype(int))
    if rp.cause is not None:  # the cause step itself is always shown
        at = np.flatnonzero(span["step"].to_numpy() == rp.cause.step)
        idx = np.unique(np.r_[idx, at])
    cols = [c for c in TIMELINE_COLUMNS if c in span]
    return span.iloc[idx][cols].reset_index(drop=True)


def cause_row(folder: str, controller: str, trial: int, outcome: str, steps: int) -> dict:
    """The causes-table row of one failed trial (a worker task: plain arguments in and out)."""
    r = replay(Path(folder), controller, trial, {"outcome": outcome, "steps": steps})
    c = r.cause
    fig = c.figures if c is not None else {}
    same_outcome = r.record["outcome"] == outcome
    return {
        "controller": controller,
        "trial": int(trial),
        "outcome": outcome,
        "steps": int(steps),
        "replay_outcome": str(r.record["outcome"]),
        "replay_steps": int(r.record["steps"]),
        "reproduced": bool(r.reproduced),
        "cause": c.cause if (c is not None and same_outcome) else "not_reproduced",
        "cause_step": int(c.step) if c is not None else -1,
        "obstacle": int(fig["obstacle"]) if "obstacle" in fig else -1,
        "slack_max_m": float(fig.get("slack_max_m", 0.0)),
        "error_normal_m": float(fig.get("error_normal_m", np.nan)),
        "margin_m": float(fig.get("margin_m", np.nan)),
        "speed": float(fig.get("speed", np.nan)),
        "goal_distance_m": float(np.hypot(*(np.asarray(r.log.true[-1])[:2] - r.probe.goal))),
    }


class _Rows:
    """A worker result with the records attribute the fan-outs collect."""

    def __init__(self, records: list[dict]) -> None:
        self.records = records


def cause_task(folder: str, controller: str, trial: int, outcome: str, steps: int) -> _Rows:
    """cause_row as a fan-out task (check's and `causes`' workers)."""
    return _Rows([cause_row(folder, controller, trial, outcome, steps)])


def failed_trials(folder: Path, controllers: list[str] | None = None, limit: int | None = None):
    """(controller, trial, outcome, steps) of the stored failed trials (first `limit` per
    controller), sorted by controller and trial; stored errors are left out."""
    from smfbench.store.results import read_parquet

    t = read_parquet(Path(folder) / "trials.parquet")
    t = t[~t["outcome"].isin(["reached", "error"])]
    if controllers:
        t = t[t["controller"].isin(controllers)]
    t = t.sort_values(["controller", "trial"])
    if limit is not None:
        t = t.groupby("controller", sort=True).head(limit)
    return [
        (str(r.controller), int(r.trial), str(r.outcome), int(r.steps))
        for r in t.itertuples(index=False)
    ]


def study_folders(folder: Path) -> list[Path]:
    """The navigation studies at or below folder (a study, or a sweep's or map's cells)."""
    folder = Path(folder)
    if (folder / "trials.parquet").exists():
        return [folder]
    found = sorted(p.parent for p in folder.rglob("trials.parquet") if p.parent.name != "parts")
    if not found:
        raise ResultsError(f"{folder}: no navigation study (trials.parquet) at or below it")
    return found


def write_causes(
    folder: Path, controllers: list[str] | None = None, jobs: int | None = None, show: bool = True
) -> dict[Path, object]:
    """Replay every failed trial of each study at or below folder; write its causes.parquet.

    The checksum of each table goes into its study's meta.json (check guards it).
    """
    import pandas as pd

    from smfbench.store.results import add_checksums, write_parquet
    from smfbench.studies.parallel import run_with_progress, tagged

    studies = study_folders(folder)
    tasks = [
        (i, cause_task, (str(f), *t))
        for i, f in enumerate(studies)
        for t in failed_trials(f, controllers)
    ]
    rows: dict[int, list[dict]] = {i: [] for i in range(len(studies))}
    for i, res in run_with_progress(tagged, tasks, "causes", jobs, show=show):
        rows[i].extend(res.records)
    out = {}
    for i, f in enumerate(studies):
        df = pd.DataFrame(rows[i], columns=CAUSE_COLUMNS)
        write_parquet(df, f / CAUSES_FILE, sort_by=["controller", "trial"])
        add_checksums(f, [CAUSES_FILE])
        out[f] = df
    return out


CAUSE_COLUMNS = [
    "controller",
    "trial",
    "outcome",
    "steps",
    "replay_outcome",
    "replay_steps",
    "reproduced",
    "cause",
    "cause_step",
    "obstacle",
    "slack_max_m",
    "error_normal_m",
    "margin_m",
    "speed",
    "goal_distance_m",
]


def cause_counts(tables: dict):
    """Counts and shares of each cause per study, controller and outcome."""
    import pandas as pd

    parts = []
    for folder, df in tables.items():
        if len(df):
            parts.append(df.assign(study=Path(folder).name))
    if not parts:
        return pd.DataFrame(columns=["study", "controller", "outcome", "cause", "n", "share"])
    all_ = pd.concat(parts, ignore_index=True)
    g = all_.groupby(["study", "controller", "outcome", "cause"]).size().rename("n").reset_index()
    tot = g.groupby(["study", "controller"])["n"].transform("sum")
    return g.assign(share=g["n"] / tot)
