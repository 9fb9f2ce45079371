"""`smfbench falsify`: search every bounded noise sequence for the one that breaks a controller.

For each setting (a value of `--x`, default the config as it is), scene (trial i's scene of the
config), run and controller, an optimizer (CMA-ES, and uniform random search as the baseline)
minimises the episode's robustness (studies/search.py) over the process and measurement
sequences within the configured bounds, `budget` episodes per search. The parametrisation,
budget, scenes and run seeds are the same for every controller. A search stops at the first
episode that violates the controller's claim: any collision or exit, or for a controller behind
the safety filter one while its certificate covered the step. Stored (docs/falsify.md):
falsify.parquet (a row per search), evaluations.parquet (a row per episode), the worst
sequences as recorded-noise files (sequences/, `noise.*.type: recorded`), cross.parquet (each
counterexample replayed on every other controller) and meta.json. Resumable; bit for bit the
same whatever `--jobs`.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from smfbench.config import NavigationConfig, config_hash, load_navigation
from smfbench.errors import ConfigError, ResultsError, StudyInterrupted
from smfbench.mpc.controllers import Controller
from smfbench.sim.noise import save_recorded
from smfbench.sim.sequences import CHANNELS, SequenceSpace
from smfbench.store.facts import facts_records
from smfbench.store.lock import folder_lock
from smfbench.store.results import (
    check_writable,
    cpu,
    file_checksums,
    git_commit,
    other_arithmetic,
    read_json,
    read_parquet,
    versions,
    write_json,
    write_parquet,
)
from smfbench.store.summary import UNSAFE_OUTCOMES
from smfbench.studies.options import RunOptions
from smfbench.studies.parallel import resolve_jobs, run_with_progress
from smfbench.studies.search import (
    OPTIMIZERS,
    SPECS,
    SearchOptions,
    evaluate,
    run_search,
    search_seed,
)

FALSIFY_FILE = "falsify.parquet"
EVALS_FILE = "evaluations.parquet"
CROSS_FILE = "cross.parquet"
SEQUENCES = "sequences"
PARTS = "parts"
SEARCH_KEYS = ["setting", "controller", "scene", "optimizer", "run"]
EVAL_KEYS = [*SEARCH_KEYS, "evaluation"]
CROSS_KEYS = ["setting", "scene", "optimizer", "run", "source", "controller"]


@dataclass(frozen=True)
class FalsifyPlan:
    """What a falsification runs: its settings, controllers, scenes, runs and optimizers."""

    settings: list[tuple[str, NavigationConfig]]  # (label, the setting's config)
    resolved: list[list[Controller]]  # per setting: the controllers resolved on its config
    scenes: int
    runs: int
    optimizers: tuple[str, ...]
    options: SearchOptions
    overrides: list[list[str]]  # per setting: what load_navigation applied to the config file

    @property
    def controllers(self) -> list[Controller]:
        """The controllers, in the config's order (as resolved on the first setting; a bound-
        dependent field such as r_mpc's constant margin differs per setting: `resolved`)."""
        return self.resolved[0]

    def tasks(self) -> list[tuple[int, int, int, str, int]]:
        """(setting, controller index, scene, optimizer, run) of every search, costliest first
        (the filtered controllers run their whole budget most often)."""
        out = [
            (s, c, scene, opt, run)
            for s in range(len(self.settings))
            for c in range(len(self.controllers))
            for scene in range(self.scenes)
            for opt in self.optimizers
            for run in range(self.runs)
        ]
        return sorted(out, key=lambda t: (self.controllers[t[1]].safety == "none", t))

    def fingerprint(self) -> dict:
        """What a resume must match: every setting's config hash, the controllers, options."""
        return {
            "settings": [[label, config_hash(cfg)] for label, cfg in self.settings],
            "controllers": [c.name for c in self.controllers],
            "options": asdict(self.options),
        }


def parse_optimizers(text: str) -> tuple[str, ...]:
    """`cma,random` -> ("cma", "random"), each one of OPTIMIZERS."""
    names = tuple(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))
    bad = [n for n in names if n not in OPTIMIZERS]
    if not names or bad:
        raise ConfigError(
            f"--optimizer: {', '.join(bad) or 'none given'}; expected a list of {OPTIMIZERS}"
        )
    return names


