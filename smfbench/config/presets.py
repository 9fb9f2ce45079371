"""Controller presets: a name -> the controller fields it fills ({estimator, margin, risk} and
their parameters), built in or from the smfbench.controllers entry points (docs/plugins.md)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

from pydantic import ValidationError

from smfbench import plugins
from smfbench.config.schema import ControllerSpec
from smfbench.errors import ConfigError

TUBE = dict(
    estimator="smf",
    margin="tube",
    risk=True,
    smf={"representation": "zonotope"},
    workspace_constraint=True,
    replan=True,
)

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
    # the same controllers behind the predictive safety filter (mpc/safety.py, docs/safety.md)
    "smf_mpc_safe": dict(estimator="smf", margin="support", risk=True, safety="backup"),
    "smf_zono_mpc_safe": dict(
        estimator="smf",
        margin="support",
        risk=True,
        smf={"representation": "zonotope"},
        safety="backup",
    ),
    "ukf_mpc_safe": dict(estimator="ukf", margin="sigma", risk=False, safety="backup"),
    "r_mpc_safe": dict(estimator="ukf", margin="constant", risk=False, safety="backup"),
    # the set over the horizon in the constraints (mpc/tube.py, docs/tube.md)
    "smf_tube_mpc": TUBE,
    "smf_tube_mpc_safe": dict(TUBE, safety="backup"),
}


class Paper(NamedTuple):
    """The paper's comparison by role (the default controllers of a navigation config)."""

    smf: str  # the set-membership filter's MPC
    ukf: str  # the UKF's MPC, its margin k sigma
    robust: str  # the robust MPC: the UKF with a constant margin


PAPER = Paper("smf_mpc", "ukf_mpc", "r_mpc")


def builtin_safety(entry: str | dict) -> str | None:
    """The `safety` of a dumped controller entry (a preset name or a mapping): its own, else its
    built-in preset's; a plugin's preset is not consulted (the config hash reads this)."""
    if isinstance(entry, str):
        return PRESETS.get(entry, {}).get("safety")
    if isinstance(entry, dict):
        base = PRESETS.get(entry.get("preset") or entry.get("name") or "", {})
        return entry.get("safety") or base.get("safety")
    return None


def preset_names() -> list[str]:
    """Every preset a config can name: the built-ins, then those of the installed plugins."""
    group = plugins.names(plugins.CONTROLLERS)
    return list(PRESETS) + [n for n in group if n not in PRESETS]


def preset(name: str, where: str) -> dict | None:
    """The preset `name` (built-in, else a plugin's, validated), or None if there is none."""
    if name in PRESETS:
        return PRESETS[name]
    group = plugins.CONTROLLERS
    try:
        obj = plugins.load(group, name)
    except KeyError:
        return None
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    label = f"{where}: entry point {group}:{name}"
    if not isinstance(obj, Mapping):
        raise ConfigError(f"{label} is a {type(obj).__name__}, not a mapping like PRESETS'")
    values = dict(obj)
    if "name" in values or "preset" in values:
        raise ConfigError(f"{label}: a preset names neither itself nor another preset")
    try:
        ControllerSpec.model_validate({"name": name, **values})
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"{label}: field {loc!r}: {first['msg']}") from None
    return values
