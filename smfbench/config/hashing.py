"""The config hash a stored study is keyed by: SHA-256 of the canonical config, with the keys
added after results were stored left out while at their default."""

from __future__ import annotations

import hashlib
import json
from typing import Any

from pydantic import BaseModel

from smfbench.config.presets import builtin_safety
from smfbench.config.schema import DEFAULT_MOTION_BOUND

# Keys added after results were stored: left out of the hash while at their default, so a config
# that does not use them hashes as before. (section the key sits in, key) -> default.
HASH_NEUTRAL: dict[tuple[str, str], Any] = {
    ("smf", "outliers"): "reset",
    ("smf", "omne_window"): 5,
    ("smf", "representation"): "ellipsoid",
    ("smf", "zonotope_order"): 4.0,
    ("smf", "zonotope_reduction"): "girard",
    ("smf", "zonotope_strip"): "hull",
    ("ukf", "noise"): "exact",
    ("ukf", "noise_scale"): 1.0,
    ("ukf", "gate"): "none",
    ("ukf", "gate_prob"): 0.999,
    ("process", "bias_fraction"): 0.8,
    ("process", "correlation_time_s"): 2.0,
    ("measurement", "bias_fraction"): 0.8,
    ("measurement", "correlation_time_s"): 2.0,
    ("process", "file"): None,
    ("measurement", "file"): None,
    ("process", "model"): "additive",
    ("process", "motion_bound"): list(DEFAULT_MOTION_BOUND),
    ("measurement", "model"): "additive",
    ("measurement", "motion_bound"): list(DEFAULT_MOTION_BOUND),
    ("controllers", "smf"): None,
    ("controllers", "ukf"): None,
    ("controllers", "margin_scale"): None,
    ("mpc", "margin_scale"): 1.0,
    ("controllers", "safety"): None,
    ("", "process_type"): None,
    ("", "filters"): ["smf", "ukf"],
    ("scene", "generator"): None,
    ("mpc", "workspace_constraint"): False,
    ("mpc", "tube_stages"): 5,
    ("mpc", "replan_after_s"): 2.0,
    ("mpc", "crawl_speed"): 0.1,
    ("controllers", "workspace_constraint"): None,
    ("controllers", "replan"): None,
}


def _drop_neutral(data: Any, section: str = "") -> Any:
    """The dumped config without the HASH_NEUTRAL keys that hold their default."""
    if isinstance(data, list):
        return [_drop_neutral(v, section) for v in data]
    if not isinstance(data, dict):
        return data
    out = {}
    for k, v in data.items():
        key = (section, k)
        if key in HASH_NEUTRAL and v == HASH_NEUTRAL[key]:
            continue
        out[k] = _drop_neutral(v, k)
    return out


def _uses_safety_filter(data: dict) -> bool:
    """Whether a dumped navigation config has a controller behind the safety filter."""
    return any(builtin_safety(c) == "backup" for c in data.get("controllers") or [])


def config_hash(cfg: BaseModel) -> str:
    """SHA-256 of the canonical config, excluding `trials` (trial i never depends on the count).

    The `safety:` block counts only when a controller uses the safety filter (it cannot change
    anything else); otherwise it is left out, as before the filter existed."""
    dumped = cfg.model_dump(mode="json", exclude={"trials"})
    safety = dumped.pop("safety", None)
    data = _drop_neutral(dumped)
    if safety is not None and _uses_safety_filter(dumped):
        data["safety"] = safety
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]
