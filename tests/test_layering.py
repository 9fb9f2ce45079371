"""The package's imports go one way (STYLE: sim/, estimators/, mpc/ know nothing of studies/,
store/, report/; nothing imports cli; the report package has no circle): read from the source
with ast, every import counted, also those inside functions."""

from __future__ import annotations

import ast
from pathlib import Path

import smfbench

ROOT = Path(smfbench.__file__).parent


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph() -> dict[str, set[str]]:
    """smfbench module -> the smfbench modules it imports (a `from pkg import name` that names
    a submodule counts as importing that submodule)."""
    modules = {_module(p): p for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.split(".")[0] == "smfbench")
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module.split(".")[0] != "smfbench":
                    continue
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    deps.add(sub if sub in modules else node.module)
        graph[name] = {d for d in deps if d in modules and d != name}
    return graph


def cycles(graph: dict[str, set[str]], within: str) -> list[list[str]]:
    """Every elementary cycle through modules under `within` (each listed once, from its
    smallest module), found by depth-first search."""
    nodes = sorted(n for n in graph if n.startswith(within))
    found = []
    for start in nodes:
        stack = [(start, [start])]
        while stack:
            node, path = stack.pop()
            for nxt in sorted(graph[node]):
                if nxt == start:
                    found.append(path)
                elif nxt.startswith(within) and nxt not in path and nxt > start:
                    stack.append((nxt, [*path, nxt]))
    return found


def test_graph_sees_lazy_imports():
    g = import_graph()  # function-level imports are edges too
    assert "smfbench.report.render" in g["smfbench.cli"]
    assert "smfbench.studies.runner" in g["smfbench.studies.grid"]


def test_cycle_finder_on_a_known_graph():
    g = {"p.a": {"p.b"}, "p.b": {"p.c"}, "p.c": {"p.a"}, "p.d": {"p.a"}, "q.e": set()}
    assert cycles(g, "p.") == [["p.a", "p.b", "p.c"]]
    assert cycles({"p.a": {"p.b"}, "p.b": set()}, "p.") == []


def test_report_package_has_no_import_circle():
    g = import_graph()
    assert cycles(g, "smfbench.report") == []
    # data loads: it imports nothing else of the report package
    assert not {m for m in g["smfbench.report.data"] if m.startswith("smfbench.report")}


def test_lower_layers_know_nothing_of_studies_store_report():
    g = import_graph()
    upper = ("smfbench.studies", "smfbench.store", "smfbench.report", "smfbench.cli")
    for name, deps in g.items():
        if name.startswith(("smfbench.sim", "smfbench.estimators", "smfbench.mpc")):
            assert not [d for d in deps if d.startswith(upper)], name
        if name != "smfbench.__main__":  # `python -m smfbench` is the CLI's other entry
            assert "smfbench.cli" not in deps, name
