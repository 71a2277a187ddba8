"""The execution's paths that the rows alone do not show (issue 30, mutation testing):

- an FMU that asks to end the run: terminateSimulation (:class:`~wmr_cosim.master.adapters.StopRun`
  with ``terminated``), or an FMI 2.0 doStep that returns discard with fmi2Terminated set (a
  non-Python FMU; pythonfmu sets the flag after every discard, so there a discard stays an
  error). The run then ends "terminated" with its rows kept; a StopRun without ``terminated``
  is an error naming the instance;
- a failure during the set-up names the phase it happened in (the initial exchange, exiting
  initialization, the exchange after it).

The transfer calls are wrapped the way test_mutants_algorithms does it (a chosen call of a
chosen instance returns a status or raises once some calls have passed).
"""
from __future__ import annotations

import numpy as np
import pytest

from wmr_cosim.master import instance as instance_mod
from wmr_cosim.master.adapters import StopRun
from wmr_cosim.master.errors import SimulationError
from wmr_cosim.master.system import load_system

from .test_mutants_algorithms import CHAIN, _arm_at_first_step, _break


def _chain(make_system, algorithm: str):
    return load_system(make_system(CHAIN.format(algorithm=algorithm, fmus="{fmus}")))


def _rows_kept(r, n_rows: int) -> None:
    t = np.arange(n_rows) * 0.1
    np.testing.assert_allclose(r["time"], t, atol=1e-12)
    np.testing.assert_allclose(r["d.x"], 2.0 * np.exp(-t), rtol=1e-12)
    # g takes d.x held at t_k (d.x does not feed through): 3 d.x of the row before
    np.testing.assert_allclose(r["g.y"], 3.0 * r["d.x"][np.maximum(np.arange(n_rows) - 1, 0)], rtol=1e-12)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_terminate_simulation_ends_the_run_with_its_rows(make_system, monkeypatch, algorithm):
    after = [None]
    _break(monkeypatch, "g", "do_step", after, StopRun("terminateSimulation at t = 0.5 s", terminated=True))
    _arm_at_first_step(monkeypatch, after, 4)
    s = _chain(make_system, algorithm)
    r = s.run(out=False, progress=False)
    assert s.stats.stopped_by == "terminated" and s.stats.ended() == "terminated"
    assert s.stats.terminated == "instance 'g': terminateSimulation at t = 0.5 s"
    assert "ended early: instance 'g': terminateSimulation at t = 0.5 s" in s.stats.summary()
    _rows_kept(r, 5)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_stop_that_is_not_a_termination_is_an_error(make_system, monkeypatch, algorithm):
    after = [None]
    _break(monkeypatch, "g", "do_step", after, StopRun("event iteration did not converge at t = 0.4 s"))
    _arm_at_first_step(monkeypatch, after, 4)
    s = _chain(make_system, algorithm)
    with pytest.raises(SimulationError, match=r"instance 'g': event iteration did not converge at "
                                              r"t = 0\.4 s; ") as info:
        s.run(out=False, progress=False)
    assert info.value.instance == "g"
    assert s.stats.stopped_by == "error" and s.stats.terminated is None


def test_a_stop_during_initialization_is_reported_or_ends_the_run(make_system, monkeypatch):
    calls = []

    def exit_initialization(self):
        calls.append(self.name)
        if self.name == "g":
            raise StopRun(f"stopped on purpose ({len(calls)})", terminated=terminated)

    monkeypatch.setattr(instance_mod.InstanceAdapter, "exit_initialization", exit_initialization)
    terminated = False
    s = _chain(make_system, "gauss-seidel")
    with pytest.raises(SimulationError, match=r"instance 'g': stopped on purpose \(2\); "):
        s.run(out=False, progress=False)
    assert s.stats.stopped_by == "error"
    terminated = True
    calls.clear()
    r = s.run(out=False, progress=False)
    assert s.stats.stopped_by == "terminated" and s.stats.terminated == "instance 'g': stopped on purpose (2)"
    assert len(r) == 0


