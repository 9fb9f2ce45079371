"""The smfbench command line: parse, call one function per verb, print errors as one line."""

from __future__ import annotations

import functools
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.markup import escape

from smfbench.errors import UserError
from smfbench.stop import Stopped, interrupt_exit, request_stop

if TYPE_CHECKING:
    from smfbench.studies.failures import TrialErrors

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Monte Carlo benchmark: SMF-MPC vs UKF-MPC vs R-MPC for AGV navigation, bounded noise.",
)
err_console = Console(stderr=True)
out_console = Console(width=None if sys.stdout.isatty() else 200)


def user_errors(fn):
    """Turn a UserError into one line on stderr and exit code 2 (bugs stay tracebacks)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except UserError as exc:
            err_console.print(
                f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True
            )
            raise typer.Exit(2) from None

    return wrapper


def exit_on_trial_errors(errors: TrialErrors) -> None:
    """Say how many trials raised (and that nothing was measured if all did): exit code 1."""
    if errors.errored:
        err_console.print(
            f"[bold red]error:[/] {escape(errors.text())}", highlight=False, soft_wrap=True
        )
        raise typer.Exit(1)


ConfigArg = Annotated[Path, typer.Argument(help="scenario YAML file")]
TrialsOpt = Annotated[int | None, typer.Option("--trials", "-n", min=1, help="override trials")]
JobsOpt = Annotated[
    int | None,
    typer.Option(
        "--jobs",
        "-j",
        help="worker processes: 0 or unset all cores, -1 all, -2 all but one; at most one a task",
    ),
]
SetOpt = Annotated[list[str] | None, typer.Option("--set", help="override a config key: a.b=value")]
StepsOpt = Annotated[
    int, typer.Option("--save-steps", min=0, help="save the step table of K trials")
]


@app.command("filter")
@user_errors
def filter_cmd(
    config: ConfigArg,
    trials: TrialsOpt = None,
    jobs: JobsOpt = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="output folder")] = None,
    save_steps: StepsOpt = 0,
    set_: SetOpt = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar")] = False,
) -> None:
    """Run the filter study (SMF vs UKF, open-loop manoeuvre) and print its report tables."""
    from smfbench.config import load_filter
    from smfbench.report.render import report
    from smfbench.studies.failures import study_errors
    from smfbench.studies.filter_study import run_filter_study
    from smfbench.studies.options import RunOptions

    opts = RunOptions(
        jobs=jobs, trials=trials, progress=not quiet, overrides=set_ or (), save_steps=save_steps
    )
    cfg = load_filter(config, opts.config_overrides())
    out_dir = out or Path("results") / cfg.name
    run_filter_study(cfg, out_dir, opts, str(config))
    errors = study_errors(out_dir)
    if not errors.nothing_measured:
        report([out_dir], "table", out_console)
    err_console.print(f"wrote {out_dir}/filter_trials.parquet, filter_summary.parquet, meta.json")
    exit_on_trial_errors(errors)


@app.command("run")
@user_errors
def run_cmd(
    config: ConfigArg,
    trials: TrialsOpt = None,
    jobs: JobsOpt = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="output folder")] = None,
    save_steps: StepsOpt = 0,
    controllers: Annotated[str | None, typer.Option(help="only these, comma-separated")] = None,
    resume: Annotated[bool, typer.Option(help="continue a stopped study")] = False,
    force: Annotated[
        bool, typer.Option(help="with --resume: start over if the config changed")
    ] = False,
    backend: Annotated[str, typer.Option(help="loky (default) or dask")] = "loky",
    scheduler: Annotated[str | None, typer.Option(help="dask scheduler address")] = None,
    set_: SetOpt = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar")] = False,
) -> None:
    """Run a navigation study (every controller on the same noise) and print its report tables."""
    from smfbench.config import load_navigation
    from smfbench.errors import StudyInterrupted
    from smfbench.report.render import report
    from smfbench.studies.failures import study_errors
    from smfbench.studies.options import RunOptions
    from smfbench.studies.runner import run_study

    names = [c.strip() for c in controllers.split(",") if c.strip()] if controllers else None
    opts = RunOptions(
        jobs=jobs,
        trials=trials,
        resume=resume,
        force=force,
        backend=backend,
        progress=not quiet,
        overrides=set_ or (),
        save_steps=save_steps,
        controllers=names,
    )
    cfg = load_navigation(config, opts.config_overrides())
    out_dir = out or Path("results") / cfg.name
    try:
        with _backend(backend, scheduler, jobs):
            run_study(cfg, out_dir, opts, str(config))
    except StudyInterrupted as exc:
        err_console.print(str(exc), highlight=False, soft_wrap=True)
        raise typer.Exit(interrupt_exit()) from None
    errors = study_errors(out_dir)
    if not errors.nothing_measured:
        report([out_dir], "table", out_console)
    err_console.print(f"wrote {out_dir}/trials.parquet, summary.parquet, meta.json")
    exit_on_trial_errors(errors)


@app.command("validate")
@user_errors
def validate_cmd(
    config: ConfigArg,
    set_: SetOpt = None,
) -> None:
    """Check a scenario file without running it; list the installed estimators and presets."""
    from smfbench.config import config_hash, load_filter, load_navigation, read_yaml
    from smfbench.studies.preflight import (
        check_controller_estimators,
        check_filter,
        check_navigation,
        installed_lines,
    )

    if "phases" in read_yaml(config):
        cfg = load_filter(config, set_)
        check_filter(cfg, str(config))
        kind = "filter study"
    else:
        from smfbench.mpc.controllers import resolve_all
        from smfbench.studies.runner import trial_setup

        cfg = load_navigation(config, set_)
        check_navigation(cfg, str(config))
        from smfbench.errors import ConfigError

        try:
            ctrls = resolve_all(cfg)
        except ConfigError as exc:
            raise ConfigError(f"{config}: {exc}") from None
        check_controller_estimators(cfg, ctrls, str(config))

        try:
            _, path, _ = trial_setup(cfg, 0)  # a scene family: trial 0's drawn scene
        except ConfigError as exc:
            if cfg.scene.generator is None:
                raise
            raise ConfigError(f"{config}: {exc}") from None
        which = "trial 0's " if cfg.scene.generator is not None else ""
        kind = f"navigation study, {which}reference path {path.length:.2f} m"
    out_console.print(f"{config}: ok ({kind}, config hash {config_hash(cfg)})", highlight=False)
    for line in installed_lines():
        out_console.print(escape(line), highlight=False, soft_wrap=True)


@app.command("sweep")
@user_errors
def sweep_cmd(
    config: ConfigArg,
    set_: Annotated[list[str], typer.Option("--set", help="KEY=V1,V2,... (grid product)")],
    trials: TrialsOpt = None,
    jobs: JobsOpt = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="sweep folder")] = None,
    resume: Annotated[bool, typer.Option(help="continue a stopped sweep")] = False,
    backend: Annotated[str, typer.Option(help="loky (default) or dask")] = "loky",
    scheduler: Annotated[str | None, typer.Option(help="dask scheduler address")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar")] = False,
) -> None:
    """Run one study per grid point into <out>/<point>/ and print its tables (`report`)."""
    from smfbench.errors import StudyInterrupted
    from smfbench.report.render import report
    from smfbench.studies.failures import study_errors
    from smfbench.studies.grid import run_sweep
    from smfbench.studies.options import RunOptions

    opts = RunOptions(jobs=jobs, trials=trials, resume=resume, backend=backend, progress=not quiet)
    try:
        with _backend(backend, scheduler, jobs):
            out_dir, results = run_sweep(config, set_, out, opts)
    except StudyInterrupted as exc:
        err_console.print(
            str(exc) + " (for a sweep: `smfbench sweep ... --resume`)",
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(interrupt_exit()) from None
    errors = study_errors(*(out_dir / point.name for point, _ in results))
    if not errors.nothing_measured:
        report([out_dir], "table", out_console)
    exit_on_trial_errors(errors)


@app.command("map")
@user_errors
def map_cmd(
    config: ConfigArg,
    x: Annotated[str, typer.Option("--x", help="KEY=V1,V2,... (the map's columns)")],
    y: Annotated[str, typer.Option("--y", help="KEY=W1,W2,... (the map's rows)")],
    trials: TrialsOpt = None,
    jobs: JobsOpt = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="map folder")] = None,
    resume: Annotated[bool, typer.Option(help="continue a stopped map")] = False,
    backend: Annotated[str, typer.Option(help="loky (default) or dask")] = "loky",
    scheduler: Annotated[str | None, typer.Option(help="dask scheduler address")] = None,
    set_: SetOpt = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar")] = False,
) -> None:
    """Run a study per cell of an x-by-y grid into <out>/<cell>/ (navigation or filter config)."""
    from smfbench.errors import StudyInterrupted
    from smfbench.studies.grid import run_map

    opts = _grid_options(jobs, trials, resume, backend, quiet, set_)
    try:
        with _backend(backend, scheduler, jobs):
            out_dir = run_map(config, x, y, out, opts)
    except StudyInterrupted as exc:
        err_console.print(str(exc), highlight=False, soft_wrap=True)
        raise typer.Exit(interrupt_exit()) from None
    _report_map(out_dir, "one study folder per cell")


@app.command("frontier")
@user_errors
def frontier_cmd(
    config: ConfigArg,
    scale: Annotated[
        str, typer.Option("--scale", help="margin scales S1,S2,... (every controller's margin x S)")
    ] = "0.5,0.75,1,1.5,2,3",
    x: Annotated[
        str | None,
        typer.Option("--x", help="KEY=V1,V2,... the settings (default: the config's noise type)"),
    ] = None,
    budget: Annotated[
        str, typer.Option("--budget", help="collision budgets B1,B2,... (shares, e.g. 0.01)")
    ] = "0.01,0.05",
    trials: TrialsOpt = None,
    jobs: JobsOpt = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="frontier folder")] = None,
    resume: Annotated[bool, typer.Option(help="continue a stopped frontier")] = False,
    backend: Annotated[str, typer.Option(help="loky (default) or dask")] = "loky",
    scheduler: Annotated[str | None, typer.Option(help="dask scheduler address")] = None,
    set_: SetOpt = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar")] = False,
    certify: Annotated[
        bool,
        typer.Option(
            "--certify",
            help="certify the one --budget: blocks of trials only where the decision is open, "
            "an anytime-valid rule, Learn-then-Test's order, held-out confirmation",
        ),
    ] = False,
    cap: Annotated[
        int | None, typer.Option("--cap", help="--certify: trials at most a point")
    ] = None,
    block: Annotated[
        int | None, typer.Option("--block", help="--certify: trials a block (default 10)")
    ] = None,
    order_trials: Annotated[
        int | None,
        typer.Option("--order-trials", help="--certify: trials that fix the order (default 50)"),
    ] = None,
    confirm_trials: Annotated[
        int | None,
        typer.Option(
            "--confirm-trials",
            help="--certify: held-out trials (default: the fewest that can bound the budget)",
        ),
    ] = None,
    alpha: Annotated[
        float | None, typer.Option("--alpha", help="--certify: error level (default 0.05)")
    ] = None,
) -> None:
    """Every controller at every margin scale on the same paired trials, per setting of --x."""
    from smfbench.errors import StudyInterrupted
    from smfbench.studies.axes import parse_budgets, parse_scales
    from smfbench.studies.grid import run_frontier

    scales, budgets = parse_scales(scale), parse_budgets(budget)
    opts = _grid_options(jobs, trials, resume, backend, quiet, set_)
    if certify:
        from smfbench.studies.certify import design, run_certified

        if trials is not None:
            raise UserError("--trials: --certify decides the trials itself (--cap bounds them)")
        given = {"alpha": alpha, "cap": cap, "block": block, "order_trials": order_trials}
        d = design(
            budgets,
            **{k: v for k, v in given.items() if v is not None},
            confirm_trials=confirm_trials,
        )

        def run() -> Path:
            return run_certified(config, scales, d, x, out, opts)
    else:
        given = {"--cap": cap, "--block": block, "--order-trials": order_trials}
        given.update({"--confirm-trials": confirm_trials, "--alpha": alpha})
        for flag, value in given.items():
            if value is not None:
                raise UserError(f"{flag} needs --certify")

        def run() -> Path:
            return run_frontier(config, scales, x, budgets, out, opts)

    try:
        with _backend(backend, scheduler, jobs):
            out_dir = run()
    except StudyInterrupted as exc:
        err_console.print(str(exc), highlight=False, soft_wrap=True)
        raise typer.Exit(interrupt_exit()) from None
    if not certify:
        _report_map(out_dir, "one study folder per setting and scale")
        return
    from smfbench.report.render import report

    report([out_dir], "table", out_console)
    err_console.print(
        f"wrote {out_dir}/certify.json, order/ (the testing order), sequential/ and confirm/"
    )


@app.command("check")
@user_errors
def check_cmd(
    trials: Annotated[
        int, typer.Option("--trials", "-n", min=0, help="trials re-run per study (0: none)")
    ] = 10,
    cell_trials: Annotated[
        int,
        typer.Option(
            "--cell-trials", min=0, help="trials re-run per sweep point and map cell (0: none)"
        ),
    ] = 2,
    tolerance: Annotated[float, typer.Option(help="relative tolerance on metrics")] = 1e-6,
    results: Annotated[Path, typer.Option(help="stored results folder")] = Path("results"),
    jobs: JobsOpt = None,
) -> None:
    """Verify checksums, summaries, REPORT.md and the README's answer, re-run the first trials."""
    from smfbench.studies.check import check_table, run_check

    checks = run_check(results, trials, tolerance, jobs=jobs, cell_trials=cell_trials)
    out_console.print(check_table(checks))
    if not all(c.ok for c in checks):
        raise typer.Exit(1)


