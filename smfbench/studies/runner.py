"""The navigation study runner: seeds, joblib fan-out, progress, part files, resume, merge."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

from smfbench.config import NavigationConfig, config_hash
from smfbench.errors import ConfigError, ResultsError, StudyInterrupted
from smfbench.estimators.registry import is_set, provenance
from smfbench.estimators.told import noise_given, ukf_given
from smfbench.mpc.controllers import Controller, resolve_all
from smfbench.sim.noise import channel_model
from smfbench.store.facts import facts_records
from smfbench.store.lock import folder_lock
from smfbench.store.results import (
    check_writable,
    cpu,
    file_checksums,
    git_commit,
    json_text,
    other_arithmetic,
    read_json,
    read_parquet,
    sha256_file,
    versions,
    write_json,
    write_parquet,
    write_text_atomic,
)
from smfbench.studies.failures import error_message
from smfbench.studies.options import RunOptions
from smfbench.studies.parallel import resolve_jobs
from smfbench.studies.preflight import check_controller_estimators, check_navigation
from smfbench.studies.protocol import run_studies

if TYPE_CHECKING:  # pandas is imported where used: a worker runs its trials without it
    import pandas as pd

PARTS = "parts"
TRIAL_KEYS = ["controller", "trial"]
STEP_KEYS = ["controller", "trial", "step"]
SCENE_KEYS = ["trial"]


@dataclass
class TrialResult:
    """All controllers' records of one trial (common random numbers) and their step tables."""

    trial: int
    records: list[dict]
    steps: pd.DataFrame | None
    scene: dict | None = None


@lru_cache(maxsize=8)
def _cached_path(cfg_json: str):
    from smfbench.studies.episode import reference_path

    return reference_path(NavigationConfig.model_validate_json(cfg_json))


# a drawn scene depends on the scene section, the seed and the trial alone: the cells of a map
# (other noise, other bounds) share trial i's, drawn and planned once per process
@lru_cache(maxsize=2048)
def _cached_scene(scene_json: str, seed: int, trial: int):
    from smfbench.config.schema import Scene
    from smfbench.sim.scenes import generate

    return generate(Scene.model_validate_json(scene_json), seed, trial)


def trial_setup(cfg: NavigationConfig, trial: int):
    """(trial config, reference path, scene row or None): planned once per scene, cached."""
    from smfbench.studies.episode import scene_setup

    if cfg.scene.generator is None:
        return cfg, _cached_path(cfg.model_dump_json()), None
    return scene_setup(cfg, trial, _cached_scene(cfg.scene.model_dump_json(), cfg.seed, trial))


def run_trial(
    cfg: NavigationConfig, ctrls: list[Controller], trial: int, keep_steps: bool, inject=None
) -> TrialResult:
    """Every controller on trial `trial`; an exception marks that record `error`, not the study."""
    from smfbench.studies.episode import run_episode

    try:
        tcfg, path, scene = trial_setup(cfg, trial)
    except Exception as exc:  # noqa: BLE001 - a scene that cannot be drawn fails this trial only
        return TrialResult(trial, [error_record(cfg, c, trial, exc) for c in ctrls], None)
    records, tables = [], []
    for ctrl in ctrls:
        try:
            if inject is not None:
                inject(ctrl, trial)
            rec, steps, _ = run_episode(tcfg, ctrl, trial, path, keep_steps)
            rec["error"] = None
        except Exception as exc:  # noqa: BLE001 - one failed trial must not stop the study
            rec = error_record(cfg, ctrl, trial, exc)
            steps = None
        records.append(rec)
        if steps is not None:
            tables.append(steps)
    if not tables:
        return TrialResult(trial, records, None, scene)
    import pandas as pd

    return TrialResult(trial, records, pd.concat(tables, ignore_index=True), scene)


def error_record(cfg: NavigationConfig, ctrl: Controller, trial: int, exc: BaseException) -> dict:
    """The record of a trial that raised: outcome `error` with the message."""
    return {
        "scenario": cfg.name,
        "noise": cfg.noise.measurement.type,
        "controller": ctrl.name,
        "trial": trial,
        "seed": cfg.seed,
        "outcome": "error",
        "success": False,
        "error": error_message(exc),
    }


