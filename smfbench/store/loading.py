"""Loading and validating stored study folders (meta.json, parquet, sweep.json, map.json,
certify.json, causes.parquet): what the analysis, the report and the figures read."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import pandas as pd
import yaml

from smfbench.errors import ResultsError
from smfbench.names import unsafe_reason
from smfbench.store.facts import ControllerFacts, controller_facts, facts_of_meta
from smfbench.store.results import read_json, read_parquet

RESULTS_ROOT = Path("results")

STATE_COLUMNS = ("rmse_px", "rmse_py", "rmse_theta", "rmse_v", "rmse_pos")  # a filter summary's
NAV_REQUIRED = ("controller", "trial", "success", "outcome")
FILTER_REQUIRED = ("filter", "noise", "n", *STATE_COLUMNS)
CAUSES_FILE = "causes.parquet"  # the causes of a study's failed trials (`smfbench causes`)


@dataclass
class NavStudy:
    """A navigation study folder: its meta and trials."""

    path: Path
    meta: dict
    trials: pd.DataFrame
    label: str = ""
    controllers: list[str] = field(default_factory=list)
    grid: str = ""  # "sweep" or "map": the grid folder it is a point or cell of ("" if none)

    @property
    def kl(self) -> float | None:
        v = self.meta.get("kl_measurement")
        return None if v is None else float(v)

    @property
    def noise(self) -> dict:
        return self.meta.get("config", {}).get("noise", {}).get("measurement", {})

    @cached_property
    def facts(self) -> dict[str, ControllerFacts]:
        """name -> what each controller is (estimator, set, filter, twin), from meta.json."""
        return facts_of_meta(self.meta)


@dataclass
class FilterStudy:
    """A filter study folder: its meta and per-(filter, noise) summary."""

    path: Path
    meta: dict
    summary: pd.DataFrame
    label: str = ""

    @cached_property
    def facts(self) -> dict[str, ControllerFacts]:
        """name -> what each filter is (its estimator, its set), from meta.json's filters."""
        return controller_facts(self.meta.get("filters") or [])


@dataclass
class SweepPoint:
    """One point of a sweep: its name, swept values and navigation study."""

    name: str
    values: dict
    study: NavStudy


@dataclass
class Sweep:
    """A sweep folder: the swept keys and one navigation study per point."""

    path: Path
    keys: list[str]
    points: list[SweepPoint]
    label: str = ""


def load_causes(study_dir: Path) -> pd.DataFrame | None:
    """A study's causes table, or None when it has none."""
    path = Path(study_dir) / CAUSES_FILE
    return read_parquet(path) if path.exists() else None


def load_filter_trials(study_dir: Path) -> pd.DataFrame:
    """A filter study's per-trial errors (filter_trials.parquet)."""
    return read_parquet(Path(study_dir) / "filter_trials.parquet")


def _read_meta(folder: Path) -> dict:
    meta = read_json(folder / "meta.json")
    if not isinstance(meta, dict):
        raise ResultsError(f"{folder / 'meta.json'}: expected a JSON object")
    return meta


def _require_columns(df: pd.DataFrame, columns, path: Path) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ResultsError(f"{path}: missing column(s) {', '.join(missing)}")


def controller_order(meta: dict, present) -> list[str]:
    """Controllers in the config's order, then any others found in the data (sorted)."""
    names: list[str] = []
    for c in meta.get("controllers") or meta.get("config", {}).get("controllers") or []:
        name = c.get("name") if isinstance(c, dict) else c
        if isinstance(name, str) and name not in names:
            names.append(name)
    present = [str(p) for p in present]
    ordered = [n for n in names if n in present]
    return ordered + sorted(set(present) - set(ordered))


def _check_dir(sub: str, path: Path, field: str) -> None:
    """A stored sub-folder name must be one safe path component: reading stays inside."""
    reason = unsafe_reason(sub)
    if reason is not None:
        raise ResultsError(f"{path}: field '{field}': {reason}")


def _read_study(
    folder: Path, meta: dict | None, table: str, required
) -> tuple[Path, dict, pd.DataFrame]:
    """(folder, meta, the study's table checked for its required columns)."""
    folder = Path(folder)
    meta = meta if meta is not None else _read_meta(folder)
    df = read_parquet(folder / table)
    _require_columns(df, required, folder / table)
    return folder, meta, df


