"""jax_train as a package of one-job modules: no import circle, no oversized file."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "jax_train"
#: The most lines a module may have: past it, it holds more than one job.
MAX_LINES = 600


def internal_imports(source: str) -> set[str]:
    """The jax_train modules ``source`` imports, at any depth (a lazy import inside a
    function closes a circle as surely as one at the top)."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module == "jax_train":
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jax_train."):
            found.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            found |= {a.name.split(".")[1] for a in node.names if a.name.startswith("jax_train.")}
    return found


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A circle of the import graph as [a, b, ..., a], or None (depth-first search)."""
    state: dict[str, str] = {}  # "open" while on the current path, "done" after
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = "open"
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        path.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def package_graph() -> dict[str, set[str]]:
    return {path.stem: internal_imports(path.read_text()) for path in PACKAGE.glob("*.py")}


def test_the_cycle_finder_finds_circles_and_only_those():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None  # a diamond is no circle
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"x": {"y"}, "y": {"y"}}) == ["y", "y"]
    # Lazy imports count: the circle that train.py and export.py used to close.
    lazy = "def f():\n    from jax_train import export as export_lib\n"
    assert internal_imports(lazy) == {"export"}
    assert internal_imports("from jax_train.model_folder import read_metadata\nimport jax_train.data\n") == {
        "model_folder",
        "data",
    }


def test_no_import_circle_in_jax_train():
    graph = package_graph()
    assert {"train", "export", "loop", "checkpoint", "model_folder"} <= set(graph)
    assert graph["train"] and graph["export"]  # the parser sees the imports at all
    assert find_cycle(graph) is None, f"import circle: {' -> '.join(find_cycle(graph))}"


def test_reading_a_model_folder_needs_no_exporter():
    # model_folder owns the folder; the training side (--init from a model) reads it without export.py.
    graph = package_graph()
    for module in ("model_folder", "warm_start", "loop", "checkpoint"):
        reach, todo = set(), [module]
        while todo:
            for nxt in graph[todo.pop()] - reach:
                reach.add(nxt)
                todo.append(nxt)
        assert "export" not in reach and "train" not in reach, (module, sorted(reach))


@pytest.mark.parametrize("path", sorted(PACKAGE.glob("*.py")), ids=lambda p: p.name)
def test_no_module_over_600_lines(path):
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_LINES, f"{path.name}: {lines} lines; split it into modules of one job each"
