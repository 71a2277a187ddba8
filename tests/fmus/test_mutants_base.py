"""The slave base's pieces, each against the rule it documents (issue 30, mutation testing of
``fmus/base.py``): the run-time requirement check and its one-line message, unit exponents, the
min/max attributes, the JSON state codec, the grid step, and a minimal slave (one parameter of
each kind, an input, an output) for the registration, the step checks' messages, the time grid
and the guarded variable access. Nothing is built: the slave classes are used directly."""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from xml.etree.ElementTree import Element, SubElement

import numpy as np
import pytest
from pythonfmu.enums import Fmi2Causality, Fmi2Status

from wmr_cosim.components.parameters import Params, param
from wmr_cosim.fmus import base


# -- requirements ---------------------------------------------------------------------------------
@pytest.fixture
def python(monkeypatch):
    """A known interpreter for the messages."""
    monkeypatch.setattr(sys, "executable", "/opt/py/bin/python3.11")
    monkeypatch.setattr(sys, "prefix", "/opt/py")
    monkeypatch.setattr(sys, "version", "3.11.7 (main) [GCC]")
    return sys


def test_the_message_names_the_modules_the_python_and_the_fix(python):
    msg = base.missing_requirements_message("FuzzyBlock", "ctl", ["skfuzzy", "scipy"], ("numpy", "skfuzzy", "scipy"))
    assert msg == ("FuzzyBlock FMU (instance 'ctl'): cannot instantiate: skfuzzy (scikit-fuzzy>=0.5.0), scipy "
                   "(scipy>=1.11) are not installed in the Python running this FMU, /opt/py/bin/python3.11 (Python "
                   "3.11.7, sys.prefix /opt/py); the FMU imports numpy, skfuzzy, scipy. Fix: /opt/py/bin/python3.11 "
                   "-m pip install \"scikit-fuzzy>=0.5.0\" \"scipy>=1.11\", or run `pythonfmu deploy -f FuzzyBlock.fmu` "
                   "with that Python (installs the FMU's resources/requirements.txt)")


def test_the_message_for_one_module_an_unlisted_one_and_another_deploy_tool(python):
    msg = base.missing_requirements_message("B", None, ["odd_mod"], ("odd_mod",), "pythonfmu3")
    assert msg.startswith("B FMU: cannot instantiate: odd_mod (odd_mod) is not installed in the Python running")
    assert 'pip install "odd_mod", or run `pythonfmu3 deploy -f B.fmu` with that Python' in msg


@pytest.mark.parametrize("exe, shown, fix", [
    ("/usr/bin/cosim-host", "/usr/bin/cosim-host", "<the python of /opt/py>"),   # a native host embedding Python
    ("/x/Python3", "/x/Python3", "/x/Python3"),
    ("", "(no sys.executable)", "<the python of /opt/py>"),
])
def test_the_fix_names_a_python_even_inside_a_native_host(python, monkeypatch, exe, shown, fix):
    monkeypatch.setattr(sys, "executable", exe)
    msg = base.missing_requirements_message("B", None, ["numpy"], ("numpy",))
    assert f"running this FMU, {shown} (Python 3.11.7" in msg and f"Fix: {fix} -m pip install" in msg


def test_missing_modules_are_found_without_importing_and_remembered(monkeypatch):
    calls = []
    real = base.importlib.util.find_spec

    def find(name):
        calls.append(name)
        if name == "broken":
            raise ValueError("None in sys.modules")
        if name == "badparent.x":
            raise ImportError("no parent")
        return real(name)

    monkeypatch.setattr(base.importlib.util, "find_spec", find)
    monkeypatch.setattr(base, "_FOUND", set())
    assert base.missing_modules(["json", "no_such_mod_q", "broken", "badparent.x", "math"]) == \
        ["no_such_mod_q", "broken", "badparent.x"]
    assert base._FOUND == {"json", "math"}
    calls.clear()
    assert base.missing_modules(["json", "no_such_mod_q"]) == ["no_such_mod_q"]
    assert calls == ["no_such_mod_q"]   # a module found once is not looked for again


