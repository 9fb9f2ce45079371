"""`smfbench check` of a stored certified frontier (`frontier --certify`): the checksums of its
sequential tables, every decision of certify.json recomputed from them, and the first trials of
every sequential cell re-run. Its order/ map and confirm/ studies are ordinary studies that
check finds and checks on its own."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from smfbench.config import config_hash, load_navigation
from smfbench.errors import ConfigError, ResultsError
from smfbench.store.results import machine_note, read_json, read_parquet, sha256_file
from smfbench.studies.axes import dump_value
from smfbench.studies.certify import (
    CERTIFY_FILE,
    SCALE_KEY,
    SEQUENTIAL,
    Chain,
    Design,
    advance,
)
from smfbench.studies.check_processor import processor_env
from smfbench.studies.check_verdicts import Rerun, StudyCheck


def _certified_trial(cell: str, cfg, ctrls, trial: int):
    """run_trial's records for one sequential cell, each tagged with the cell."""
    from smfbench.studies.runner import run_trial

    res = run_trial(cfg, ctrls, trial, False)
    res.records = [{**r, "cell": cell} for r in res.records]
    return res


def replay_points(spec: dict, tables: dict[str, pd.DataFrame]) -> list[dict]:
    """certify.json's points recomputed from the stored sequential tables (cell name -> trials):
    every chain replayed through the same decisions in its stored order."""
    d = Design(**spec["design"])
    cells = {(int(c["ix"]), float(c["y"])): str(c["name"]) for c in spec["cells"]}
    by_chain: dict[tuple[int, str], list[dict]] = {}
    for p in spec["points"]:
        by_chain.setdefault((int(p["ix"]), str(p["controller"])), []).append(p)
    out = []
    for (ix, ctrl), pts in by_chain.items():
        order = [float(p["scale"]) for p in sorted(pts, key=lambda p: p["rank"])]
        recs = {}
        for s in order:
            t = tables[cells[(ix, s)]]
            g = t[t["controller"] == ctrl]
            recs[s] = {int(r["trial"]): r for r in g.to_dict(orient="records")}
        chain = Chain(ix, ctrl, order)
        missing = advance(chain, recs, d)
        for s in order:
            r = chain.results.get(s)
            out.append(
                {
                    "ix": ix,
                    "controller": ctrl,
                    "scale": s,
                    "missing": bool(missing),
                    "decision": r["decision"] if r else "not tested",
                    "trials": r["trials"] if r else 0,
                    "collisions": r["collisions"] if r else 0,
                    "arrivals": r["arrivals"] if r else 0,
                }
            )
    return out


def plan_certified(folder: Path, trials: int, base: Path, name: str):
    """(StudyCheck, Rerun or None) of one certified frontier."""
    from smfbench.mpc.controllers import resolve_all
    from smfbench.studies.runner import run_trial  # noqa: F401 - the workers' import, early

    spec = read_json(folder / CERTIFY_FILE)
    problems = []
    files = spec.get("files") or {}
    names = [f"{SEQUENTIAL}/{c['name']}/trials.parquet" for c in spec.get("cells", [])]
    for rel in names:
        if rel not in files:
            problems.append(f"{name}/{rel}: not covered by a checksum in {CERTIFY_FILE}")
        elif not (folder / rel).is_file():
            problems.append(f"{name}/{rel}: missing (its checksum is in {CERTIFY_FILE})")
        elif sha256_file(folder / rel) != files[rel]:
            problems.append(f"{name}/{rel}: edited or truncated (SHA-256 differs)")
    if problems or "points" not in spec:
        problems = problems or [f"{name}: unfinished certified frontier (--resume)"]
        return StudyCheck(name, "certified", 0, None, [], problems), None
    tables = {
        str(c["name"]): read_parquet(folder / SEQUENTIAL / str(c["name"]) / "trials.parquet")
        for c in spec["cells"]
    }
    stored_points = {(int(p["ix"]), p["controller"], float(p["scale"])): p for p in spec["points"]}
    for p in replay_points(spec, tables):
        s = stored_points[(p["ix"], p["controller"], p["scale"])]
        keys = ("decision", "trials", "collisions", "arrivals")
        if p["missing"] or any(p[k] != s[k] for k in keys):
            problems.append(
                f"{name}: {p['controller']} at scale {p['scale']:g} (setting {p['ix']}): "
                f"certify.json says {[s[k] for k in keys]}, its stored trials give "
                f"{[p[k] for k in keys]}"
            )
    k = min(trials, int(spec["design"]["block"]))
    stale = None
    tasks, stored = [], []
    x_key = spec["x"]["key"]
    for c, want in zip(spec["cells"], spec["config_hashes"], strict=True):
        ov = list(spec.get("overrides") or [])
        ov += [f"{x_key}={dump_value(c['x'])}", f"{SCALE_KEY}={dump_value(c['y'])}"]
        ov += [f"seed={spec['seeds']['test']}", f"trials={spec['design']['cap']}"]
        try:
            cfg = load_navigation(base / spec["config_path"], ov)
        except ConfigError as exc:
            raise ResultsError(
                f"{folder / CERTIFY_FILE}: its config no longer loads ({exc})"
            ) from None
        if config_hash(cfg) != want:
            stale = f"{spec['config_path']} changed since the run (config hash differs)"
            continue
        t = tables[str(c["name"])]
        t = t[t["trial"] < k]
        if t.empty or k == 0:
            continue
        ctrls = resolve_all(cfg, sorted(t["controller"].unique()))
        tasks += [(str(c["name"]), cfg, ctrls, i) for i in sorted(t["trial"].unique())]
        stored.append(t.assign(cell=str(c["name"])))
    check = StudyCheck(name, "certified", k, stale, [], problems)
    if not tasks:
        return check, None
    meta = {"cpu": spec.get("cpu") or _parts_cpu(folder)}
    rerunnable, env = processor_env(check, meta)
    if not rerunnable:
        return check, None
    table = pd.concat(stored, ignore_index=True)
    rerun = Rerun(_certified_trial, tasks, table, ["cell", "controller", "trial"])
    rerun.machine = machine_note(meta)
    rerun.env = env
    return check, rerun


def _parts_cpu(folder: Path) -> dict | None:
    """The processor kind a certified frontier from before certify.json recorded it ran on:
    its ordering map's, made by the same run (None if none says)."""
    for meta in sorted((folder / "order").glob("*/meta.json")):
        cpu = read_json(meta).get("cpu")
        if isinstance(cpu, dict):
            return cpu
    return None
