"""The package's imports go one way (STYLE: sim/, estimators/, mpc/ know nothing of studies/,
store/, report/; nothing imports cli; no import circle anywhere): read from the source with ast,
every import counted, also those inside functions (a lazy import that only hides a circle is
still one); only those under `if TYPE_CHECKING:` are left out, as they never run."""

from __future__ import annotations

import ast
from pathlib import Path

import smfbench

ROOT = Path(smfbench.__file__).parent


def _module_names(root: Path) -> dict[str, Path]:
    """Dotted module name -> file, for the package at `root` (a package is its __init__)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    """`TYPE_CHECKING` or `typing.TYPE_CHECKING`."""
    if isinstance(test, ast.Name):
        return test.id == "TYPE_CHECKING"
    return isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement of a module, at any depth, except those under `if TYPE_CHECKING:`."""
    found = []
    stack: list[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.Import | ast.ImportFrom):
            found.append(node)
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)  # the `else:` branch runs
            continue
        stack.extend(ast.iter_child_nodes(node))
    return found


def _absolute(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    """The absolute module a `from ... import` reads from (relative levels resolved)."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Module of the package at `root` -> the package's modules it imports.

    `import a.b` depends on the module (or package) a.b; `from a import name` on the module
    a.name if there is one, else on a."""
    modules = _module_names(root)
    top = root.name
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        deps: set[str] = set()
        for node in _imports(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
                continue
            source = _absolute(node, name, is_package)
            for a in node.names:
                sub = f"{source}.{a.name}"
                deps.add(sub if sub in modules else source)
        graph[name] = {d for d in deps if d.split(".")[0] == top and d in modules and d != name}
    return graph


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module, each sorted (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def cycles(graph: dict[str, set[str]], within: str = "") -> list[list[str]]:
    """Every elementary cycle through modules under `within` (each listed once, from its
    smallest module), found by depth-first search inside each strongly connected component."""
    found = []
    for comp in strongly_connected(graph):
        members = {n for n in comp if n.startswith(within)}
        for start in sorted(members):
            stack = [(start, [start])]
            while stack:
                node, path = stack.pop()
                for nxt in sorted(graph[node]):
                    if nxt == start:
                        found.append(path)
                    elif nxt in members and nxt not in path and nxt > start:
                        stack.append((nxt, [*path, nxt]))
    return sorted(found)


def _describe(found: list[list[str]]) -> str:
    return "\n".join(" -> ".join([*c, c[0]]) for c in found)


def _write_package(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root / "pkg"


def test_a_cycle_through_a_function_level_import_is_found(tmp_path):
    pkg = _write_package(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/a.py": "from pkg.b import f\n",
            "pkg/sub/__init__.py": "",
            "pkg/b.py": "def f():\n    from .sub import c\n    return c\n",
            "pkg/sub/c.py": "def g():\n    import pkg.a\n",
        },
    )
    g = import_graph(pkg)
    assert g["pkg.b"] == {"pkg.sub.c"}  # relative, function level, names a submodule
    assert cycles(g) == [["pkg.a", "pkg.b", "pkg.sub.c"]]


def test_a_type_checking_import_is_not_an_edge(tmp_path):
    pkg = _write_package(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/a.py": "from pkg import b\n",
            "pkg/b.py": (
                "from typing import TYPE_CHECKING\nimport typing\n"
                "if TYPE_CHECKING:\n    from pkg.a import x\n"
                "if typing.TYPE_CHECKING:\n    from . import a\n"
                "else:\n    from pkg import c\n"
            ),
            "pkg/c.py": "",
        },
    )
    g = import_graph(pkg)
    assert g["pkg.a"] == {"pkg.b"}
    assert g["pkg.b"] == {"pkg.c"}  # only the `else:` branch counts
    assert cycles(g) == []


def test_a_name_of_a_package_that_is_no_module_depends_on_the_package(tmp_path):
    pkg = _write_package(
        tmp_path,
        {
            "pkg/__init__.py": "from pkg.a import X\n",
            "pkg/a.py": "X = 1\nfrom pkg import X as Y\n",
        },
    )
    assert cycles(import_graph(pkg)) == [["pkg", "pkg.a"]]


def test_cycle_finder_on_a_known_graph():
    g = {"p.a": {"p.b"}, "p.b": {"p.c"}, "p.c": {"p.a"}, "p.d": {"p.a"}, "q.e": set()}
    assert cycles(g, "p.") == [["p.a", "p.b", "p.c"]]
    assert cycles({"p.a": {"p.b"}, "p.b": set()}, "p.") == []


def test_graph_sees_lazy_imports():
    g = import_graph()  # function-level imports are edges too
    assert "smfbench.report.render" in g["smfbench.cli"]
    assert "smfbench.studies.runner" in g["smfbench.studies.grid"]


def test_the_package_has_no_import_circle():
    found = cycles(import_graph())
    assert not found, "import circles:\n" + _describe(found)


def test_the_store_knows_nothing_of_studies_analysis_report_figures():
    g = import_graph()
    upper = ("smfbench.studies", "smfbench.analysis", "smfbench.report", "smfbench.figures")
    for name, deps in g.items():
        if name.startswith("smfbench.store"):
            assert not [d for d in deps if d.startswith((*upper, "smfbench.cli"))], name


def test_only_the_cli_imports_the_figures():
    g = import_graph()
    for name, deps in g.items():
        if not name.startswith(("smfbench.figures", "smfbench.cli")):
            assert not [d for d in deps if d.startswith("smfbench.figures")], name


def test_lower_layers_know_nothing_of_studies_store_report():
    g = import_graph()
    upper = ("smfbench.studies", "smfbench.store", "smfbench.report", "smfbench.figures")
    upper = (*upper, "smfbench.cli")
    for name, deps in g.items():
        if name.startswith(("smfbench.sim", "smfbench.estimators", "smfbench.mpc")):
            assert not [d for d in deps if d.startswith(upper)], name
        if name != "smfbench.__main__":  # `python -m smfbench` is the CLI's other entry
            assert "smfbench.cli" not in deps, name


# -- no module outside estimators/ decides by an estimator's or controller's name -------------

# where a name literal is compared but is no estimator's or controller's name: a controller
# entry's `smf:` and `ukf:` parameter sections share the built-in estimators' names
NOT_A_NAME = {("smfbench.mpc.controllers", "f.name not in ('smf', 'ukf')")}
DECLARE = ("smfbench.config", "smfbench.estimators")  # where the names are declared


def _name_literals() -> frozenset[str]:
    """Every built-in preset and estimator name."""
    from smfbench.config.presets import PRESETS
    from smfbench.estimators.builtin import BUILTIN

    return frozenset(PRESETS) | frozenset(BUILTIN)


def _named(node: ast.expr, names: frozenset[str]) -> bool:
    """A string constant naming one of `names`, or a tuple, list, set or dict literal of one."""
    if isinstance(node, ast.Constant):
        return isinstance(node.value, str) and node.value in names
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return any(_named(e, names) for e in node.elts)
    if isinstance(node, ast.Dict):
        return any(k is not None and _named(k, names) for k in node.keys)
    return False


def name_decisions(tree: ast.AST, names: frozenset[str]) -> list[str]:
    """The source of every comparison with a name literal among its operands, and of every
    module-level constant that collects name literals (a tuple, set or dict of them)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare) and any(
            _named(x, names) for x in (node.left, *node.comparators)
        ):
            found.append(ast.unparse(node))
    for node in getattr(tree, "body", []):
        if isinstance(node, ast.Assign | ast.AnnAssign) and node.value is not None:
            value = node.value
            if not isinstance(value, ast.Constant) and _named(value, names):
                found.append(ast.unparse(node))
    return found


def test_the_name_check_sees_comparisons_and_collections():
    names = frozenset({"smf", "smf_mpc"})
    tree = ast.parse(
        "A = ('smf_mpc', 'x')\nB = {'smf': 1}\nC = 'smf'\n"
        "def f(c, k):\n    if c.estimator == 'smf' or k in ('x', 'smf_mpc'):\n        return 1\n"
        "    return c.name == 'other'\n"
    )
    assert name_decisions(tree, names) == [
        "c.estimator == 'smf'",
        "k in ('x', 'smf_mpc')",
        "A = ('smf_mpc', 'x')",
        "B = {'smf': 1}",
    ]


def test_no_module_outside_estimators_decides_by_a_name():
    names = _name_literals()
    found = []
    for module, path in _module_names(ROOT).items():
        if module.startswith(DECLARE):
            continue
        for src in name_decisions(ast.parse(path.read_text(encoding="utf-8")), names):
            if (module, src) not in NOT_A_NAME:
                found.append(f"{module}: {src}")
    assert not found, "decided by a name (ask the facts or the registry):\n" + "\n".join(found)


def test_no_controller_name_is_written_outside_config():
    """A built-in preset's name, which is never also a config section, stands only in config/
    (the presets and their roles, config.presets.PAPER): every other module asks the facts."""
    from smfbench.config.presets import PRESETS

    found = []
    for module, path in _module_names(ROOT).items():
        if module.startswith("smfbench.config"):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and node.value in PRESETS:
                found.append(f"{module}:{node.lineno}: {node.value!r}")
    assert not found, "preset names written outside config/:\n" + "\n".join(found)


FILE_CALLS = {"is_file", "exists", "is_dir", "open", "read_text", "read_bytes", "glob", "iterdir"}
FILE_READERS = {"read_json", "read_parquet", "read_csv", "read_table", "print"}


def test_analysis_reads_no_files_and_prints_nothing():
    """docs/development.md: analysis/ is statistics as frames, no printing or files. Every call
    in its modules (ast): no path method that touches the disk, no reader, no print; the store
    records what a file said (e.g. NavStudy.grid: the grid folder a study is a cell of)."""
    found = []
    for path in sorted((ROOT / "analysis").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name in FILE_CALLS | FILE_READERS:
                found.append(f"{path.name}:{node.lineno} {name}")
    assert not found, found