def load_navigation(folder: Path, meta: dict | None = None) -> NavStudy:
    """Read a navigation study folder (meta.json, trials.parquet)."""
    folder, meta, trials = _read_study(folder, meta, "trials.parquet", NAV_REQUIRED)
    trials = trials.assign(
        success=trials["success"].astype(bool), controller=trials["controller"].astype(str)
    )
    label = str(meta.get("scenario") or meta.get("config", {}).get("name") or folder.name)
    order = controller_order(meta, trials["controller"].unique())
    grid = next((g for g in ("sweep", "map") if (folder.parent / f"{g}.json").is_file()), "")
    return NavStudy(folder, meta, trials, label, order, grid)


def load_filter(folder: Path, meta: dict | None = None) -> FilterStudy:
    """Read a filter study folder (meta.json, filter_summary.parquet)."""
    folder, meta, summary = _read_study(folder, meta, "filter_summary.parquet", FILTER_REQUIRED)
    label = str(meta.get("config", {}).get("name") or folder.name)
    return FilterStudy(folder, meta, summary, label)


def load_sweep(folder: Path) -> Sweep:
    """Read a sweep folder: sweep.json and the navigation study of each point."""
    folder = Path(folder)
    path = folder / "sweep.json"
    spec = read_json(path)
    try:
        keys = [str(k) for k in spec["keys"]]
        raw_points = list(spec["points"])
        points = []
        for i, p in enumerate(raw_points):
            name, values, sub = str(p["name"]), dict(p["values"]), str(p["dir"])
            _check_dir(sub, path, f"points[{i}].dir")
            points.append((name, values, sub))
    except (KeyError, TypeError, ValueError) as exc:
        raise ResultsError(
            f"{path}: expected keys and points [{{name, values, dir}}] "
            f"({type(exc).__name__}: {exc})"
        ) from None
    if not points:
        raise ResultsError(f"{path}: the sweep has no points")
    out = []
    for name, values, sub in points:
        study_dir = folder / sub
        if not (study_dir / "meta.json").exists():
            raise ResultsError(f"{study_dir}: sweep point {name!r} has no meta.json")
        out.append(SweepPoint(name, values, load_navigation(study_dir)))
    return Sweep(folder, keys, out, folder.name)


def discover(root: Path) -> tuple[list[Path], list[Path], list[Path]]:
    """Study (meta.json), sweep (sweep.json) and map (map.json) folders under root, sorted."""
    studies: list[Path] = []
    sweeps: list[Path] = []
    maps: list[Path] = []

    def walk(d: Path) -> None:
        if (d / CERTIFY_FILE).is_file():  # a certified frontier: certified_folders, one unit
            return
        if (d / "map.json").is_file():
            maps.append(d)
        elif (d / "sweep.json").is_file():
            sweeps.append(d)
        elif (d / "meta.json").is_file():
            studies.append(d)
        else:
            for sub in sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")):
                walk(sub)

    walk(Path(root))
    return studies, sweeps, maps


CERTIFY_FILE = "certify.json"


def certified_folders(root: Path) -> list[Path]:
    """The certified frontiers (certify.json) under root, sorted; root itself if it is one."""
    root = Path(root)
    if (root / CERTIFY_FILE).is_file():
        return [root]
    return sorted(p.parent for p in root.rglob(CERTIFY_FILE))


@dataclass
class CertifiedData:
    """A certified frontier (`smfbench frontier --certify`): certify.json, every point's test
    trials (sequential/), the ordering frontier's counts (order/) and the held-out studies."""

    path: Path
    spec: dict
    trials: pd.DataFrame  # controller, trial, outcome, success, ... and setting, ix, scale
    confirm: dict[int, NavStudy]  # setting index -> held-out study of its chosen points
    label: str = ""

    @property
    def x_key(self) -> str:
        return str(self.spec["x"]["key"])

    def setting(self, ix: int) -> str:
        return str(self.spec["x"]["values"][ix])

    @property
    def held_out(self) -> dict[int, pd.DataFrame]:
        """setting index -> the trials of its held-out study."""
        return {ix: s.trials for ix, s in self.confirm.items()}


