"""A Model Exchange instance's CVODE is restarted only when something changed the right-hand side
(an input value, an event), not at every macro step: counted on fmpy's CVodeSolver.reset.
The CPU time this saves is printed by the reference (e.g. StateSpace fed a constant, 2000 steps:
about 0.10 s against 0.50 s when restarted every step)."""
from __future__ import annotations

import warnings
from pathlib import Path

import fmpy.sundials
import pytest

from wmr_cosim.master import SystemWarning, load_system

pytestmark = pytest.mark.slow   # they need the Reference FMUs built (tests/peers/conftest.py)


def system(tmp_path: Path, reference, source: str, connection: str) -> Path:
    toml = tmp_path / "restarts.toml"
    toml.write_text(f"""connections = ["{connection}"]
[system]
name = "restarts"
stop = 20.0
step = 0.01

[instances.src]
fmu = "{source}"

[instances.m]
fmu = "{reference.fmu(3, 'StateSpace')}"
interface = "ModelExchange"
""")
    return toml


@pytest.fixture
def resets(monkeypatch) -> list:
    times: list = []
    original = fmpy.sundials.CVodeSolver.reset

    def counted(self, t):
        times.append(t)
        return original(self, t)

    monkeypatch.setattr(fmpy.sundials.CVodeSolver, "reset", counted)
    return times


def run(toml: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SystemWarning)   # the other inputs at their starts
        return load_system(toml).run(out=False, progress=False)


def test_an_unchanged_input_does_not_restart_cvode(tmp_path, reference, resets):
    toml = system(tmp_path, reference, reference.fmu(2, "Feedthrough"),
                  "src.Float64_continuous_output -> m.u[1]")   # a constant 0
    rows = run(toml)
    assert len(rows) == 2001 and resets == []


def test_a_changed_input_restarts_cvode_at_that_step_only(tmp_path, reference, resets):
    # VanDerPol's x0 changes at every step: one restart per step after the first.
    toml = system(tmp_path, reference, reference.fmu(2, "VanDerPol"), "src.x0 -> m.u[1]")
    rows = run(toml)
    assert len(rows) == 2001
    assert 1990 <= len(resets) <= 2000
    assert resets == sorted(resets) and len(set(resets)) == len(resets)


def test_no_inputs_no_events_no_restart(tmp_path, reference, resets):
    toml = tmp_path / "vdp.toml"
    toml.write_text(f"""connections = []
[system]
name = "vdp"
stop = 20.0
step = 0.01

[instances.m]
fmu = "{reference.fmu(3, 'VanDerPol')}"
interface = "ModelExchange"
""")
    run(toml)
    assert resets == []
