"""Fixtures for the interop tests: test FMUs built once per session, and FMI hosts.

A host that is missing skips its tests with the reason locally, and fails them when the
environment variable CI is "true" (CI must install every host: see docs/interop.md).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
# Import the installed pythonfmu before any FMU is loaded into this process. A pythonfmu FMU
# bundles a copy of the pythonfmu package (without its binaries) in resources/, and loading
# the FMU puts resources/ on sys.path: if `pythonfmu` were not imported yet, the FMU's copy
# would become sys.modules["pythonfmu"], and a later in-process build would silently write
# FMUs without binaries/.
import pythonfmu  # noqa: F401

from wmr_cosim.hosts.drivers import HOSTS, HostUnavailable, require_host

FMUS_SRC = Path(__file__).parent / "fmus_src"
IN_CI = os.environ.get("CI", "").lower() == "true"


def missing(reason: str) -> None:
    """Skip locally, fail under CI=true."""
    if IN_CI:
        pytest.fail(f"CI=true and an FMI host is missing: {reason}", pytrace=False)
    pytest.skip(reason)


def _build(script: Path, dest: Path) -> Path:
    # In a subprocess: pythonfmu's builder imports the slave script, which would leave
    # the module in this interpreter's sys.modules.
    proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(dest)],
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        raise RuntimeError(f"pythonfmu build of {script} failed:\n{proc.stdout}\n{proc.stderr}")
    return dest


@pytest.fixture(scope="session")
def interop_fmus(tmp_path_factory) -> dict[str, Path]:
    """{"counter": InteropCounter.fmu, "gain": InteropGain.fmu}, built into a session tmp folder."""
    dest = tmp_path_factory.mktemp("interop_fmus")
    _build(FMUS_SRC / "interop_counter.py", dest)
    _build(FMUS_SRC / "interop_gain.py", dest)
    fmus = {"counter": dest / "InteropCounter.fmu", "gain": dest / "InteropGain.fmu"}
    for f in fmus.values():
        assert f.is_file(), f"{f} was not built"
    return fmus


_checked: dict[str, str | HostUnavailable] = {}


def _check(host: str):
    if host not in _checked:
        try:
            _checked[host] = require_host(host)
        except HostUnavailable as exc:
            _checked[host] = exc
    return _checked[host]


@pytest.fixture(params=HOSTS)
def host(request) -> str:
    """Each external FMI host in turn; skipped (or failed under CI=true) if unavailable."""
    status = _check(request.param)
    if isinstance(status, HostUnavailable):
        missing(status.reason)
    return request.param


@pytest.fixture
def ecospy_host() -> str:
    status = _check("ecospy")
    if isinstance(status, HostUnavailable):
        missing(status.reason)
    return "ecospy"
