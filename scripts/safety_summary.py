"""The safety filter's figures of a navigation map (issue 19): per cell, each controller's
collisions counted from the true trajectories (with the Wilson 95% upper bound), the collisions
with a certificate covering them, arrivals, timeouts and overrides, and every filtered controller
against its unfiltered self on the same trials (exact McNemar on arrivals and on collisions).

Usage: python scripts/safety_summary.py MAP_DIR [--pair-with OTHER_MAP_DIR ...]
An unfiltered controller missing from MAP_DIR (e.g. smf_mpc in map_safety) is taken from the
same cell of the first OTHER_MAP_DIR that has it (results/map_random: the trials are paired,
same seed and scenes).
Reads each cell's trials.parquet, or its parts/ while a map is still running.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smfbench.store.stats import paired_mcnemar, wilson_interval  # noqa: E402


def cell_trials(cell: Path) -> pd.DataFrame | None:
    """A cell's trial rows (trials.parquet, else the finished part files)."""
    if (cell / "trials.parquet").is_file():
        return pd.read_parquet(cell / "trials.parquet")
    parts = sorted((cell / "parts").glob("trial_*.parquet"))
    return pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True) if parts else None


def covered(row) -> bool:
    """Whether a collision happened while a certificate covered the step (no lapse before)."""
    lapse = row.get("safety_lapse_step")
    return lapse is None or pd.isna(lapse) or int(row["steps"]) <= int(lapse)


def summarise(map_dir: Path, pair_dirs: list[Path]) -> list[str]:
    """The markdown lines of both tables."""
    lines = [
        "| cell | controller | n | collisions | Wilson 95% upper | collisions covered by a "
        "certificate | arrived | timeout | mean overrides | max run | trials with a lapse |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    pairs = [
        "| cell | filtered vs unfiltered | n paired | arrived (filt / unfilt) | McNemar b / c, p "
        "| collisions (filt / unfilt) | McNemar b / c, p | timeouts (filt / unfilt) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for cell in sorted(p for p in map_dir.iterdir() if p.is_dir() and p.name != "plots"):
        t = cell_trials(cell)
        if t is None:
            continue
        n_min = t.groupby("controller").size().min()
        t = t[t.trial < n_min]  # a running map: the trials every controller has finished
        for pair_dir in pair_dirs:
            if not (pair_dir / cell.name).is_dir():
                continue
            other = cell_trials(pair_dir / cell.name)
            missing = {c[: -len("_safe")] for c in t.controller.unique() if c.endswith("_safe")}
            missing -= set(t.controller.unique())
            if other is not None and missing:
                extra = other[other.controller.isin(missing) & (other.trial < n_min)]
                t = pd.concat([t, extra], ignore_index=True)
        for name, g in sorted(t.groupby("controller")):
            n = len(g)
            col = g.outcome == "collision"
            hi = wilson_interval(int(col.sum()), n)[1]
            cov = (
                int(sum(covered(r) for _, r in g[col].iterrows()))
                if "safety_lapse_step" in g
                else "-"
            )
            filt = name.endswith("_safe")
            lapses = int(g.safety_lapse_step.notna().sum()) if filt else "-"
            lines.append(
                f"| {cell.name} | {name} | {n} | {int(col.sum())} | {hi:.3f} | "
                f"{cov if filt else '-'} | {int((g.outcome == 'reached').sum())} | "
                f"{int((g.outcome == 'timeout').sum())} | "
                + (
                    f"{g.safety_overrides.mean():.1f} | {int(g.safety_max_run.max())} | "
                    if filt
                    else "- | - | "
                )
                + f"{lapses} |"
            )
        for name in sorted(t.controller.unique()):
            if not name.endswith("_safe"):
                continue
            base = name[: -len("_safe")]
            a = t[t.controller == name].set_index("trial").sort_index()
            b = t[t.controller == base].set_index("trial").sort_index()
            common = a.index.intersection(b.index)
            if not len(common):
                continue
            a, b = a.loc[common], b.loc[common]
            ra, rb = (a.outcome == "reached").to_numpy(), (b.outcome == "reached").to_numpy()
            ca, cb = (a.outcome == "collision").to_numpy(), (b.outcome == "collision").to_numpy()
            b1, c1, p1 = paired_mcnemar(ra, rb)
            b2, c2, p2 = paired_mcnemar(ca, cb)
            pairs.append(
                f"| {cell.name} | {name} vs {base} | {len(common)} | {ra.sum()} / {rb.sum()} | "
                f"{b1} / {c1}, {p1:.3g} | {ca.sum()} / {cb.sum()} | {b2} / {c2}, {p2:.3g} | "
                f"{(a.outcome == 'timeout').sum()} / {(b.outcome == 'timeout').sum()} |"
            )
    return lines + [""] + pairs


def main() -> None:
    """Print both tables as markdown."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("map_dir", type=Path)
    ap.add_argument("--pair-with", type=Path, action="append", default=[])
    args = ap.parse_args()
    print("\n".join(summarise(args.map_dir, args.pair_with)))


if __name__ == "__main__":
    main()