def test_a_missing_requirement_fails_the_instantiation_with_the_line_on_stderr(python, capsys, monkeypatch):
    monkeypatch.setattr(base, "_FOUND", set())
    with pytest.raises(base.MissingRequirementError) as e:
        base.check_requirements("B", "i", ("json", "no_such_mod_q"), "pythonfmu3")
    assert isinstance(e.value, ImportError)
    assert str(e.value) == base.missing_requirements_message("B", "i", ["no_such_mod_q"], ("json", "no_such_mod_q"),
                                                             "pythonfmu3")
    assert capsys.readouterr().err == str(e.value) + "\n"
    base.check_requirements("B", "i", ("json",))
    assert capsys.readouterr().err == ""


def test_no_usable_stderr_loses_only_the_copy(monkeypatch):
    class Broken:
        def write(self, s):
            raise OSError("closed")

        def flush(self):
            raise OSError("closed")

    monkeypatch.setattr(sys, "stderr", Broken())
    base._to_stderr("a line")   # no exception


def test_to_stderr_prints_one_line(capsys):
    base._to_stderr("the line")
    assert capsys.readouterr().err == "the line\n"


# -- units and ranges -----------------------------------------------------------------------------
@pytest.mark.parametrize("unit, exps", [
    ("N.m.s/rad", {"kg": 1, "m": 2, "s": -1, "rad": -1}), ("kg.m2", {"kg": 1, "m": 2}), ("1", {}),
    ("m/s2", {"m": 1, "s": -2}), ("rad/s", {"rad": 1, "s": -1}), ("N.m/N.m", {}), ("Hz", {"s": -1}),
    ("W", {"kg": 1, "m": 2, "s": -3}), ("J/K", {"kg": 1, "m": 2, "s": -2, "K": -1}), ("m-2", {"m": -2}),
    ("1/s", {"s": -1}), ("A.mol.cd", {"A": 1, "mol": 1, "cd": 1}), ("1.m/s", {"m": 1, "s": -1}),
])
def test_unit_exponents(unit, exps):
    assert base.base_unit_exponents(unit) == exps


@pytest.mark.parametrize("unit, text", [
    ("m/s/s", "unit 'm/s/s': at most one '/' is allowed"),
    ("furlong", "unit 'furlong': unknown symbol 'furlong' (known: kg, m, s, A, K, mol, cd, rad, N, J, W, Hz)"),
    ("m.2", "unit 'm.2': unknown symbol '2' (known: "),
    ("m^2", "unit 'm^2': unknown symbol 'm^2' (known: "),
])
def test_a_bad_unit_is_named(unit, text):
    with pytest.raises(ValueError) as e:
        base.base_unit_exponents(unit)
    assert str(e.value).startswith(text)


def test_ranges_are_written_exactly_and_only_when_given():
    node = Element("ScalarVariable")
    SubElement(node, "Real")
    base._set_range(node, "Real", 0.1, 5)
    assert node.find("Real").attrib == {"min": "0.1", "max": "5"}
    node2 = Element("ScalarVariable")
    SubElement(node2, "Integer")
    base._set_range(node2, "Integer", None, 1e-300)
    assert node2.find("Integer").attrib == {"max": "1e-300"}
    base._set_range(node2, "Integer", -3, None)
    assert node2.find("Integer").attrib == {"max": "1e-300", "min": "-3"}