@app.command("report")
@user_errors
def report_cmd(
    dirs: Annotated[
        list[Path] | None, typer.Argument(help="study folders (default: results/*)")
    ] = None,
    fmt: Annotated[str, typer.Option("--format", "-f", help="table|markdown|csv|json")] = "table",
    pair: Annotated[
        str | None,
        typer.Option(
            help="maps: the two controllers compared per cell, A,B (default smf_mpc,ukf_mpc; "
            "a map without them: its first *_safe controller and its unfiltered self)"
        ),
    ] = None,
    budget: Annotated[
        str | None,
        typer.Option(
            "--budget",
            help="frontiers: the collision budgets B1,B2,... to report (shares, e.g. 0.02; "
            "default: those stored with the frontier; nothing is re-run)",
        ),
    ] = None,
) -> None:
    """Print the success-rate, McNemar, RMSE, KL and path-quality tables of stored studies."""
    from smfbench.report.render import report
    from smfbench.studies.axes import parse_budgets

    budgets = parse_budgets(budget) if budget is not None else None
    names = None
    if pair is not None:
        names = [p.strip() for p in pair.split(",")]
        if len(names) != 2 or not all(names) or names[0] == names[1]:
            raise UserError(f"--pair {pair!r}: expected two different controllers A,B")
    report(
        list(dirs or []),
        fmt,
        out_console,
        (names[0], names[1]) if names else None,
        budgets=budgets,
    )


