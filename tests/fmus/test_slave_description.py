"""What a slave class declares (its model description, from the class alone, no build) and the
edges of its state handling: every parameter's range and unit as the component declares them,
every unit defined with its SI exponents, no output feeding through; a state's round trip, a
state of other parameters, a state restored twice, and the one-line refusals of states that
are not this FMU's (issue 30: mutants of fmus/base.py that only built FMUs' tests saw)."""
from __future__ import annotations

import importlib
import xml.etree.ElementTree as ET

import pytest
from pythonfmu.enums import Fmi2Causality, Fmi2Status

from wmr_cosim.fmus.base import base_unit_exponents, state_to_bytes
from wmr_cosim.fmus.build import REGISTRY

KINDS = sorted(n for n in REGISTRY if n != "RemotePlant")
H = 1e-3


def _cls(name: str):
    return getattr(importlib.import_module(f"wmr_cosim.fmus.{REGISTRY[name]}"), name)


def _bound(value) -> str:
    return repr(value) if isinstance(value, float) else str(value)


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_the_description_declares_each_parameters_range_and_unit(name):
    cls = _cls(name)
    root = cls(instance_name="xml").to_xml()
    by_name = {sv.get("name"): sv for sv in root.iter("ScalarVariable")}
    specs = cls.params_class.specs()
    assert specs
    for s in specs:
        sv = by_name[s.name]
        element = next(iter(sv))
        low = s.ge if s.ge is not None else s.gt
        high = s.le if s.le is not None else s.lt
        assert element.get("min") == (None if low is None else _bound(low)), s.name
        assert element.get("max") == (None if high is None else _bound(high)), s.name
        if element.tag == "Real":
            assert element.get("unit") == (s.unit or None), s.name
    # every unit used is defined, with its SI exponents
    used = {e.get("unit") for e in root.iter("Real") if e.get("unit")}
    defs = root.find("UnitDefinitions")
    assert used and defs is not None
    assert list(root).index(defs) == list(root).index(root.find("CoSimulation")) + 1
    defined = {u.get("name"): u.find("BaseUnit") for u in defs.findall("Unit")}
    assert set(defined) == used
    for unit, base in defined.items():
        assert base is not None and {k: int(v) for k, v in base.attrib.items()} == base_unit_exponents(unit), unit
    # outputs change only in do_step: every Unknown lists no dependencies (not "all inputs")
    structure = root.find("ModelStructure")
    unknowns = [u for section in ("Outputs", "InitialUnknowns") if structure.find(section) is not None
                for u in structure.find(section).findall("Unknown")]
    assert len(structure.find("Outputs").findall("Unknown")) == len(cls(instance_name="n").output_names)
    assert unknowns and all(u.get("dependencies") == "" for u in unknowns)
    ET.tostring(root)   # serialisable as it is


def _slave(name: str, start: float = 0.0, **params):
    s = _cls(name)(instance_name="state")
    s.setup_experiment(start)
    s.enter_initialization_mode()
    by_name = {v.name: v for v in s.vars.values()}
    for k, v in params.items():
        by_name[k].setter(v)
    s.exit_initialization_mode()
    return s


def _outputs(s) -> list[float]:
    return list(s.get_real([v.value_reference for v in s.vars.values() if v.causality == Fmi2Causality.output]))


def _errors(s) -> list[str]:
    return [m.msg for m in s.log_queue if m.status == Fmi2Status.error]


def _inputs(s, k: int) -> None:
    vrs = [v.value_reference for v in s.vars.values() if v.causality == Fmi2Causality.input]
    if vrs:
        s.set_real(vrs, [0.3 * ((i + k) % 5) - 0.4 for i in range(len(vrs))])


@pytest.mark.parametrize("name", KINDS)
def test_a_state_round_trips_and_restores_twice_the_same(name):
    s = _slave(name, start=0.0123)
    for k in range(3):
        _inputs(s, k)
        assert s.do_step(0.0123 + k * H, H)
    state = s._get_fmu_state()
    data = state_to_bytes(state)
    runs = []
    for _ in range(2):
        s._set_fmu_state(state)
        assert state_to_bytes(s._get_fmu_state()) == data, "restored: the same state again"
        run = []
        for k in range(3, 6):
            _inputs(s, k)
            # a host's time a rounding error off the grid is snapped back onto it
            assert s.do_step(0.0123 + k * H + 1e-16, H)
            run.append(_outputs(s))
        runs.append(run)
    assert runs[0] == runs[1] and not _errors(s)


@pytest.mark.parametrize("name, params", [("Disturbance", {"constant_r": 6.0, "harmonic_amplitude": 2.0}),
                                          ("Trajectory", {"radius": 2.0}),
                                          ("WmrPlant", {"r": 0.2, "m_c": 20.0, "m": 21.0})])
def test_a_state_taken_with_other_parameters_brings_them_along(name, params):
    a, b = _slave(name, **params), _slave(name)
    for k in range(3):
        _inputs(a, k)
        _inputs(b, k)
        a.do_step(k * H, H)
        b.do_step(k * H, H)
    b._set_fmu_state(a._get_fmu_state())
    for k in range(3, 6):
        _inputs(a, k)
        _inputs(b, k)
        a.do_step(k * H, H)
        b.do_step(k * H, H)
        assert _outputs(b) == _outputs(a)


def test_states_that_are_not_this_fmus_are_refused_with_what_they_are():
    from wmr_cosim.fmus.plant_fmu import WmrPlant

    s = _slave("WmrPlant")
    s._set_fmu_state(WmrPlant._fmu_state_from_bytes(b"not json"))
    (msg,) = _errors(s)
    assert "cannot restore the FMU state: ValueError: cannot deserialise the FMU state: JSONDecodeError" in msg
    s = _slave("WmrPlant")
    s._set_fmu_state(_slave("Trajectory")._get_fmu_state())
    (msg,) = _errors(s)
    assert "not a state of this FMU (format 'wmrfmu-state-1', model 'Trajectory')" in msg
    s = _slave("WmrPlant")
    s._set_fmu_state(["a", "list"])
    (msg,) = _errors(s)
    assert msg.endswith("cannot restore the FMU state: ValueError: not a state")
    assert not s.do_step(0.0, H)
