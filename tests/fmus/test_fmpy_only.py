"""The FMUs in a Python that has only fmpy and pythonfmu: fmpy_only_check.py in a fresh venv."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

CHECK = Path(__file__).with_name("fmpy_only_check.py")
IN_CI = os.environ.get("CI", "").lower() == "true"


@pytest.fixture(scope="session")
def fmpy_only_venv(tmp_path_factory):
    """Where the check makes its venv (pip install fmpy pythonfmu): once per session, removed
    at its end (about 380 MB with the FMUs' requirements)."""
    path = tmp_path_factory.mktemp("fmpy_only") / "venv"
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.mark.slow
def test_fmus_work_in_a_python_with_only_fmpy_after_pythonfmu_deploy(built, fmpy_only_venv):
    """In a Python with only fmpy and pythonfmu, before and after `pythonfmu deploy -f`, every FMU
    runs with default and non-default parameters, equal to the project's run to 1e-12."""
    p = subprocess.run([sys.executable, str(CHECK), str(built["dir"]), "--venv", str(fmpy_only_venv)],
                       capture_output=True, text=True, timeout=1800, cwd=fmpy_only_venv.parent)
    print(p.stdout, p.stderr)
    if p.returncode == 3 and not IN_CI:
        pytest.skip(p.stdout.strip().splitlines()[-1])
    assert p.returncode == 0, p.stdout[-6000:] + p.stderr[-3000:]
    # Every FMU needs numpy only, which fmpy brings: all run before the deploy too (the refusal of
    # an FMU whose module is missing is tested in test_requirements.py).
    assert "instantiation refused" not in p.stdout and "runs without deploy" in p.stdout
