"""`smfbench frontier`: every controller at every margin scale on the same paired trials.

A frontier is a map whose rows (y) are `mpc.margin_scale` and whose columns (x) are the settings
(any other key, by default the config's own measurement-noise type). map.json carries a
`frontier` entry: the collision budgets and how trials split into tuning and held-out ones.
"""

from __future__ import annotations

import math
from pathlib import Path

import yaml

from smfbench.config import load_navigation
from smfbench.errors import ConfigError

SCALE_KEY = "mpc.margin_scale"
DEFAULT_SCALES = (0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
DEFAULT_BUDGETS = (0.01, 0.05)
SPLIT = "parity"  # even trial indices tune, odd ones are held out (report/frontier.py)


def _numbers(text: str, flag: str) -> list[float]:
    """`a,b,c` -> floats, each finite, with errors naming the flag."""
    out = []
    for item in (s.strip() for s in str(text).split(",")):
        try:
            v = yaml.safe_load(item) if item else None
        except yaml.YAMLError:
            v = None
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"{flag}: {item!r} is not a number (expected e.g. {flag} 0.5,1,2)")
        out.append(float(v))
    if len(set(out)) != len(out):
        raise ConfigError(f"{flag}: a value appears twice ({text})")
    return out


def parse_scales(text: str) -> list[float]:
    """The margin scales of `--scale`: positive numbers, each once."""
    scales = _numbers(text, "--scale")
    bad = [s for s in scales if s <= 0]
    if bad:
        raise ConfigError(f"--scale: every scale must be positive (got {bad[0]:g})")
    return scales


def parse_budgets(text: str) -> list[float]:
    """The collision budgets of `--budget`: shares in [0, 1), each once."""
    budgets = _numbers(text, "--budget")
    bad = [b for b in budgets if not 0 <= b < 1]
    if bad:
        raise ConfigError(f"--budget: a budget is a collision rate in [0, 1) (got {bad[0]:g})")
    return budgets


def frontier_spec(budgets: list[float]) -> dict:
    """The `frontier` entry of map.json."""
    return {"budgets": list(budgets), "split": SPLIT, "scale_key": SCALE_KEY}


def run_frontier(
    config: Path,
    scales: list[float],
    x_item: str | None = None,
    budgets: list[float] | None = None,
    out_dir: Path | None = None,
    jobs: int | None = None,
    trials: int | None = None,
    resume: bool = False,
    backend: str = "loky",
    show_progress: bool = True,
    extra: list[str] | None = None,
) -> Path:
    """Run the frontier grid (settings x scales) as one map; return its folder."""
    from smfbench.studies.map import run_map, study_kind

    if study_kind(config) == "filter":
        raise ConfigError(f"{config}: a frontier needs a navigation config (this one has phases)")
    cfg = load_navigation(config, list(extra or []))
    if x_item is None:
        x_item = f"noise.measurement.type={cfg.noise.measurement.type}"
    if x_item.partition("=")[0].strip() == SCALE_KEY:
        raise ConfigError(f"--x: {SCALE_KEY} is the frontier's own axis (--scale)")
    y_item = f"{SCALE_KEY}=" + ",".join(f"{s:g}" for s in scales)
    out_dir = Path(out_dir) if out_dir else Path("results") / f"frontier_{cfg.name}"
    return run_map(
        config,
        x_item,
        y_item,
        out_dir,
        jobs,
        trials,
        resume,
        backend,
        show_progress,
        extra,
        spec_extra={"frontier": frontier_spec(list(budgets or DEFAULT_BUDGETS))},
        resume_hint=f"smfbench frontier {config} --scale ... --out {out_dir} --resume",
    )
