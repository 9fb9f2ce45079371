"""Controller presets: a name -> {estimator, margin, risk} and their parameters."""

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


@dataclass(frozen=True)
class Controller:
    """A fully resolved controller: which estimator feeds the MPC and how it tightens."""

    name: str
    estimator: str  # "smf" | "ukf"
    margin: str  # "support" | "sigma" | "constant" | "none"
    risk: bool
    propagation: str = "frozen"  # "frozen" | "open_loop"
    kappa_sigma: float = 2.0
    margin_constant: float | None = None  # None: the norm of the measurement position bound
    risk_weight: float = 1.0
    risk_gamma: float = 1.0
    risk_eps: float = 0.05
    margin_scale: float = 1.0  # multiplies the margin (support value, k sigma, the constant)
    smf: SMFParams | None = None  # the study's smf: section with this controller's overrides
    ukf: UKFParams | None = None  # the study's ukf: section with this controller's overrides


PRESETS: dict[str, dict] = {
    "smf_mpc": dict(estimator="smf", margin="support", risk=True),
    "ukf_mpc": dict(estimator="ukf", margin="sigma", risk=False),
    "r_mpc": dict(estimator="ukf", margin="constant", risk=False),
    # ablations: the same MPC, the estimator told or configured otherwise
    "ukf_mpc_nominal": dict(estimator="ukf", margin="sigma", risk=False, ukf={"noise": "nominal"}),
    "ukf_mpc_gated": dict(estimator="ukf", margin="sigma", risk=False, ukf={"gate": "chi2"}),
    "smf_mpc_omne": dict(estimator="smf", margin="support", risk=True, smf={"outliers": "omne"}),
    "smf_zono_mpc": dict(
        estimator="smf", margin="support", risk=True, smf={"representation": "zonotope"}
    ),
}


def resolve(entry: str | ControllerSpec, cfg: NavigationConfig) -> Controller:
    """Fill a controller entry of the config from its preset (a bare name must be a preset)."""
    if isinstance(entry, str):
        if entry not in PRESETS:
            from smfbench.errors import ConfigError

            raise ConfigError(
                f"controllers: unknown controller {entry!r}; presets are {', '.join(PRESETS)} "
                "(or give a mapping with name, estimator, margin, risk)"
            )
        values = dict(PRESETS[entry], name=entry)
        where = f"controllers.{entry}"
    else:
        preset = entry.preset or (entry.name if entry.name in PRESETS else None)
        values = dict(PRESETS.get(preset, {}), name=entry.name)
        for f in fields(Controller):
            v = getattr(entry, f.name, None)
            if v is not None and f.name not in ("smf", "ukf"):
                values[f.name] = v
        for key in ("smf", "ukf"):  # the entry's overrides go on top of the preset's
            if getattr(entry, key):
                values[key] = {**values.get(key, {}), **getattr(entry, key)}
        index = next((i for i, c in enumerate(cfg.controllers) if c is entry), None)
        where = f"controllers[{index}]" if index is not None else f"controllers.{entry.name}"
        missing = [k for k in ("estimator", "margin", "risk") if k not in values]
        if missing:
            from smfbench.errors import ConfigError

            raise ConfigError(
                f"controllers.{entry.name}: needs {', '.join(missing)} (or a preset to take from)"
            )
    from smfbench.errors import ConfigError

    try:
        values["smf"] = merged_params(cfg.smf, values.get("smf"), f"{where}.smf")
        values["ukf"] = merged_params(cfg.ukf, values.get("ukf"), f"{where}.ukf")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    values.setdefault("margin_scale", cfg.mpc.margin_scale)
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
