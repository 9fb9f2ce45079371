"""`smfbench check`: every figure a reader sees is guarded.

Integrity (each stored file against the SHA-256 in its study's meta.json), consistency (stored
summaries against the summaries recomputed from the stored trials; the generated documents,
results/REPORT.md and the README's answer, against the stored results) and regression (the
first K trials re-run from config and seed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from smfbench.config import config_hash, load_navigation
from smfbench.errors import ConfigError, ResultsError
from smfbench.store.results import (
    TIMING_COLUMNS,
    machine_note,
    read_json,
    read_parquet,
    sha256_file,
)
from smfbench.studies.check_processor import processor_env
from smfbench.studies.check_verdicts import Difference, Rerun, StudyCheck
from smfbench.studies.kinds import KINDS, NAVIGATION

DEFAULT_RTOL = 1e-6
DEFAULT_ATOL = 1e-9
SUMMARY_RTOL = 1e-9  # a stored summary is recomputed from the same stored trials: ~exact
NO_CHECKSUMS = "no checksums: regenerate with make results"


def find_studies(root: Path) -> list[Path]:
    """Every study, sweep or map folder (meta.json, sweep.json or map.json) under root, sorted."""
    root = Path(root)
    if not root.is_dir():
        raise ResultsError(f"{root}: no stored results folder")
    found = {p.parent for p in root.rglob("meta.json") if p.parent.name != "parts"}
    found |= {p.parent for p in root.rglob("sweep.json")}
    found |= {p.parent for p in root.rglob("map.json")}
    found |= {p.parent for p in root.rglob("certify.json")}  # certified frontiers
    if not found:
        raise ResultsError(f"{root}: no stored studies (meta.json) found; run `make results`")
    return sorted(found)


def _stored_files(folder: Path) -> list[str]:
    """Files of one study folder (not meta.json, part files, hidden files or nested studies)."""
    out = []

    def walk(d: Path, prefix: str) -> None:
        for p in sorted(d.iterdir()):
            if p.name.startswith(".") or (d == folder and p.name in ("meta.json", "parts")):
                continue
            if p.is_dir():
                if not any((p / f).exists() for f in ("meta.json", "sweep.json", "map.json")):
                    walk(p, f"{prefix}{p.name}/")
            else:
                out.append(f"{prefix}{p.name}")

    walk(folder, "")
    return out


def verify_files(folder: Path, meta: dict, name: str) -> list[str]:
    """Integrity: one line per listed file missing or changed, or stored file not listed."""
    files = meta.get("files")
    if not isinstance(files, dict) or not files:
        return [f"{name}: {NO_CHECKSUMS}"]
    problems = []
    for rel, digest in sorted(files.items()):
        path = folder / rel
        if not path.is_file():
            problems.append(f"{name}/{rel}: missing (its checksum is in meta.json)")
        elif sha256_file(path) != digest:
            problems.append(f"{name}/{rel}: edited or truncated (SHA-256 differs from meta.json)")
    for rel in _stored_files(folder):
        if rel not in files:
            problems.append(f"{name}/{rel}: not covered by a checksum in meta.json")
    return problems


def verify_summary(
    folder: Path, kind: str, name: str, controllers: list[str] | None = None
) -> list[str]:
    """Consistency: the stored summary equals the summary recomputed from the stored trials."""
    study = KINDS[kind]
    trials_name, summary_name, keys = study.trials_file, study.summary_file, study.summary_keys
    trials = read_parquet(folder / trials_name)
    stored = read_parquet(folder / summary_name)
    now = study.summarise(folder, trials, stored)
    problems = []
    missing = sorted(set(now.columns) ^ set(stored.columns))
    if missing:
        problems.append(
            f"{name}/{summary_name}: columns {', '.join(missing)} differ from the summary "
            f"recomputed from {trials_name}"
        )
    common = [c for c in stored.columns if c in now.columns]
    diffs = _compare(name, stored[common], now[common], keys, SUMMARY_RTOL, 0.0, timing=True)
    for d in diffs:
        problems.append(
            f"{name}/{summary_name}: {d.key} {d.column} is {_show(d.stored)}, the summary of "
            f"{trials_name} gives {_show(d.now)}"
        )
    return problems


def _config_file(meta: dict, base: Path) -> tuple[Path | None, str | None]:
    """The stored results' config file (relative to the repository holding results/, else to
    the cwd), or why it is missing: (path, None), (None, reason), or (None, None) if none."""
    path = meta.get("config_path")
    if not path:
        return None, None
    p = Path(path)
    if not p.is_absolute():
        p = base / p if (base / p).exists() else Path.cwd() / p
    if not p.exists():
        return None, f"config file {path} no longer exists"
    return p, None


def _stale_reason(meta: dict, study, base: Path) -> str | None:
    """Why the stored results no longer match their config file, if they do not (study: its
    kind, studies/kinds.py)."""
    p, missing = _config_file(meta, base)
    if p is None:
        return missing
    path = meta.get("config_path")
    try:
        cfg = study.load(p, meta.get("overrides") or [])
    except ConfigError as exc:
        return f"config file no longer loads: {exc}"
    now = config_hash(cfg)
    if now != meta.get("config_hash"):
        return f"{path} now hashes to {now}, the stored results to {meta.get('config_hash')}"
    return None


def _compare(
    study: str,
    stored: pd.DataFrame,
    now: pd.DataFrame,
    keys: list[str],
    rtol: float,
    atol: float,
    timing: bool = False,
) -> list[Difference]:
    diffs: list[Difference] = []
    stored = stored.set_index(keys).sort_index()
    now = now.set_index(keys).sort_index()
    for key in stored.index.difference(now.index):
        diffs.append(Difference(study, str(key), "(row)", "present", "missing"))
    for key in now.index.difference(stored.index):
        diffs.append(Difference(study, str(key), "(row)", "missing", "present"))
    common = stored.index.intersection(now.index)
    cols = [c for c in stored.columns if c in now.columns and (timing or c not in TIMING_COLUMNS)]
    stored, now = stored.loc[common, cols], now.loc[common, cols]
    for col in cols:
        a, b = stored[col].to_numpy(), now[col].to_numpy()
        for i in _unequal(a, b):  # equal values are the same; the rest get the tolerances
            va, vb = a[i], b[i]
            if not _same(va, vb, rtol, atol):
                key = common[i]
                shown = "/".join(map(str, key)) if isinstance(key, tuple) else str(key)
                diffs.append(Difference(study, shown, col, va, vb))
    return diffs


def _unequal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Indices where a[i] == b[i] does not hold (every index if the arrays do not compare)."""
    try:
        eq = np.asarray(a == b, dtype=bool)
    except (TypeError, ValueError):
        eq = np.zeros(len(a), dtype=bool)
    if eq.shape != (len(a),):
        eq = np.zeros(len(a), dtype=bool)
    return np.flatnonzero(~eq)


