"""`smfbench frontier --certify`: collision budgets certified by an anytime-valid rule, trials
spent only on the (setting, controller, scale) points still open (DESIGN.md 16,
docs/statistics.md).

Three seed streams, so that no trial serves two purposes:
- `order/`: a frontier (a map, `order_trials` trials, the config's own seed) that fixes each
  controller's testing order, most cautious first (Learn-then-Test);
- `sequential/`: per (setting, controller) its scales in that order, one at a time, in blocks
  of trials 0..cap-1 of the test stream; a point stops when certified, when its evidence says
  rate > budget, or at the cap; the chain stops at its first point not certified. Block b of
  every point is the same trial indices (common random numbers, pairing kept);
- `confirm/`: per setting, each controller at its chosen scale on fresh trials (a third
  stream), paired across controllers.
Every trial is a part file first (resume after a crash, Ctrl-C or kill); certify.json holds the
design, the testing orders, every point's decision and trials, the choices and the trials spent.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from smfbench.analysis.certify import (
    BLOCK,
    CAP,
    CERTIFIED,
    OPEN,
    block_ends,
    caution_order,
    decide,
    fixed_sequence,
    trials_needed,
)
from smfbench.config import config_hash, load_navigation
from smfbench.errors import ConfigError, ResultsError, StudyInterrupted
from smfbench.store.invocations import earlier_wall_time, timed_invocation
from smfbench.store.lock import folder_lock
from smfbench.store.results import (
    check_writable,
    cpu,
    file_checksums,
    other_arithmetic,
    read_json,
    read_parquet,
    write_json,
    write_parquet,
)
from smfbench.studies.axes import Cell, dump_value, map_cells, parse_axis
from smfbench.studies.grid import SCALE_KEY, frontier_spec, run_cells, run_map, scale_axis
from smfbench.studies.kinds import NAVIGATION
from smfbench.studies.options import RunOptions
from smfbench.studies.parallel import resolve_jobs, run_with_progress

CERTIFY_FILE = "certify.json"
ORDER, SEQUENTIAL, CONFIRM = "order", "sequential", "confirm"
TEST_STREAM, CONFIRM_STREAM = 1, 2
EVENTS = ("collision", "error")  # a trial that raised cannot count as safe


@dataclass(frozen=True)
class Design:
    """A certified frontier's statistical design (validated by `design`)."""

    budget: float
    alpha: float = 0.05
    cap: int = CAP
    block: int = BLOCK
    order_trials: int = 50
    confirm_trials: int = 299


def design(
    budgets: list[float],
    alpha: float = 0.05,
    cap: int = CAP,
    block: int = BLOCK,
    order_trials: int = 50,
    confirm_trials: int | None = None,
) -> Design:
    """The design of `--certify` from its options; ConfigError naming the option."""
    if len(budgets) != 1:
        raise ConfigError(f"--budget: --certify takes one budget (got {len(budgets)})")
    b = float(budgets[0])
    if not 0.0 < b < 1.0:
        raise ConfigError(f"--budget: a certified budget is a collision rate in (0, 1) (got {b:g})")
    if not 0.0 < alpha < 1.0:
        raise ConfigError(f"--alpha: the error level lies in (0, 1) (got {alpha:g})")
    if block < 1:
        raise ConfigError(f"--block: a block is at least 1 trial (got {block})")
    if cap < block:
        raise ConfigError(f"--cap: the cap ({cap}) must be at least one block (--block {block})")
    if order_trials < 1:
        raise ConfigError(f"--order-trials: at least 1 trial (got {order_trials})")
    need = trials_needed(0, b, alpha)
    confirm = need if confirm_trials is None else int(confirm_trials)
    if confirm < need:
        raise ConfigError(
            f"--confirm-trials: {confirm} trials cannot bound a rate at {100 * b:g}% "
            f"(0 collisions need {need})"
        )
    return Design(b, float(alpha), int(cap), int(block), int(order_trials), confirm)


def stream_seed(seed: int, stream: int) -> int:
    """The seed of stream `stream` (1 test, 2 confirmation) derived from the config's seed."""
    return int(np.random.SeedSequence([seed, stream]).generate_state(1, dtype=np.uint32)[0])