# -- the state codec ------------------------------------------------------------------------------
def test_the_state_codec_is_exact_and_keeps_tuples_and_arrays():
    state = {"format": base.STATE_FORMAT, "t": (0.1, (1, "a")), "l": [1.0 / 3.0, None, True, math.inf],
             "a": np.arange(6, dtype=np.int32).reshape(2, 3), "f": np.float64(0.1) + 0.2, "i": np.int64(7),
             "n": {"x": [np.array([1.5, -0.0])]}}
    data = base.state_to_bytes(state)
    assert b" " not in data and b"Infinity" in data
    back = base.state_from_bytes(data)
    assert back["t"] == (0.1, (1, "a")) and type(back["t"][1]) is tuple
    assert back["l"] == [1.0 / 3.0, None, True, math.inf] and type(back["l"]) is list
    assert back["a"].dtype == np.int32 and back["a"].shape == (2, 3) and back["a"].tolist() == [[0, 1, 2], [3, 4, 5]]
    assert back["f"] == 0.1 + 0.2 and type(back["f"]) is float and back["i"] == 7 and type(back["i"]) is int
    assert back["n"]["x"][0].tolist() == [1.5, -0.0] and math.copysign(1, back["n"]["x"][0][1]) == -1
    assert base.state_from_bytes(bytearray(data))["t"] == (0.1, (1, "a"))
    assert base._decode(base._encode(())) == () and base._encode([(1,)]) == [{"__tuple__": [1]}]
    assert base._encode(np.zeros((0, 2))) == {"__ndarray__": [], "dtype": "<f8", "shape": [0, 2]}
    assert base._decode(base._encode(np.zeros((0, 2)))).shape == (0, 2)


@pytest.mark.parametrize("obj, text", [
    ({1: 2}, "FMU state: dict keys must be strings, got [1]"),
    ({"a": {"b": object()}}, "FMU state: cannot serialise a object"),
    ({"s": {1, 2}}, "FMU state: cannot serialise a set"),
])
def test_what_the_codec_cannot_keep_is_named(obj, text):
    with pytest.raises(TypeError) as e:
        base.state_to_bytes(obj)
    assert str(e.value) == text


@pytest.mark.parametrize("data", [b'{"format": "other"}', b"[1, 2]", b'{"x": 1}'])
def test_bytes_of_another_kind_are_no_state(data):
    with pytest.raises(ValueError) as e:
        base.state_from_bytes(data)
    assert str(e.value) == "not a serialised wmr-cosim FMU state (expected format 'wmrfmu-state-1')"


# -- the grid step --------------------------------------------------------------------------------
@pytest.mark.parametrize("h, step", [(1e-3 + 9e-19, 1e-3), (1e-3, 1e-3), (0.25, 0.25), (0.1 + 0.2, 0.3),
                                     (1e-3 * (1 + 5e-15), 1e-3), (123.456, 123.456), (2.5e-7, 2.5e-7)])
def test_the_grid_step_is_the_shortest_decimal_within_rounding(h, step):
    assert base.grid_step(h) == step


def test_a_step_that_is_no_short_decimal_moves_by_rounding_at_most():
    for h in (1.0 / 3.0, math.pi * 1e-3, 1e-3 * (1 + 1e-12)):
        g = base.grid_step(h)
        assert abs(g - h) <= 1e-14 * h
    assert base.grid_step(1e-3 * (1 + 1e-12)) == 1e-3 * (1 + 1e-12) or \
        abs(base.grid_step(1e-3 * (1 + 1e-12)) - 1e-3) > 1e-16


# -- a minimal slave ------------------------------------------------------------------------------
@dataclass(frozen=True)
class TinyParams(Params):
    """Parameters of the tiny block."""

    gain: float = param(2.0, "1", "the gain", gt=0.0, le=10.0)
    count: int = param(3, "", "a count", ge=1, lt=100)
    on: bool = param(True, "", "a switch")
    label: str = param("a", "", "a label")
    offset: float = param(0.0, "m", "an offset")

    def _validate(self) -> None:
        if self.label == "bad":
            raise ValueError("TinyParams.label: 'bad' is not allowed")


class Tiny(base.ComponentSlave):
    """y(t + h) = gain * u + offset + count * t (t the step's end)."""

    params_class = TinyParams
    input_names = ("u",)
    input_units = {"u": "N"}
    output_names = ("y", "t_out")
    output_units = {"y": "N"}
    variable_descriptions = {"u": "the input", "y": "the output"}

    def make_component(self, params):
        return {"p": params, "last": None}

    def component_outputs(self, t):
        return [0.0, t]

    def advance(self, t, h, inputs):
        self.component["last"] = (t, h, tuple(inputs))

    def step_outputs(self, t, h, inputs):
        self.advance(t, h, inputs)
        p = self.component["p"]
        if inputs[0] == 13.0:
            raise RuntimeError("thirteen")
        return [p.gain * inputs[0] + p.offset + p.count * (t + h), t + h]