def _same(a, b, rtol: float, atol: float) -> bool:
    a_missing = a is None or (isinstance(a, float) and np.isnan(a))
    b_missing = b is None or (isinstance(b, float) and np.isnan(b))
    if a_missing or b_missing:
        return a_missing and b_missing
    if isinstance(a, (bool, np.bool_, str)) or isinstance(b, (bool, np.bool_, str)):
        return a == b
    try:
        return bool(np.isclose(float(a), float(b), rtol=rtol, atol=atol))
    except (TypeError, ValueError):
        return a == b


def plan_check(
    folder: Path, trials: int, base: Path, name: str | None = None
) -> tuple[StudyCheck, Rerun | None]:
    """Verify one stored study's files and summary; the re-run of its first `trials` trials."""
    name = name or str(folder)
    if (folder / "certify.json").exists():
        from smfbench.studies.check_certified import plan_certified

        return plan_certified(folder, trials, base, name)
    if not (folder / "meta.json").exists():  # a sweep or map folder from before checksums
        kind = "map" if (folder / "map.json").exists() else "sweep"
        return StudyCheck(name, kind, 0, None, [], [f"{name}: {NO_CHECKSUMS}"]), None
    meta = read_json(folder / "meta.json")
    if not isinstance(meta, dict):
        raise ResultsError(f"{folder / 'meta.json'}: expected a JSON object")
    kind = meta.get("study")
    if kind not in ("navigation", "filter", "sweep", "map", "falsify"):
        raise ResultsError(f"{folder / 'meta.json'}: unknown study kind {kind!r}")
    problems = verify_files(folder, meta, name)
    if kind in ("sweep", "map") or problems:  # nothing to re-run, or files not to be trusted
        return StudyCheck(name, str(kind), 0, None, [], problems), None
    if kind == "falsify":
        return _plan_falsify(folder, meta, trials, base, name)
    study = KINDS[kind]
    problems = verify_summary(folder, kind, name)
    cfg = _validate(study.model, meta, folder)
    stale = _stale_reason(meta, study, base)
    k = min(trials, cfg.trials)
    check = StudyCheck(name, kind, k, stale, [], problems)
    if k == 0:  # integrity and consistency only
        return check, None
    rerunnable, env = processor_env(check, meta)
    if not rerunnable:
        return check, None
    stored = read_parquet(folder / study.trials_file)
    rerun = Rerun(*study.rerun(cfg, stored, k), stored, study.row_keys)
    if study is NAVIGATION:  # a navigation study's failed trials have causes to re-derive
        rerun.causes = _plan_causes(folder, min(k, CAUSE_TRIALS))
    rerun.stored = rerun.stored[rerun.stored["trial"] < k]
    rerun.machine = machine_note(meta)
    rerun.env = env
    if rerun.stored.empty:
        raise ResultsError(f"{folder}: the stored table has none of the first {k} trials")
    return check, rerun