class PartStore:
    """Finished trials as small atomic part files under <out>/parts/, with the config hash.

    A trial's records and scene are one JSON file (trial_<i>.json: the values as the trial
    returned them, key order kept, floats exact), written last: a stored trial has its step
    table (steps_<i>.parquet, if kept) too. A finished table split back for a resume
    (_store_previous) keeps Parquet parts (trial_<i>.parquet, scene_<i>.parquet); both load.
    """

    def __init__(self, out_dir: Path) -> None:
        self.dir = Path(out_dir) / PARTS

    def manifest(self) -> dict | None:
        """The stored {config_hash, seed} of the parts, if any."""
        path = self.dir / "manifest.json"
        return read_json(path) if path.exists() else None

    def start(self, cfg_hash: str, seed: int) -> None:
        """Create the folder and its manifest; drop temp files of writes cut short by a kill."""
        self.dir.mkdir(parents=True, exist_ok=True)
        for tmp in self.dir.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)
        manifest = {"config_hash": cfg_hash, "seed": seed, "cpu": cpu()}  # cpu: the arithmetic
        write_json(manifest, self.dir / "manifest.json")

    def clear(self) -> None:
        """Forget every stored part."""
        shutil.rmtree(self.dir, ignore_errors=True)

    def write(self, res: TrialResult) -> None:
        """Store one finished trial (its step table first: a stored trial has both)."""
        if res.steps is not None:
            write_parquet(res.steps, self.dir / f"steps_{res.trial:07d}.parquet", STEP_KEYS)
        part = {"records": res.records, "scene": res.scene}
        write_text_atomic(self.dir / f"trial_{res.trial:07d}.json", json_text(part))

    def done(self) -> set[int]:
        """Trial indices stored so far."""
        if not self.dir.exists():
            return set()
        parts = [*self.dir.glob("trial_*.json"), *self.dir.glob("trial_*.parquet")]
        return {int(p.stem.split("_")[1]) for p in parts}

    def load(self, kind: str = "trial") -> pd.DataFrame | None:
        """Concatenate the stored parts of one kind ("trial", "steps" or "scene"), in trial
        order: a JSON part's records (or scene) as one frame, as the trial's frame was built."""
        import pandas as pd

        frames = []
        if kind != "steps":
            for f in sorted(self.dir.glob("trial_*.json")):
                part = read_json(f)
                rows = part["records"] if kind == "trial" else [part["scene"]]
                if rows != [None]:
                    frames.append((f.stem, pd.DataFrame(rows)))
        for f in sorted(self.dir.glob(f"{kind}_*.parquet")):
            frames.append((f.stem, read_parquet(f)))
        if not frames:
            return None
        frames.sort(key=lambda named: int(named[0].split("_")[1]))
        return pd.concat([df for _, df in frames], ignore_index=True)


def run_study(
    cfg: NavigationConfig,
    out_dir: Path,
    opts: RunOptions | None = None,
    config_path: str | None = None,
    inject=None,
) -> pd.DataFrame:
    """Run (or continue) a study and write trials, summary, steps and meta; return the summary.

    Everything knowable before the first trial is checked before anything is written; the
    output folder is locked for the whole run (a second writer is refused). meta.json's
    overrides are opts.config_overrides() (cfg was loaded with them); inject is the tests'
    fault hook (called before each episode).
    """
    opts = opts or RunOptions()
    controllers = opts.controller_names()
    check_study(cfg, controllers, config_path)  # before the lock: a bad input writes nothing
    with folder_lock(Path(out_dir)):
        if finished_as_asked(cfg, out_dir, opts):
            return read_parquet(Path(out_dir) / "summary.parquet")
        study = NavigationStudy(cfg, out_dir, opts, config_path, opts.config_overrides(), inject)
        try:
            (summary,) = run_studies([study], f"{cfg.name}", opts)
        except KeyboardInterrupt:
            n = len(study.prep.store.done())
            raise StudyInterrupted(
                f"interrupted: {n} of {cfg.trials} trials are stored in {study.prep.store.dir}; "
                f"continue with `smfbench run {config_path or 'CONFIG'} --out "
                f"{study.prep.out_dir} --resume`"
            ) from None
        return summary


