"""Stored studies that ran the same trials: a frontier beside another frontier's controllers
(the same config, axis, seed and trial count), a map under motion process noise beside its
twin under additive noise (the same cells but the process model), the key two studies of the
same setting share. Joining and matching only."""

from __future__ import annotations

import json
from dataclasses import replace

import pandas as pd

from smfbench.store.loading import CertifiedData, MapData, value_label


def _cell_key(c) -> tuple[str, float]:
    return (value_label(c.x), float(c.y))


def same_trials(a: MapData, b: MapData) -> bool:
    """Whether frontier b ran other controllers on a's trials: the same config file and x
    axis, b's settings and scales among a's with the same seed and trial count, and no
    controller in both (trial i is then the same scene and noise in both)."""
    if not (a.is_frontier and b.is_frontier) or a.path == b.path:
        return False
    if a.spec.get("config_path") != b.spec.get("config_path") or a.spec["x"] != b.spec["x"]:
        return False
    if set(a.controllers) & set(b.controllers):
        return False
    cells = {_cell_key(c): c for c in a.cells}
    for c in b.cells:
        mine = cells.get(_cell_key(c))
        if mine is None:
            return False
        ca, cb = (x.study.meta.get("config", {}) for x in (mine, c))
        if (ca.get("seed"), ca.get("trials")) != (cb.get("seed"), cb.get("trials")):
            return False
    return True


def joined(a: MapData, b: MapData) -> MapData:
    """Frontier a with b's controllers added to the cells both have (same_trials): one frame of
    trials per cell, the controllers' entries and facts of both."""
    extra = {_cell_key(c): c for c in b.cells}
    cells = []
    for c in a.cells:
        o = extra.get(_cell_key(c))
        if o is None:
            cells.append(c)
            continue
        meta = dict(c.study.meta)
        for key in ("controllers", "controller_facts"):
            meta[key] = list(c.study.meta.get(key) or []) + list(o.study.meta.get(key) or [])
        study = replace(
            c.study,
            meta=meta,
            trials=pd.concat([c.study.trials, o.study.trials], ignore_index=True),
            controllers=[*c.study.controllers, *o.study.controllers],
        )
        cells.append(replace(c, study=study))
    label = f"{a.label} with {b.label}'s controllers (the same trials)"
    return replace(a, cells=cells, label=label)


def _without_controllers(config: dict) -> dict:
    return {k: v for k, v in config.items() if k != "controllers"}


def same_held_out(a: CertifiedData, b: CertifiedData) -> bool:
    """Whether certified frontier b held out a's trials: the same config file, axis, seeds and
    held-out count, no controller in both, and in every setting both confirmed in the same
    config but its controllers (trial i is then the same scene and noise in both)."""
    if a.path == b.path or set(a.spec["controllers"]) & set(b.spec["controllers"]):
        return False
    if any(a.spec.get(k) != b.spec.get(k) for k in ("config_path", "x", "seeds")):
        return False
    if a.spec["design"]["confirm_trials"] != b.spec["design"]["confirm_trials"]:
        return False
    common = set(a.confirm) & set(b.confirm)
    return bool(common) and all(
        _without_controllers(a.confirm[ix].meta.get("config", {}))
        == _without_controllers(b.confirm[ix].meta.get("config", {}))
        for ix in common
    )


def process_model(m: MapData) -> str:
    """The process model of a map's cells (noise.process.model; `additive` where not stored)."""
    for c in m.cells:
        noise = c.study.meta.get("config", {}).get("noise", {})
        return str(noise.get("process", {}).get("model", "additive"))
    return "additive"


def _without_process_model(config: dict) -> dict:
    """A cell's config with the process model and its eps bounds left out."""
    noise = dict(config.get("noise", {}))
    noise["process"] = {
        k: v for k, v in noise.get("process", {}).items() if k not in ("model", "motion_bound")
    }
    return {**config, "noise": noise}


def additive_twin(m: MapData, maps: list[MapData]) -> MapData | None:
    """For a map under `motion`, the stored map that differs from it in the process model only
    (the same axes, every cell's config the same but noise.process.model and motion_bound), so
    that trial i of a cell has the same scene and measurement noise in both; else None."""
    if process_model(m) != "motion":
        return None
    mine = {c.name: _without_process_model(c.study.meta.get("config", {})) for c in m.cells}
    for other in maps:
        if other is m or other.is_frontier or process_model(other) != "additive":
            continue
        if (other.spec["x"], other.spec["y"]) != (m.spec["x"], m.spec["y"]):
            continue
        theirs = {
            c.name: _without_process_model(c.study.meta.get("config", {})) for c in other.cells
        }
        if theirs == mine:
            return other
    return None


def setting_key(meta: dict, label: str, kl: float | None) -> str:
    """Scene, noise and seed of a study (its meta, label and measurement KL): two studies
    sharing them give the same trials; a study without a stored config stands alone."""
    cfg = meta.get("config") or {}
    if not cfg.get("noise"):
        return f"study:{label}"
    keys = [cfg.get(k) for k in ("scene", "noise", "seed", "model", "mpc")]
    return json.dumps([*keys, kl], sort_keys=True)
