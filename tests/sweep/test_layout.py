"""The shape of wmr_cosim.sweep: one file per role, short functions, every file saying what it
is for, and the names code imported from the single study.py it once was, now from the package."""
from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import wmr_cosim.sweep

PACKAGE = Path(wmr_cosim.sweep.__file__).parent
FILES = sorted(PACKAGE.rglob("*.py"))
MAX_LINES = 80
#: What tests, benchmarks/bench_sweep.py, the CLI and the worker code import (from
#: wmr_cosim.sweep.study before the split, from wmr_cosim.sweep now).
OLD_NAMES = ["Study", "StudyResult", "Parameter", "load_study", "run_study", "read_table", "write_table",
             "summary_figure", "execute_run", "compute_metrics", "with_fmus", "check_workers",
             "worker_problem", "METRIC_COLUMNS", "METRICS", "DISTRIBUTIONS", "COLUMN_UNITS",
             "METRIC_NAMES", "TEXT_COLUMNS", "SHIPPED_DIR", "WORKER_MODULES", "WORKER_WAIT_TIMEOUT",
             "NO_WORKERS_TIMEOUT", "_worker_code", "_worker_functions", "_files_plugin", "_check_pythons",
             "_have_pyarrow"]


def test_no_function_over_80_lines():
    long_ = [f"{path.relative_to(PACKAGE)}: {node.name}, {node.end_lineno - node.lineno + 1} lines"
             for path in FILES for node in ast.walk(ast.parse(path.read_text()))
             if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
             and node.end_lineno - node.lineno + 1 > MAX_LINES]
    assert long_ == []


def test_every_file_says_what_it_is_for_and_the_package_lists_them():
    listing = ast.get_docstring(ast.parse((PACKAGE / "__init__.py").read_text()))
    for path in FILES:
        assert ast.get_docstring(ast.parse(path.read_text())), f"{path} has no module docstring"
        rel = path.relative_to(PACKAGE)
        if path.name != "__init__.py" and rel.parent == Path("."):
            assert f"``{path.name}``" in listing, f"wmr_cosim/sweep/__init__.py does not list {path.name}"
    assert "``backends/``" in listing


def test_the_old_names_import_from_the_package():
    mod = importlib.import_module("wmr_cosim.sweep")
    missing = [n for n in OLD_NAMES if not hasattr(mod, n)]
    assert missing == []
    assert mod.run_study is wmr_cosim.sweep.runner.run_study
    with pytest.raises(AttributeError):
        mod.no_such_name  # noqa: B018


def test_the_worker_code_names_are_unchanged():
    ns = wmr_cosim.sweep._worker_code()
    assert {"probe", "task", "WmrCosimFiles"} <= set(ns)
    assert "from wmr_cosim.sweep import execute_run" in wmr_cosim.sweep.worker._WORKER_SOURCE
