"""No import circles among pyphongcl's and bench's modules, counting imports inside functions
too (a lazy import that closes a circle only hides it)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def module_graph(package):
    """{module: set of modules of the same package it imports at module level}."""
    base = ROOT / package
    names = {}
    for path in base.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names[".".join(parts)] = path
    graph = {}
    for mod, path in names.items():
        is_pkg = path.name == "__init__.py"
        here = mod.split(".") if is_pkg else mod.split(".")[:-1]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    prefix = ".".join(here[: len(here) - node.level + 1])
                    src = f"{prefix}.{node.module}" if node.module else prefix
                else:
                    src = node.module
                targets = [src] + [f"{src}.{a.name}" for a in node.names]
            else:
                continue
            # a submodule importing its own package (`from . import x`) is no circle: the
            # package is always initialised first
            deps.update(t for t in targets if t in names and t != mod
                        and not mod.startswith(t + "."))
        graph[mod] = deps
    return graph


def find_cycle(graph):
    state, stack = {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


@pytest.mark.parametrize("package", ["pyphongcl", "bench"])
def test_no_import_circles(package):
    graph = module_graph(package)
    assert graph, package
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)


def test_the_checker_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
