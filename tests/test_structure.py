"""The package's shape: layers as folders, no import cycle between its modules (function-level
imports included, a package's re-exports resolved to the module that defines the name), lower
layers never importing higher ones, no module reading another package's underscore names, and
no module far above 400 lines without a reason stated in its docstring."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "adaptive_tracking"
LONG = 420
LONG_REASON = "This module is long because"
ROOT_MODULE_LIMIT = 10

# Layers, lowest first: a module may import its own layer and the ones below, never above.
# simulation and compiled are one layer: the two backends of `simulate`.
LAYERS = [
    {"exceptions", "io"},
    {"model", "space_robot"},
    {"controllers"},
    {"references"},
    {"simulation", "compiled"},
    {"identification"},
    {"scenario"},
    {"viz"},
    {"experiments", "study"},
    {"commands", "cli", "__main__"},
]
RANK = {name: rank for rank, layer in enumerate(LAYERS) for name in layer}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _trees() -> dict[str, tuple[Path, ast.Module]]:
    return {_module_name(path): (path, ast.parse(path.read_text())) for path in PACKAGE.rglob("*.py")}


def _reexports(trees) -> dict[str, dict[str, str]]:
    """package -> {name: module that defines it} for the names its __init__ imports."""
    table: dict[str, dict[str, str]] = {}
    for name, (path, tree) in trees.items():
        if path.name != "__init__.py":
            continue
        names = table.setdefault(name, {})
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                    and node.module.startswith(name + "."):
                for alias in node.names:
                    names[alias.asname or alias.name] = node.module
    return table


def _resolve(target: str, imported: str | None, trees, reexports) -> str:
    """The module an import of `imported` from `target` really runs."""
    if imported is not None:
        if f"{target}.{imported}" in trees:
            return f"{target}.{imported}"
        if imported in reexports.get(target, {}):
            return _resolve(reexports[target][imported], None, trees, reexports)
    return target


def _imports() -> dict[str, set[str]]:
    trees = _trees()
    reexports = _reexports(trees)
    graph: dict[str, set[str]] = {}
    for name, (_, tree) in trees.items():
        edges = graph.setdefault(name, set())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                    and node.module.startswith("adaptive_tracking"):
                for alias in node.names:
                    edges.add(_resolve(node.module, alias.name, trees, reexports))
            elif isinstance(node, ast.Import):
                edges.update(a.name for a in node.names if a.name.startswith("adaptive_tracking"))
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for target in sorted(graph.get(node, ())):
            if target == node:
                continue
            if state.get(target) == 1:
                cycles.append(path[path.index(target):] + [target])
            elif state.get(target) is None:
                visit(target, path + [target])
        state[node] = 2

    for node in sorted(graph):
        if state.get(node) is None:
            visit(node, [node])
    return cycles


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_no_import_cycle():
    """Module-level and function-level imports alike; `from package import name` counts as an
    import of the module the package's __init__ takes `name` from."""
    cycles = _cycles(_imports())
    assert not cycles, cycles


def test_the_cycle_check_sees_function_level_imports_through_reexports():
    """The check itself: a function-level import of a package's re-export closes a cycle."""
    graph = {"a.low": {"a.high"}, "a.high": {"a.low"}}
    assert _cycles(graph)
    trees = {"adaptive_tracking.scenario": (PACKAGE / "scenario" / "__init__.py", ast.Module([], [])),
             "adaptive_tracking.model.truth": (PACKAGE / "scenario" / "truth.py", ast.Module([], []))}
    reexports = {"adaptive_tracking.scenario": {"build_true_plant": "adaptive_tracking.model.truth"}}
    assert _resolve("adaptive_tracking.scenario", "build_true_plant", trees, reexports) \
        == "adaptive_tracking.model.truth"


def test_lower_layers_never_import_higher_ones():
    graph = _imports()
    upward = []
    for module, targets in sorted(graph.items()):
        source = _layer(module)
        if source not in RANK:
            continue
        for target in sorted(targets):
            layer = _layer(target)
            if layer in RANK and RANK[layer] > RANK[source]:
                upward.append(f"{module} -> {target}")
    assert not upward, upward


def test_every_package_has_a_layer():
    packages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    modules = {p.stem for p in PACKAGE.glob("*.py")} - {"__init__"}
    assert packages | modules <= set(RANK), sorted((packages | modules) - set(RANK))


def test_root_holds_few_modules():
    modules = sorted(p.name for p in PACKAGE.glob("*.py") if p.name not in {"__init__.py", "__main__.py"})
    assert len(modules) <= ROOT_MODULE_LIMIT, modules


def _private_definitions(trees) -> dict[str, set[str]]:
    """layer -> the underscore names (attributes, functions, classes, globals) it defines."""
    defined: dict[str, set[str]] = {}
    for module, (_, tree) in trees.items():
        names = defined.setdefault(_layer(module), set())
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(node.name)
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                names.add(node.attr)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                names.add(node.id)
    return {layer: {n for n in names if _private(n)} for layer, names in defined.items()}


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_module_reads_another_packages_private_names():
    """An underscore name imported from another layer's module, or read as an attribute when
    only another layer defines it (the compiled backend once read the regressors' `_real_q`)."""
    trees = _trees()
    defined = _private_definitions(trees)
    reads = []
    for module, (_, tree) in sorted(trees.items()):
        own = _layer(module)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                    and node.module.startswith("adaptive_tracking"):
                if _layer(node.module) != own:
                    reads += [f"{module}: from {node.module} import {a.name}"
                              for a in node.names if _private(a.name)]
            elif isinstance(node, ast.Attribute) and _private(node.attr) \
                    and not (isinstance(node.value, ast.Name) and node.value.id in {"self", "cls"}):
                others = [layer for layer, names in defined.items() if layer != own and node.attr in names]
                if others and node.attr not in defined.get(own, set()):
                    reads.append(f"{module}: .{node.attr} (defined in {', '.join(sorted(others))})")
    assert not reads, reads


def test_long_modules_say_why():
    long_without_reason = []
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text()
        if text.count("\n") > LONG:
            docstring = ast.get_docstring(ast.parse(text)) or ""
            if LONG_REASON not in docstring:
                long_without_reason.append(f"{path.relative_to(PACKAGE)}: {text.count(chr(10))}")
    assert not long_without_reason, long_without_reason
