"""The shape of the code: one physical package, layers that only look down, no import cycles
between modules or packages, no long functions, and imports that every tool can follow.

The layers (a package may import its own layer's packages and lower ones, never a higher one):

    0  wmr_cosim (the root: version), wmr_cosim.errors
    1  wmr_cosim.components (the maths), wmr_cosim.fmi (reading FMUs: versions, interface types)
    2  wmr_cosim.fmus (our blocks as FMUs)
    3  wmr_cosim.master (the co-simulation master)
    4  wmr_cosim.figures (plots and their style)
    5  wmr_cosim.paper, .sweep, .hil, .hosts (the applications)
    6  wmr_cosim.cli (the one command line, mounting the applications)
"""
from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import networkx as nx
import pytest

import wmr_cosim

PACKAGE = Path(wmr_cosim.__file__).resolve().parent
ROOT = PACKAGE.parent
IN_CHECKOUT = (ROOT / "pyproject.toml").is_file() and (ROOT / "tests").is_dir()

LAYERS = {
    "wmr_cosim": 0, "wmr_cosim.errors": 0,
    "wmr_cosim.components": 1, "wmr_cosim.fmi": 1,
    "wmr_cosim.fmus": 2,
    "wmr_cosim.master": 3,
    "wmr_cosim.figures": 4,
    "wmr_cosim.paper": 5, "wmr_cosim.sweep": 5, "wmr_cosim.hil": 5, "wmr_cosim.hosts": 5,
    "wmr_cosim.cli": 6,
}
#: data packages (shipped TOML files), mapped into wmr_cosim by pyproject's package-dir
DATA_PACKAGES = ("wmr_cosim.systems", "wmr_cosim.studies", "wmr_cosim.docs")
MAX_LINES = 80


def _modules() -> dict[str, Path]:
    """Every module of the package, by dotted name (the files under wmr_cosim/)."""
    mods = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"]
        mods[".".join(["wmr_cosim", *parts])] = path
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


def _unit(module: str) -> str:
    """The layered unit a module belongs to: a root module, or its top-level subpackage."""
    parts = module.split(".")
    return module if module in LAYERS else ".".join(parts[:2])


def _graph() -> nx.DiGraph:
    mods = _modules()
    g = nx.DiGraph()
    for name, path in mods.items():
        g.add_node(name)
        for dep in _imports(name, path, set(mods)):
            if dep != "wmr_cosim":
                g.add_edge(name, dep)
    return g


def test_no_import_cycles():
    g = _graph()
    assert g.number_of_nodes() > 30
    cycles = list(nx.simple_cycles(g))
    assert cycles == [], "import cycles: " + "; ".join(" -> ".join(c + [c[0]]) for c in cycles[:5])


def test_every_package_has_a_layer():
    units = {_unit(m) for m in _modules()}
    assert units - set(LAYERS) == set(), "give these a layer in tests/test_structure.py: " \
        f"{sorted(units - set(LAYERS))}"


def test_no_package_cycles_and_layers_only_look_down():
    packages = nx.DiGraph()
    upward = []
    for a, b in _graph().edges:
        ua, ub = _unit(a), _unit(b)
        if ua == ub:
            continue
        packages.add_edge(ua, ub)
        if LAYERS.get(ub, 99) > LAYERS.get(ua, -1):
            upward.append(f"{a} (layer {LAYERS.get(ua)}) imports {b} (layer {LAYERS.get(ub)})")
    assert upward == []
    cycles = list(nx.simple_cycles(packages))
    assert cycles == [], "package cycles: " + "; ".join(" -> ".join(c + [c[0]]) for c in cycles)


def test_the_layer_check_sees_an_upward_import(tmp_path):
    """The checks above would catch a master module importing the CLI (as the master's CLI once
    did through the applications)."""
    mod = tmp_path / "run.py"
    mod.write_text("from wmr_cosim.cli import main\n")
    deps = _imports("wmr_cosim.master.run", mod, set(_modules()))
    assert deps == {"wmr_cosim.cli"}
    assert LAYERS[_unit("wmr_cosim.cli")] > LAYERS[_unit("wmr_cosim.master.run")]


def _long_functions(path: Path, name: str) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            if n > MAX_LINES:
                out.append(f"{name}.{node.name}: {n} lines")
    return out


