"""The shape of the code (docs/architecture.md): no import cycles, no reaching into another package's
private names, and a measurement type added as one module plus one registry line."""
from __future__ import annotations

import ast
from pathlib import Path

import perigon
from perigon.registry import REGISTRY

SRC = Path(perigon.__file__).parent


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(module: str, is_package: bool, level: int, target: str | None) -> str:
    base = module.split(".") if is_package else module.split(".")[:-1]
    if level:
        base = base[:len(base) - (level - 1)] if level > 1 else base
    name = ".".join(base + ([target] if target else [])) if level else (target or "")
    return name


def _imports():
    """(importer, imported module, names, at module level) for every perigon import in the package."""
    out = []
    for path in SRC.rglob("*.py"):
        module = _module_name(path)
        is_package = path.name == "__init__.py"
        tree = ast.parse(path.read_text())
        top = set(map(id, tree.body))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                target = _resolve(module, is_package, node.level, node.module)
                if target.startswith("perigon"):
                    out.append((module, target, [a.name for a in node.names], id(node) in top))
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("perigon"):
                        out.append((module, a.name, [], id(node) in top))
    return out


def _modules() -> set[str]:
    return {_module_name(p) for p in SRC.rglob("*.py")}


def _graph(include_lazy: bool) -> dict[str, set[str]]:
    modules = _modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for importer, target, names, top in _imports():
        if not (top or include_lazy):
            continue
        for name in names or [None]:
            sub = f"{target}.{name}" if name else None
            dest = sub if sub in modules else target
            if dest in modules and dest != importer:
                graph[importer].add(dest)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _packages() -> set[str]:
    return {_module_name(p) for p in SRC.rglob("__init__.py")}


def _package(module: str) -> str:
    """The package a module belongs to (a package's own __init__ belongs to that package)."""
    return module if module in _packages() else module.rsplit(".", 1)[0]


def test_no_import_cycles_even_through_imports_inside_functions():
    # a package's __init__ importing its own submodules is not a cycle of design; everything else is
    graph = _graph(include_lazy=True)
    for m in graph:
        graph[m] = {d for d in graph[m] if not (m == d.rsplit(".", 1)[0] or d == m.rsplit(".", 1)[0])}
    assert _cycles(graph) == []


def test_no_module_imports_another_packages_private_names():
    bad = []
    for importer, target, names, _ in _imports():
        other_package = _package(importer) != _package(target)
        if other_package and any(part.startswith("_") and part != "__init__" for part in target.split(".")):
            bad.append(f"{importer} imports the private module {target}")
        for n in names:
            if n.startswith("_") and other_package:
                bad.append(f"{importer} imports {target}.{n}")
    assert bad == []


def test_every_constraint_module_declares_its_method_and_the_registry_lists_it():
    """A method is declared beside its constraints; the registry holds one line per method."""
    text = (SRC / "registry.py").read_text()
    for name, method in REGISTRY.items():
        module = method.load.__module__ if method.build is None else method.build.__module__
        assert module.startswith("perigon.constraints."), (name, module)
        assert f"{module.rsplit('.', 1)[1]}.METHOD" in text
    assert len(REGISTRY) == len({m.name for m in REGISTRY.values()})
