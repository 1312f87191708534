"""The package's layout rules, read from the source (``docs/architecture.md``): no import
cycle among the ``maglev_spd`` modules, the sub-packages import one way (no algorithm
module imports a simulator, a file format or the command line), and no ``_private`` name
is imported from another module."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "maglev_spd"

#: import cycles through imports inside functions that are known and not yet broken (each
#: a module pair that imports the other lazily); no new one may appear, and none at all
#: among the imports a module runs when it is imported
KNOWN_LAZY_CYCLES = {
    frozenset({"maglev_spd.shortstator.joints", "maglev_spd.shortstator.kernel"}),
    frozenset({"maglev_spd.shortstator.driver", "maglev_spd.shortstator.pipeline"}),
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py") if p.name != "conftest.py"}


def _type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports(name: str, *, lazy: bool) -> tuple[set[str], list[tuple[str, str]]]:
    """The ``maglev_spd`` modules module ``name`` imports (those inside functions too when
    ``lazy``; never those under ``if TYPE_CHECKING``), and the ``(module, name)`` of every
    ``_private`` name it imports from another module."""
    path = MODULES[name]
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: set[str] = set()
    private: list[tuple[str, str]] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking(child):
                for stmt in child.orelse:
                    visit_one(stmt)
                continue
            if not lazy and isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            visit_one(child)

    def visit_one(node: ast.AST) -> None:
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("maglev_spd"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] == "maglev_spd":
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    if sub in MODULES:
                        found.add(sub)
                        continue
                    found.add(target)
                    private_name = alias.name.startswith("_") and not alias.name.startswith("__")
                    if private_name and target != name:
                        private.append((target, alias.name))
        visit(node)

    visit(ast.parse(path.read_text(encoding="utf-8")))
    return {m for m in found if m in MODULES and m != name}, private


def cycles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[frozenset[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(frozenset(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return found


def test_the_modules_are_found() -> None:
    assert {"maglev_spd.cli", "maglev_spd.cli.root", "maglev_spd.config"} <= set(MODULES)
    assert len(MODULES) > 50


def test_no_import_cycle_at_import_time() -> None:
    graph = {m: imports(m, lazy=False)[0] for m in MODULES}
    assert cycles(graph) == []


def test_no_new_import_cycle_through_lazy_imports() -> None:
    graph = {m: imports(m, lazy=True)[0] for m in MODULES}
    assert set(cycles(graph)) <= KNOWN_LAZY_CYCLES


#: sub-package -> the sub-packages it may not import ("top": the top-level modules)
FORBIDDEN = {
    "dsp": {"longstator", "shortstator", "simulation", "io", "cli", "evaluation", "live", "fleet"},
    "longstator": {"shortstator", "simulation", "io", "cli", "evaluation", "live", "fleet"},
    "shortstator": {"longstator", "simulation", "io", "cli", "evaluation", "live", "fleet"},
    "simulation": {"dsp", "longstator", "shortstator", "cli", "evaluation", "live", "fleet"},
    "top": {"dsp", "longstator", "shortstator", "simulation", "cli", "evaluation", "live", "fleet"},
    "evaluation": {"cli", "live", "fleet"},
    "live": {"cli", "evaluation", "fleet"},
    "fleet": {"cli", "live"},
    "io": {"cli", "evaluation", "live", "fleet", "simulation"},
    # the Python API (``maglev_spd.api``) is a facade over the algorithms, like the CLI
    # but without printing: it may not import the CLI, live or the fleet
    "api": {"cli", "live", "fleet", "evaluation"},
}


def layer(module: str) -> str:
    """The sub-package of ``module`` (``top`` for the top-level modules)."""
    parts = module.split(".")
    if module == "maglev_spd.api":
        return "api"
    return parts[1] if len(parts) > 1 and parts[1] in {*FORBIDDEN, "cli"} else "top"


def test_the_layers_point_one_way() -> None:
    # the algorithms never import a simulator, a file format or the command line; nothing
    # but the command line imports it
    wrong = [
        (m, d)
        for m in MODULES
        if layer(m) != "cli"
        for d in imports(m, lazy=True)[0]
        if layer(d) in FORBIDDEN[layer(m)] and layer(d) != layer(m)
    ]
    assert wrong == []


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_is_imported_from_another_module(name: str) -> None:
    assert imports(name, lazy=True)[1] == []


def test_the_checks_can_fail(tmp_path: Path) -> None:
    # a cycle and a private import, as the checks see them
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [frozenset("abc")]
    assert cycles({"a": {"b"}, "b": set()}) == []
    assert (
        layer("maglev_spd.shortstator.run") == "shortstator" and layer("maglev_spd.stage") == "top"
    )
    assert "simulation" in FORBIDDEN[layer("maglev_spd.longstator.voting")]
    probe = "maglev_spd.cli.root"
    real = MODULES[probe]
    fake = tmp_path / "root.py"
    fake.write_text(
        "from maglev_spd.cli.shortstator import _hidden\ndef f():\n    import maglev_spd.config\n"
    )
    MODULES[probe] = fake
    try:
        # the path decides package-relative resolution only; root.py is not __init__
        eager, private = imports(probe, lazy=False)
        assert eager == {"maglev_spd.cli.shortstator"}
        assert private == [("maglev_spd.cli.shortstator", "_hidden")]
        assert "maglev_spd.config" in imports(probe, lazy=True)[0]
    finally:
        MODULES[probe] = real
