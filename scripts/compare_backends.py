"""Closed-loop agreement of two QP backends: studies run with each, paired trial by trial.

Usage: python scripts/compare_backends.py REF_DIR:NEW_DIR[:LABEL] ...
Each pair is a study folder run with the reference backend (e.g. the stored results/mixed, OSQP;
or a map cell's folder, results/map_random/type=mixed,bound=[...]) and one run on the same config
with the other (e.g. out/mixed_daqp, `--set mpc.qp_solver=daqp`). Trials pair by (controller,
trial): the same noise and scene in trial i whatever the backend. Per cell: the success counts,
the discordant pairs b (reference only) and c (new only), the exact McNemar p and its Holm
adjustment over every cell given, the outcomes that differ, the median |difference| of the
minimum clearance. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smfbench.store.stats import holm, paired_mcnemar  # noqa: E402


def compare(pairs: list[tuple[Path, Path, str]]) -> list[str]:
    """The markdown lines of the comparison."""
    rows = []
    for ref_dir, new_dir, label in pairs:
        ref = pd.read_parquet(ref_dir / "trials.parquet")
        new = pd.read_parquet(new_dir / "trials.parquet")
        m = ref.merge(new, on=["controller", "trial"], suffixes=("_ref", "_new"), validate="1:1")
        if len(m) != len(new):
            raise SystemExit(
                f"{new_dir}: {len(new) - len(m)} trials without a partner in {ref_dir}"
            )
        if "seed_ref" in m and not (m["seed_ref"] == m["seed_new"]).all():
            raise SystemExit(f"{new_dir}: seeds differ from {ref_dir}")
        for ctrl, g in m.groupby("controller", sort=False):
            b, c, p = paired_mcnemar(g["success_ref"].to_numpy(), g["success_new"].to_numpy())
            dclear = (g["min_clearance_m_ref"] - g["min_clearance_m_new"]).abs()
            rows.append(
                dict(
                    cell=label,
                    controller=ctrl,
                    n=len(g),
                    ref=int(g["success_ref"].sum()),
                    new=int(g["success_new"].sum()),
                    b=b,
                    c=c,
                    p=p,
                    outcomes=int((g["outcome_ref"] != g["outcome_new"]).sum()),
                    dclear=float(dclear.median()),
                )
            )
    adj = holm([r["p"] for r in rows])
    out = [
        "| cell | controller | trials | successes ref / new | b (ref only) | c (new only) | "
        "exact McNemar p | Holm p | outcomes differing | median abs. diff. min clearance [m] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r, a in zip(rows, adj, strict=True):
        out.append(
            f"| {r['cell']} | {r['controller']} | {r['n']} | {r['ref']} / {r['new']} | {r['b']} | "
            f"{r['c']} | {r['p']:.3g} | {a:.3g} | {r['outcomes']} | {r['dclear']:.2g} |"
        )
    low = min(adj) if len(adj) else 1.0
    out += ["", f"{len(rows)} cells, smallest Holm-adjusted p {low:.3g}."]
    return out


def main() -> None:
    """Parse the pairs and print the table."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("pairs", nargs="+", help="REF_DIR:NEW_DIR[:LABEL]")
    args = ap.parse_args()
    pairs = []
    for spec in args.pairs:
        parts = spec.split(":")
        if len(parts) not in (2, 3):
            raise SystemExit(f"compare_backends.py: {spec!r} is not REF_DIR:NEW_DIR[:LABEL]")
        label = parts[2] if len(parts) == 3 else Path(parts[1]).name
        pairs.append((Path(parts[0]), Path(parts[1]), label))
    print("\n".join(compare(pairs)))


if __name__ == "__main__":
    main()