@app.command("plot")
@user_errors
def plot_cmd(
    study: Annotated[Path, typer.Argument(help="a study folder (with steps.parquet)")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="figure folder")] = None,
) -> None:
    """Write the paper-style PNG figures of one study."""
    from smfbench.figures import render

    done = render(study, out)
    for path in done.paths:
        err_console.print(f"wrote {path}")
    if done.skipped:
        err_console.print(
            f"skipped unreadable sibling study folder(s): {'; '.join(done.skipped)}",
            highlight=False,
            soft_wrap=True,
        )


@app.command("falsify")
@user_errors
def falsify_cmd(
    config: ConfigArg,
    controllers: Annotated[str | None, typer.Option(help="only these, comma-separated")] = None,
    scenes: Annotated[int, typer.Option("--scenes", help="scenes: trials 0..N-1's scenes")] = 10,
    budget: Annotated[int, typer.Option("--budget", help="episodes per search")] = 300,
    optimizer: Annotated[
        str, typer.Option("--optimizer", help="cma (CMA-ES), random (the baseline), or both")
    ] = "cma,random",
    runs: Annotated[int, typer.Option("--runs", help="independent searches per scene")] = 1,
    segments: Annotated[
        int, typer.Option("--segments", help="constant pieces per noise component")
    ] = 10,
    spec: Annotated[
        str, typer.Option("--spec", help="clear (always clear) or clear_and_goal (... and arrive)")
    ] = "clear",
    x: Annotated[
        str | None, typer.Option("--x", help="KEY=V1,V2,... settings (e.g. a bound)")
    ] = None,
    jobs: JobsOpt = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="output folder")] = None,
    resume: Annotated[bool, typer.Option(help="continue a stopped falsification")] = False,
    backend: Annotated[str, typer.Option(help="loky (default) or dask")] = "loky",
    scheduler: Annotated[str | None, typer.Option(help="dask scheduler address")] = None,
    set_: SetOpt = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar")] = False,
) -> None:
    """Search every noise sequence within the bounds for a collision (CMA-ES vs random search)."""
    from smfbench.errors import StudyInterrupted
    from smfbench.studies.falsify import parse_optimizers, plan_falsify, run_falsify
    from smfbench.studies.options import RunOptions
    from smfbench.studies.search import SearchOptions

    names = [c.strip() for c in controllers.split(",") if c.strip()] if controllers else None
    search = SearchOptions(budget=budget, segments=segments, spec=spec)
    plan = plan_falsify(
        config, x, names, scenes, runs, parse_optimizers(optimizer), search, list(set_ or [])
    )
    out_dir = out or Path("results") / f"falsify_{plan.settings[0][1].name}"
    opts = RunOptions(jobs=jobs, resume=resume, backend=backend, progress=not quiet)
    try:
        with _backend(backend, scheduler, jobs):
            run_falsify(plan, out_dir, opts, str(config))
    except StudyInterrupted as exc:
        err_console.print(str(exc), highlight=False, soft_wrap=True)
        raise typer.Exit(interrupt_exit()) from None
    from smfbench.report.render import report

    report([out_dir], "table", out_console)
    err_console.print(f"wrote {out_dir}/falsify.parquet, evaluations.parquet, cross.parquet")


