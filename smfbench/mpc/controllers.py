"""Controllers: a config's entries resolved (from their presets, config/presets.py) into the
fields the MPC runs with."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from smfbench.config import (
    ControllerSpec,
    NavigationConfig,
    SMFParams,
    UKFParams,
    merged_params,
)
from smfbench.config.presets import preset, preset_names
from smfbench.sets import Zonotope


@dataclass(frozen=True)
class Controller:
    """A fully resolved controller: which estimator feeds the MPC and how it tightens."""

    name: str
    estimator: str  # "smf" | "ukf" | an smfbench.estimators plugin
    margin: str  # "support" | "sigma" | "constant" | "tube" | "none"
    risk: bool
    propagation: str = "frozen"  # "frozen" | "open_loop"
    kappa_sigma: float = 2.0
    margin_constant: float | None = None  # None: the norm of the measurement position bound
    risk_weight: float = 1.0
    risk_gamma: float = 1.0
    risk_eps: float = 0.05
    margin_scale: float = 1.0  # multiplies the margin (support value, k sigma, the constant)
    safety: str = "none"  # "none" | "backup": the predictive safety filter (mpc/safety.py)
    workspace_constraint: bool = False  # the workspace edges as MPC constraints
    replan: bool = False  # the reference re-planned when blocked (docs/tube.md)
    smf: SMFParams | None = None  # the study's smf: section with this controller's overrides
    ukf: UKFParams | None = None  # the study's ukf: section with this controller's overrides


def resolve(entry: str | ControllerSpec, cfg: NavigationConfig) -> Controller:
    """Fill a controller entry of the config from its preset (a bare name must be a preset)."""
    from smfbench.errors import ConfigError

    if isinstance(entry, str):
        where = f"controllers.{entry}"
        values = preset(entry, where)
        if values is None:
            raise ConfigError(
                f"controllers: unknown controller {entry!r}; presets are "
                f"{', '.join(preset_names())} (or give a mapping with name, estimator, margin, "
                "risk)"
            )
        values = dict(values, name=entry)
    else:
        index = next((i for i, c in enumerate(cfg.controllers) if c is entry), None)
        where = f"controllers[{index}]" if index is not None else f"controllers.{entry.name}"
        name = entry.preset or entry.name
        found = preset(name, f"{where}.preset" if entry.preset else where)
        if entry.preset and found is None:
            raise ConfigError(
                f"{where}.preset: unknown preset {entry.preset!r}; presets are "
                f"{', '.join(preset_names())}"
            )
        values = dict(found or {}, name=entry.name)
        for f in fields(Controller):
            v = getattr(entry, f.name, None)
            if v is not None and f.name not in ("smf", "ukf"):
                values[f.name] = v
        for key in ("smf", "ukf"):  # the entry's overrides go on top of the preset's
            if getattr(entry, key):
                values[key] = {**values.get(key, {}), **getattr(entry, key)}
        missing = [k for k in ("estimator", "margin", "risk") if k not in values]
        if missing:
            raise ConfigError(
                f"controllers.{entry.name}: needs {', '.join(missing)} (or a preset to take from)"
            )
    from smfbench.estimators import registry

    if values["estimator"] not in registry.BUILTIN:
        registry.plugin(values["estimator"], f"{where}.estimator")  # installed and well-typed
    try:
        values["smf"] = merged_params(cfg.smf, values.get("smf"), f"{where}.smf")
        values["ukf"] = merged_params(cfg.ukf, values.get("ukf"), f"{where}.ukf")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    values.setdefault("margin_scale", cfg.mpc.margin_scale)
    values.setdefault("workspace_constraint", cfg.mpc.workspace_constraint)
    if values["margin"] == "tube":
        kind = registry.set_kind(values["estimator"], values["smf"].representation)
        if kind != Zonotope.kind:
            raise ConfigError(
                f"{where}: margin tube needs a zonotopic set estimator (smf with "
                f"smf.representation: zonotope); {values['estimator']!r} gives a {kind}"
            )
    uses_sqp = values["margin"] == "tube" or values["workspace_constraint"]
    if uses_sqp and cfg.mpc.solver != "sqp":
        raise ConfigError(
            f"{where}: margin tube and workspace_constraint need mpc.solver sqp "
            f"(got {cfg.mpc.solver})"
        )
    ctrl = Controller(**values)
    if ctrl.margin == "constant" and ctrl.margin_constant is None:
        bx, by = cfg.noise.measurement.bound[:2]
        ctrl = Controller(**{**ctrl.__dict__, "margin_constant": math.hypot(bx, by)})
    return ctrl


def resolve_all(cfg: NavigationConfig, only: list[str] | None = None) -> list[Controller]:
    """Every controller of the config, optionally only those named."""
    ctrls = [resolve(e, cfg) for e in cfg.controllers]
    if only:
        names = {c.name for c in ctrls}
        unknown = [n for n in only if n not in names]
        if unknown:
            from smfbench.errors import ConfigError

            raise ConfigError(
                f"--controllers: {', '.join(unknown)} not in the config "
                f"({', '.join(sorted(names))})"
            )
        ctrls = [c for c in ctrls if c.name in only]
    return ctrls