def tiny(start=0.0, init=True, **params) -> Tiny:
    s = Tiny(instance_name="tiny")
    s.setup_experiment(start)
    s.enter_initialization_mode()
    for k, v in params.items():
        s.vars[vr(s, k)].setter(v)
    if init:
        s.exit_initialization_mode()
    return s


def vr(s, name):
    return next(v.value_reference for v in s.vars.values() if v.name == name)


def errors(s):
    return [m.msg for m in s.log_queue if m.status == Fmi2Status.error]


def test_each_parameter_is_registered_with_its_kind_unit_range_and_description():
    s = tiny(init=False)
    v = {x.name: x for x in s.vars.values()}
    assert [type(v[n]).__name__ for n in ("gain", "count", "on", "label", "offset")] == \
        ["UnitReal", "RangedInteger", "Boolean", "String", "UnitReal"]
    assert (v["gain"].unit, v["gain"].low, v["gain"].high) == ("1", 0.0, 10.0)
    assert (v["count"].low, v["count"].high) == (1, 100)
    assert (v["offset"].unit, v["offset"].low, v["offset"].high) == ("m", None, None)
    assert v["gain"].description == "the gain (valid: > 0.0, <= 10.0)"
    assert v["count"].description == "a count (valid: >= 1, < 100)" and v["on"].description == "a switch"
    assert all(v[n].causality == Fmi2Causality.parameter for n in ("gain", "count", "on", "label", "offset"))
    assert (v["u"].causality, v["u"].unit, v["u"].description) == (Fmi2Causality.input, "N", "the input")
    assert (v["y"].causality, v["y"].unit, v["y"].description) == (Fmi2Causality.output, "N", "the output")
    assert (v["t_out"].unit, v["t_out"].description) == ("", None)
    assert [x.name for x in s.vars.values()] == ["gain", "count", "on", "label", "offset", "u", "y", "t_out"]


def test_a_parameter_of_an_unsupported_kind_is_named():
    @dataclass(frozen=True)
    class OddParams(Params):
        """Odd."""

        xs: tuple = param((1,), "", "a tuple")

    class Odd(Tiny):
        params_class = OddParams

        def step_outputs(self, t, h, inputs):
            return [0.0, 0.0]

    with pytest.raises(TypeError) as e:
        Odd(instance_name="o")
    assert str(e.value) == "Odd: parameter xs has unsupported kind tuple"


def test_parameters_are_converted_and_fixed_after_initialisation():
    s = tiny(gain=3, count=4.0, on=0, label=5)
    assert s._values == {"gain": 3.0, "count": 4, "on": False, "label": "5", "offset": 0.0}
    assert type(s._values["gain"]) is float and type(s._values["count"]) is int
    s.vars[vr(s, "gain")].setter(9.0)
    assert s._values["gain"] == 3.0
    assert errors(s) == ["Tiny FMU (instance 'tiny'): parameter gain is fixed; set it before initialisation "
                         "(value 9.0 ignored)"]


def test_an_output_cannot_be_set_and_the_getters_read_each_kind():
    s = tiny()
    s.vars[vr(s, "y")].setter(1.0)
    assert errors(s) == ["Tiny FMU (instance 'tiny'): y is an output and cannot be set (value 1.0 ignored)"]
    s.set_real([vr(s, "u")], [1.5])
    assert s.vars[vr(s, "u")].getter() == 1.5 and s.vars[vr(s, "t_out")].getter() == 0.0
    assert s.vars[vr(s, "label")].getter() == "a" and s.vars[vr(s, "count")].getter() == 3