@app.command("explain")
@user_errors
def explain_cmd(
    study: Annotated[Path, typer.Argument(help="a stored navigation study (or map cell) folder")],
    controller: Annotated[str, typer.Option("--controller", "-c", help="controller name")],
    trial: Annotated[
        int, typer.Option("--trial", "-t", min=0, help="trial index (a falsification: the scene)")
    ],
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="figure (PNG; default explained/...)")
    ] = None,
    setting: Annotated[int, typer.Option(min=0, help="a falsification's setting index")] = 0,
    optimizer: Annotated[str, typer.Option(help="a falsification's optimizer")] = "cma",
    run: Annotated[int, typer.Option(min=0, help="a falsification's run index")] = 0,
) -> None:
    """Replay one stored trial (or a falsification's worst sequence) with every diagnostic: its
    cause, a timeline and a figure."""
    from smfbench.figures.explain import explain_figure
    from smfbench.store.results import read_json
    from smfbench.studies.replay import replay, replay_falsify, timeline

    meta_path = study / "meta.json"
    if meta_path.is_file() and read_json(meta_path).get("study") == "falsify":
        rp = replay_falsify(study, controller, trial, setting, optimizer, run)
    else:
        rp = replay(study, controller, trial)
    rec = rp.record
    if not rp.reproduced:
        err_console.print(
            f"[bold yellow]warning:[/] {escape(rp.mismatch())}; explaining the replay",
            highlight=False,
            soft_wrap=True,
        )
    if rp.cause is None:
        out_console.print(f"{controller} trial {trial}: reached the goal at step {rec['steps']}")
    else:
        figs = ", ".join(f"{k} {_fmt(v)}" for k, v in rp.cause.figures.items())
        out_console.print(
            f"{controller} trial {trial}: {rec['outcome']} at step {rec['steps']}; "
            f"cause [bold]{rp.cause.cause}[/] at step {rp.cause.step} ({figs})",
            highlight=False,
            soft_wrap=True,
        )
    out_console.print(_frame_table(timeline(rp), "timeline"))
    path = out or Path("explained") / f"{study.resolve().name}-{controller}-trial{trial}.png"
    if path.suffix.lower() != ".png":
        raise UserError(f"--out {path}: the figure is a PNG (give a .png path)")
    explain_figure(rp, path)
    steps_path = path.with_suffix(".parquet")
    from smfbench.store.results import write_parquet

    write_parquet(rp.steps(), steps_path)
    err_console.print(f"wrote {path} and {steps_path}")