def _terminated_flag(monkeypatch, name: str, flag, python: bool):
    """Instance ``name``'s fmi2GetBooleanStatus answers ``flag`` (or raises it); ``python``:
    whether the master takes the FMU for a pythonfmu one (in this interpreter)."""
    from fmpy.fmi2 import fmi2Terminated

    asked = []
    original_bind = instance_mod.InstanceAdapter.bind

    def get_boolean_status(kind):
        asked.append(kind)
        if isinstance(flag, Exception):
            raise flag
        return flag

    def bind(self, inst, inputs, layout):
        original_bind(self, inst, inputs, layout)
        if self.name == name:
            self.slave.getBooleanStatus = get_boolean_status

    monkeypatch.setattr(instance_mod.InstanceAdapter, "bind", bind)
    monkeypatch.setattr(instance_mod, "in_this_interpreter", lambda md: python)
    return asked, fmi2Terminated


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_discard_with_fmi2terminated_ends_the_run_with_its_rows(make_system, monkeypatch, algorithm):
    asked, fmi2_terminated = _terminated_flag(monkeypatch, "g", True, python=False)
    after = [None]
    _break(monkeypatch, "g", "do_step", after, 2)
    _arm_at_first_step(monkeypatch, after, 4)
    s = _chain(make_system, algorithm)
    r = s.run(out=False, progress=False)
    assert asked == [fmi2_terminated]
    assert s.stats.stopped_by == "terminated"
    assert s.stats.terminated == ("instance 'g': the FMU asked to terminate the simulation "
                                  "(fmi2DoStep, fmi2Terminated) at t = 0.4 s")
    _rows_kept(r, 5)


@pytest.mark.parametrize("flag, python, call", [
    (False, False, "do_step"),                       # a plain discard
    (RuntimeError("no such function"), False, "do_step"),   # no fmi2GetBooleanStatus
    (True, True, "do_step"),                         # pythonfmu: the flag follows every discard
    (True, False, "setters"),                        # only doStep's discard can mean "terminated"
])
def test_a_discard_without_a_termination_request_is_an_error(make_system, monkeypatch, flag, python, call):
    asked, _ = _terminated_flag(monkeypatch, "g", flag, python=python)
    after = [None]
    _break(monkeypatch, "g", call, after, 2)
    _arm_at_first_step(monkeypatch, after, 4)
    s = _chain(make_system, "gauss-seidel")
    what = "fmi2DoStep returned discard in the step from" if call == "do_step" else "fmi2SetReal returned discard at"
    with pytest.raises(SimulationError, match=rf"instance 'g': {what} t = 0\.4 s"):
        s.run(out=False, progress=False)
    assert s.stats.stopped_by == "error" and s.stats.terminated is None
    assert len(asked) == (1 if call == "do_step" and not python else 0)


@pytest.mark.parametrize("which, after, phase", [
    ("getters", 0, "initial exchange"),
    ("getters", 1, "reading outputs after initialization"),
    ("getters", 2, "exchange after initialization"),
    ("setters", 0, "initial exchange"),
    ("setters", 1, "exchange after initialization"),
])
def test_a_failure_during_set_up_names_its_phase(make_system, monkeypatch, which, after, phase):
    _break(monkeypatch, "g", which, [after], 3)
    s = _chain(make_system, "gauss-seidel")
    with pytest.raises(SimulationError, match=rf"instance 'g': {phase} returned error at t = 0 s") as info:
        s.run(out=False, progress=False)
    assert info.value.instance == "g" and s.stats.stopped_by == "error"


def test_a_failure_exiting_initialization_names_the_call(make_system, monkeypatch):
    from fmpy.fmi1 import FMICallException

    def exit_initialization(self):
        if self.name == "d":
            raise FMICallException("fmi2ExitInitializationMode", 3)

    monkeypatch.setattr(instance_mod.InstanceAdapter, "exit_initialization", exit_initialization)
    s = _chain(make_system, "jacobi")
    with pytest.raises(SimulationError, match=r"instance 'd': fmi2ExitInitializationMode returned "
                                              r"error at t = 0 s"):
        s.run(out=False, progress=False)