def test_the_first_step_starts_the_grid_and_the_outputs_are_at_its_end():
    s = tiny(start=0.5)
    assert s._time == 0.5 and s.get_real([vr(s, "t_out")]) == [0.5]
    s.set_real([vr(s, "u")], [1.0])
    assert s.do_step(0.5, 1e-3 + 9e-19) is True
    assert s._grid == (0.5, 1e-3) and s.component["last"] == (0.5, 1e-3, (1.0,))
    assert s._time == 0.5 + 1e-3 and s.get_real([vr(s, "y"), vr(s, "t_out")]) == [2.0 + 3 * 0.501, 0.501]
    assert s._snap == [0.5, 1e-3, base.GRID_SNAP * 1e-3, 1, 0.5 + 1 * 1e-3]


def test_times_and_steps_within_the_snap_are_taken_as_the_grids():
    s = tiny()
    assert s.do_step(0.0, 1e-3)
    # the next point, a few ulps off (as libcosim and ecos pass it): snapped to origin + 1 h
    assert s.do_step(1e-3 * (1 + 1e-12), 1e-3 * (1 - 1e-12))
    assert s.component["last"][:2] == (1e-3, 1e-3)
    # a point further on (a step skipped by the host), within the snap: taken as origin + 5 h
    assert s.do_step(5e-3 + 1e-12, 1e-3)
    assert s.component["last"][:2] == (0.0 + 5 * 1e-3, 1e-3) and s._snap[3] == 6
    # off the grid by more than the snap: kept as it is
    assert s.do_step(7.5e-3, 1e-3)
    assert s.component["last"][:2] == (7.5e-3, 1e-3)
    # a step of another size: a new grid from here
    assert s.do_step(0.01, 2e-3)
    assert s._grid == (0.01, 2e-3) and s.component["last"][:2] == (0.01, 2e-3)
    assert s._time == 0.01 + 2e-3 and errors(s) == []


def test_a_step_just_outside_the_snap_starts_a_new_grid():
    s = tiny()
    s.do_step(0.0, 1e-3)
    h = 1e-3 * (1 + 2 * base.GRID_SNAP)
    s.do_step(1e-3, h)
    assert s._grid == (1e-3, base.grid_step(h)) and s.component["last"][1] == base.grid_step(h)
    hg = base.grid_step(h)
    t = 1e-3 + hg + 3 * base.GRID_SNAP * hg   # off the new grid by 3 snaps
    s.do_step(t, h)
    assert s.component["last"][0] == t
    s.do_step(1e-3 + 3 * hg + 0.5 * base.GRID_SNAP * hg, h)   # within the snap of origin + 3 h
    assert s.component["last"][0] == 1e-3 + 3 * hg


@pytest.mark.parametrize("t, h, u, text", [
    (0.0, 0.0, 0.0, "communication step size must be > 0 and finite, got step_size = 0.0 s"),
    (0.0, -1e-3, 0.0, "communication step size must be > 0 and finite, got step_size = -0.001 s"),
    (0.0, math.inf, 0.0, "communication step size must be > 0 and finite, got step_size = inf s"),
    (0.0, math.nan, 0.0, "communication step size must be > 0 and finite, got step_size = nan s"),
    (math.nan, 1e-3, 0.0, "current communication point must be finite, got nan s"),
    (-math.inf, 1e-3, 0.0, "current communication point must be finite, got -inf s"),
    (math.inf, 1e-3, 0.0, "current communication point must be finite, got inf s"),
    (0.0, 1e-3, math.nan, "input u must be finite, got nan N"),
    (0.0, 1e-3, -math.inf, "input u must be finite, got -inf N"),
    (0.0, 1e-3, 13.0, "step from t = 0.0 s failed: RuntimeError: thirteen"),
])
def test_a_refused_step_says_why_and_returns_false(t, h, u, text):
    s = tiny()
    s.set_real([vr(s, "u")], [u])
    assert s.do_step(t, h) is False
    assert errors(s) == [f"Tiny FMU (instance 'tiny'): {text}"]
    assert s._time == 0.0