def load_certified(folder: Path) -> CertifiedData:
    """Read a finished certified frontier (ResultsError naming the file when it is not)."""
    folder = Path(folder)
    spec = read_json(folder / CERTIFY_FILE)
    if "points" not in spec:
        raise ResultsError(f"{folder / CERTIFY_FILE}: unfinished certified frontier (--resume)")
    frames = []
    for c in spec.get("cells", []):
        _check_dir(str(c["name"]), folder / CERTIFY_FILE, "cells[].name")
        path = folder / "sequential" / str(c["name"]) / "trials.parquet"
        if not path.exists():
            raise ResultsError(f"{path}: missing (unfinished certified frontier: --resume)")
        t = read_parquet(path)
        frames.append(t.assign(ix=int(c["ix"]), scale=float(c["y"])))
    trials = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    confirm = {}
    for ch in spec.get("chosen", []):
        ix, sub = int(ch["ix"]), str(ch["confirm_dir"])
        _check_dir(sub, folder / CERTIFY_FILE, "chosen[].confirm_dir")
        if ix not in confirm:
            confirm[ix] = load_navigation(folder / "confirm" / sub)
    return CertifiedData(folder, spec, trials, confirm, folder.name)


def value_label(v: object) -> str:
    """An axis value as a short string (`[0.1,0.1,0.05,0.1]`, `uniform`, `0.05`)."""
    text = yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()
    return text.replace(" ", "")


@dataclass
class MapCell:
    """One cell of a map: its grid position, axis values and study."""

    name: str
    ix: int
    iy: int
    x: object
    y: object
    study: NavStudy | FilterStudy

    def causes(self) -> pd.DataFrame | None:
        """The cell's causes table (`smfbench causes`), None when it has none."""
        return load_causes(self.study.path)

    def filter_trials(self) -> pd.DataFrame:
        """A filter map cell's per-trial errors (filter_trials.parquet)."""
        return load_filter_trials(self.study.path)


@dataclass
class MapData:
    """A map folder: map.json and one study per cell."""

    path: Path
    spec: dict
    kind: str
    cells: list[MapCell]
    label: str = ""

    @property
    def x_key(self) -> str:
        return str(self.spec["x"]["key"])

    @property
    def y_key(self) -> str:
        return str(self.spec["y"]["key"])

    @cached_property
    def facts(self) -> dict[str, ControllerFacts]:
        """name -> facts of every controller of the map's cells (the first cell naming it)."""
        out: dict[str, ControllerFacts] = {}
        for c in self.cells:
            for name, f in facts_of_meta(c.study.meta).items():
                out.setdefault(name, f)
        return out

    @property
    def controllers(self) -> list[str]:
        """Every controller of the map's cells, in the order they first appear."""
        return list(dict.fromkeys(n for c in self.cells for n in c.study.controllers))

    def setting_trials(self) -> pd.DataFrame:
        """Every cell's trials in one frame with its setting (the x value's label), setting
        index (ix) and scale (the y value: a frontier's margin scale)."""
        return pd.concat(
            [
                c.study.trials.assign(setting=value_label(c.x), ix=c.ix, scale=float(c.y))
                for c in self.cells
            ],
            ignore_index=True,
        )

    def causes(self) -> pd.DataFrame | None:
        """Every cell's causes table in one frame, None when no cell has one."""
        tables = [t for t in (c.causes() for c in self.cells) if t is not None]
        return pd.concat(tables, ignore_index=True) if tables else None

    @property
    def is_frontier(self) -> bool:
        """A frontier (`smfbench frontier`): the margin scale is its y axis (report/frontier.py)."""
        return isinstance(self.spec.get("frontier"), dict)


def load_map(folder: Path) -> MapData:
    """Read a map folder: map.json and every cell's study (all cells must be finished)."""
    folder = Path(folder)
    spec = read_json(folder / "map.json")
    try:
        kind = str(spec["study"])
        raw = [
            (str(c["name"]), str(c["dir"]), int(c["ix"]), int(c["iy"]), c["x"], c["y"])
            for c in spec["cells"]
        ]
        for axis in ("x", "y"):
            spec[axis] = {"key": str(spec[axis]["key"]), "values": list(spec[axis]["values"])}
    except (KeyError, TypeError, ValueError) as exc:
        raise ResultsError(
            f"{folder / 'map.json'}: expected study, x, y and cells [{{name, dir, ix, iy, x, y}}] "
            f"({type(exc).__name__}: {exc})"
        ) from None
    for i, (_, sub, *_rest) in enumerate(raw):
        _check_dir(sub, folder / "map.json", f"cells[{i}].dir")
    cells = []
    for name, sub, ix, iy, x, y in raw:
        d = folder / sub
        if not (d / "meta.json").exists():
            raise ResultsError(f"{d}: map cell {name!r} has no meta.json (unfinished: --resume)")
        study = load_filter(d) if kind == "filter" else load_navigation(d)
        cells.append(MapCell(name, ix, iy, x, y, study))
    return MapData(folder, spec, kind, cells, folder.name)


