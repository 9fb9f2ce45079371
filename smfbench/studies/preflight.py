"""Checks of everything knowable before the first trial: solver, episode length, QP size.

The limits are measured, not guessed (`benchmarks/limits.py`, docs/usage.md "Limits"):
- an episode step holds about 1.3 kB of Python heap (noise, log, step table) and costs about
  2 ms: 100 000 steps (250 x the default 400) are about 0.13 GiB and 3 minutes per episode and
  worker, beyond which a study of 100 trials x 3 controllers stops being a run one waits for;
- the QP's time per control step grows faster than its nonzeros (measured on the default scene:
  988 nonzeros at N = 20, 3 748 at N = 80, 14 788 at N = 320, where one step took 4.3 s):
  10 000 nonzeros (about 10 x the default QP, N ~ 200 with 5 obstacles) keeps a step within
  seconds.
"""

from __future__ import annotations

import math
import os

import numpy as np

from smfbench.config import FilterConfig, NavigationConfig
from smfbench.errors import ConfigError
from smfbench.estimators import registry
from smfbench.estimators.base import EstimatorInputs
from smfbench.mpc.qp import check_qp_solver, qp_nonzeros
from smfbench.studies.channels import channels_for

MAX_EPISODE_STEPS = 100_000
MAX_QP_NONZEROS = 10_000
# Main-process memory per trial, a lower bound from measurements (tracemalloc, pandas 2; tested
# in tests/test_limits.py): a task and its to-do entry take 128 B; merging the part files holds
# one small frame per trial and the concatenated rows, 16.0 kB per trial of 3 controllers before
# the sort and re-read of finalise add theirs. A filter study keeps every trial's records until
# it writes (2.7 kB per (trial, noise) with 2 filters). A study refused needs more than this.
TASK_BYTES = 120
PART_FRAME_BYTES = 10_000
NAV_ROW_BYTES = 1_500
FILTER_ROW_BYTES = 1_000


def episode_steps(cfg: NavigationConfig) -> int:
    """Control steps of a timed-out episode: ceil(scene.max_time_s / model.dt)."""
    from smfbench.studies.episode import max_steps

    return max_steps(cfg)


def memory_bytes() -> int | None:
    """This machine's physical memory in bytes (None where the OS does not say)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def navigation_bytes(trials: int, controllers: int) -> int:
    """A lower bound of a navigation study's main-process memory: its tasks and merged tables."""
    return trials * (TASK_BYTES + PART_FRAME_BYTES + controllers * NAV_ROW_BYTES)


def filter_bytes(trials: int, noise_types: int, filters: int) -> int:
    """A lower bound of a filter study's main-process memory: its tasks and every record."""
    return trials * noise_types * (TASK_BYTES + filters * FILTER_ROW_BYTES)


def check_memory(need: int, source: str, what: str, limit: int | None = None) -> None:
    """Refuse, before anything runs, a study whose tasks and tables would not fit in memory."""
    limit = memory_bytes() if limit is None else limit
    if limit is not None and need > limit:
        raise ConfigError(
            f"{source}: field 'trials': {what} need at least {need / 2**30:.3g} GiB of memory "
            f"in the main process (tasks and tables, docs/cli.md), above this machine's "
            f"{limit / 2**30:.3g} GiB; run fewer trials"
        )


def check_navigation(cfg: NavigationConfig, source: str) -> None:
    """Raise ConfigError naming the file and field if a trial of `cfg` cannot sensibly run."""
    n_ctrl = len(cfg.controllers)
    check_memory(
        navigation_bytes(cfg.trials, n_ctrl), source, f"{cfg.trials} trials x {n_ctrl} controllers"
    )
    steps = cfg.scene.max_time_s / cfg.model.dt
    if steps > MAX_EPISODE_STEPS:
        raise ConfigError(
            f"{source}: field 'model.dt': scene.max_time_s / model.dt = "
            f"{cfg.scene.max_time_s:g} / {cfg.model.dt:g} = {steps:.3g} steps per episode, above "
            f"the limit of {MAX_EPISODE_STEPS} (about 1.3 kB and 2 ms per step; see docs/usage.md, "
            "Limits)"
        )
    n_obs = len(cfg.scene.obstacles)
    nnz = qp_nonzeros(cfg.mpc.horizon, cfg.mpc.control_horizon, n_obs)
    if nnz > MAX_QP_NONZEROS:
        field = "mpc.horizon" if cfg.mpc.horizon > 20 or n_obs <= 20 else "scene.obstacles"
        raise ConfigError(
            f"{source}: field '{field}': a QP of horizon {cfg.mpc.horizon} with {n_obs} "
            f"obstacles has {nnz} nonzeros, above the limit of {MAX_QP_NONZEROS} (the default "
            "has 988; time per step grows faster than the size; see docs/usage.md, Limits)"
        )
    if cfg.mpc.solver == "sqp":
        try:
            check_qp_solver(cfg.mpc.qp_solver)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
    check_recorded(cfg, source)


