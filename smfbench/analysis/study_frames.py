"""Frames of loaded studies (store.loading's types), the study-level counterpart of map_frames:
one row per study folder with its provenance, each scenario's noise and KL, the controllers at a
margin scale other than 1, a sweep's success rates per point, and a controller's Pearson r of
success with the KL."""

from __future__ import annotations

from dataclasses import replace

import pandas as pd

from smfbench.analysis.rates import rate_correlation
from smfbench.analysis.summaries import (
    column_means_ci,
    controller_rate,
    controller_rates,
    errored,
    nan_to_none,
)
from smfbench.store.loading import Loaded, NavStudy, Sweep
from smfbench.store.pairing import setting_key
from smfbench.store.results import PACKAGES


def all_controllers(studies: list[NavStudy]) -> list[str]:
    """Every controller of the studies, first seen first."""
    return list(dict.fromkeys(c for s in studies for c in s.controllers))


def per_study(studies: list[NavStudy], frame_of) -> pd.DataFrame:
    """frame_of(trials, controllers) of every study, its label as the first column."""
    frames = [frame_of(s.trials, s.controllers).assign(scenario=s.label) for s in studies]
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame()
    return pd.concat(frames, ignore_index=True)[["scenario", *frames[0].columns[:-1]]]


def success_rates(studies: list[NavStudy]) -> pd.DataFrame:
    """per_study of controller_rates, by controller in all_controllers' order (stable)."""
    ctrls = all_controllers(studies)
    data = per_study(studies, controller_rates)
    return data.sort_values("controller", key=lambda c: c.map(ctrls.index), kind="stable")


def state_means(studies: list[NavStudy], columns: list[str]) -> pd.DataFrame:
    """per_study of column_means_ci of the RMSE `columns`, each named by its state (the name
    after `rmse_`)."""
    data = per_study(studies, lambda t, c: column_means_ci(t, c, columns))
    if not len(data):
        return data
    data = data.assign(state=data.pop("column").str[5:])
    return data[["scenario", "controller", "state", "mean", "ci_lo", "ci_hi", "n"]]


def point_studies(sweep: Sweep) -> list[NavStudy]:
    """A sweep's point studies, each labelled by its point's name (a table's scenario column)."""
    return [replace(p.study, label=p.name) for p in sweep.points]


def rate_pct(study: NavStudy, name: str) -> tuple[int, int]:
    """(successes, n) of one controller."""
    return controller_rate(study.trials, name)[:2]


def kl_r(studies: list[NavStudy], name: str) -> tuple[float | None, int]:
    """A controller's Pearson r of success rate with the KL over the studies that ran it, and its
    points (analysis.rates.rate_correlation: a repeated setting once, an infinite KL left out)."""
    ran = [s for s in studies if name in s.controllers]
    return rate_correlation(
        (setting_key(s.meta, s.label, s.kl), s.kl, *rate_pct(s, name)) for s in ran
    )


def everywhere_kl_r(studies: list[NavStudy]) -> list[tuple[str, float]]:
    """(controller, kl_r) of the controllers every study ran, where r is defined."""
    everywhere = [c for c in all_controllers(studies) if all(c in s.controllers for s in studies)]
    found = [(c, kl_r(studies, c)[0]) for c in everywhere]
    return [(c, r) for c, r in found if r is not None]


def kl_correlations(studies: list[NavStudy], what: str) -> pd.DataFrame:
    """Per controller: kl_r over the studies (pearson_r) and how many points it used (`what`)."""
    return pd.DataFrame(
        [
            dict(zip(("controller", "pearson_r", what), (c, *kl_r(studies, c)), strict=True))
            for c in all_controllers(studies)
        ]
    )


def versions_text(metas: list[dict]) -> str:
    """`smfbench 0.1, python 3.11.9, numpy 1.26 / 2.0, ...`: every version the studies ran on."""
    found: dict[str, set[str]] = {}
    for m in metas:
        for k, v in (m.get("versions") or {}).items():
            found.setdefault(str(k), set()).add(str(v))
    order = ["smfbench", "python", *(p for p in PACKAGES if p != "smfbench")]
    names = [n for n in order if n in found] + sorted(set(found) - set(order))
    return ", ".join(f"{n} {' / '.join(sorted(found[n]))}" for n in names) or "versions unknown"