def test_no_function_over_80_lines():
    long_ = [f for name, path in _modules().items() for f in _long_functions(path, name)]
    assert long_ == []


def test_the_length_check_counts_a_long_function(tmp_path):
    f = tmp_path / "long.py"
    f.write_text("def f():\n" + "    x = 1\n" * MAX_LINES)
    assert _long_functions(f, "m") == [f"m.f: {MAX_LINES + 1} lines"]


def test_every_package_says_what_it_holds():
    missing = [str(p.relative_to(ROOT)) for p in PACKAGE.rglob("__init__.py")
               if not ast.get_docstring(ast.parse(p.read_text()))]
    assert missing == []


@pytest.mark.skipif(not IN_CHECKOUT, reason="needs the checkout's pyproject.toml")
def test_pyproject_lists_every_package_folder():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    folders = {"wmr_cosim." + ".".join(p.parent.relative_to(PACKAGE).parts) if p.parent != PACKAGE
               else "wmr_cosim" for p in PACKAGE.rglob("__init__.py")}
    assert folders - listed == set(), "add to pyproject.toml's packages"
    assert listed - folders == set(DATA_PACKAGES)
    # the only mapping left is the data's: code is where its import path says
    assert set(cfg["package-dir"]) == set(DATA_PACKAGES)


@pytest.mark.skipif(not IN_CHECKOUT, reason="a checkout's layout")
def test_the_cards_top_level_folders_are_views_of_the_package():
    for name in ("components", "fmus", "master"):
        top = ROOT / name
        assert top.is_symlink() and top.resolve() == PACKAGE / name, name
    # imported by its top-level name it refuses (it would be a second copy of every module)
    proc = subprocess.run([sys.executable, "-c", "import master.errors"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1] == (
        "ImportError: import wmr_cosim.master, not master: the top-level master/ is a view of "
        "wmr_cosim/master/ (README, Layout)")


def _tool(name: str) -> str:
    exe = Path(sys.executable).with_name(name)
    found = str(exe) if exe.is_file() else shutil.which(name)
    if not found:
        pytest.skip(f"{name} is not installed (pip install -e '.[test]')")
    return found


#: what both checkers are asked to read, from the checkout's root, with no path settings
CHECKED = ["wmr_cosim", "tests", "benchmarks", "tools"]


@pytest.mark.slow
@pytest.mark.skipif(not IN_CHECKOUT, reason="runs over the checkout")
def test_pyright_resolves_every_import_of_ours():
    """basedpyright (pyright's engine and import resolution) from the root, no configuration."""
    exe = _tool("basedpyright")
    proc = subprocess.run([exe, "--outputjson", *CHECKED], cwd=ROOT, capture_output=True,
                          text=True, timeout=900, env={**os.environ, "NO_COLOR": "1"})
    diags = json.loads(proc.stdout)["generalDiagnostics"]
    unresolved = [f"{d['file']}:{d['range']['start']['line'] + 1}: {d['message']}" for d in diags
                  if d.get("rule") in ("reportMissingImports", "reportAttributeAccessIssue")
                  and "wmr_cosim" in d["message"]]
    assert unresolved == []
    assert json.loads(proc.stdout)["summary"]["filesAnalyzed"] > 100


@pytest.mark.slow
@pytest.mark.skipif(not IN_CHECKOUT, reason="runs over the checkout")
def test_mypy_resolves_every_import_of_ours(tmp_path):
    exe = _tool("mypy")
    proc = subprocess.run([exe, "--no-incremental", "--cache-dir", str(tmp_path), "--no-color-output",
                           "--no-error-summary", *CHECKED], cwd=ROOT, capture_output=True,
                          text=True, timeout=900)
    lines = proc.stdout.splitlines()
    assert not any("errors prevented further checking" in line for line in lines), proc.stdout[-2000:]
    unresolved = [line for line in lines if "wmr_cosim" in line and (
        "[import-not-found]" in line or "[import]" in line
        or ("[attr-defined]" in line and 'Module "wmr_cosim' in line))]
    assert unresolved == []
    assert any(": error:" in line for line in lines), "mypy checked nothing"


def test_the_version_is_defined_once():
    from importlib.metadata import version

    assert version("wmr-cosim") == wmr_cosim.__version__
