"""Two certified frontiers that held out the same trials (store.pairing.same_held_out): the best
certified controller of the later one against the best of the earlier, setting by setting, on
their held-out arrivals paired by trial (analysis.verdict.newcomer_verdicts)."""

from __future__ import annotations

import pandas as pd

from smfbench.analysis.certified import joint_verdicts, newcomer_sides
from smfbench.report.table import Section, fmt_p, of, only, table
from smfbench.store.loading import CertifiedData


def _rate(arrivals, n) -> str:
    return f"{int(arrivals)}/{int(n)} ({100 * arrivals / n:.1f}%)"


def verdict_text(r) -> str:
    """`significantly above`, `not significantly below`, `tied` ..., or `the only certified`."""
    if pd.isna(r.old_best):
        return "the only certified"
    if r.new_arrivals == r.old_arrivals:
        return "tied"
    side = "above" if r.new_arrivals > r.old_arrivals else "below"
    return f"significantly {side}" if r.significant else f"not significantly {side}"


def summary(v: pd.DataFrame, old: str, new: str) -> str:
    """One computed sentence: where new's best arrives significantly more than old's best, where
    it is the only certified, where it is significantly below."""
    above, below, alone = newcomer_sides(v)
    parts = [
        f"significantly more in {len(above)} of {len(v)} settings ({', '.join(above)})"
        if above
        else f"significantly more in none of the {len(v)} settings",
    ]
    if alone:
        parts.append(f"the only certified controllers in {', '.join(alone)}")
    parts.append(
        f"significantly fewer in {', '.join(below)}" if below else "significantly fewer in none"
    )
    return f"{new}'s best certified controller arrives " + "; ".join(parts) + f" (against {old}'s)"


def _known(column: str):
    return lambda r: not pd.isna(getattr(r, column))


def joint_certified_sections(old: CertifiedData, new: CertifiedData) -> list[Section]:
    """The table of joint_verdicts, its summary sentence in the title."""
    v = joint_verdicts(old.held_out, new.held_out, new.spec)
    budget = float(new.spec["design"]["budget"])
    title = (
        f"Certified frontier {new.label} beside {old.label} (the same held-out trials): per "
        f"setting, the best controller each certified within {100 * budget:g}% against each "
        f"other, held-out arrivals paired by trial (exact McNemar, Holm over the settings "
        f"tested): {summary(v, old.label, new.label)}"
    )
    rival = _known("old_best")
    cells = [
        (new.x_key.split(".")[-1], "setting"),
        (f"best of {new.label}", "new_best"),
        ("its arrivals", of(_rate, "new_arrivals", "trials")),
        (f"best of {old.label}", only(rival, lambda r: r.old_best)),
        ("arrivals", only(rival, of(_rate, "old_arrivals", "trials"))),
        ("discordant", only(rival, lambda r: f"{int(r.new_only)}:{int(r.old_only)}")),
        ("p", only(_known("p_value"), of(fmt_p, "p_value"))),
        ("Holm p", only(_known("p_holm"), of(fmt_p, "p_holm"))),
        ("verdict", verdict_text),
    ]
    return [table("certified_joint", title, v, cells, left=3)]