class NavigationStudy:
    """A navigation study folder behind the Study protocol (studies/protocol.py): its trials
    still to run, stored as part files as they finish, merged by finalise. The caller ran
    check_study and holds the folder's lock."""

    run_one = staticmethod(run_trial)

    def __init__(
        self,
        cfg: NavigationConfig,
        out_dir: Path,
        opts: RunOptions,
        config_path: str | None,
        overrides: list[str],
        inject=None,
    ) -> None:
        self.cfg, self.opts, self.config_path, self.inject = cfg, opts, config_path, inject
        self.overrides = overrides  # what cfg was loaded with (meta.json, without trials=)
        self.prep = prepare_study(cfg, out_dir, opts)

    def tasks(self) -> list[tuple]:
        """run_trial's arguments for every trial not stored yet."""
        keep = self.opts.save_steps
        return [(self.cfg, self.prep.ctrls, i, i < keep, self.inject) for i in self.prep.todo]

    def store(self, result: TrialResult) -> bool:
        """One trial as part files; the merge waits for the end of the run."""
        self.prep.store.write(result)
        return False

    def finalise(self, wall_s: float) -> pd.DataFrame:
        """The merged tables and meta.json (finalise); the summary."""
        p = self.prep
        info = study_info(self.config_path, self.overrides, wall_s, p, self.opts)
        return finalise(self.cfg, p.ctrls, p.out_dir, p.store, p.cfg_hash, info)

    def progress(self) -> tuple[int, int]:
        """(trials stored, trials of the study)."""
        return len(self.prep.store.done()), self.cfg.trials


def check_study(
    cfg: NavigationConfig, controllers: list[str] | None = None, config_path: str | None = None
) -> list[Controller]:
    """Everything knowable before the first trial (limits, solver, controllers, trial 0's scene
    and path, planned once in the main process); return the resolved controllers."""
    source = config_path or cfg.name
    check_navigation(cfg, source)
    try:
        ctrls = resolve_all(cfg, controllers)
    except ConfigError as exc:
        raise ConfigError(f"{config_path}: {exc}" if config_path else str(exc)) from None
    check_controller_estimators(cfg, ctrls, source)
    try:
        trial_setup(cfg, 0)
    except ConfigError as exc:
        raise ConfigError(f"{config_path}: {exc}" if config_path else str(exc)) from None
    return ctrls


@dataclass
class PreparedStudy:
    """A study folder ready to run: its controllers, part store and the trials still to do."""

    out_dir: Path
    ctrls: list[Controller]
    cfg_hash: str
    store: PartStore
    done: set[int]
    todo: list[int]


def finished_as_asked(cfg: NavigationConfig, out_dir: Path, opts: RunOptions) -> bool:
    """Whether --resume finds the study finished as cfg and opts ask: no parts pending, and
    meta.json's config hash, seed, trials, controllers and arithmetic this run's, its
    trials.parquet the one it names. Such a study is kept as it is: there is nothing to run,
    and meta.json keeps its wall time, commit and the checksums of files added later."""
    out_dir = Path(out_dir)
    meta_path, trials_path = out_dir / "meta.json", out_dir / "trials.parquet"
    if not opts.resume or opts.force or PartStore(out_dir).manifest() is not None:
        return False
    if not (meta_path.exists() and trials_path.exists() and (out_dir / "summary.parquet").exists()):
        return False
    meta = read_json(meta_path)
    names = [c.name for c in resolve_all(cfg, opts.controller_names())]
    return (
        (meta.get("config_hash"), meta.get("seed"), meta.get("trials"))
        == (config_hash(cfg), cfg.seed, cfg.trials)
        and [c.get("name") for c in meta.get("controllers") or []] == names
        and other_arithmetic(meta.get("cpu"), "--force") is None
        and (meta.get("files") or {}).get("trials.parquet") == sha256_file(trials_path)
    )