def plan_falsify(
    config: Path,
    x_item: str | None,
    controllers: list[str] | None,
    scenes: int,
    runs: int,
    optimizers: tuple[str, ...],
    options: SearchOptions,
    extra: list[str] | None = None,
) -> FalsifyPlan:
    """Load and check every setting before anything is written (bad input: ConfigError)."""
    from smfbench.studies.axes import dump_value, grid_points, parse_axis
    from smfbench.studies.runner import check_study

    if options.budget < 1:
        raise ConfigError(f"--budget {options.budget}: a search needs at least 1 episode")
    if scenes < 1 or runs < 1:
        raise ConfigError(f"--scenes {scenes} / --runs {runs}: at least 1 of each")
    if options.segments < 1:
        raise ConfigError(f"--segments {options.segments}: at least 1 piece per component")
    if options.spec not in SPECS:
        raise ConfigError(f"--spec {options.spec!r}: expected one of {', '.join(SPECS)}")
    # the searched box is every bounded family's; the UKF is told the box's uniform covariance
    base = [*(extra or []), f"trials={scenes}", *(f"noise.{c}.type=uniform" for c in CHANNELS)]
    if x_item is None:
        settings = [("config", base)]
    else:
        key, values = parse_axis(x_item, "--x")
        if key in {f"noise.{c}.type" for c in CHANNELS}:
            raise ConfigError(
                f"--x {key}: falsify searches every sequence in the box of the bounds, whatever "
                "the family; vary a bound instead (e.g. noise.measurement.bound=...)"
            )
        points = grid_points({key: values}, {key: "--x"})
        settings = [(p.name, [*base, f"{key}={dump_value(p.values[key])}"]) for p in points]
    loaded, resolved = [], []
    for label, overrides in settings:
        cfg = load_navigation(config, overrides)
        _check_bounds(cfg, config)
        resolved.append(check_study(cfg, controllers, str(config)))
        loaded.append((label, cfg))
    return FalsifyPlan(
        loaded, resolved, scenes, runs, optimizers, options, [ov for _, ov in settings]
    )


def _check_bounds(cfg: NavigationConfig, config: Path) -> None:
    """The searched box must be a box: every component of both bounds positive and finite; the
    process noise additive (the motion plant's eps box is not searched yet)."""
    if getattr(cfg.noise.process, "model", "additive") != "additive":
        raise ConfigError(
            f"{config}: field 'noise.process.model': falsify searches the additive plant's "
            "process box; the motion model's eps box is not searched yet (docs/falsify.md)"
        )
    for name in CHANNELS:
        b = list(getattr(cfg.noise, name).bound)
        zero = [i for i, v in enumerate(b) if not (v > 0.0 and math.isfinite(v))]
        if zero:
            raise ConfigError(
                f"{config}: field 'noise.{name}.bound': falsify searches the box [-b, b] of "
                f"every component; component {zero[0]} is {b[zero[0]]:g} (give a positive bound)"
            )


def steps_of(cfg: NavigationConfig) -> int:
    from smfbench.studies.episode import max_steps

    return max_steps(cfg)


def space_of(cfg: NavigationConfig, opts: SearchOptions) -> SequenceSpace:
    """The search space of a setting: its bounds, its episode length."""
    return SequenceSpace(
        tuple(cfg.noise.process.bound),
        tuple(cfg.noise.measurement.bound),
        steps_of(cfg),
        opts.segments,
        opts.reach,
    )


def claims_certificate(ctrl: Controller) -> bool:
    """Whether the controller's claim is "no collision before a lapse of its certificate"."""
    return ctrl.safety != "none"


