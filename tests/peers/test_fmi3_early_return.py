"""FMI 3.0 co-simulation: the master instantiates with ``eventModeUsed = false`` and
``earlyReturnAllowed = false``; an FMU that returns early anyway stops the run with one line
naming the FMU file, the step and the time it reached (a stand-in slave, no FMU built)."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from wmr_cosim.master.adapters import CoSimulation3Adapter, StopRun


class _Slave:
    component = None

    def __init__(self, result):
        self.result = result

    def doStep(self, t, h):
        return self.result


def adapter(result) -> CoSimulation3Adapter:
    a = CoSimulation3Adapter.__new__(CoSimulation3Adapter)
    a.slave, a.current = _Slave(result), ["plant", ""]
    a.inst = SimpleNamespace(fmu=Path("/somewhere/Plant3.fmu"))
    return a


def test_instantiated_without_event_mode_or_early_return():
    assert CoSimulation3Adapter.instantiate_options(adapter(None)) == {
        "eventModeUsed": False, "earlyReturnAllowed": False}


def test_an_early_return_anyway_is_one_line_naming_the_fmu():
    step = adapter((False, False, True, 0.25)).do_step_function()
    with pytest.raises(StopRun) as e:
        step(None, 0.2, 0.1, 1)
    msg = str(e.value)
    assert "\n" not in msg and not e.value.terminated and e.value.time == 0.25
    assert msg.startswith("Plant3.fmu: fmi3DoStep from t = 0.2 s to 0.3")
    assert "returned early at 0.25 s" in msg and "earlyReturnAllowed = false" in msg


def test_a_full_step_is_ok_and_terminate_ends_the_run_after_its_row():
    assert adapter((False, False, False, 0.3)).do_step_function()(None, 0.2, 0.1, 1) == 0
    step = adapter((False, True, False, 0.3)).do_step_function()
    assert step(None, 0.2, 0.1, 1) == 0          # the row at 0.3 s is kept
    with pytest.raises(StopRun) as e:
        step(None, 0.3, 0.1, 1)
    assert e.value.terminated
