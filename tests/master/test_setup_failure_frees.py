"""An instance whose set-up fails (fmi2SetupExperiment, a value the FMU refuses,
fmi2EnterInitializationMode) is freed with the others: before, it had no adapter in the run
yet, so nothing called fmi2FreeInstance and a long-lived process (a sweep worker, a session)
kept the FMU instance until exit."""
from __future__ import annotations

import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from wmr_cosim.master import instance as instance_mod
from wmr_cosim.master.errors import SimulationError
from wmr_cosim.master.system import load_system

SYSTEM = """
    connections = ["f.y -> g.u"]
    [system]
    stop = 0.5
    step = 0.1
    [instances.f]
    fmu = "{fmus}/MsTestGain.fmu"
    parameters = { u = 1.0 }
    [instances.g]
    fmu = "{fmus}/MsTestGain.fmu"
"""


@pytest.mark.parametrize("failing_call", ["fmi2SetupExperiment", "fmi2EnterInitializationMode"])
def test_an_instance_whose_set_up_fails_is_freed(make_system, monkeypatch, failing_call):
    freed, real_setup, real_free = [], instance_mod.InstanceAdapter.setup, FMU2Slave.freeInstance

    def setup(self, inst, current, t_start, t_stop):
        if self.name == "g":
            current[1] = failing_call
            raise FMICallException(failing_call, 3)
        real_setup(self, inst, current, t_start, t_stop)

    def free(slave):
        freed.append(slave.instanceName)
        real_free(slave)

    monkeypatch.setattr(instance_mod.InstanceAdapter, "setup", setup)
    monkeypatch.setattr(FMU2Slave, "freeInstance", free)
    with pytest.raises(SimulationError, match=rf"instance 'g': {failing_call} returned error"):
        load_system(make_system(SYSTEM)).run(out=False, progress=False)
    assert sorted(freed) == ["f", "g"]