def prepare_study(cfg: NavigationConfig, out_dir: Path, opts: RunOptions) -> PreparedStudy:
    """Check the folder and keep what a resume keeps (the config and scene are checked before;
    opts: the controllers, resume and force).

    The caller ran check_study and holds the folder's lock (run_study, or a grid for its cells).
    """
    out_dir = Path(out_dir)
    ctrls = resolve_all(cfg, opts.controller_names())  # check_study ran before the lock
    check_writable(out_dir)
    cfg_hash = config_hash(cfg)
    store = PartStore(out_dir)
    previous = _previous_rows(out_dir, store, cfg_hash, cfg.seed, opts.resume, opts.force)
    store.start(cfg_hash, cfg.seed)
    for df in previous:
        _store_previous(store, df)
    done = store.done()
    todo = [i for i in range(cfg.trials) if i not in done]
    return PreparedStudy(out_dir, ctrls, cfg_hash, store, done, todo)


def study_info(
    config_path: str | None,
    overrides: list[str] | None,
    wall_s: float,
    prep: PreparedStudy,
    opts: RunOptions,
) -> dict:
    """The run's provenance for meta.json."""
    return {
        "config_path": config_path,
        "overrides": [o for o in (overrides or []) if not o.startswith("trials=")],
        "wall_time_s": wall_s,
        "trials_resumed": len(prep.done),
        "jobs": resolve_jobs(opts.jobs),
        "backend": opts.backend,
    }


def _previous_rows(out_dir, store, cfg_hash, seed, resume, force) -> list[pd.DataFrame]:
    """Rows to keep from an earlier run of this study (parts or a finished trials.parquet)."""
    manifest = store.manifest()
    if not resume:
        store.clear()
        return []
    if manifest is not None and (manifest.get("config_hash"), manifest.get("seed")) != (
        cfg_hash,
        seed,
    ):
        if not force:
            raise ResultsError(
                f"{store.dir}: stored trials were run with config hash "
                f"{manifest.get('config_hash')} (seed {manifest.get('seed')}), this config has "
                f"{cfg_hash} (seed {seed}); refusing to mix them (use --force to start over)"
            )
        store.clear()
        return []
    if manifest is not None and _other_arithmetic(store.dir, manifest.get("cpu"), force):
        store.clear()
        return []
    meta_path = out_dir / "meta.json"
    if manifest is None and meta_path.exists() and (out_dir / "trials.parquet").exists():
        meta = read_json(meta_path)
        if (meta.get("config_hash"), meta.get("seed")) != (cfg_hash, seed):
            if not force:
                raise ResultsError(
                    f"{out_dir}: stored results have config hash {meta.get('config_hash')}, this "
                    f"config has {cfg_hash}; refusing to mix them (use --force to start over)"
                )
            return []
        if _other_arithmetic(out_dir, meta.get("cpu"), force):
            return []
        rows = [read_parquet(out_dir / "trials.parquet")]
        for extra in ("steps.parquet", "scenes.parquet"):
            if (out_dir / extra).exists():
                rows.append(read_parquet(out_dir / extra))
        return rows
    return []


def _other_arithmetic(where: Path, stored_cpu: dict | None, force: bool) -> bool:
    """Whether trials stored at `where` were computed with another arithmetic than this
    process's (store.results.other_arithmetic): True to start over under --force, else
    ResultsError. Mixed, a study's trials would not be one run's bit for bit."""
    why = other_arithmetic(stored_cpu, "--force")
    if why is None or force:
        return why is not None
    raise ResultsError(f"{where}: the stored trials were {why}")


def _store_previous(store: PartStore, df: pd.DataFrame) -> None:
    """Split a finished table back into part files (resume after a completed run)."""
    if "obstacles_x" in df.columns:
        for trial, grp in df.groupby("trial"):
            write_parquet(grp, store.dir / f"scene_{int(trial):07d}.parquet", SCENE_KEYS)
        return
    if "step" in df.columns:
        for trial, grp in df.groupby("trial"):
            write_parquet(grp, store.dir / f"steps_{int(trial):07d}.parquet", STEP_KEYS)
        return
    for trial, grp in df.groupby("trial"):
        write_parquet(grp, store.dir / f"trial_{int(trial):07d}.parquet", TRIAL_KEYS)


