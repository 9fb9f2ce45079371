"""The report's contents: every table of the loaded studies and maps, grouped under headings."""

from __future__ import annotations

from smfbench.report.certified import certified_sections
from smfbench.report.certified_joint import joint_certified_sections
from smfbench.report.falsify_sections import falsify_sections
from smfbench.report.frontier import frontier_sections, joint_sections
from smfbench.report.map_sections import map_sections
from smfbench.report.provenance import studies_section
from smfbench.report.safety_sections import safety_sections
from smfbench.report.sections import (
    Section,
    filter_sections,
    kl_correlation_section,
    kl_section,
    margin_scale_section,
    outcome_section,
    paired_section,
    path_section,
    rmse_section,
    success_section,
    sweep_sections,
)
from smfbench.store.loading import Loaded
from smfbench.store.pairing import same_held_out, same_trials

# a navigation study's tables, in the report's order
NAVIGATION = (
    success_section,
    outcome_section,
    paired_section,
    rmse_section,
    kl_section,
    kl_correlation_section,
    path_section,
)


def build(loaded: Loaded, pair: tuple[str, str] | None = None) -> list[tuple[str, list[Section]]]:
    """The report's sections, grouped under headings (`pair`: the two controllers maps compare)."""
    groups: list[tuple[str, list[Section]]] = []
    if loaded.navigation or loaded.filters or loaded.sweeps:  # a map's cells list their own
        groups.append(("Provenance", [studies_section(loaded)]))
    nav = loaded.navigation
    if nav:
        scales = margin_scale_section(nav, "margin_scale", "Navigation studies")
        groups.append(("Navigation studies", [t(nav) for t in NAVIGATION] + _present(scales)))
    if loaded.filters:
        groups.append(("Filter study", filter_sections(loaded.filters)))
    for sw in loaded.sweeps:
        groups.append((f"Sweep {sw.label}", sweep_sections(sw)))
    maps = loaded.map_data()
    for m in maps:
        if m.is_frontier:
            groups.append((f"Frontier {m.path.name}", frontier_sections(m)))
            for other in maps:
                if same_trials(m, other):
                    title = f"Frontier {m.path.name} with {other.path.name}'s controllers"
                    groups.append((title, joint_sections(m, other)))
        else:
            scales = margin_scale_section(
                [c.study for c in m.cells], f"map_margin_scale[{m.label}]", f"Map {m.label}"
            )
            groups.append(
                (
                    f"Map {m.path.name}",
                    map_sections(m, pair)
                    + safety_sections(m, loaded.map_data())
                    + _present(scales),
                )
            )
    for i, c in enumerate(loaded.certified):
        groups.append((f"Certified frontier {c.path.name}", certified_sections(c)))
        for old in loaded.certified[:i]:  # an earlier one on the same held-out trials
            if same_held_out(old, c):
                title = f"Certified frontier {c.path.name} beside {old.path.name}"
                groups.append((title, joint_certified_sections(old, c)))
    for fd in loaded.falsifications:
        groups.append((f"Falsification {fd.path.name}", falsify_sections(fd, loaded)))
    return groups


def _present(section: Section | None) -> list[Section]:
    return [section] if section is not None else []