def _plan_falsify(folder: Path, meta: dict, scenes: int, base: Path, name: str):
    """A falsification: its tables consistent with each other and with the stored sequences;
    the worst sequences of the first `scenes` scenes replayed, and each search's first
    candidate of scene 0 drawn again from its seed and re-run."""
    from smfbench.studies import falsify

    stored, tasks, problems = falsify.plan_check(folder, meta, scenes)
    stale = _falsify_stale_reason(meta, base)
    check = StudyCheck(name, "falsify", len(tasks), stale, [], problems)
    if not tasks:
        return check, None
    rerunnable, env = processor_env(check, meta)
    if not rerunnable:
        return check, None
    rerun = Rerun(falsify.check_task, tasks, stored, falsify.CHECK_KEYS)
    rerun.machine = machine_note(meta)
    rerun.env = env
    return check, rerun


def _falsify_stale_reason(meta: dict, base: Path) -> str | None:
    """Why a stored falsification no longer matches its config file: a setting's overrides on
    it no longer hash to the stored hash."""
    p, missing = _config_file(meta, base)
    if p is None:
        return missing
    for setting in meta.get("settings") or []:
        try:
            cfg = load_navigation(p, list(setting.get("overrides") or []))
        except ConfigError as exc:
            return f"config file no longer loads: {exc}"
        if config_hash(cfg) != setting.get("config_hash"):
            return (
                f"{meta.get('config_path')} with {setting['label']} now hashes to "
                f"{config_hash(cfg)}, the stored searches to {setting.get('config_hash')}"
            )
    return None


CAUSE_TRIALS = 2  # failed trials per study whose stored cause is re-derived (at most)