def search_task(plan_part: tuple, task: tuple) -> tuple[tuple, dict, list[dict], dict]:
    """Run one search (a worker task): (task, summary row, evaluation rows, worst arrays)."""
    from smfbench.studies.runner import trial_setup

    label, cfg, ctrl, opts = plan_part
    s, c, scene, optimizer, run = task
    tcfg, path, _ = trial_setup(cfg, scene)
    space = space_of(cfg, opts)
    filtered = claims_certificate(ctrl)

    def claim_violated(ev) -> bool:
        return ev.violated_before_lapse if filtered else ev.collided

    found = run_search(
        tcfg,
        ctrl,
        scene,
        path,
        space,
        optimizer,
        search_seed(cfg.seed, scene, run),
        opts,
        claim_violated,
    )
    key = {
        "setting": s,
        "controller": ctrl.name,
        "scene": scene,
        "optimizer": optimizer,
        "run": run,
    }
    evals = [
        {
            **key,
            "evaluation": i + 1,
            "robustness_m": ev.robustness_m,
            "cert_robustness_m": ev.cert_robustness_m,
            "outcome": ev.outcome,
            "steps": ev.steps,
            "lapse_step": ev.lapse_step,
        }
        for i, ev in enumerate(found.evaluations)
    ]
    summary = {
        **key,
        "setting_label": label,
        "filtered": filtered,
        "budget": opts.budget,
        **summarise_search(evals),
        "worst_params": [float(v) for v in found.worst_z],
    }
    arrays = {"z": found.worst_z, "w": found.worst_w, "e": found.worst_e}
    return task, summary, evals, arrays