def test_a_step_before_initialisation_or_after_a_bad_parameter_is_refused():
    s = tiny(init=False)
    assert s.do_step(0.0, 1e-3) is False
    assert errors(s) == ["Tiny FMU (instance 'tiny'): do_step called before initialisation ended (call "
                         "exitInitializationMode first)"]
    b = tiny(label="bad")
    assert errors(b) == ["Tiny FMU (instance 'tiny'): bad parameter: TinyParams.label: 'bad' is not allowed. Set it "
                         "in range before initialisation"]
    assert all(math.isnan(v) for v in b.get_real([vr(b, "y"), vr(b, "t_out")]))
    assert b.do_step(0.0, 1e-3) is False
    assert errors(b)[-1] == ("Tiny FMU (instance 'tiny'): cannot step: bad parameter: TinyParams.label: 'bad' is not "
                             "allowed. Set it in range before initialisation")


def test_a_module_that_fails_to_import_at_initialisation_is_named():
    class Broken(Tiny):
        def make_component(self, params):
            if self._initialized:
                raise ImportError("libfoo.so: wrong ELF class")
            return super().make_component(params)

    s = Broken(instance_name="b")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert errors(s) == [f"Broken FMU (instance 'b'): a module this FMU needs failed to import: ImportError: "
                         f"libfoo.so: wrong ELF class (Python {sys.executable}); reinstall its "
                         f"resources/requirements.txt there"]


def test_the_check_names_no_input_when_only_their_sum_overflows():
    s = tiny()
    assert s._check_step(0.0, 1e-3, [1e308, 1e308]) is None
    assert s._check_step(0.0, 1e-3, [1.0]) is None


def test_reading_and_writing_inputs_and_outputs_in_any_order_and_subset():
    s = tiny()
    u, y, t = vr(s, "u"), vr(s, "y"), vr(s, "t_out")
    s.set_real([u], [2.0])
    s.do_step(0.0, 1e-3)
    assert s.get_real([t, y]) == [1e-3, 4.0 + 3e-3] and s.get_real([y, u, t]) == [4.0 + 3e-3, 2.0, 1e-3]
    assert s.get_real([u]) == [2.0] and s.get_real([y, t]) == s._out
    s.set_real((u,), (5.0,))
    assert s._in == [5.0] and type(s._in) is list
    s.set_real([u], (6.0,))          # every input in order, the values a tuple: kept as a list
    assert s._in == [6.0] and type(s._in) is list
    mine = [7.0]
    s.set_real([u], mine)            # a list: kept as it is (pythonfmu hands over a new one per call)
    assert s._in is mine
    assert s.get_real([vr(s, "gain")]) == [2.0]     # a parameter: pythonfmu's checked path
    assert errors(s) == []


def test_bad_references_are_logged_and_answered_with_a_fallback():
    s = tiny()
    assert s.get_real([999]) == [math.nan] or math.isnan(s.get_real([999])[0])
    assert s.get_integer([998]) == [0] and s.get_boolean([997]) == [False] and s.get_string([996]) == [""]
    s.set_integer([995], [1])
    s.set_boolean([994], [True])
    s.set_string([993], ["x"])
    s.set_real([992], [1.0])
    msgs = errors(s)
    assert len(msgs) == 8
    assert msgs[0].startswith("Tiny FMU (instance 'tiny'): cannot get value references [999]: ")
    assert msgs[4].startswith("Tiny FMU (instance 'tiny'): cannot set value references [995]: ")
    assert msgs[7].startswith("Tiny FMU (instance 'tiny'): cannot set value references [992]: ")


def test_integer_boolean_and_string_parameters_through_the_fmi_calls():
    s = tiny(init=False)
    s.set_integer([vr(s, "count")], [7])
    s.set_boolean([vr(s, "on")], [False])
    s.set_string([vr(s, "label")], ["zz"])
    assert s.get_integer([vr(s, "count")]) == [7] and s.get_boolean([vr(s, "on")]) == [False]
    assert s.get_string([vr(s, "label")]) == ["zz"] and errors(s) == []