@dataclass
class Chain:
    """One (setting, controller): its scales in testing order and where the test is."""

    ix: int
    controller: str
    order: list[float]
    pos: int = 0
    done: bool = False
    results: dict[float, dict] = field(default_factory=dict)


def _events(rec: dict) -> bool:
    return str(rec.get("outcome")) in EVENTS


def advance(chain: Chain, recs: dict[float, dict[int, dict]], d: Design) -> list[int]:
    """Move the chain on through the stored trials; the trials its open point needs next
    ([] once the chain is done). `recs`: scale -> trial -> record of this chain's controller."""
    ends = block_ends(d.block, d.cap)
    while not chain.done:
        scale = chain.order[chain.pos]
        got = recs.get(scale, {})
        prev, decision = 0, None
        for end in ends:
            missing = [i for i in range(prev, end) if i not in got]
            if missing:
                return missing
            k = sum(_events(got[i]) for i in range(end))
            outcome = decide(k, end, d.budget, d.alpha, d.cap)
            if outcome != OPEN or end == ends[-1]:
                arrivals = sum(bool(got[i].get("success")) for i in range(end))
                decision = {"decision": outcome, "trials": end, "collisions": k}
                decision["arrivals"] = arrivals
                break
            prev = end
        chain.results[scale] = decision
        chain.pos += 1
        chain.done = decision["decision"] != CERTIFIED or chain.pos == len(chain.order)
    return []


def choose(chain: Chain) -> float | None:
    """Among the scales Learn-then-Test certifies (the certified prefix of the order), the one
    with the most arrivals on its test trials (ties: fewer collisions, then the larger scale)."""
    outcomes = {s: r["decision"] for s, r in chain.results.items()}
    ok = fixed_sequence(chain.order, outcomes)
    if not ok:
        return None
    rate = {s: chain.results[s]["arrivals"] / chain.results[s]["trials"] for s in ok}
    col = {s: chain.results[s]["collisions"] / chain.results[s]["trials"] for s in ok}
    return max(ok, key=lambda s: (rate[s], -col[s], s))


def _point_trial(k: int, cfg, ctrls, trial: int):
    """One trial of one cell for the controllers whose point there is open (tagged with k)."""
    from smfbench.studies.runner import run_trial

    return k, run_trial(cfg, ctrls, trial, False)


def _part_path(folder: Path, ctrl: str, trial: int) -> Path:
    return folder / "parts" / ctrl / f"t_{trial:07d}.parquet"


def _load_stored(folder: Path) -> dict[str, dict[int, dict]]:
    """controller -> trial -> record of one sequential cell (its merged table or its parts)."""
    out: dict[str, dict[int, dict]] = {}
    frames = []
    if (folder / "trials.parquet").exists():
        frames.append(read_parquet(folder / "trials.parquet"))
    frames += [read_parquet(p) for p in sorted((folder / "parts").glob("*/t_*.parquet"))]
    for df in frames:
        for rec in df.to_dict(orient="records"):
            out.setdefault(str(rec["controller"]), {})[int(rec["trial"])] = rec
    return out


def _controllers_entry(cfg, chosen: dict[str, float]) -> list[dict]:
    """The config's controllers that have a chosen scale, each with its own margin_scale."""
    out = []
    for entry in cfg.controllers:
        spec = {"name": entry} if isinstance(entry, str) else entry.model_dump(exclude_none=True)
        if spec["name"] in chosen:
            out.append({**spec, "margin_scale": chosen[spec["name"]]})
    return out


