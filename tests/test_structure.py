"""The package's shape: no import cycle between its modules, and no module far above 400 lines
without a reason stated in its docstring."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "adaptive_tracking"
LONG = 420
LONG_REASON = "This module is long because"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        name = _module_name(path)
        edges = graph.setdefault(name, set())
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                    and node.module.startswith("adaptive_tracking"):
                edges.add(node.module)
            elif isinstance(node, ast.Import):
                edges.update(a.name for a in node.names if a.name.startswith("adaptive_tracking"))
    return graph


def test_no_import_cycle():
    """Module-level and function-level imports alike; a package importing its own submodules
    (its __init__ re-exporting them) is not a cycle."""
    graph = _imports()

    def is_own_submodule(parent: str, child: str) -> bool:
        return child.startswith(parent + ".") or parent.startswith(child + ".")

    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for target in graph.get(node, ()):
            if target == node or is_own_submodule(node, target):
                continue
            if state.get(target) == 1:
                cycles.append(path[path.index(target):] + [target])
            elif state.get(target) is None:
                visit(target, path + [target])
        state[node] = 2

    for node in sorted(graph):
        if state.get(node) is None:
            visit(node, [node])
    assert not cycles, cycles


def test_long_modules_say_why():
    long_without_reason = []
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text()
        if text.count("\n") > LONG:
            docstring = ast.get_docstring(ast.parse(text)) or ""
            if LONG_REASON not in docstring:
                long_without_reason.append(f"{path.relative_to(PACKAGE)}: {text.count(chr(10))}")
    assert not long_without_reason, long_without_reason