@app.command("causes")
@user_errors
def causes_cmd(
    study: Annotated[Path, typer.Argument(help="a stored study, sweep or map folder")],
    controllers: Annotated[
        str | None, typer.Option(help="only these controllers, A,B (default all)")
    ] = None,
    jobs: JobsOpt = None,
) -> None:
    """Replay every failed trial and store its cause (causes.parquet in each study folder)."""
    from smfbench.studies.replay import cause_counts, write_causes

    only = [c.strip() for c in controllers.split(",")] if controllers else None
    tables = write_causes(study, only, jobs)
    for folder in tables:
        err_console.print(f"wrote {folder / 'causes.parquet'}")
    if (study / "map.json").is_file():  # the map's cause heatmaps, checksummed in its meta
        from smfbench.figures.heatmaps import plot_map_causes
        from smfbench.store.results import add_checksums

        for path in plot_map_causes(study):
            add_checksums(study, [str(path.relative_to(study))])
            err_console.print(f"wrote {path}")
    out_console.print(_frame_table(cause_counts(tables), "causes of the failed trials"))


def _fmt(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _frame_table(df, title: str):
    """A DataFrame as a rich table (floats to 3 significant digits)."""
    from rich.table import Table

    table = Table(title=title)
    for c in df.columns:
        table.add_column(str(c))
    for row in df.itertuples(index=False):
        table.add_row(*(_fmt(v) for v in row))
    return table


def _report_map(out_dir: Path, folders: str) -> None:
    """After a map or frontier: its tables (unless nothing was measured), what was written, and
    the exit code for trials that raised."""
    from smfbench.studies.failures import study_errors
    from smfbench.studies.grid import cell_folders

    errors = study_errors(*cell_folders(out_dir))
    if not errors.nothing_measured:
        from smfbench.report.render import report

        report([out_dir], "table", out_console)
    err_console.print(f"wrote {out_dir}/map.json and {folders}")
    exit_on_trial_errors(errors)


def _grid_options(jobs, trials, resume: bool, backend: str, quiet: bool, set_):
    """The RunOptions of `map` and `frontier` (the same flags)."""
    from smfbench.studies.options import RunOptions

    return RunOptions(
        jobs=jobs,
        trials=trials,
        resume=resume,
        backend=backend,
        progress=not quiet,
        overrides=set_ or (),
    )


def _backend(backend: str, scheduler: str | None, jobs: int | None):
    """A context that provides the chosen joblib backend (a dask Client for `dask`)."""
    import contextlib

    if backend == "loky":
        if scheduler:
            raise UserError("--scheduler needs --backend dask")
        return contextlib.nullcontext()
    if backend != "dask":
        raise UserError(f"--backend: unknown backend {backend!r} (loky or dask)")
    from smfbench.studies.distributed import dask_client

    return dask_client(scheduler, jobs)


def _stop(signum: int, frame) -> None:  # noqa: ANN001 - signal's handler signature
    """Ctrl-C, and SIGTERM (what a batch scheduler sends) as Ctrl-C: recorded (smfbench.stop),
    then KeyboardInterrupt; the study keeps its finished trials. Further SIGTERMs are ignored
    while the command cleans up (a SIGKILL still stops it)."""
    request_stop(signum)
    if signum == signal.SIGTERM:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise Stopped


def main() -> None:  # pragma: no cover - console entry
    """Entry point: Ctrl-C and SIGTERM end a command cleanly (parts kept, the resume hint, exit
    130 or 143), and no worker process outlives the command."""
    signal.signal(signal.SIGTERM, _stop)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not if started ignored
        signal.signal(signal.SIGINT, _stop)
    try:
        app()
    except KeyboardInterrupt:
        _interrupted()
    except SystemExit as exc:
        if _typer_interrupt(exc):
            _interrupted()
        raise


def _typer_interrupt(exc: SystemExit) -> bool:
    """Whether typer turned a KeyboardInterrupt raised in a command (outside a study's loop,
    e.g. while the config loads) into its silent exit 130."""
    raised = exc.__context__
    return exc.code == 130 and isinstance(getattr(raised, "__cause__", None), KeyboardInterrupt)


def _interrupted() -> None:
    err_console.print("interrupted")
    sys.exit(interrupt_exit())