def run_certified(
    config: Path,
    scales: list[float],
    d: Design,
    x_item: str | None = None,
    out_dir: Path | None = None,
    opts: RunOptions | None = None,
) -> Path:
    """Order, sequential test and confirmation of a certified frontier; return its folder
    (opts.trials is not used: the design decides the trials)."""
    from smfbench.studies.runner import check_study

    opts = opts or RunOptions()
    extra = list(opts.overrides)
    cfg0 = load_navigation(config, extra)
    if x_item is None:
        x_item = f"noise.measurement.type={cfg0.noise.measurement.type}"
    x = parse_axis(x_item, "--x")
    if x[0] == SCALE_KEY:
        raise ConfigError(f"--x: {SCALE_KEY} is the frontier's own axis (--scale)")
    y = parse_axis(scale_axis(scales), "--scale")
    cells = map_cells(x, y)
    test_seed = stream_seed(cfg0.seed, TEST_STREAM)
    confirm_seed = stream_seed(cfg0.seed, CONFIRM_STREAM)
    cfgs = [
        load_navigation(
            config,
            extra
            + [f"{x[0]}={dump_value(c.x)}", f"{SCALE_KEY}={dump_value(c.y)}"]
            + [f"seed={test_seed}", f"trials={d.cap}"],
        )
        for c in cells
    ]
    for cfg in cfgs:  # everything knowable before the first trial, before anything is written
        check_study(cfg, None, str(config))
    out_dir = Path(out_dir) if out_dir else Path("results") / f"frontier_{cfg0.name}_certified"
    spec = {
        "study": "certified_frontier",
        "config_path": str(config),
        "overrides": extra,
        "design": asdict(d),
        "x": {"key": x[0], "values": x[1]},
        "scales": [float(s) for s in scales],
        "controllers": [c.name for c in _resolve(cfgs[0])],
        "seeds": {"order": cfg0.seed, "test": test_seed, "confirm": confirm_seed},
        "config_hashes": [config_hash(cfg) for cfg in cfgs],
        "cells": [{"name": c.name, "ix": c.ix, "iy": c.iy, "x": c.x, "y": c.y} for c in cells],
        "cpu": cpu(),  # the arithmetic the trials compute with (a resume's, the check's re-run)
    }
    hint = f"smfbench frontier {config} --certify ... --out {out_dir} --resume"
    with folder_lock(out_dir):
        check_writable(out_dir)
        earlier = earlier_wall_time(_check_resume(out_dir, spec, opts.resume))
        run = _Run(config, spec, cells, cfgs, d, out_dir, opts, hint)
        with timed_invocation(spec, earlier, out_dir / CERTIFY_FILE) as invocation:
            run.order(x_item, scales)
            run.sequential()
            run.confirm(x)
        spec.update(run.summary())
        spec.update({**invocation.times(), "jobs": resolve_jobs(opts.jobs)})
        spec["backend"] = opts.backend
        names = [f"{SEQUENTIAL}/{c.name}/trials.parquet" for c in cells]
        spec["files"] = file_checksums(out_dir, names)
        write_json(spec, out_dir / CERTIFY_FILE)
    return out_dir


def _resolve(cfg):
    from smfbench.mpc.controllers import resolve_all

    return resolve_all(cfg, None)


def _check_resume(out_dir: Path, spec: dict, resume: bool) -> dict:
    """A resume continues only the same design on the same configs (else ResultsError); the
    block alone may change, since trial i of the test stream does not depend on it: the stored
    trials are replayed through the new looks. Return the stored certify.json ({} if none)."""
    path = out_dir / CERTIFY_FILE
    if not (resume and path.exists()):
        import shutil

        for sub in (SEQUENTIAL, CONFIRM):
            shutil.rmtree(out_dir / sub, ignore_errors=True)
        return {}
    old = read_json(path)
    why = other_arithmetic(old.get("cpu"), "run without --resume")
    if why is not None:
        raise ResultsError(f"{path}: the stored trials were {why}")
    keys = ("design", "x", "scales", "controllers", "seeds", "config_hashes")
    changed = [k for k in keys if _without_block(old.get(k), k) != _without_block(spec[k], k)]
    if changed:
        raise ResultsError(
            f"{path}: the stored certified frontier has another {', '.join(changed)}; refusing "
            f"to mix them (run without --resume to start over)"
        )
    return old


def _without_block(value, key: str):
    """A stored field as a resume compares it: the design without its block."""
    if key == "design" and isinstance(value, dict):
        return {k: v for k, v in value.items() if k != "block"}
    return value