def finalise(
    cfg: NavigationConfig,
    ctrls: list[Controller],
    out_dir: Path,
    store: PartStore,
    cfg_hash: str,
    run_info: dict,
) -> pd.DataFrame:
    """Merge the parts into the study's tables, write them atomically, then drop the parts."""
    trials = store.load("trial")
    if trials is None:
        raise ResultsError(f"{store.dir}: no trial was stored")
    trials = trials[trials["trial"] < cfg.trials]
    trials = trials.sort_values(TRIAL_KEYS, kind="stable").reset_index(drop=True)
    from smfbench.store.summary import summarise_trials  # the main process's, not a worker's

    summary = summarise_trials(trials, [c.name for c in ctrls])
    write_parquet(trials, out_dir / "trials.parquet", TRIAL_KEYS)
    expected = [(c.name, i) for c in ctrls for i in range(cfg.trials)]
    verify_rows(out_dir / "trials.parquet", TRIAL_KEYS, expected)
    write_parquet(summary, out_dir / "summary.parquet", ["controller"])
    steps = store.load("steps")
    if steps is not None:
        write_parquet(steps, out_dir / "steps.parquet", STEP_KEYS)
    else:  # a step table left by an earlier run of this folder would not match these trials
        (out_dir / "steps.parquet").unlink(missing_ok=True)
    scenes = store.load("scene")
    if scenes is not None:
        scenes = scenes[scenes["trial"] < cfg.trials]
        write_parquet(scenes, out_dir / "scenes.parquet", SCENE_KEYS)
    else:
        (out_dir / "scenes.parquet").unlink(missing_ok=True)
    proc = channel_model(cfg.noise.process, cfg.model.dt)
    meas = channel_model(cfg.noise.measurement, cfg.model.dt)
    given = noise_given(proc, meas, cfg.ukf)
    fixed = cfg.scene.generator is None
    path = _cached_path(cfg.model_dump_json()) if fixed else None
    meta = {
        "study": "navigation",
        "scenario": cfg.name,
        **run_info,
        "config": cfg.model_dump(mode="json"),
        "config_hash": cfg_hash,
        "seed": cfg.seed,
        "trials": cfg.trials,
        "controllers": [c.__dict__ for c in ctrls],
        "controller_facts": facts_records([c.__dict__ for c in ctrls]),
        "versions": versions(),
        "cpu": cpu(),
        "git_commit": git_commit(),
        "reference_path": path.points.tolist() if fixed else None,
        "scenes": None if fixed else "scenes.parquet (one drawn scene per trial)",
        "ukf_noise": {cfg.noise.measurement.type: given["ukf"]},
        "ukf_noise_by_controller": {
            c.name: ukf_given(proc, meas, c.ukf or cfg.ukf)
            for c in ctrls
            if not is_set(c.estimator)
        },
        "smf_bounds": given["smf"],
        "kl_process": given["kl_process"],
        "kl_measurement": given["kl_measurement"],
    }
    used = provenance(c.estimator for c in ctrls)
    if used:  # estimators from other packages: which entry point, distribution and version
        meta["estimator_plugins"] = used
    meta["files"] = file_checksums(
        out_dir, ("trials.parquet", "summary.parquet", "steps.parquet", "scenes.parquet")
    )
    write_json(meta, out_dir / "meta.json")
    store.clear()
    return summary


def verify_rows(path: Path, keys: list[str], expected: list[tuple]) -> None:
    """Re-read a written table: it must hold every expected key once (else ResultsError)."""
    table = read_parquet(path)
    got = list(table[keys].itertuples(index=False, name=None))
    dup = len(got) - len(set(got))
    missing = set(expected) - set(got)
    if missing or dup:
        first = sorted(missing)[:3]
        raise ResultsError(
            f"{path}: the table written holds {len(got)} rows but {len(missing)} of the "
            f"{len(expected)} ({', '.join(keys)}) this run ran are missing (e.g. {first}) and "
            f"{dup} are duplicated: something else wrote into the folder"
        )