def test_the_read_plans_are_kept_for_at_most_64_sets():
    s = tiny()
    u, y, t = vr(s, "u"), vr(s, "y"), vr(s, "t_out")
    assert s.get_real([u, y]) == [0.0, s._out[0]] and callable(s._get_plans[(u, y)])   # inputs and outputs mixed
    for k in range(70):
        s.get_real([y] * (k + 1))
    assert len(s._get_plans) == 64 and all(callable(p) for p in s._get_plans.values())
    assert s.get_real([y] * 70) == [s._out[0]] * 70
    assert s._get_plan((u, 999)) is None


def test_a_state_restores_time_grid_inputs_outputs_and_the_component():
    s = tiny()
    u = vr(s, "u")
    s.set_real([u], [1.0])
    s.do_step(0.0, 1e-3)
    state = s._get_fmu_state()
    assert state["grid"] == (0.0, 1e-3) and state["initialized"] is True and state["model"] == "Tiny"
    assert state["values"]["u"] == 1.0 and state["time"] == 1e-3 and state["start_time"] == 0.0
    out = s.get_real([vr(s, "y")])
    s.set_real([u], [7.0])
    s.do_step(1e-3, 1e-3)
    s.do_step(0.5, 1e-3)
    s._set_fmu_state(base.ComponentSlave._fmu_state_from_bytes(base.ComponentSlave._fmu_state_to_bytes(state)))
    assert s._in == [1.0] and s.get_real([vr(s, "y")]) == out and s._time == 1e-3
    assert s._grid == (0.0, 1e-3) and s._snap[:4] == [0.0, 1e-3, base.GRID_SNAP * 1e-3, 0] and math.isnan(s._snap[4])
    s.do_step(1e-3 * (1 + 1e-12), 1e-3)
    assert s.component["last"] == (1e-3, 1e-3, (1.0,)) and errors(s) == []


def test_a_state_before_initialisation_and_the_refused_ones():
    s = tiny(init=False)
    state = s._get_fmu_state()
    assert state["component"] is None and state["grid"] is None and state["initialized"] is False
    s2 = tiny()
    s2._set_fmu_state(state)
    assert s2._initialized is False and s2._snap is None and s2._grid is None
    bad = base.ComponentSlave._fmu_state_from_bytes(b"not json")
    assert bad["error"].startswith("cannot deserialise the FMU state: JSONDecodeError: ")
    s2._set_fmu_state(bad)
    assert errors(s2)[-1].startswith("Tiny FMU (instance 'tiny'): cannot restore the FMU state: ValueError: "
                                     "cannot deserialise the FMU state: JSONDecodeError")
    s3 = tiny()
    s3._set_fmu_state({**state, "model": "Other"})
    assert errors(s3) == ["Tiny FMU (instance 'tiny'): cannot restore the FMU state: ValueError: not a state of this "
                          "FMU (format 'wmrfmu-state-1', model 'Other')"]
    s4 = tiny()
    s4._set_fmu_state(["x"])
    assert errors(s4) == ["Tiny FMU (instance 'tiny'): cannot restore the FMU state: ValueError: not a state"]


def test_the_model_description_defines_every_unit_after_cosimulation():
    s = tiny(init=False)
    root = s.to_xml()
    names = [c.tag for c in root]
    assert names[names.index("CoSimulation") + 1] == "UnitDefinitions"
    units = {u.get("name"): u.find("BaseUnit").attrib for u in root.find("UnitDefinitions")}
    assert units == {"1": {}, "N": {"kg": "1", "m": "1", "s": "-2"}, "m": {"m": "1"}}
    unknowns = [u for section in ("Outputs", "InitialUnknowns")
                if (node := root.find("ModelStructure").find(section)) is not None for u in node.findall("Unknown")]
    assert len(unknowns) >= 2 and all(u.get("dependencies") == "" for u in unknowns)
    gain = next(v for v in root.iter("ScalarVariable") if v.get("name") == "gain")
    assert gain.find("Real").attrib.get("unit") == "1" and gain.find("Real").get("min") == "0.0"
    count = next(v for v in root.iter("ScalarVariable") if v.get("name") == "count")
    assert (count.find("Integer").get("min"), count.find("Integer").get("max")) == ("1", "100")


