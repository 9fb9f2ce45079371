"""Success-rate figure: every sibling scenario, Wilson 95% intervals."""

from __future__ import annotations

from pathlib import Path

from smfbench.figures.common import (
    Drawn,
    _colors,
    _fig_legend,
    _figure,
    _save,
    _scenario,
)
from smfbench.store.loading import controller_order
from smfbench.store.results import read_parquet
from smfbench.store.stats import wilson_interval


def _fig_success(sibs, out: Path) -> Drawn:
    studies = []
    for d, meta in sibs:
        tr = read_parquet(d / "trials.parquet")
        studies.append((_scenario(d, meta), meta, tr))
    ctrls: list[str] = []
    for _, meta, tr in studies:
        ctrls += [c for c in controller_order(meta, tr["controller"].unique()) if c not in ctrls]
    colors = _colors(ctrls)
    fig, ax = _figure(figsize=(max(6.0, 2.2 * len(studies) + 2.5), 4.6))
    width = 0.8 / max(len(ctrls), 1)
    ns = set()
    for j, c in enumerate(ctrls):
        xs, ys, lo, hi = [], [], [], []
        for i, (_, _, tr) in enumerate(studies):
            g = tr[tr["controller"] == c]
            if g.empty:
                continue
            k, n = int(g["success"].astype(bool).sum()), len(g)
            ns.add(n)
            a, b = wilson_interval(k, n)
            xs.append(i - 0.4 + width * (j + 0.5))
            ys.append(100.0 * k / n)
            lo.append(100.0 * (k / n - a))
            hi.append(100.0 * (b - k / n))
        ax.bar(
            xs,
            ys,
            width * 0.92,
            color=colors[c],
            label=c,
            yerr=[lo, hi],
            capsize=3,
            error_kw={"lw": 1.0},
        )
        for x, y in zip(xs, ys, strict=True):
            ax.text(
                x,
                1.5,
                f"{y:.0f}",
                ha="center",
                va="bottom",
                fontsize=8,
                color="white",
                fontweight="bold",
            )
    ax.set_xticks(range(len(studies)))
    ax.set_xticklabels(
        [f"{s}\nKL = {float(m.get('kl_measurement') or 0):.2f}" for s, m, _ in studies]
    )
    ax.set_ylim(0, 109)
    ax.set_ylabel("success rate [%]")
    ax.set_xlabel("scenario (measurement noise, KL from the Gaussian in nats)")
    trials_txt = "/".join(str(n) for n in sorted(ns))
    ax.set_title(f"Navigation success rate with Wilson 95% intervals ({trials_txt} trials each)")
    _fig_legend(fig, ax)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, out / "success_rates.png")