class _Run:
    """The three stages of a certified frontier, sharing the design and the folders."""

    def __init__(self, config, spec, cells, cfgs, d: Design, out_dir, opts: RunOptions, hint):
        self.config, self.spec, self.cells, self.cfgs, self.d = config, spec, cells, cfgs, d
        self.out_dir, self.opts, self.hint = out_dir, opts, hint
        self.chains: list[Chain] = []
        self.confirmed: dict[int, dict[str, float]] = {}

    def order(self, x_item: str, scales) -> None:
        """The ordering frontier (a map under order/), then every chain's testing order."""
        folder = self.out_dir / ORDER
        run_map(
            self.config,
            x_item,
            scale_axis(scales),
            folder,
            replace(self.opts, trials=self.d.order_trials),
            spec_extra={"frontier": frontier_spec([self.d.budget])},
            resume_hint=self.hint,
        )
        counts: dict[tuple[int, str], dict[float, int]] = {}
        for c in self.cells:
            t = read_parquet(folder / c.name / "trials.parquet")
            for ctrl, g in t.groupby("controller", sort=False):
                n_events = int(g["outcome"].isin(EVENTS).sum())
                counts.setdefault((c.ix, str(ctrl)), {})[float(c.y)] = n_events
        for ix in sorted({c.ix for c in self.cells}):
            for ctrl in self.spec["controllers"]:
                got = counts[(ix, ctrl)]
                order = caution_order(list(got), list(got.values()))
                self.chains.append(Chain(ix, ctrl, order))
        self.order_counts = counts

    def _cell_index(self, ix: int, scale: float) -> int:
        return next(k for k, c in enumerate(self.cells) if c.ix == ix and float(c.y) == scale)

    def sequential(self) -> None:
        """Rounds of blocks for the open points until every chain is done."""
        folders = [self.out_dir / SEQUENTIAL / c.name for c in self.cells]
        stored = [_load_stored(f) for f in folders]
        ctrls = [{c.name: c for c in _resolve(cfg)} for cfg in self.cfgs]
        rounds = 0
        while True:
            need: dict[tuple[int, int], list[str]] = {}
            for ch in self.chains:
                recs = {
                    s: stored[self._cell_index(ch.ix, s)].get(ch.controller, {}) for s in ch.order
                }
                for i in advance(ch, recs, self.d):
                    k = self._cell_index(ch.ix, ch.order[ch.pos])
                    need.setdefault((k, i), []).append(ch.controller)
            if not need:
                break
            rounds += 1
            tasks = [
                (k, self.cfgs[k], [ctrls[k][n] for n in names], i)
                for (k, i), names in sorted(need.items())
            ]
            open_points = len({(k, n) for (k, _), names in need.items() for n in names})

            def store(result) -> None:
                k, res = result
                import pandas as pd

                for rec in res.records:
                    path = _part_path(folders[k], str(rec["controller"]), res.trial)
                    path.parent.mkdir(parents=True, exist_ok=True)
                    write_parquet(pd.DataFrame([rec]), path, ["controller", "trial"])
                    stored[k].setdefault(str(rec["controller"]), {})[res.trial] = rec

            label = f"certify {self.out_dir.name}: round {rounds}, {open_points} open points"
            try:
                o = self.opts
                run_with_progress(_point_trial, tasks, label, o.jobs, o.backend, o.progress, store)
            except KeyboardInterrupt:
                done = sum(len(v) for s in stored for v in s.values())
                raise StudyInterrupted(
                    f"interrupted: {done} point trials of the certified frontier are stored "
                    f"under {self.out_dir / SEQUENTIAL}; continue with `{self.hint}`"
                ) from None
        used = self._trials_used()
        for k, (folder, recs) in enumerate(zip(folders, stored, strict=True)):
            _merge(folder, recs, used.get(k, {}))

    def _trials_used(self) -> dict[int, dict[str, int]]:
        """cell -> controller -> the test trials its decision there used (0..n-1)."""
        used: dict[int, dict[str, int]] = {}
        for ch in self.chains:
            for s, r in ch.results.items():
                used.setdefault(self._cell_index(ch.ix, s), {})[ch.controller] = r["trials"]
        return used

    def rounds(self) -> int:
        """The rounds a run from scratch takes: each round runs one block of every chain's open
        point, so a chain takes a round per block of each point it tests."""
        b = self.d.block
        return max(
            (sum(-(-r["trials"] // b) for r in ch.results.values()) for ch in self.chains),
            default=0,
        )

    def confirm(self, x) -> None:
        """Each setting's chosen points on fresh trials (a third seed stream), paired."""
        extra = list(self.opts.overrides)
        seed = self.spec["seeds"]["confirm"]
        cells, cfgs, overrides = [], [], []
        for ix, value in enumerate(x[1]):
            chosen = {ch.controller: choose(ch) for ch in self.chains if ch.ix == ix}
            chosen = {c: s for c, s in chosen.items() if s is not None}
            self.confirmed[ix] = chosen
            if not chosen:
                continue
            ctrl = _controllers_entry(self.cfgs[0], chosen)
            ov = extra + [f"{x[0]}={dump_value(value)}", f"seed={seed}"]
            ov += [f"trials={self.d.confirm_trials}", f"controllers={dump_value(ctrl)}"]
            name = map_cells((x[0], [value]), ("seed", [seed]))[0].name
            cells.append(Cell(name, ix, 0, value, seed))
            cfgs.append(load_navigation(self.config, ov))
            overrides.append(ov)
        if not cells:
            return
        folder = self.out_dir / CONFIRM
        folder.mkdir(parents=True, exist_ok=True)
        planned = list(zip(cells, cfgs, overrides, strict=True))
        run_cells(self.config, NAVIGATION, planned, folder, self.opts, self.hint)
        self.confirm_cells = {c.ix: c.name for c in cells}

    def summary(self) -> dict:
        """What certify.json records of the run: orders, points, choices, trials spent."""
        d = self.d
        points = []
        for ch in self.chains:
            for rank, s in enumerate(ch.order):
                r = ch.results.get(s)
                points.append(
                    {
                        "ix": ch.ix,
                        "controller": ch.controller,
                        "scale": s,
                        "rank": rank,
                        "order_collisions": self.order_counts[(ch.ix, ch.controller)][s],
                        "decision": r["decision"] if r else "not tested",
                        "trials": r["trials"] if r else 0,
                        "collisions": r["collisions"] if r else 0,
                        "arrivals": r["arrivals"] if r else 0,
                    }
                )
        spent = sum(p["trials"] for p in points)
        fixed_n = trials_needed(0, d.budget, d.alpha)
        confirm_cells = getattr(self, "confirm_cells", {})
        chosen = [
            {"ix": ix, "controller": c, "scale": s, "confirm_dir": confirm_cells[ix]}
            for ix, got in self.confirmed.items()
            for c, s in got.items()
        ]
        n_confirm = sum(d.confirm_trials for _ in chosen)
        return {
            "order_collisions_file": f"{ORDER}/map.json",
            "points": points,
            "chosen": chosen,
            "rounds": self.rounds(),
            "trials": {
                "sequential": spent,
                "fixed_design_per_point": fixed_n,
                "fixed_design": fixed_n * len(points),
                "cap_design": d.cap * len(points),
                "saving": 1.0 - spent / (fixed_n * len(points)) if points else math.nan,
                "order": d.order_trials * len(points),
                "confirm": n_confirm,
            },
        }


def _merge(folder: Path, recs: dict[str, dict[int, dict]], used: dict[str, int]) -> None:
    """One sequential cell's records as trials.parquet (sorted), then its parts dropped. Only the
    trials a decision used are kept (`used`: controller -> n): a resume with a finer block
    stops some points earlier than the stored trials reach, and the table is what a run from
    scratch would store."""
    import shutil

    import pandas as pd

    rows = [
        r for ctrl, by_trial in recs.items() for i, r in by_trial.items() if i < used.get(ctrl, 0)
    ]
    folder.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(rows) if rows else pd.DataFrame({"controller": [], "trial": []})
    write_parquet(df, folder / "trials.parquet", ["controller", "trial"])
    shutil.rmtree(folder / "parts", ignore_errors=True)
