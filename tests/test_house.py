"""The house rules that the layout must keep (DEVELOPERS.md): one-way imports, baselines beside the core.

Read with Python's ``ast`` (no import of the package needed): every import
statement of every module, at the top or inside a function, becomes an edge
of a graph of the package's modules.  Names that the registry and the
deprecation shims resolve by string are deliberately not edges.
"""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

PKG = Path(__file__).resolve().parents[1] / "optformation"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _imports(name: str, path: Path):
    """``(target module, line, inside a function)`` for each import in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    parents = {}
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[child] = node

    def in_function(node) -> bool:
        while node in parents:
            node = parents[node]
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                return True
        return False

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "optformation":
                    yield alias.name, node.lineno, in_function(node)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                if node.level > 1:
                    base = base[: -(node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            if module.split(".")[0] != "optformation":
                continue
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                yield (sub if sub in MODULES else module), node.lineno, in_function(node)


def _graph() -> nx.DiGraph:
    g = nx.DiGraph()
    g.add_nodes_from(MODULES)
    for name, path in MODULES.items():
        for target, line, fn in _imports(name, path):
            if target in MODULES and target != name:
                g.add_edge(name, target, line=line, function=fn)
    return g


def test_the_scan_sees_the_package():
    # a guard for the test itself: the scan finds the modules and their edges
    g = _graph()
    assert {"optformation.separation", "optformation.proximity", "optformation.registry"} <= set(g)
    assert g.has_edge("optformation.proximity", "optformation.separation")
    assert g.has_edge("optformation.runs.formation", "optformation.simulation")


def test_no_import_cycle_including_function_level_imports():
    g = _graph()
    # the package's __init__ is the facade that re-exports everything; a module
    # importing it back would close a cycle through the facade
    importers_of_init = sorted(n for n, _ in g.in_edges("optformation") if n != "optformation")
    assert not importers_of_init, f"modules import the package facade optformation/__init__.py: {importers_of_init}"
    cycles = list(nx.simple_cycles(g.subgraph(n for n in g if n != "optformation")))
    described = [
        " -> ".join(c + [c[0]]) + "  (" + ", ".join(
            f"{a}:{g.edges[a, b]['line']}{' in a function' if g.edges[a, b]['function'] else ''}"
            for a, b in zip(c, c[1:] + c[:1])) + ")"
        for c in cycles[:10]
    ]
    assert not cycles, "import cycles:\n" + "\n".join(described)


def _core(name: str) -> bool:
    return not (name == "optformation" or name.startswith("optformation.thesis"))


@pytest.mark.parametrize("name", sorted(n for n in MODULES if _core(n)))
def test_no_core_module_imports_the_thesis(name):
    bad = [(t, line) for t, line, _ in _imports(name, MODULES[name]) if t.startswith("optformation.thesis")]
    assert not bad, f"{name} imports the thesis's baselines directly (use optformation.registry): {bad}"


def test_every_registered_name_resolves():
    from optformation import registry

    for kind in registry.TABLES:
        for name in registry.names(kind):
            spec = registry.target(kind, name)
            module = spec.partition(":")[0]
            assert module in MODULES, f"{kind}:{name} names a module outside the package: {spec}"
            assert registry.get(kind, name) is not None


def test_defaults_written_in_signatures_agree_with_params():
    """Where a public signature spells a default out (for readability), it must be the one of optformation.params."""
    import inspect

    from optformation import mapping_compare, navigation
    from optformation import params as P

    sig = inspect.signature(navigation.simulate).parameters
    sf, goals = P.SafetyFilterParams(), P.GoalParams()
    assert sig["d_safe"].default == sf.d_safe and sig["dt"].default == sf.dt
    assert sig["arrival_tol"].default == goals.arrival_tol and sig["deadlock_time"].default == goals.deadlock_time
    sig = inspect.signature(mapping_compare.compare_mapping).parameters
    assert sig["kappa_adaptive"].default == P.MappingParams(name="adaptive").kappa
    assert sig["kappa_ch5"].default == P.MappingParams(name="ch5-random").kappa