def test_a_time_function_block_outputs_its_function_at_the_steps_end():
    class Ramp(base.TimeFunctionSlave):
        params_class = None
        output_names = ("r",)

        def make_component(self, params):
            return lambda t: [2.0 * t]

    s = Ramp(instance_name="r")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.do_step(0.0, 0.25) and s.get_real([vr(s, "r")]) == [0.5]
    assert base.TimeFunctionSlave.component_outputs(s, 1.0) == [2.0]


def test_the_components_come_from_the_package_outside_an_fmu():
    assert base.BUNDLED is False
    assert base.component_module("plant").__name__ == "wmr_cosim.components.plant"


# -- survivors of the first fmus run --------------------------------------------------------------
def test_the_default_step_advances_then_reads_the_outputs_at_the_steps_end():
    s = tiny()
    out = base.ComponentSlave.step_outputs(s, 0.25, 0.5, [3.0])
    assert out == [0.0, 0.75] and type(out) is list and s.component["last"] == (0.25, 0.5, (3.0,))


def test_an_input_without_a_unit_is_named_without_one():
    class TwoInputs(Tiny):
        input_names = ("u", "w")

    s = TwoInputs(instance_name="two")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s._check_step(0.0, 1e-3, [0.0, math.nan]) == "input w must be finite, got nan"
    assert s._check_step(0.0, 1e-3, [math.inf, 0.0]) == "input u must be finite, got inf N"


def test_a_parameters_max_is_written_on_its_real_element():
    root = tiny(init=False).to_xml()
    gain = next(v for v in root.iter("ScalarVariable") if v.get("name") == "gain").find("Real")
    assert (gain.get("min"), gain.get("max"), gain.get("unit")) == ("0.0", "10.0", "1")
    offset = next(v for v in root.iter("ScalarVariable") if v.get("name") == "offset").find("Real")
    assert (offset.get("min"), offset.get("max"), offset.get("unit")) == (None, None, "m")


def test_the_message_on_stderr_is_flushed_at_once(monkeypatch):
    class Recording:
        def __init__(self):
            self.text, self.flushes = "", 0

        def write(self, s):
            self.text += s

        def flush(self):
            self.flushes += 1

    err = Recording()
    monkeypatch.setattr(sys, "stderr", err)
    base._to_stderr("the line")
    assert err.text == "the line\n" and err.flushes >= 1


def test_inside_an_fmu_the_components_come_from_its_own_package(monkeypatch):
    monkeypatch.setattr(base, "BUNDLED", True)
    monkeypatch.setattr(base, "__package__", "wmr_cosim")   # the bundle's package holds components/
    assert base.component_module("kinematics").__name__ == "wmr_cosim.components.kinematics"


class Counting(Tiny):
    """A block whose hidden state is a dict holding a list that every step appends to in place
    (the kind of state a component may hand out without copying)."""

    def make_component(self, params):
        c = super().make_component(params)
        c["state"] = {"hist": []}
        return c

    def advance(self, t, h, inputs):
        super().advance(t, h, inputs)
        self.component["state"]["hist"].append(t)

    def component_state(self):
        return self.component["state"]            # the live object

    def restore_component_state(self, state):
        self.component["state"] = state           # taken as it is


def test_a_saved_state_is_a_snapshot_that_later_steps_and_restores_cannot_change():
    s = Counting(instance_name="c")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    s.do_step(0.0, 0.25)
    saved = s._get_fmu_state()
    s.do_step(0.25, 0.25)                         # a step after the save
    assert saved["component"] == {"hist": [0.0]}
    s._set_fmu_state(saved)
    s.do_step(0.25, 0.25)                         # a step after the restore
    assert s.component["state"] == {"hist": [0.0, 0.25]} and saved["component"] == {"hist": [0.0]}
    s._set_fmu_state(saved)                       # restored twice: the same state
    assert s.component["state"] == {"hist": [0.0]}
