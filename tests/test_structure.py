"""The shape of the code: no import cycles anywhere, no long functions in the master's engine."""
from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import networkx as nx

import wmr_cosim

#: The engine's modules (the stepping loop and its parts): no function longer than this.
ENGINE_MODULES = ("engine", "execution", "instance", "layout", "session", "stats", "algorithms",
                  "observers", "errors", "results")
MAX_LINES = 80


def _modules() -> dict[str, Path]:
    """Every module of the installed wmr_cosim namespace, by dotted name."""
    mods = {}
    for pkg in ("wmr_cosim", "wmr_cosim.components", "wmr_cosim.fmus", "wmr_cosim.master"):
        root = Path(importlib.util.find_spec(pkg).origin).parent
        for path in root.rglob("*.py"):
            rel = path.relative_to(root).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            if pkg == "wmr_cosim" and parts and parts[0] in ("components", "fmus", "master"):
                continue
            mods[".".join([pkg, *parts])] = path
    return mods


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The wmr_cosim modules ``name`` imports, at module level or inside functions."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        for t in targets:
            # the module itself, or the nearest enclosing module we know
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name and not name.startswith(t + "."):
                out.add(t)
    return out


def test_no_import_cycles():
    mods = _modules()
    assert len(mods) > 30
    g = nx.DiGraph()
    for name, path in mods.items():
        g.add_node(name)
        for dep in _imports(name, path, set(mods)):
            if dep != "wmr_cosim":
                g.add_edge(name, dep)
    cycles = list(nx.simple_cycles(g))
    assert cycles == [], "import cycles: " + "; ".join(" -> ".join(c + [c[0]]) for c in cycles[:5])


def test_engine_functions_are_short():
    long_ = []
    for name, path in _modules().items():
        parts = name.split(".")
        if len(parts) < 3 or parts[1] != "master" or parts[2] not in ENGINE_MODULES:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_LINES:
                    long_.append(f"{name}.{node.name}: {n} lines")
    assert long_ == []


def test_the_version_is_defined_once():
    from importlib.metadata import version

    assert version("wmr-cosim") == wmr_cosim.__version__