def _plan_causes(folder: Path, k: int) -> Rerun | None:
    """Re-derive the stored causes of the k failed trials of causes.parquet that end soonest
    (the cheapest replays; ties by controller and trial)."""
    from smfbench.store.loading import CAUSES_FILE
    from smfbench.studies.replay import cause_task

    path = folder / CAUSES_FILE
    if k == 0 or not path.exists():
        return None
    stored = read_parquet(path)
    if stored.empty:
        return None
    stored = stored.sort_values(["steps", "controller", "trial"], kind="stable").head(k)
    tasks = [
        (str(folder), str(r.controller), int(r.trial), str(r.outcome), int(r.steps))
        for r in stored.itertuples(index=False)
    ]
    return Rerun(cause_task, tasks, stored, ["controller", "trial"])


def _validate(model, meta: dict, folder: Path):
    try:
        return model.model_validate(meta["config"])
    except Exception as exc:  # noqa: BLE001 - any schema drift is a results problem
        raise ResultsError(
            f"{folder / 'meta.json'}: stored config no longer validates ({exc})".splitlines()[0]
        ) from None


def is_cell(folder: Path) -> bool:
    """Whether a folder is one point of a stored sweep or one cell of a stored map."""
    return any((folder.parent / f).exists() for f in ("sweep.json", "map.json"))


def is_falsification(folder: Path) -> bool:
    """Whether a folder is a stored falsification (its scenes are checked like a map's cells:
    each scene re-runs one episode per setting, controller, optimizer and run)."""
    path = folder / "meta.json"
    return path.is_file() and read_json(path).get("study") == "falsify"


def run_check(
    root: Path,
    trials: int = 10,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    jobs: int | None = None,
    readme: Path | None = None,
    cell_trials: int | None = None,
) -> list[StudyCheck]:
    """Check every stored study under root, then the generated documents: root/REPORT.md and the
    answer of the README beside root (or `readme`), when that README exists.

    Every study's files and summaries are verified in full; the first `trials` trials of each
    study are re-run, `cell_trials` (default: `trials`) of each sweep point and map cell. The
    base for relative config paths is root's parent.
    """
    from concurrent.futures import ThreadPoolExecutor

    from smfbench.report.readme import REPORT_NAME, document_problems
    from smfbench.studies.emulated import run_emulated
    from smfbench.studies.parallel import run_with_progress, tagged

    root = Path(root)
    base = root.resolve().parent
    per_cell = trials if cell_trials is None else cell_trials
    folders = find_studies(root)
    plans: list[tuple[StudyCheck, Rerun | None]] = []

    emulated: dict[tuple, list[tuple]] = {}  # by environment: the tasks of studies run there

    def tasks():
        """Each study's re-run trials, planned (files and summary verified) as the fan-out asks
        for more work: the workers start on the first study while the rest are verified. A
        study stored on a processor kind this one emulates keeps its tasks for a child process
        with that kind's dispatch (studies/emulated.py), after this fan-out."""
        for f in folders:
            k = per_cell if is_cell(f) or is_falsification(f) else trials
            plans.append(plan_check(f, k, base, _name(root, f)))
            rerun = plans[-1][1]
            if rerun is None:
                continue
            planned = [((len(plans) - 1, 0), rerun.fn, t) for t in rerun.tasks]
            if rerun.causes is not None:
                planned += [((len(plans) - 1, 1), rerun.causes.fn, t) for t in rerun.causes.tasks]
            if rerun.env is not None:
                emulated.setdefault(tuple(sorted(rerun.env.items())), []).extend(planned)
            else:
                yield from planned

    readme = Path(readme) if readme is not None else base / "README.md"
    with ThreadPoolExecutor(1) as pool:  # the generated documents, beside the re-runs
        readme_check = pool.submit(document_problems, readme, root) if readme.is_file() else None
        rows: dict[tuple[int, int], list[dict]] = {}
        for tag, res in run_with_progress(tagged, tasks(), "check", jobs, show=False):
            rows.setdefault(tag, []).extend(res.records)
        for env, group in emulated.items():
            try:
                results = run_emulated(group, dict(env), jobs)
            except ResultsError as exc:  # its studies fail, the others are still checked
                for i in sorted({tag[0] for tag, _, _ in group}):
                    check = plans[i][0]
                    check.problems.append(f"{check.study}: {exc}")
                    plans[i] = (check, None)
                continue
            for tag, res in results:
                rows.setdefault(tag, []).extend(res.records)
        checks = []
        for i, (check, rerun) in enumerate(plans):
            if rerun is not None:
                now = pd.DataFrame(rows.get((i, 0), []))
                check.differences = _compare(check.study, rerun.stored, now, rerun.keys, rtol, atol)
                if check.differences and rerun.machine:
                    check.problems.append(f"{check.study}: {rerun.machine}")
            if rerun is not None and rerun.causes is not None:
                c = rerun.causes
                now = pd.DataFrame(rows.get((i, 1), []))
                found = _compare(f"{check.study}/causes", c.stored, now, c.keys, rtol, atol)
                check.differences += found
            checks.append(check)
        if readme_check is not None:
            try:
                found = readme_check.result()
            except ResultsError as exc:  # a stored file that fails its checksum may not load
                why = f"not checked, the stored results do not load ({exc})"
                found = {doc: [f"{doc}: {why}"] for doc in (root / REPORT_NAME, readme)}
            for doc, problems in found.items():
                checks.append(StudyCheck(str(doc), "document", 0, None, [], problems))
    return checks


