"""What a stored falsification says, as frames: falsification rates, episodes to falsify, the
worst robustness, the search against its random baseline (paired by scene), the certificate's
claim, and the cross-replays of the counterexamples."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import pandas as pd

from smfbench.store.stats import paired_mcnemar, wilson_interval
from smfbench.store.summary import UNSAFE_OUTCOMES

GROUP = ["setting", "setting_label", "controller", "optimizer"]


def falsification_rates(searches: pd.DataFrame, order: list[str] | None = None) -> pd.DataFrame:
    """Per setting, controller and optimizer (ARCH-COMP's figures): searches, those that found a
    collision or exit (rate, Wilson 95%), median episodes to falsify among them, the worst
    robustness, episodes run; for a filtered controller the searches that found one while its
    certificate covered the step and the worst robustness before a lapse."""
    rows = []
    for (s, label, ctrl, opt), g in searches.groupby(GROUP, sort=False):
        n, k = len(g), int(g["falsified"].sum())
        lo, hi = wilson_interval(k, n)
        to_falsify = pd.to_numeric(g["episodes_to_falsify"], errors="coerce").dropna()
        filtered = bool(g["filtered"].iloc[0])
        rows.append(
            {
                "setting": int(s),
                "setting_label": label,
                "controller": ctrl,
                "optimizer": opt,
                "searches": n,
                "falsified": k,
                "rate": k / n,
                "rate_lo": lo,
                "rate_hi": hi,
                "median_episodes_to_falsify": float(to_falsify.median()) if k else None,
                "worst_robustness_m": float(g["best_robustness_m"].min()),
                "episodes": int(g["episodes"].sum()),
                "budget": int(g["budget"].max()),
                "filtered": filtered,
                "violated_before_lapse": int(g["violated_before_lapse"].sum())
                if filtered
                else None,
                "worst_cert_robustness_m": float(g["worst_cert_robustness_m"].min())
                if filtered
                else None,
            }
        )
    out = pd.DataFrame(rows)
    if order and not out.empty:
        rank = {c: i for i, c in enumerate(order)}
        out = out.sort_values(
            ["setting", "controller", "optimizer"],
            key=lambda col: col.map(rank) if col.name == "controller" else col,
            kind="stable",
        ).reset_index(drop=True)
    return out


def against_baseline(
    searches: pd.DataFrame, search: str = "cma", baseline: str = "random"
) -> pd.DataFrame:
    """The search against its baseline, paired by (setting, controller, scene, run): scenes
    falsified by each, by one only (exact McNemar), median episodes to falsify of each over the
    pairs both falsified and over their own falsified scenes."""
    keys = ["setting", "setting_label", "controller", "scene", "run"]
    a = searches[searches["optimizer"] == search]
    b = searches[searches["optimizer"] == baseline]
    both = a.merge(b, on=keys, how="inner", suffixes=("_s", "_b")).set_index(keys)
    rows = []
    for (s, label, ctrl), g in both.groupby(level=[0, 1, 2], sort=False):
        fa, fb = g["falsified_s"].to_numpy(bool), g["falsified_b"].to_numpy(bool)
        only_a, only_b, p = paired_mcnemar(fa, fb)
        ea = pd.to_numeric(g["episodes_to_falsify_s"], errors="coerce")
        eb = pd.to_numeric(g["episodes_to_falsify_b"], errors="coerce")
        rows.append(
            {
                "setting": int(s),
                "setting_label": label,
                "controller": ctrl,
                "scenes": len(g),
                f"{search}_falsified": int(fa.sum()),
                f"{baseline}_falsified": int(fb.sum()),
                f"only_{search}": only_a,
                f"only_{baseline}": only_b,
                "p_mcnemar": p,
                f"{search}_median_episodes": _median(ea[fa]),
                f"{baseline}_median_episodes": _median(eb[fb]),
                f"{search}_worst_robustness_m": float(g["best_robustness_m_s"].min()),
                f"{baseline}_worst_robustness_m": float(g["best_robustness_m_b"].min()),
                f"{search}_lower_robustness": int(
                    (g["best_robustness_m_s"] < g["best_robustness_m_b"]).sum()
                ),
            }
        )
    return pd.DataFrame(rows)


def _median(values: pd.Series) -> float | None:
    v = values.dropna()
    return float(np.median(v)) if len(v) else None


def cross_matrix(cross: pd.DataFrame, order: list[str] | None = None) -> pd.DataFrame:
    """Rows: the controller a counterexample was found on (source); columns: the controller it
    was replayed on; cells: replays that collided or left the workspace / replays."""
    if cross.empty:
        return pd.DataFrame()
    hit = cross["outcome"].isin(UNSAFE_OUTCOMES)
    t = cross.assign(hit=hit).groupby(["source", "controller"])["hit"].agg(["sum", "count"])
    names = order or sorted(set(cross["source"]) | set(cross["controller"]))
    out = pd.DataFrame(index=[n for n in names if n in t.index.get_level_values(0)])
    for c in names:
        col = []
        for src in out.index:
            if (src, c) in t.index:
                s, n = t.loc[(src, c)]
                col.append(f"{int(s)}/{int(n)}")
            else:
                col.append("-" if src == c else "")
        out[c] = col
    out.index.name = "found on"
    return out


BOUNDED_FAMILIES = ("uniform", "bias", "drift", "adversarial")


def _same_setting(cell_cfg: dict, setting_cfg: dict) -> bool:
    """A Monte Carlo cell of the falsified setting: its scenes (generator, seed) and bounds."""

    def key(c: dict):
        noise = c.get("noise", {})
        return (
            c.get("seed"),
            c.get("scene", {}).get("generator"),
            list(noise.get("process", {}).get("bound", [])),
            list(noise.get("measurement", {}).get("bound", [])),
        )

    return key(cell_cfg) == key(setting_cfg)


def monte_carlo_rates(
    settings: list[dict], order: list[str], cells: Iterable[tuple[str, dict, pd.DataFrame]]
) -> pd.DataFrame:
    """Per falsified setting (meta.json `settings`), controller and bounded family: the
    collisions or exits of the Monte Carlo trials on the same scenes and bounds, from `cells`
    (map name, cell config, cell trials; the map with most trials where two have the
    controller)."""
    rows = []
    cells = list(cells)
    for s, setting in enumerate(settings):
        for ctrl in order:
            for family in BOUNDED_FAMILIES:
                best = None
                for name, cfg, trials in cells:
                    if cfg.get("noise", {}).get("measurement", {}).get("type") != family:
                        continue
                    if not _same_setting(cfg, setting["config"]):
                        continue
                    t = trials[trials["controller"] == ctrl]
                    if len(t) and (best is None or len(t) > best[1]):
                        hit = int(t["outcome"].isin(UNSAFE_OUTCOMES).sum())
                        best = (hit, len(t), name)
                if best is not None:
                    rows.append(
                        {
                            "setting": s,
                            "setting_label": setting["label"],
                            "controller": ctrl,
                            "family": family,
                            "collisions_or_exits": best[0],
                            "trials": best[1],
                            "map": best[2],
                        }
                    )
    return pd.DataFrame(rows)


def beside_monte_carlo(rates: pd.DataFrame, mc: pd.DataFrame) -> list[tuple[tuple, pd.DataFrame]]:
    """Per row of falsification_rates searched by its first optimizer with Monte Carlo cells on
    the same setting and controller: (the row, those rows of monte_carlo_rates)."""
    first = rates[rates["optimizer"] == rates["optimizer"].iloc[0]]
    out = []
    for r in first.itertuples(index=False):
        cells = mc[(mc["setting"] == r.setting) & (mc["controller"] == r.controller)]
        out += [(r, cells)] if len(cells) else []
    return out


FAILED, HEURISTIC = "failed proof", "heuristic"  # what a collision while certified says


def proof_state(violated: int, guaranteed: bool) -> str | None:
    """What collisions or exits while a filtered controller's certificate covered the step say:
    FAILED (its set is guaranteed: a failed proof), HEURISTIC (it is not: no proof); None
    without any."""
    if not violated:
        return None
    return FAILED if guaranteed else HEURISTIC


def worst_case(
    searches: pd.DataFrame, order: list[str], search: str = "cma", baseline: str = "random"
) -> pd.DataFrame:
    """Per controller (in `order`) searched by `search`: the scenes it falsified of those it
    searched, what `baseline` falsified on the same scenes (None where it did not run), the
    episodes run, and for a filtered controller the scenes with a collision or exit while a
    certificate covered the step and the worst robustness before a lapse, over both searches."""
    rates = falsification_rates(searches, order)
    rows = []
    for ctrl in order:
        a = rates[(rates["controller"] == ctrl) & (rates["optimizer"] == search)]
        b = rates[(rates["controller"] == ctrl) & (rates["optimizer"] == baseline)]
        if a.empty:
            continue
        both = rates[rates["controller"] == ctrl]
        rows.append(
            {
                "controller": ctrl,
                "falsified": int(a["falsified"].sum()),
                "searches": int(a["searches"].sum()),
                "baseline_falsified": int(b["falsified"].sum()) if not b.empty else None,
                "episodes": int(a["episodes"].sum()),
                "filtered": bool(a["filtered"].iloc[0]),
                "violated_before_lapse": int(both["violated_before_lapse"].sum()),
                "worst_cert_robustness_m": float(both["worst_cert_robustness_m"].min()),
            }
        )
    return pd.DataFrame(rows)
