"""What a resolved controller is, read from its stored dict (meta.json `controllers`), never
from its name: its estimator and set type, whether that set is guaranteed, whether it runs behind
the safety filter, its margin scale, and which unfiltered controller it is the filtered twin of."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from smfbench.errors import ConfigError
from smfbench.estimators import registry

SET_MARGINS = ("support", "tube")  # margins from a set's support (the tube's first stage too)
COVARIANCE_MARGINS = ("sigma",)  # margins from a covariance (k sigma)
# keys of a resolved controller that do not make it another controller than its twin
_TWIN_KEYS = ("name", "safety")
# ... and what a tube controller adds to the controller it extends (mpc/tube.py, docs/tube.md)
_TUBE_KEYS = ("name", "margin", "workspace_constraint", "replan")


@dataclass(frozen=True)
class ControllerFacts:
    """One resolved controller: set_type is `zonotope`, `ellipsoid` (a set estimator) or `box`
    (the k-sigma box of a covariance estimator); guaranteed: the set bounds the truth whenever the
    noise respects its bounds; filtered: it runs behind the safety filter; base: the controller of
    the same config without the filter (None when the study has none, or it is unfiltered);
    extends: for a tube controller (margin `tube`), the controller of the study that is the same
    but for the tube, the workspace constraint and re-planning (the one it adds them to);
    margin: its margin's kind (support, sigma, constant, tube, none)."""

    name: str
    estimator: str
    set_type: str
    guaranteed: bool
    filtered: bool
    margin_scale: float
    base: str | None = None
    extends: str | None = None
    margin: str = ""

    @property
    def set_based(self) -> bool:
        """Its margin is a set's support value."""
        return self.margin in SET_MARGINS

    @property
    def rests_on_margin(self) -> bool:
        """Its only guarantee is the set's support value in its margin: set-based and not behind
        the safety filter, whose certificate uses the whole set at every margin scale. A margin
        scale below 1 gives that guarantee up."""
        return self.set_based and not self.filtered


def guaranteed_set(estimator: str | None) -> bool:
    """Whether the estimator declares its set guaranteed (estimators.registry); an estimator
    not stored, or a plugin not installed here, is not known to be."""
    if estimator is None:
        return False
    try:
        return registry.guaranteed(estimator)
    except ConfigError:
        return False


def _set_type(entry: dict) -> str:
    """The type of the set the entry's estimator returns (registry.set_kind; "box" for an
    estimator not installed here)."""
    smf = entry.get("smf") or {}  # a dict when read from meta.json, SMFParams when resolved
    shape = smf.get("representation") if isinstance(smf, dict) else smf.representation
    try:
        return registry.set_kind(str(entry.get("estimator")), shape or "ellipsoid")
    except ConfigError:
        return "box"


def _twin_key(entry: dict, keys: tuple[str, ...] = _TWIN_KEYS) -> str:
    return repr(sorted((k, repr(v)) for k, v in entry.items() if k not in keys))


def controller_facts(entries: list[dict]) -> dict[str, ControllerFacts]:
    """name -> facts of every resolved controller dict of one study, in the given order; a
    filtered controller's base is the unfiltered one whose dict is the same but name and safety."""
    entries = [e for e in entries or [] if isinstance(e, dict) and "name" in e]
    unfiltered = {
        _twin_key(e): str(e["name"]) for e in entries if str(e.get("safety", "none")) == "none"
    }
    no_tube = {
        _twin_key(e, _TUBE_KEYS): str(e["name"]) for e in entries if e.get("margin") != "tube"
    }
    out: dict[str, ControllerFacts] = {}
    for e in entries:
        filtered = str(e.get("safety", "none")) != "none"
        name = str(e["name"])
        out.setdefault(
            name,
            ControllerFacts(
                name=name,
                estimator=str(e.get("estimator")),
                set_type=_set_type(e),
                guaranteed=guaranteed_set(e.get("estimator")),
                filtered=filtered,
                margin_scale=float(e.get("margin_scale", 1.0)),
                base=unfiltered.get(_twin_key(e)) if filtered else None,
                extends=no_tube.get(_twin_key(e, _TUBE_KEYS))
                if e.get("margin") == "tube"
                else None,
                margin=str(e.get("margin", "")),
            ),
        )
    return out


def facts_of_meta(meta: dict) -> dict[str, ControllerFacts]:
    """The facts of a study's controllers: meta.json's `controller_facts` where a study wrote
    them, else derived from its `controllers` (the studies stored before they were written)."""
    stored = meta.get("controller_facts")
    derived = controller_facts(meta.get("controllers") or [])
    if isinstance(stored, list) and stored:  # a fact written later than the study: derived
        return {
            str(f["name"]): ControllerFacts(**{**_asdict_or_empty(derived, f["name"]), **f})
            for f in stored
        }
    return derived


def _asdict_or_empty(facts: dict[str, ControllerFacts], name) -> dict:
    return asdict(facts[str(name)]) if str(name) in facts else {}


def set_and_box(facts: dict[str, ControllerFacts], names) -> tuple[str, str] | None:
    """The first unfiltered controller of `names` on an ellipsoidal set and the first on a
    covariance box (the paper's SMF-MPC and UKF-MPC), None without both."""
    plain = [facts[n] for n in names if n in facts and not facts[n].filtered]
    ellipsoid = [f.name for f in plain if f.set_type == "ellipsoid"]
    box = [f.name for f in plain if f.set_type == "box"]
    return (ellipsoid[0], box[0]) if ellipsoid and box else None


def variants(entries: list[dict], of: str, keys: tuple[str, ...] = ("name", "smf")) -> list[str]:
    """`of` and, in the given order, the resolved controllers that are the same but for `keys`
    (by default the set-membership filter's parameters: its set, its outlier rule); [] when
    `of` is not among `entries`."""
    entries = [e for e in entries or [] if isinstance(e, dict) and "name" in e]
    mine = [e for e in entries if str(e["name"]) == of]
    if not mine:
        return []
    key = _twin_key(mine[0], keys)
    return [of] + [
        str(e["name"]) for e in entries if e is not mine[0] and _twin_key(e, keys) == key
    ]


def facts_records(entries: list[dict]) -> list[dict]:
    """The facts of resolved controller dicts as meta.json's `controller_facts` list."""
    return [asdict(f) for f in controller_facts(entries).values()]