class SearchStore:
    """Finished searches as part files under <out>/parts/ (the summary written last)."""

    def __init__(self, out_dir: Path) -> None:
        self.dir = Path(out_dir) / PARTS

    @staticmethod
    def name(task: tuple) -> str:
        s, c, scene, optimizer, run = task
        return f"{s:02d}_{c:02d}_{scene:04d}_{optimizer}_{run:02d}"

    def start(self, fingerprint: dict, resume: bool) -> None:
        import shutil

        manifest = self.dir / "manifest.json"
        fingerprint = {**fingerprint, "cpu": cpu()}  # the arithmetic (smfbench/arithmetic.py)
        if resume and manifest.exists():
            stored = read_json(manifest)
            why = other_arithmetic(stored.get("cpu"), "run without --resume")
            if why is not None:
                raise ResultsError(f"{self.dir}: the stored searches were {why}")
            stored.setdefault("cpu", fingerprint["cpu"])  # a search from before it was recorded
            if stored != fingerprint:
                raise ResultsError(
                    f"{self.dir}: the stored searches were run with other settings, controllers "
                    "or options; refusing to mix them (run without --resume to start over)"
                )
        elif self.dir.exists():
            shutil.rmtree(self.dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        for tmp in self.dir.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)
        write_json(fingerprint, manifest)

    def write(self, result: tuple) -> None:
        import pandas as pd

        task, summary, evals, arrays = result
        n = self.name(task)
        write_parquet(pd.DataFrame(evals), self.dir / f"evals_{n}.parquet", EVAL_KEYS)
        path = self.dir / f"worst_{n}.npz"
        tmp = path.with_name(f".{path.name}.tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        tmp.replace(path)
        write_parquet(pd.DataFrame([summary]), self.dir / f"search_{n}.parquet", SEARCH_KEYS)

    def done(self) -> set[str]:
        return {p.stem.removeprefix("search_") for p in self.dir.glob("search_*.parquet")}

    def load(self, kind: str):
        import pandas as pd

        files = sorted(self.dir.glob(f"{kind}_*.parquet"))
        return pd.concat([read_parquet(f) for f in files], ignore_index=True) if files else None

    def worst(self, task: tuple) -> dict[str, np.ndarray]:
        with np.load(self.dir / f"worst_{self.name(task)}.npz") as data:
            return {k: data[k] for k in data.files}


def finished(out_dir: Path, plan: FalsifyPlan) -> bool:
    """Whether out_dir holds a finished falsification of exactly this plan (its settings'
    hashes, controllers and options)."""
    meta_path = Path(out_dir) / "meta.json"
    if not meta_path.is_file() or not (Path(out_dir) / FALSIFY_FILE).is_file():
        return False
    meta = read_json(meta_path)
    if meta.get("study") != "falsify":
        return False
    stored = {
        "settings": [[s.get("label"), s.get("config_hash")] for s in meta.get("settings") or []],
        "controllers": meta.get("controller_order"),
        "options": meta.get("options"),
    }
    same_runs = (meta.get("scenes"), meta.get("runs"), meta.get("optimizers")) == (
        plan.scenes,
        plan.runs,
        list(plan.optimizers),
    )
    return stored == plan.fingerprint() and same_runs


def sequence_file(out_dir: Path, setting: int, optimizer: str, run: int, ctrl: str, channel: str):
    """The recorded-noise file of a controller's worst sequences (row i: scene i)."""
    return (
        Path(out_dir)
        / SEQUENCES
        / f"s{setting:02d}"
        / optimizer
        / f"r{run:02d}"
        / (f"{ctrl}.{channel}.npz")
    )


def run_falsify(
    plan: FalsifyPlan,
    out_dir: Path,
    opts: RunOptions | None = None,
    config_path: str | None = None,
) -> Path:
    """Run (or continue) every search, then the cross-replays; write the tables; the folder."""
    opts = opts or RunOptions()
    out_dir = Path(out_dir)
    with folder_lock(out_dir):
        check_writable(out_dir)
        if opts.resume and finished(out_dir, plan):
            return out_dir  # every search stored by a finished run of this plan: nothing to do
        store = SearchStore(out_dir)
        store.start(plan.fingerprint(), opts.resume)
        done = store.done()
        todo = [t for t in plan.tasks() if store.name(t) not in done]
        t0 = time.perf_counter()
        parts = {
            (s, c): (label, cfg, ctrl, plan.options)
            for s, (label, cfg) in enumerate(plan.settings)
            for c, ctrl in enumerate(plan.resolved[s])
        }
        tasks = [(parts[(t[0], t[1])], t) for t in todo]
        try:
            run_with_progress(
                search_task,
                tasks,
                "falsify",
                opts.jobs,
                opts.backend,
                opts.progress,
                on_result=store.write,
            )
        except KeyboardInterrupt:
            n = len(store.done())
            raise StudyInterrupted(
                f"interrupted: {n} of {len(plan.tasks())} searches are stored in {store.dir}; "
                f"continue with `smfbench falsify {config_path or 'CONFIG'} ... --out {out_dir} "
                "--resume`"
            ) from None
        search_s = time.perf_counter() - t0
        return _finalise(plan, out_dir, store, opts, config_path, search_s)


def _finalise(plan, out_dir, store, opts: RunOptions, config_path, search_s) -> Path:
    """Merge the parts, write the worst sequences, replay the counterexamples, write meta."""
    searches = store.load("search")
    evals = store.load("evals")
    if searches is None:
        raise ResultsError(f"{store.dir}: no search was stored")
    names = [c.name for c in plan.controllers]
    planned = {(t[0], names[t[1]], *t[2:]) for t in plan.tasks()}  # parts of a larger run: out

    def in_plan(df):
        keys = df[SEARCH_KEYS].itertuples(index=False, name=None)
        return df[[k in planned for k in keys]]

    searches = in_plan(searches).sort_values(SEARCH_KEYS, kind="stable").reset_index(drop=True)
    evals = in_plan(evals).sort_values(EVAL_KEYS, kind="stable").reset_index(drop=True)
    written = _write_sequences(plan, out_dir, store)
    t0 = time.perf_counter()
    cross = _cross_replays(plan, out_dir, searches, opts)
    cross_s = time.perf_counter() - t0
    write_parquet(searches, out_dir / FALSIFY_FILE, SEARCH_KEYS)
    write_parquet(evals, out_dir / EVALS_FILE, EVAL_KEYS)
    write_parquet(cross, out_dir / CROSS_FILE, CROSS_KEYS)
    meta = {
        "study": "falsify",
        "config_path": config_path,
        "settings": [
            {
                "label": label,
                "overrides": overrides,
                "config": cfg.model_dump(mode="json"),
                "config_hash": config_hash(cfg),
            }
            for (label, cfg), overrides in zip(plan.settings, plan.overrides, strict=True)
        ],
        "controllers": [c.__dict__ for c in plan.controllers],
        "controller_facts": facts_records([c.__dict__ for c in plan.controllers]),
        "controllers_by_setting": [[c.__dict__ for c in ctrls] for ctrls in plan.resolved],
        "controller_order": names,
        "scenes": plan.scenes,
        "runs": plan.runs,
        "optimizers": list(plan.optimizers),
        "options": asdict(plan.options),
        "parametrisation": (
            f"piecewise constant, {plan.options.segments} segments per component and channel, "
            f"z in [-{plan.options.reach:g}, {plan.options.reach:g}], level clip(z, -1, 1) x bound"
        ),
        "episodes": int(len(evals)),
        "cross_episodes": int(len(cross)),
        "search_wall_time_s": search_s,
        "cross_wall_time_s": cross_s,
        "jobs": resolve_jobs(opts.jobs),
        "backend": opts.backend,
        "versions": versions(),
        "cpu": cpu(),
        "git_commit": git_commit(),
    }
    files = [FALSIFY_FILE, EVALS_FILE, CROSS_FILE, *written]
    meta["files"] = file_checksums(out_dir, files)
    write_json(meta, out_dir / "meta.json")
    import shutil

    shutil.rmtree(store.dir, ignore_errors=True)
    return out_dir


def _write_sequences(plan: FalsifyPlan, out_dir: Path, store: SearchStore) -> list[str]:
    """Per setting, optimizer, run and controller: the worst sequences of its scenes as two
    recorded-noise files (process, measurement), row i for scene i; their relative paths."""
    from smfbench.sim.noise import channel_model

    written = []
    for s, (_, cfg) in enumerate(plan.settings):
        proc = channel_model(cfg.noise.process, cfg.model.dt)
        meas = channel_model(cfg.noise.measurement, cfg.model.dt)
        for optimizer in plan.optimizers:
            for run in range(plan.runs):
                for c, ctrl in enumerate(plan.controllers):
                    worst = [store.worst((s, c, i, optimizer, run)) for i in range(plan.scenes)]
                    for channel, key, model in (("process", "w", proc), ("measurement", "e", meas)):
                        path = sequence_file(out_dir, s, optimizer, run, ctrl.name, channel)
                        path.parent.mkdir(parents=True, exist_ok=True)
                        save_recorded(path, np.stack([w[key] for w in worst]), model.variance())
                        written.append(str(path.relative_to(out_dir)))
    return written


def recorded_config(
    folder: Path, cfg: NavigationConfig, setting: int, optimizer: str, run: int, controller: str
) -> NavigationConfig:
    """The setting's config with both noise channels read from the stored worst sequences of
    `controller` (trial i = scene i): `smfbench run` of it replays every search's worst case."""
    noise = cfg.noise.model_copy(
        update={
            name: getattr(cfg.noise, name).model_copy(
                update={
                    "type": "recorded",
                    "file": str(sequence_file(folder, setting, optimizer, run, controller, name)),
                }
            )
            for name in CHANNELS
        }
    )
    return cfg.model_copy(update={"noise": noise})


def _cross_replays(plan, out_dir, searches, opts: RunOptions):
    """Each counterexample (a search that found a collision or exit) on every other controller:
    the same scene, the same applied noise."""
    import pandas as pd

    found = searches[searches["falsified"]]
    tasks = []
    for row in found.itertuples(index=False):
        s = int(row.setting)
        for ctrl in plan.resolved[s]:
            if ctrl.name == row.controller:
                continue
            rec_cfg = recorded_config(
                out_dir, plan.settings[s][1], s, row.optimizer, int(row.run), row.controller
            )
            key = (s, int(row.scene), row.optimizer, int(row.run), row.controller)
            tasks.append((rec_cfg, ctrl, key, plan.options.spec))
    rows = run_with_progress(
        _cross_task, tasks, "cross-replay", opts.jobs, opts.backend, opts.progress and bool(tasks)
    )
    columns = [*CROSS_KEYS, "outcome", "steps", "robustness_m", "cert_robustness_m"]
    return pd.DataFrame(rows, columns=columns) if rows else pd.DataFrame(columns=columns)


def replay_recorded(rec_cfg: NavigationConfig, ctrl: Controller, scene: int, spec: str):
    """The Evaluation of `ctrl` on `scene` of a config whose noise is recorded (a stored worst
    sequence, recorded_config)."""
    from smfbench.studies.episode import run_episode
    from smfbench.studies.runner import trial_setup
    from smfbench.studies.search import evaluation_of

    tcfg, path, _ = trial_setup(rec_cfg, scene)
    rec, _, log = run_episode(tcfg, ctrl, scene, path)
    return evaluation_of(rec, np.asarray(log.true)[:, :2], tcfg, spec)


def _cross_task(rec_cfg: NavigationConfig, ctrl: Controller, key: tuple, spec: str) -> dict:
    s, scene, optimizer, run, source = key
    ev = replay_recorded(rec_cfg, ctrl, scene, spec)
    return {
        "setting": s,
        "scene": scene,
        "optimizer": optimizer,
        "run": run,
        "source": source,
        "controller": ctrl.name,
        "outcome": ev.outcome,
        "steps": ev.steps,
        "robustness_m": ev.robustness_m,
        "cert_robustness_m": ev.cert_robustness_m,
    }


def falsify_meta(folder: Path) -> dict:
    """meta.json of a stored falsification (ResultsError if the folder is not one)."""
    path = Path(folder) / "meta.json"
    if not path.is_file():
        raise ResultsError(f"{folder}: no meta.json (not a stored falsification)")
    meta = read_json(path)
    if meta.get("study") != "falsify":
        raise ResultsError(f"{path}: not a falsification (study: {meta.get('study')})")
    return meta


__all__ = ["evaluate", "run_falsify", "plan_falsify", "recorded_config", "falsify_meta"]


def summarise_search(evals: list[dict]) -> dict:
    """The figures of one search from its evaluation rows (in order): what falsify.parquet
    holds beside the search's keys, recomputable from evaluations.parquet."""
    rho = np.asarray([e["robustness_m"] for e in evals], float)
    cert = np.asarray([e["cert_robustness_m"] for e in evals], float)
    hit = [e["outcome"] in UNSAFE_OUTCOMES for e in evals]
    w = int(np.argmin(rho))  # the first least robust: a search keeps the first of equals

    def first(flags) -> int | None:
        return next((i + 1 for i, f in enumerate(flags) if f), None)

    lapse = evals[w]["lapse_step"]
    return {
        "episodes": len(evals),
        "best_robustness_m": float(rho[w]),
        "falsified": any(hit),
        "episodes_to_falsify": first(hit),
        "worst_outcome": evals[w]["outcome"],
        "worst_steps": int(evals[w]["steps"]),
        "worst_lapse_step": None if _missing(lapse) else int(lapse),
        "violated_before_lapse": bool((cert < 0).any()),
        "episodes_to_violation_before_lapse": first(cert < 0),
        "worst_cert_robustness_m": float(cert.min()),
        "lapsed_episodes": sum(not _missing(e["lapse_step"]) for e in evals),
    }


def _missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


class _Rows:
    """A check task's result: records, as run_trial's TrialResult carries them."""

    def __init__(self, records: list[dict]) -> None:
        self.records = records


CHECK_KEYS = ["kind", "setting", "controller", "scene", "optimizer", "run", "evaluation"]


def check_task(
    kind: str,
    cfg: NavigationConfig,
    ctrl: Controller,
    key: tuple,
    spec: str,
    evaluation: int,
    opts: SearchOptions | None = None,
) -> _Rows:
    """Re-run one stored episode: a worst sequence read back as recorded noise (`worst`), or a
    search's first candidate drawn again from its seed (`first`)."""
    from smfbench.studies.runner import trial_setup
    from smfbench.studies.search import make_optimizer

    s, scene, optimizer, run = key
    if kind == "worst":
        ev = replay_recorded(cfg, ctrl, scene, spec)
    else:
        tcfg, path, _ = trial_setup(cfg, scene)
        space = space_of(cfg, opts)
        opt = make_optimizer(optimizer, space, search_seed(cfg.seed, scene, run), opts.sigma0)
        zs: list[np.ndarray] = []
        while len(zs) < evaluation:
            zs += opt.ask(evaluation - len(zs))
        ev, _, _ = evaluate(tcfg, ctrl, scene, path, space, zs[evaluation - 1], spec)
    row = {
        "kind": kind, "setting": s, "controller": ctrl.name, "scene": scene,
        "optimizer": optimizer, "run": run, "evaluation": evaluation,
        "outcome": ev.outcome, "steps": ev.steps, "robustness_m": ev.robustness_m,
    }  # fmt: skip
    return _Rows([row])


def plan_check(folder: Path, meta: dict, scenes: int):
    """The stored episodes a check re-runs (the worst sequence of scenes 0..scenes-1 of every
    setting, controller, optimizer and run, and the first candidate of each search of scene 0),
    their stored rows (CHECK_KEYS), and the consistency problems of the stored tables."""
    import pandas as pd

    from smfbench.mpc.controllers import resolve_all
    from smfbench.sim.noise import load_recorded

    folder = Path(folder)
    searches = read_parquet(folder / FALSIFY_FILE)
    evals = read_parquet(folder / EVALS_FILE)
    opts = SearchOptions(**meta["options"])
    problems = []
    by_key = searches.set_index(SEARCH_KEYS)
    for key, g in evals.groupby(SEARCH_KEYS, sort=True):
        row = by_key.loc[key]
        now = summarise_search(g.sort_values("evaluation").to_dict("records"))
        for col, v in now.items():
            stored = row[col]
            if not (v == stored or (_missing(v) and _missing(stored))):
                problems.append(
                    f"{folder}/{FALSIFY_FILE}: {'/'.join(map(str, key))} {col} is {stored}, "
                    f"{EVALS_FILE} gives {v}"
                )
    stored_rows, tasks = [], []
    k = min(scenes, int(meta["scenes"]))
    for s, setting in enumerate(meta["settings"]):
        cfg = NavigationConfig.model_validate(setting["config"])
        ctrls = resolve_all(cfg, list(meta["controller_order"]))
        space = space_of(cfg, opts)
        for r in searches[searches["setting"] == s].itertuples(index=False):
            ctrl = next(c for c in ctrls if c.name == r.controller)
            key = (s, int(r.scene), r.optimizer, int(r.run))
            rec_cfg = recorded_config(folder, cfg, s, r.optimizer, int(r.run), r.controller)
            w_file = sequence_file(folder, s, r.optimizer, int(r.run), r.controller, "process")
            e_file = sequence_file(folder, s, r.optimizer, int(r.run), r.controller, "measurement")
            w, e = space.decode(np.asarray(r.worst_params, float))
            if not (
                np.array_equal(load_recorded(str(w_file)).noise[r.scene], w)
                and np.array_equal(load_recorded(str(e_file)).noise[r.scene], e)
            ):
                problems.append(
                    f"{folder}: the stored worst sequence of {r.controller} on scene {r.scene} "
                    f"({r.optimizer}, setting {s}) is not its decoded worst_params"
                )
            if r.scene < k:
                tasks.append(("worst", rec_cfg, ctrl, key, opts.spec, 0))
                stored_rows.append(
                    {"kind": "worst", "setting": s, "controller": r.controller,
                     "scene": int(r.scene), "optimizer": r.optimizer, "run": int(r.run),
                     "evaluation": 0, "outcome": r.worst_outcome, "steps": int(r.worst_steps),
                     "robustness_m": float(r.best_robustness_m)}
                )  # fmt: skip
            if r.scene == 0 and k > 0:
                tasks.append(("first", cfg, ctrl, key, opts.spec, 1, opts))
                first = evals[
                    (evals["setting"] == s) & (evals["controller"] == r.controller)
                    & (evals["scene"] == 0) & (evals["optimizer"] == r.optimizer)
                    & (evals["run"] == r.run) & (evals["evaluation"] == 1)
                ].iloc[0]  # fmt: skip
                stored_rows.append(
                    {"kind": "first", "setting": s, "controller": r.controller, "scene": 0,
                     "optimizer": r.optimizer, "run": int(r.run), "evaluation": 1,
                     "outcome": first["outcome"], "steps": int(first["steps"]),
                     "robustness_m": float(first["robustness_m"])}
                )  # fmt: skip
    return pd.DataFrame(stored_rows), tasks, problems