def all_metas(loaded: Loaded) -> list[dict]:
    """The meta of every stored study: navigation, filter, sweep point, map cell, certified."""
    return (
        [s.meta for s in loaded.navigation]
        + [s.meta for s in loaded.filters]
        + [p.study.meta for sw in loaded.sweeps for p in sw.points]
        + [c.study.meta for m in loaded.map_data() for c in m.cells]
        + [s.meta for c in loaded.certified for s in c.confirm.values()]
    )


def commits(metas: list[dict]) -> list[str]:
    """The studies' git commits, 12 characters each, sorted."""
    return sorted({str(m.get("git_commit"))[:12] for m in metas if m.get("git_commit")})


def errored_studies(loaded: Loaded) -> list[tuple[str, int, int]]:
    """(label, errored trials, trials) of every navigation study and sweep point with any."""
    studies = [(s.label, s) for s in loaded.navigation] + [
        (f"{sw.label}/{p.name}", p.study) for sw in loaded.sweeps for p in sw.points
    ]
    return [
        (label, sum(errs.values()), len(s.trials))
        for label, s in studies
        if (errs := errored(s.trials))
    ]


def study_records(loaded: Loaded) -> pd.DataFrame:
    """One row per study folder (navigation, filter, sweep point): its kind, folder, noise,
    trials, config hash, commit, wall time, errored trials and versions."""
    items = (
        [("navigation", s.label, s.meta, s.path, s) for s in loaded.navigation]
        + [("filter", s.label, s.meta, s.path, None) for s in loaded.filters]
        + [
            ("sweep point", f"{sw.label}/{p.name}", p.study.meta, p.study.path, p.study)
            for sw in loaded.sweeps
            for p in sw.points
        ]
    )
    data = []
    for kind, label, meta, path, nav in items:
        cfg = meta.get("config", {})
        noise = (
            cfg.get("noise", {}).get("measurement", {}).get("type", "-")
            if kind != "filter"
            else ", ".join(cfg.get("noise_types") or [])
        )
        data.append({"study": label, "kind": kind, "folder": path.name, "noise": noise})
        data[-1].update({k: meta.get(k) for k in ("trials", "config_hash", "git_commit")})
        data[-1]["wall_time_s"] = nan_to_none(meta.get("wall_time_s"))
        data[-1]["errored_trials"] = sum(errored(nav.trials).values()) if nav is not None else 0
        data[-1]["versions"] = versions_text([meta])
    return pd.DataFrame(data)


def noise_records(studies: list[NavStudy]) -> pd.DataFrame:
    """Per scenario: its measurement-noise type, outlier probability (mixed noise only) and the
    measurement and process noise's KL divergence from the equal-variance Gaussian."""
    data = []
    for s in studies:
        kind = str(s.noise.get("type", s.trials["noise"].iloc[0] if "noise" in s.trials else "?"))
        data.append({"scenario": s.label, "noise": kind})
        data[-1]["outlier_prob"] = s.noise.get("outlier_prob") if kind == "mixed" else None
        data[-1].update(kl_measurement=s.kl, kl_process=nan_to_none(s.meta.get("kl_process")))
    return pd.DataFrame(data)


def margin_scales(studies: list[NavStudy]) -> pd.DataFrame:
    """Per study, the controllers at a margin scale other than 1: their margin, scale, and
    whether the scale gives up the set's guarantee (below 1 on a margin that rests on it)."""
    return pd.DataFrame(
        [
            {
                "study": s.label,
                "controller": f.name,
                "margin": f.margin,
                "margin_scale": f.margin_scale,
                "guarantee_given_up": f.margin_scale < 1 and f.rests_on_margin,
            }
            for s in studies
            for f in s.facts.values()
            if f.margin_scale != 1.0
        ]
    )


def sweep_rates(sweep: Sweep) -> pd.DataFrame:
    """Per sweep point and controller (all_controllers' order): the swept values, the point's
    measurement KL and controller_rates."""
    ctrls = all_controllers([p.study for p in sweep.points])
    return pd.DataFrame(
        [
            {"sweep": sweep.label, "point": p.name, **{k: p.values.get(k) for k in sweep.keys}}
            | {"kl_measurement": p.study.kl, **r}
            for p in sweep.points
            for r in controller_rates(
                p.study.trials, [c for c in ctrls if c in p.study.controllers]
            ).to_dict("records")
        ]
    )
