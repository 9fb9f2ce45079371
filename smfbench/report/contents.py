"""The report's contents: every table of the loaded studies and maps, grouped under headings."""

from __future__ import annotations

from smfbench.report import sections as nav
from smfbench.report.certified import certified_sections
from smfbench.report.certified_joint import joint_certified_sections
from smfbench.report.falsify_sections import falsify_sections
from smfbench.report.frontier import frontier_sections, joint_sections
from smfbench.report.map_sections import map_sections
from smfbench.report.provenance import studies_section
from smfbench.report.safety_sections import safety_sections
from smfbench.report.table import Section
from smfbench.store.loading import Loaded
from smfbench.store.pairing import same_held_out, same_trials

# a navigation study's tables, in the report's order
NAVIGATION = (
    nav.success_section,
    nav.outcome_section,
    nav.paired_section,
    nav.rmse_section,
    nav.kl_section,
    nav.kl_correlation_section,
    nav.path_section,
)
Groups = list[tuple[str, list[Section]]]


def build(loaded: Loaded, pair: tuple[str, str] | None = None) -> Groups:
    """The report's sections, grouped under headings (`pair`: the two controllers maps compare)."""
    groups: Groups = []
    if loaded.navigation or loaded.filters or loaded.sweeps:  # a map's cells list their own
        groups.append(("Provenance", [studies_section(loaded)]))
    studies = loaded.navigation
    if studies:
        scales = nav.margin_scale_section(studies, "margin_scale", "Navigation studies")
        groups.append(("Navigation studies", [t(studies) for t in NAVIGATION] + _present(scales)))
    if loaded.filters:
        groups.append(("Filter study", nav.filter_sections(loaded.filters)))
    groups += [(f"Sweep {sw.label}", nav.sweep_sections(sw)) for sw in loaded.sweeps]
    maps = loaded.map_data()
    for m in maps:
        if m.is_frontier:
            groups.append((f"Frontier {m.path.name}", frontier_sections(m)))
            groups += [
                (f"Frontier {m.path.name} with {o.path.name}'s controllers", joint_sections(m, o))
                for o in maps
                if same_trials(m, o)
            ]
            continue
        cells = [c.study for c in m.cells]
        scales = nav.margin_scale_section(cells, f"map_margin_scale[{m.label}]", f"Map {m.label}")
        tables = map_sections(m, pair) + safety_sections(m, maps) + _present(scales)
        groups.append((f"Map {m.path.name}", tables))
    for i, c in enumerate(loaded.certified):
        groups.append((f"Certified frontier {c.path.name}", certified_sections(c)))
        groups += [  # an earlier one on the same held-out trials
            (
                f"Certified frontier {c.path.name} beside {old.path.name}",
                joint_certified_sections(old, c),
            )
            for old in loaded.certified[:i]
            if same_held_out(old, c)
        ]
    groups += [
        (f"Falsification {fd.path.name}", falsify_sections(fd, loaded))
        for fd in loaded.falsifications
    ]
    return groups


def _present(section: Section | None) -> list[Section]:
    return [section] if section is not None else []
