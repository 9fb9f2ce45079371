"""The computed tables of docs/statistics.md (issue 29): sample sizes, the decision rule on
Bernoulli streams, and the cost of certifying the stored frontier's grid.

    .venv/bin/python scripts/statistics_tables.py [--frontier results/frontier_random]

prints markdown; tests/test_statistics_doc.py checks the first two tables in the doc against it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from smfbench.analysis.certify import (
    ALPHA,
    CERTIFY_BETS,
    anytime_upper,
    cp_upper,
    pct,
    simulate,
    trials_needed,
)
from smfbench.analysis.plan import cost_summary, simulate_chains

BUDGETS = (0.05, 0.01, 0.001)


def sample_size_table() -> str:
    """Trials a claim `rate <= budget` needs at 95%: fixed design (exact) and the sequential
    rule at 0 collisions (block 1, i.e. its first look that can certify)."""
    rows = [
        "| budget | 0 collisions | 1 collision | 2 collisions | sequential rule, 0 collisions |",
        "|---:|---:|---:|---:|---:|",
    ]
    w0 = dict((c, w) for c, w in CERTIFY_BETS)[0.0]
    for b in BUDGETS:
        fixed = [trials_needed(k, b) for k in (0, 1, 2)]
        n = fixed[0]
        while anytime_upper(0, n) > b:
            n += 1
        rows.append(f"| {pct(b)} | {fixed[0]:,} | {fixed[1]:,} | {fixed[2]:,} | {n:,} |")
    return "\n".join(rows) + f"\n\n(the sequential rule's weight on a collision-free stream: {w0})"


def bound_table() -> str:
    """The exact one-sided 95% upper bound of a few counts the report prints (a fixed number of
    trials), beside the anytime-valid bound of the sequential rule (trials chosen by the data)."""
    rows = [
        "| collisions / trials | exact upper bound | anytime-valid upper bound |",
        "|:---|---:|---:|",
    ]
    counts = [(0, 50), (0, 100), (0, 299), (0, 310), (0, 350)]
    counts += [(1, 473), (1, 600), (2, 600), (0, 2995)]
    for k, n in counts:
        rows.append(
            f"| {k}/{n} | {pct(cp_upper(k, n, ALPHA))} | {pct(anytime_upper(k, n, ALPHA))} |"
        )
    return "\n".join(rows)


def rule_table(runs: int = 2000) -> str:
    """The rule at a 1% budget (the default design: block 10, cap 600) on streams of known
    rates."""
    theta = 0.01
    df = simulate([0.0, theta / 2, theta, 2 * theta, 5 * theta], theta, runs=runs, seed=0)
    rows = [
        "| true rate | certified | stopped as exceeding | stopped as futile | median trials | "
        "mean trials |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for r in df.itertuples():
        rows.append(
            f"| {pct(r.rate)} | {r.certified:.3f} | {r.exceeds:.3f} | {r.futile:.3f} | "
            f"{r.median_trials:g} | {r.mean_trials:.0f} |"
        )
    return "\n".join(rows) + f"\n\n({runs} streams per rate)"


def frontier_points(folder: Path) -> pd.DataFrame:
    """(ix, controller, scale, collisions, n) of every point of a stored frontier (all trials)."""
    import json

    spec = json.loads((folder / "map.json").read_text())
    rows = []
    for c in spec["cells"]:
        t = pd.read_parquet(folder / c["dir"] / "trials.parquet")
        for ctrl, g in t.groupby("controller", sort=False):
            rows.append(
                {
                    "ix": c["ix"],
                    "controller": ctrl,
                    "scale": float(c["y"]),
                    "collisions": int((g["outcome"] == "collision").sum()),
                    "n": len(g),
                }
            )
    return pd.DataFrame(rows)


def cost_table(folder: Path, budget: float = 0.01, cap: int = 600, runs: int = 200) -> str:
    """The certified frontier's expected cost on the stored grid (simulate_chains)."""
    plan = simulate_chains(frontier_points(folder), budget, cap=cap, runs=runs, seed=0)
    s = cost_summary(plan, budget, cap=cap)
    return "\n".join(
        [
            "| | trials (episodes) | CPU hours at 0.1 s an episode |",
            "|:---|---:|---:|",
            f"| sequential test, expected | {s['sequential_trials']:,.0f} | "
            f"{s['sequential_cpu_h']:.1f} |",
            f"| fixed design, {trials_needed(0, budget)} a point | "
            f"{s['fixed_design_trials']:,} | {s['fixed_cpu_h']:.1f} |",
            f"| fixed design at the cap {cap} | {s['cap_design_trials']:,} | "
            f"{s['cap_design_trials'] * 0.1 / 3600:.1f} |",
            f"| ordering trials (50 a point) | {s['order_trials']:,} | "
            f"{s['order_trials'] * 0.1 / 3600:.1f} |",
            "",
            f"({s['points']} points; the sequential test spends {100 * s['share_of_fixed']:.0f}% "
            f"of the fixed design; points certified in at least half the runs: "
            f"{int((plan['certified_share'] >= 0.5).sum())}; {runs} runs)",
        ]
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frontier", type=Path, default=None, help="a stored frontier (map.json)")
    args = ap.parse_args()
    print("## Sample sizes\n\n" + sample_size_table() + "\n")
    print("## Exact bounds\n\n" + bound_table() + "\n")
    print("## The rule on Bernoulli streams\n\n" + rule_table() + "\n")
    if args.frontier is not None:
        print("## Cost on the stored grid\n\n" + cost_table(args.frontier) + "\n")


if __name__ == "__main__":
    main()