@dataclass
class FalsifyData:
    """A stored falsification folder (`smfbench falsify`): meta, searches, cross-replays."""

    path: Path
    meta: dict
    searches: pd.DataFrame
    cross: pd.DataFrame
    label: str = ""

    @property
    def order(self) -> list[str]:
        """The controllers in the config's order."""
        return list(self.meta.get("controller_order") or [])

    @cached_property
    def facts(self) -> dict[str, ControllerFacts]:
        """name -> what each searched controller is, from meta.json."""
        return facts_of_meta(self.meta)


def load_falsify(folder: Path, meta: dict | None = None) -> FalsifyData:
    """Read a falsification folder's tables."""
    folder = Path(folder)
    meta = meta if meta is not None else _read_meta(folder)
    searches = read_parquet(folder / "falsify.parquet")
    _require_columns(searches, ("setting", "controller", "scene", "optimizer", "falsified"), folder)
    cross = read_parquet(folder / "cross.parquet")
    return FalsifyData(folder, meta, searches, cross, folder.name)


@dataclass
class Loaded:
    """Everything one report covers."""

    navigation: list[NavStudy]
    filters: list[FilterStudy]
    sweeps: list[Sweep]
    maps: list[Path] = field(default_factory=list)
    _map_data: list[MapData] | None = field(default=None, repr=False, compare=False)
    falsifications: list[FalsifyData] = field(default_factory=list)
    certified: list[CertifiedData] = field(default_factory=list)

    def map_data(self) -> list[MapData]:
        """Every map folder read once (map.json and its cells' studies)."""
        if self._map_data is None:
            self._map_data = [load_map(d) for d in self.maps]
        return self._map_data


def _unique_labels(items) -> None:
    """Make labels unique by adding the folder name (then an index) where two collide."""
    seen: dict[str, int] = {}
    for it in items:
        seen[it.label] = seen.get(it.label, 0) + 1
    for it in items:
        if seen[it.label] > 1 and it.path.name != it.label:
            it.label = f"{it.label} ({it.path.name})"
    counts: dict[str, int] = {}
    for it in items:
        counts[it.label] = counts.get(it.label, 0) + 1
        if counts[it.label] > 1:
            it.label = f"{it.label} #{counts[it.label]}"


def load(dirs: list[Path], root: Path | None = None) -> Loaded:
    """Load the given folders (studies, sweeps, or folders holding them); default all of root."""
    study_dirs: list[Path] = []
    sweep_dirs: list[Path] = []
    map_dirs: list[Path] = []
    certified: list[Path] = []
    root = Path(root) if root is not None else RESULTS_ROOT
    if not dirs:
        if root.is_dir():
            study_dirs, sweep_dirs, map_dirs = discover(root)
            certified = certified_folders(root)
        if not study_dirs and not sweep_dirs and not map_dirs and not certified:
            raise ResultsError(
                f"{root}: no stored studies (run `smfbench run CONFIG` or "
                "`smfbench filter CONFIG` first, or name study folders)"
            )
    for d in dirs:
        d = Path(d)
        if not d.is_dir():
            raise ResultsError(f"{d}: no such folder")
        found = discover(d)
        certified += certified_folders(d)
        if not any(found) and not certified_folders(d):
            raise ResultsError(f"{d}: no study found (no meta.json, sweep.json or map.json)")
        study_dirs += found[0]
        sweep_dirs += found[1]
        map_dirs += found[2]
    loaded = Loaded([], [], [])
    for d in dict.fromkeys(study_dirs):  # keep the order, drop repeats
        meta = _read_meta(d)
        kind = meta.get("study")
        if kind == "navigation":
            loaded.navigation.append(load_navigation(d, meta))
        elif kind == "filter":
            loaded.filters.append(load_filter(d, meta))
        elif kind == "falsify":
            loaded.falsifications.append(load_falsify(d, meta))
        else:
            raise ResultsError(
                f"{d / 'meta.json'}: unknown study kind {kind!r} (navigation, filter or falsify)"
            )
    loaded.sweeps = [load_sweep(d) for d in dict.fromkeys(sweep_dirs)]
    loaded.maps = list(dict.fromkeys(map_dirs))
    loaded.certified = [load_certified(d) for d in dict.fromkeys(certified)]
    if not dirs:  # discovered: order scenarios from the Gaussian to the heaviest tails
        loaded.navigation.sort(key=lambda s: (s.kl if s.kl is not None else math.inf, s.label))
    _unique_labels(loaded.navigation)
    _unique_labels(loaded.filters)
    _unique_labels(loaded.sweeps)
    return loaded
