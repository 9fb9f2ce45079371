"""Estimator kinds by name: the built-in smf and ukf, and plugins of `smfbench.estimators`."""

from __future__ import annotations

import numpy as np

from smfbench import plugins
from smfbench.errors import ConfigError
from smfbench.estimators.base import UNCERTAINTIES, EstimatorInputs, EstimatorPlugin

BUILTIN: dict[str, str] = {"smf": "ellipsoid", "ukf": "covariance"}  # name -> uncertainty


def names() -> list[str]:
    """Every estimator a config can name: the built-ins, then the installed plugins."""
    return list(BUILTIN) + [n for n in plugins.names(plugins.ESTIMATORS) if n not in BUILTIN]


def plugin(name: str, where: str) -> EstimatorPlugin:
    """The plugin estimator `name`; ConfigError naming `where` (the config field) if it is not
    installed, does not import or is not an EstimatorPlugin."""
    group = plugins.ESTIMATORS
    try:
        obj = plugins.load(group, name)
    except KeyError:
        raise ConfigError(
            f"{where}: unknown estimator {name!r}; installed: {', '.join(names())} "
            f"(a plugin registers one under the entry-point group {group}, docs/plugins.md)"
        ) from None
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if not isinstance(obj, EstimatorPlugin):
        raise ConfigError(
            f"{where}: entry point {group}:{name} is a {type(obj).__name__}, not a "
            "smfbench.estimators.base.EstimatorPlugin"
        )
    if obj.uncertainty not in UNCERTAINTIES or not callable(obj.build):
        raise ConfigError(
            f"{where}: entry point {group}:{name}: uncertainty must be one of "
            f"{', '.join(UNCERTAINTIES)} and build callable (got {obj.uncertainty!r})"
        )
    return obj


def uncertainty(name: str, where: str = "estimator") -> str:
    """What the estimator's shape is: "covariance" or "ellipsoid" (base.Uncertainty)."""
    if name in BUILTIN:
        return BUILTIN[name]
    return plugin(name, where).uncertainty


def is_set(name: str) -> bool:
    """Whether the estimator is a set estimator (its shape bounds the truth; it has contains)."""
    return uncertainty(name) == "ellipsoid"


def provenance(names_used) -> dict:
    """Entry point, distribution and version of each plugin among `names_used`, for meta.json."""
    out = {}
    for name in dict.fromkeys(names_used):
        if name not in BUILTIN:
            found = plugins.find(plugins.ESTIMATORS, name)
            if found is not None:
                out[name] = found.describe()
    return out


def check_plugin(name: str, where: str, inputs: EstimatorInputs) -> None:
    """Build plugin `name` once and run one predict and update: ConfigError naming `where` and
    the entry point if it breaks the protocol (a missing method, a wrong shape, an exception)."""
    if name in BUILTIN:
        return
    spec = plugin(name, where)
    label = f"{where}: estimator {name!r} (entry point {plugins.ESTIMATORS}:{name})"
    try:
        est = spec.build(inputs)
    except Exception as exc:  # noqa: BLE001 - a plugin's failure, reported as the user's error
        raise ConfigError(f"{label}: build failed ({type(exc).__name__}: {exc})") from None
    required = ["predict", "update"] + (["contains"] if spec.uncertainty == "ellipsoid" else [])
    missing = [m for m in required if not callable(getattr(est, m, None))]
    missing += [
        a
        for a in ("center", "shape", "outliers_rejected", "resets", "last_outlier")
        if not hasattr(est, a)
    ]
    if missing:
        raise ConfigError(f"{label}: the estimator it builds has no {', '.join(missing)}")
    _check_state(est, label, "after build")
    try:
        est.predict(np.zeros(2))
        est.update(np.asarray(inputs.y0, float))
    except Exception as exc:  # noqa: BLE001
        raise ConfigError(f"{label}: predict/update failed ({type(exc).__name__}: {exc})") from None
    _check_state(est, label, "after one predict and update")


def _check_state(est, label: str, when: str) -> None:
    center, shape = np.asarray(est.center), np.asarray(est.shape)
    if center.shape != (4,) or shape.shape != (4, 4):
        raise ConfigError(
            f"{label}: center must be (4,) and shape (4, 4), got {center.shape} and "
            f"{shape.shape} {when}"
        )
    if not (np.isfinite(center).all() and np.isfinite(shape).all()):
        raise ConfigError(f"{label}: center or shape is not finite {when}")
