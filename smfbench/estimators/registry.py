"""Estimator kinds by name: the built-in smf and ukf (estimators.builtin) and the plugins of
`smfbench.estimators`, all as EstimatorPlugin; what each one's set is."""

from __future__ import annotations

import numpy as np

from smfbench import plugins
from smfbench.errors import ConfigError
from smfbench.estimators.base import SET_KINDS, UNCERTAINTIES, EstimatorInputs, EstimatorPlugin
from smfbench.estimators.builtin import BUILTIN
from smfbench.sets import SetValued, UncertaintySet


def names() -> list[str]:
    """Every estimator a config can name: the built-ins, then the installed plugins."""
    return list(BUILTIN) + [n for n in plugins.names(plugins.ESTIMATORS) if n not in BUILTIN]


def spec(name: str, where: str = "estimator") -> EstimatorPlugin:
    """The registered estimator `name`, built-in or plugin (ConfigError naming `where`)."""
    return BUILTIN[name] if name in BUILTIN else plugin(name, where)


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
    if obj.set_kind not in SET_KINDS:
        raise ConfigError(
            f"{where}: entry point {group}:{name}: set_kind must be one of "
            f"{', '.join(SET_KINDS)} (got {obj.set_kind!r})"
        )
    return obj


def uncertainty(name: str, where: str = "estimator") -> str:
    """What the estimator's shape is: "covariance" or "set" (base.Uncertainty)."""
    return spec(name, where).uncertainty


def is_set(name: str) -> bool:
    """Whether the estimator is a set estimator (its shape bounds a set; it has contains)."""
    return uncertainty(name) == "set"


def set_kind(name: str, representation: str = "ellipsoid") -> str:
    """The type of the set the estimator returns ("ellipsoid", "zonotope", "box");
    representation: the controller's smf.representation, for the estimator that follows it."""
    kind = spec(name).set_kind
    return representation if kind == "representation" else str(kind)


def guaranteed(name: str) -> bool:
    """Whether the estimator proves its set holds the truth when the noise is within bounds."""
    return bool(spec(name).guaranteed)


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
    found = plugin(name, where)
    label = f"{where}: estimator {name!r} (entry point {plugins.ESTIMATORS}:{name})"
    try:
        est = found.build(inputs)
    except Exception as exc:  # noqa: BLE001 - a plugin's failure, reported as the user's error
        raise ConfigError(f"{label}: build failed ({type(exc).__name__}: {exc})") from None
    required = ["predict", "update"] + (["contains"] if found.uncertainty == "set" else [])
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
    if isinstance(est, SetValued):
        _check_set(est, label)


def _check_state(est, label: str, when: str) -> None:
    center, shape = np.asarray(est.center), np.asarray(est.shape)
    if center.shape != (4,) or shape.shape != (4, 4):
        raise ConfigError(
            f"{label}: center must be (4,) and shape (4, 4), got {center.shape} and "
            f"{shape.shape} {when}"
        )
    if not (np.isfinite(center).all() and np.isfinite(shape).all()):
        raise ConfigError(f"{label}: center or shape is not finite {when}")


def _check_set(est: SetValued, label: str) -> None:
    """The plugin's own set: an UncertaintySet whose outer zonotopes are (4,), (4, m), finite."""
    try:
        found = est.uncertainty_set(1.0)
        ok = isinstance(found, UncertaintySet) and all(
            np.shape(c) == (4,)
            and np.ndim(G) == 2
            and np.shape(G)[0] == 4
            and np.isfinite(c).all()
            and np.isfinite(G).all()
            for c, G in found.outer_zonotopes()
        )
    except Exception as exc:  # noqa: BLE001
        why = f"{type(exc).__name__}: {exc}"
        raise ConfigError(f"{label}: uncertainty_set failed ({why})") from None
    if not ok:
        raise ConfigError(
            f"{label}: uncertainty_set must return a smfbench.sets.UncertaintySet whose "
            "outer_zonotopes are finite (centre (4,), generators (4, m))"
        )