def check_recorded(cfg: NavigationConfig, source: str) -> None:
    """A recorded noise channel's file must hold a sequence of the episode's length for every
    trial (row i for trial i) and a variance per component."""
    from smfbench.sim.noise import RecordedNoiseError, load_recorded

    steps = int(math.ceil(cfg.scene.max_time_s / cfg.model.dt - 1e-9))
    for name, rows in (("process", steps), ("measurement", steps + 1)):
        channel = getattr(cfg.noise, name)
        if channel.type != "recorded":
            continue
        width = 5 if getattr(channel, "model", "additive") == "motion" else 4  # eps or w, e
        field = f"noise.{name}.file"
        try:
            rec = load_recorded(channel.file)
        except RecordedNoiseError as exc:
            raise ConfigError(f"{source}: field '{field}': {exc}") from None
        n_seq, n_rows, n = rec.noise.shape
        if n_rows != rows or n != width:
            raise ConfigError(
                f"{source}: field '{field}': {channel.file} holds sequences of {n_rows} steps x "
                f"{n} components; the {name} channel of this study needs {rows} x {width}"
            )
        if n_seq < cfg.trials:
            raise ConfigError(
                f"{source}: field '{field}': {channel.file} holds {n_seq} sequences, one per "
                f"trial, but the study runs {cfg.trials} trials"
            )


def check_filter(cfg: FilterConfig, source: str) -> None:
    """Raise ConfigError naming the file and field if the filter study is too long to run or
    names an estimator that is not installed or breaks the protocol."""
    n_noise, n_filt = len(cfg.noise_types), len(cfg.filters)
    check_memory(
        filter_bytes(cfg.trials, n_noise, n_filt),
        source,
        f"{cfg.trials} trials x {n_noise} noise types x {n_filt} filters",
    )
    if cfg.steps > MAX_EPISODE_STEPS:
        raise ConfigError(
            f"{source}: field 'steps': {cfg.steps} steps, above the limit of "
            f"{MAX_EPISODE_STEPS} (see docs/usage.md, Limits)"
        )
    check_filter_estimators(cfg, source)


def check_controller_estimators(cfg: NavigationConfig, ctrls, source: str) -> None:
    """Build every plugin estimator of the resolved controllers once (registry.check_plugin)."""
    from smfbench.sim.noise import channel_model

    proc = channel_model(cfg.noise.process, cfg.model.dt)
    meas = channel_model(cfg.noise.measurement, cfg.model.dt)
    y0 = np.asarray(cfg.scene.start, float)
    for c in ctrls:
        inputs = EstimatorInputs(y0, cfg.model, proc, meas, c.smf or cfg.smf, c.ukf or cfg.ukf)
        registry.check_plugin(c.estimator, f"{source}: field 'controllers.{c.name}'", inputs)


def check_filter_estimators(cfg: FilterConfig, source: str) -> None:
    """Every filter names an installed estimator, and every plugin one builds and runs a step."""
    proc, meas = channels_for(cfg, cfg.noise_types[0])
    y0 = np.asarray(cfg.start, float)
    for i, (_, kind, smf, ukf) in enumerate(cfg.filter_entries()):
        isstr = isinstance(cfg.filters[i], str)
        where = f"{source}: field 'filters[{i}]{'' if isstr else '.estimator'}'"
        if kind not in registry.BUILTIN:
            registry.plugin(kind, where)
        registry.check_plugin(kind, where, EstimatorInputs(y0, cfg.model, proc, meas, smf, ukf))


def installed_lines() -> list[str]:
    """What `smfbench validate` lists: the estimators and controller presets a config can name,
    each plugin with its distribution and version, or why it does not load."""
    from smfbench import plugins
    from smfbench.config.presets import PRESETS, preset

    def entry(group: str, found, check) -> str:
        origin = f"{found.distribution} {found.version}" if found.distribution else found.value
        try:
            check(found.name)
        except ConfigError as exc:
            return f"{found.name} ({origin}; broken: {exc})"
        return f"{found.name} ({origin})"

    lines = []
    for label, group, builtin, check in (
        ("estimators", plugins.ESTIMATORS, list(registry.BUILTIN), registry.plugin),
        ("controllers", plugins.CONTROLLERS, list(PRESETS), preset),
    ):
        extra = [
            entry(group, f, lambda n, c=check, g=group: c(n, f"entry point {g}:{n}"))
            for f in plugins.installed(group)
            if f.name not in builtin
        ]
        shadowed = [f.name for f in plugins.installed(group) if f.name in builtin]
        text = f"{label}: {', '.join(builtin)} (built in)"
        if extra:
            text += f"; plugins ({group}): {', '.join(extra)}"
        if shadowed:
            text += f"; ignored (a built-in has the name): {', '.join(shadowed)}"
        lines.append(text)
    return lines