def _name(root: Path, folder: Path) -> str:
    """The study folder as the user names it: root joined with its path below root."""
    rel = folder.relative_to(root)
    return str(root / rel) if str(rel) != "." else str(root)


def check_table(checks: list[StudyCheck], max_rows: int = 60):
    """A verdict per study, then every difference (stored vs now) up to max_rows."""
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    verdicts = Table(title="smfbench check: stored results re-run")
    for col in ("study", "kind", "trials", "verdict"):
        verdicts.add_column(col)
    for c in checks:
        verdicts.add_row(c.study, c.kind, str(c.trials_checked), verdict(c))
    problems = [p for c in checks for p in c.problems]
    lines = [Text(f"FAIL {p}", style="red") for p in problems]
    skipped = [c for c in checks if c.not_rerun]
    if skipped:
        lines.append(
            Text(
                f"NOTE {len(skipped)} studies verified but not re-run: {skipped[0].not_rerun}",
                style="yellow",
            )
        )
    kinds: dict[str, int] = {}
    for c in checks:
        if c.rerun_as:
            kinds[c.rerun_as] = kinds.get(c.rerun_as, 0) + 1
    for kind, n in kinds.items():
        lines.append(
            Text(
                f"NOTE {n} studies stored on another processor kind re-run as that kind "
                f"computes: numpy's dispatch and OpenBLAS's kernels of {kind}",
                style="yellow",
            )
        )
    diffs = [d for c in checks for d in c.differences]
    if not diffs:
        return Group(verdicts, *lines)
    table = Table(title=f"differences ({len(diffs)}; showing up to {max_rows})")
    for col in ("study", "row", "column", "stored", "now", "rel. change"):
        table.add_column(col)
    for d in diffs[:max_rows]:
        table.add_row(
            d.study, d.key, d.column, _show(d.stored), _show(d.now), _rel(d.stored, d.now)
        )
    return Group(verdicts, *lines, table)


def verdict(c: StudyCheck) -> str:
    """`ok`, or what failed: problems (integrity, consistency), stale config, differences."""
    if c.ok:
        if c.not_rerun:
            return "ok (not re-run: another processor kind)"
        return f"ok (re-run as {c.rerun_as.split(' (')[0]})" if c.rerun_as else "ok"
    parts = []
    if c.problems:
        parts.append(f"{len(c.problems)} problems (listed below)")
    if c.stale:
        parts.append(f"stale: {c.stale}")
    if c.differences:
        parts.append(f"{len(c.differences)} differences")
    return "FAIL: " + "; ".join(parts)


def _show(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _rel(a, b) -> str:
    try:
        a, b = float(a), float(b)
    except (TypeError, ValueError):
        return "-"
    return f"{(b - a) / abs(a):+.2e}" if a else "-"
