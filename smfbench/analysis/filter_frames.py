"""analysis.filters of a loaded filter study (store.loading.FilterStudy): its summary in the
config's noise order, each SMF-type filter's improvement, the rows of chosen filters per noise."""

from __future__ import annotations

import pandas as pd

from smfbench.analysis import filters
from smfbench.config.schema import DEFAULT_FILTERS
from smfbench.store.loading import FilterStudy


def summary_in_order(study: FilterStudy) -> pd.DataFrame:
    """The study's summary in the config's noise order, the SMF and UKF first."""
    noises = study.meta.get("config", {}).get("noise_types") or []
    return filters.in_order(study.summary, noises, DEFAULT_FILTERS)


def study_improvements(study: FilterStudy, columns: list[str]) -> list[dict]:
    """analysis.filters.improvements of a filter study, over its first UKF entry."""
    given = study.meta.get("noise_given", {})
    smf = DEFAULT_FILTERS[0]
    return filters.improvements(summary_in_order(study), columns, given, smf, study.label)


def filter_rows(
    study: FilterStudy, chosen: tuple[str, ...] = DEFAULT_FILTERS, noises: list[str] | None = None
) -> list[tuple]:
    """analysis.filters.filter_rows of a filter study, in the given noise order (default: the
    config's)."""
    df = study.summary
    if noises is None:
        noises = study.meta.get("config", {}).get("noise_types") or sorted(df["noise"].unique())
    return filters.filter_rows(df, chosen, noises)
