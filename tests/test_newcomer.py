"""A certified frontier of new controllers beside one of the old on the same held-out trials:
store.pairing.same_held_out and analysis.verdict.newcomer_verdicts, against brute force, scipy's
exact binomial test and the stored certified frontiers."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binomtest

from smfbench.analysis.certified import pooled
from smfbench.analysis.verdict import newcomer_verdicts, ranked
from smfbench.store.loading import load_certified
from smfbench.store.pairing import same_held_out

from conftest import ROOT

OLD, NEW = (
    ROOT / "results" / "frontier_random_certified",
    ROOT / "results" / "frontier_random_tube_certified",
)


def _trials(ix: int, ctrl: str, success: np.ndarray, collided: np.ndarray) -> pd.DataFrame:
    outcome = np.where(success, "reached", np.where(collided, "collision", "timeout"))
    n = len(success)
    return pd.DataFrame(
        {
            "ix": ix,
            "controller": ctrl,
            "trial": np.arange(n),
            "success": success,
            "outcome": outcome,
        }
    )


def _holm(p: list[float]) -> list[float]:
    """Holm's step-down adjustment, written out."""
    order = np.argsort(p)
    out, running = np.empty(len(p)), 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(p) - rank) * p[i]))
        out[i] = running
    return out.tolist()


def test_newcomer_verdicts_against_brute_force_and_scipy():
    rng = np.random.default_rng(3)
    n = 120
    old, new = [], []
    for ix in range(3):
        for ctrl, rate in (("a", 0.6), ("b", 0.8)):
            old.append(_trials(ix, ctrl, rng.uniform(size=n) < rate, rng.uniform(size=n) < 0.05))
        for ctrl, rate in (("x", 0.7 + 0.1 * ix), ("y", 0.5)):
            new.append(_trials(ix, ctrl, rng.uniform(size=n) < rate, np.zeros(n, bool)))
    new.append(_trials(3, "x", rng.uniform(size=n) < 0.9, np.zeros(n, bool)))  # only new
    old, new = pd.concat(old, ignore_index=True), pd.concat(new, ignore_index=True)
    v = newcomer_verdicts(old, new)
    assert v["ix"].tolist() == [0, 1, 2, 3]
    p = []
    for r in v.itertuples():
        g = new[new["ix"] == r.ix]
        arrivals = g.groupby("controller")["success"].sum()
        assert r.new_best == arrivals.idxmax() and r.new_arrivals == arrivals.max()
        if r.ix == 3:
            assert pd.isna(r.old_best) and pd.isna(r.p_value) and not r.significant
            continue
        h = old[old["ix"] == r.ix]
        best_old = h.groupby("controller")["success"].sum().idxmax()
        assert r.old_best == best_old
        a = g[g["controller"] == r.new_best].set_index("trial")["success"]
        b = h[h["controller"] == best_old].set_index("trial")["success"]
        assert (r.new_only, r.old_only) == (int((a & ~b).sum()), int((b & ~a).sum()))
        k, m = int(r.new_only), int(r.new_only + r.old_only)
        assert r.p_value == pytest.approx(binomtest(k, m, 0.5).pvalue)
        p.append(r.p_value)
    assert v["p_holm"].iloc[:3].tolist() == pytest.approx(_holm(p))


def test_ranked_breaks_ties_by_collisions_then_order():
    yes, no = np.ones(4, bool), np.zeros(4, bool)
    g = pd.concat(
        [
            _trials(0, "first", yes, no),
            _trials(0, "crashes", np.array([1, 1, 1, 0], bool), np.array([0, 0, 0, 1], bool)),
            _trials(0, "waits", np.array([1, 1, 1, 0], bool), no),
            _trials(0, "second", yes, no),
        ]
    )
    assert ranked(g) == ["first", "second", "waits", "crashes"]


def test_the_stored_tube_frontier_held_out_the_old_frontiers_trials():
    old, new = load_certified(OLD), load_certified(NEW)
    assert same_held_out(old, new) and same_held_out(new, old)
    assert not same_held_out(old, old)  # the same study (and every controller in both)
    other_seed = copy.deepcopy(new.spec)
    other_seed["seeds"]["confirm"] += 1
    assert not same_held_out(old, replace(new, spec=other_seed))
    ix = next(iter(new.confirm))
    study = new.confirm[ix]
    meta = copy.deepcopy(study.meta)
    meta["config"]["seed"] += 1
    moved = replace(new, confirm={**new.confirm, ix: replace(study, meta=meta)})
    assert not same_held_out(old, moved)
    # the stored figures: the brute-force counts of the two folders' held-out trials
    v = newcomer_verdicts(pooled(old.held_out), pooled(new.held_out))
    for r in v.itertuples():
        t = new.held_out[r.ix]
        assert r.new_arrivals == int(t[t["controller"] == r.new_best]["success"].sum())
        if r.ix in old.held_out:
            t = old.held_out[r.ix]
            assert r.old_arrivals == int(t[t["controller"] == r.old_best]["success"].sum())


def test_the_joint_section_states_what_its_rows_say():
    """REPORT.md's joint table: a row per setting of the newer frontier, its verdicts from the
    rows' own counts and Holm p, the title's sentence counted from them."""
    from smfbench.report.certified_joint import joint_certified_sections

    old, new = load_certified(OLD), load_certified(NEW)
    (section,) = joint_certified_sections(old, new)
    v = section.data
    assert v["setting"].tolist() == [new.setting(ix) for ix in sorted(new.held_out)]
    verdicts = [row[-1] for row in section.rows]
    for r, said in zip(v.itertuples(), verdicts, strict=True):
        if r.ix not in old.held_out:
            assert said == "the only certified"
            continue
        side = "above" if r.new_arrivals > r.old_arrivals else "below"
        assert said == (f"significantly {side}" if r.p_holm < 0.05 else f"not significantly {side}")
    pairs = zip(v["setting"], verdicts, strict=True)
    above = [s for s, said in pairs if said == "significantly above"]
    assert f"significantly more in {len(above)} of {len(v)} settings ({', '.join(above)})" in (
        section.title
    )
