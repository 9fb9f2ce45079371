"""analysis.filters of loaded filter studies (store.loading.FilterStudy): a summary in the
config's noise order, each SMF-type filter's improvement, the rows of chosen filters per noise
(the SMF on both sets beside the UKF, outlier-robust filters beside their twins)."""

from __future__ import annotations

import pandas as pd

from smfbench.analysis import filters, roles
from smfbench.config.schema import DEFAULT_FILTERS
from smfbench.store.loading import FilterStudy


def summary_in_order(study: FilterStudy) -> pd.DataFrame:
    """The study's summary in the config's noise order, the SMF and UKF first."""
    noises = study.meta.get("config", {}).get("noise_types") or []
    return filters.in_order(study.summary, noises, DEFAULT_FILTERS)


def summaries_in_order(studies: list[FilterStudy]) -> pd.DataFrame:
    """Every study's summary_in_order in one frame, the study's label in column study."""
    frames = [summary_in_order(st).assign(study=st.label) for st in studies]
    return pd.concat(frames, ignore_index=True)


def improvement_records(studies: list[FilterStudy], columns: list[str]) -> tuple[list[dict], bool]:
    """analysis.filters.improvements of every study over its first UKF entry, and whether any
    names another SMF-type filter than the SMF (then every record names its filter)."""
    smf, recs = DEFAULT_FILTERS[0], []
    for st in studies:
        given = st.meta.get("noise_given", {})
        recs += filters.improvements(summary_in_order(st), columns, given, smf, st.label)
    named = any("filter" in rec for rec in recs)
    for rec in recs if named else []:
        rec.setdefault("filter", smf)
    return recs, named


def filter_rows(
    study: FilterStudy, chosen: tuple[str, ...] = DEFAULT_FILTERS, noises: list[str] | None = None
) -> list[tuple]:
    """analysis.filters.filter_rows of a filter study, in the given noise order (default: the
    config's)."""
    df = study.summary
    if noises is None:
        noises = study.meta.get("config", {}).get("noise_types") or sorted(df["noise"].unique())
    return filters.filter_rows(df, chosen, noises)


def set_filter_rows(study: FilterStudy) -> list[tuple]:
    """filter_rows of the study's ellipsoidal SMF, zonotopic SMF and UKF (roles.set_filters;
    [] without all three)."""
    three = roles.set_filters(study.facts)
    return filter_rows(study, three) if three else []


def outlier_rows(study: FilterStudy) -> list[tuple]:
    """(a, b, noise, a's row, b's row) per outlier-robust filter and its reset-rule twin
    (roles.outlier_twins) and per noise with both, the noises by name."""
    noises = sorted(set(study.summary["noise"]))
    twins = roles.outlier_twins(study.meta.get("filters") or [])
    return [(a, b, *row) for a, b in twins for row in filter_rows(study, (a, b), noises)]
