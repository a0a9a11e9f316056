"""The packages' modules import each other in a one-way order: no circle, not even through a
function-level import, and no arrow from the method (``torchrl_sds``) into the paper's
benchmark (``sds_paper``)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
PACKAGES = (ROOT / "torchrl_sds", ROOT / "paper" / "sds_paper")


def module_name(path: Path, package: Path) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """``{module: the package's modules it imports}``, from every import statement of its source,
    at module level or inside a function. ``from a import b`` names module ``a.b`` where there
    is one, else ``a``; a module's parent packages are not counted (Python runs them first,
    whatever the module imports)."""
    modules = {module_name(path, package): path for package in PACKAGES for path in package.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        imported = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                imported.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the package, up level - 1 packages
                    anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                    base = f"{anchor}.{base}" if base else anchor
                for alias in node.names:
                    imported.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base)
        graph[name] = {module for module in imported if module in modules and module != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A circle of imports as ``[a, b, ..., a]``, or ``None``."""
    state = {}  # 1: on the current path, 2: done

    def visit(module, path):
        state[module] = 1
        path.append(module)
        for child in sorted(graph[module]):
            if state.get(child) == 1:
                return path[path.index(child) :] + [child]
            if child not in state and (cycle := visit(child, path)):
                return cycle
        path.pop()
        state[module] = 2
        return None

    for module in sorted(graph):
        if module not in state and (cycle := visit(module, [])):
            return cycle
    return None


def test_the_package_imports_in_one_direction():
    graph = import_graph()
    assert "torchrl_sds.tasks.maze" in graph and graph["torchrl_sds.data.play"]  # the graph was read
    cycle = find_cycle(graph)
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_the_method_never_imports_the_benchmark():
    graph = import_graph()
    assert "torchrl_sds.transform" in graph["sds_paper.baselines.labelling"]  # the benchmark's arrows were read
    into_benchmark = {
        (module, imported)
        for module, imports in graph.items()
        if module.split(".")[0] == "torchrl_sds"
        for imported in imports
        if imported.split(".")[0] == "sds_paper"
    }
    assert not into_benchmark


@pytest.mark.parametrize(
    "graph, cycle",
    [
        ({"a": {"b"}, "b": {"c"}, "c": set()}, None),
        ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, ["a", "b", "c", "a"]),
        ({"a": {"b"}, "b": {"b2"}, "b2": {"b"}}, ["b", "b2", "b"]),
    ],
)
def test_find_cycle_finds_circles_and_only_them(graph, cycle):
    assert find_cycle(graph) == cycle


def test_data_import_tasks_and_tasks_never_import_data():
    graph = import_graph()
    tasks_to_data = {
        (module, imported)
        for module, imports in graph.items()
        if module.startswith("torchrl_sds.tasks")
        for imported in imports
        if imported.startswith("torchrl_sds.data")
    }
    assert not tasks_to_data
    assert "torchrl_sds.tasks.registry" in graph["torchrl_sds.data.play"]
