"""An FMU instance's set-up and transfer calls (master/instance.py) without an FMU (issue 30,
mutation testing, third session): ``InstanceAdapter.open`` over stand-ins (a new slave or one a
session kept; the FMI call in progress at each call; a failed set-up frees the instance),
``bind``'s transfer calls over a real ValueLayout of a stand-in system (one call per kind into
the instance's slice, a contiguous run of the producers' slice passed without a copy, scattered
sources gathered in the receiver's value-reference order, the held half for a connection read
at t_k), run through C function pointers (ctypes callbacks standing in for fmi2Get/SetXxx: an
untyped function as in a real run, the typed function and fmpy's wrapper as fallbacks), the
status thresholds, and the logger's callbacks (bytes that are no UTF-8, the memory functions,
fmpy's formatting proxy). Every value is compared exactly."""
from __future__ import annotations

import ctypes
from types import SimpleNamespace

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

import wmr_cosim.fmi
from tests.master.standin_system import Conn, FakeSystem, Inst, Var
from wmr_cosim.master import instance as im
from wmr_cosim.master.errors import UserError
from wmr_cosim.master.layout import ValueLayout


# -- a stand-in system (tests/master/standin_system.py) ------------------------------------

def _system(sampling: str) -> FakeSystem:
    """s -> q: two Reals (one contiguous run of s's slice) and an Integer passed within the
    step; q -> s: two Reals and two Integers from scattered positions (gathered, the receiver's
    value references in the other order) and a Boolean."""
    s = Inst("s", [Var("a", "Real", 0), Var("b", "Real", 1), Var("c", "Real", 2), Var("k", "Integer", 3),
                   Var("x", "Real", 4), Var("y", "Real", 5), Var("sb", "Boolean", 6),
                   Var("n1", "Integer", 8), Var("n2", "Integer", 9)], record=["c", "k"])
    q = Inst("q", [Var("w", "Real", 1), Var("v", "Real", 2), Var("e", "Real", 3), Var("flag", "Boolean", 4),
                   Var("i1", "Integer", 5), Var("i2", "Integer", 6), Var("i3", "Integer", 7),
                   Var("u1", "Real", 10), Var("u2", "Real", 11), Var("m", "Integer", 12)],
             record=["w", "v", "i2"])
    conns = [Conn("s", "a", "q", "u1"), Conn("s", "b", "q", "u2"), Conn("s", "k", "q", "m", same_step=True),
             Conn("q", "e", "s", "x"), Conn("q", "w", "s", "y"), Conn("q", "flag", "s", "sb"),
             Conn("q", "i1", "s", "n2"), Conn("q", "i3", "s", "n1")]
    return FakeSystem([s, q], conns, sampling)


# -- an FMU's transfer functions as C function pointers --------------------------------------

CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}


class _Untyped(ctypes._CFuncPtr):
    """A C function without argtypes, as ``raw_untyped`` makes them from the FMU's library."""
    _flags_ = ctypes._FUNCFLAG_CDECL
    _restype_ = ctypes.c_int


class CSlave:
    """fmi2Get/SetReal, Integer, Boolean as ctypes callbacks (the prototypes of fmpy's typed
    functions) over ``store`` (value reference -> value); every call recorded with the
    component and value references it got; ``status`` is what every call returns."""

    def __init__(self, component: int, store: dict):
        self.component, self.store, self.calls, self.status = component, dict(store), [], 0
        self.typed = {}
        for t, c in CTYPE.items():
            proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint),
                                     ctypes.c_size_t, ctypes.POINTER(c))
            self.typed[f"fmi2Get{t}"] = proto(self._call(f"fmi2Get{t}", get=True))
            self.typed[f"fmi2Set{t}"] = proto(self._call(f"fmi2Set{t}", get=False))

    def _call(self, name, get):
        def fn(comp, vrs, n, values):
            refs = [vrs[i] for i in range(n)]
            self.calls.append((name, comp, refs))
            for i, vr in enumerate(refs):
                if get:
                    values[i] = self.store.get(vr, -99)
                else:
                    self.store[vr] = values[i]
            return self.status
        return fn


def _raw_untyped(mode: str, asked: list):
    """Stands in for ``instance.raw_untyped``: records what bind asks for and returns the
    slave's function untyped (a real run), typed (fallback), or behind a Python wrapper
    (fmpy's wrapper methods, the last fallback)."""
    def raw_untyped(slave, name, hold_gil=False):
        asked.append((slave.component, name, hold_gil))
        fn = slave.typed[name]
        if mode == "untyped":
            return _Untyped(ctypes.cast(fn, ctypes.c_void_p).value)
        if mode == "typed":
            return fn
        return lambda *args: fn(*args)
    return raw_untyped


def _bound(tmp_path, monkeypatch, mode, sampling):
    system = _system(sampling)
    asked: list = []
    monkeypatch.setattr(im, "raw_untyped", _raw_untyped(mode, asked))
    fmu = tmp_path / "X.fmu"
    fmu.write_bytes(b"x")
    slaves = {"s": CSlave(1111, {0: 1.5, 1: -2.25, 2: 3.0, 3: 7}),
              "q": CSlave(2222, {1: 10.5, 2: -0.5, 3: 0.125, 4: 1, 5: 11, 6: 12, 7: 13})}
    lay = ValueLayout(system)
    adapters = {n: im.InstanceAdapter(n, slaves[n], 1, fmu, n == "s") for n in ("s", "q")}
    for n, a in adapters.items():
        a.bind(system.instances[n], [c for c in system.connections if c.dst_instance == n], lay)
    return lay, slaves, adapters, asked


@pytest.mark.parametrize("mode", ["untyped", "typed", "wrapper"])
def test_bind_makes_one_get_per_kind_into_the_instances_slice(tmp_path, monkeypatch, mode):
    lay, slaves, adapters, asked = _bound(tmp_path, monkeypatch, mode, "sampled")
    assert asked == [(1111, "fmi2GetReal", True), (1111, "fmi2GetInteger", True),
                     (1111, "fmi2SetReal", True), (1111, "fmi2SetBoolean", True), (1111, "fmi2SetInteger", True),
                     (2222, "fmi2GetReal", False), (2222, "fmi2GetBoolean", False), (2222, "fmi2GetInteger", False),
                     (2222, "fmi2SetReal", False), (2222, "fmi2SetInteger", False)]
    s, q = adapters["s"], adapters["q"]
    assert (s.real_slice, s.real_names) == ((0, 3), ["a", "b", "c"])
    assert (q.real_slice, q.real_names) == ((3, 6), ["w", "v", "e"])
    s.get_outputs()
    q.get_outputs()
    assert lay.values["r"].tolist() == [1.5, -2.25, 3.0, 10.5, -0.5, 0.125]
    assert lay.values["i"].tolist() == [7, 11, 12, 13] and lay.values["b"].tolist() == [1]
    assert slaves["s"].calls == [("fmi2GetReal", 1111, [0, 1, 2]), ("fmi2GetInteger", 1111, [3])]
    assert slaves["q"].calls == [("fmi2GetReal", 2222, [1, 2, 3]), ("fmi2GetBoolean", 2222, [4]),
                                 ("fmi2GetInteger", 2222, [5, 6, 7])]
    # the untyped calls' arguments hold addresses: the adapter keeps the value references
    kept = [[0, 1, 2], [3], [4, 5], [6], [8, 9]] if mode == "untyped" else []
    assert [list(v) for v in s.keep] == kept


@pytest.mark.parametrize("mode", ["untyped", "typed", "wrapper"])
@pytest.mark.parametrize("sampling", ["sampled", "newest"])
def test_bind_passes_each_input_from_its_source(tmp_path, monkeypatch, mode, sampling):
    lay, slaves, adapters, _ = _bound(tmp_path, monkeypatch, mode, sampling)
    for a in adapters.values():
        a.get_outputs()
        slaves[a.name].calls.clear()
    lay.hold()
    # the live values change after t_k: a connection read at t_k still passes the held ones
    lay.values["r"][:] = [-1.0, -2.0, -3.0, -4.0, -5.0, -6.0]
    lay.values["i"][:] = [-10, -11, -12, -13]
    lay.values["b"][:] = [0]
    adapters["q"].set_inputs()
    adapters["s"].set_inputs()
    q, s = slaves["q"].store, slaves["s"].store
    if sampling == "sampled":
        assert (q[10], q[11], q[12]) == (1.5, -2.25, -10)   # m: within the step, the live value
        assert (s[4], s[5], s[6], s[8], s[9]) == (0.125, 10.5, 1, 13, 11)
    else:
        assert (q[10], q[11], q[12]) == (-1.0, -2.0, -10)
        assert (s[4], s[5], s[6], s[8], s[9]) == (-6.0, -4.0, 0, -13, -11)
    assert slaves["q"].calls == [("fmi2SetReal", 2222, [10, 11]), ("fmi2SetInteger", 2222, [12])]
    assert slaves["s"].calls == [("fmi2SetReal", 1111, [4, 5]), ("fmi2SetBoolean", 1111, [6]),
                                 ("fmi2SetInteger", 1111, [8, 9])]
    # q's Reals are one run of s's slice: passed without a copy; s's are gathered
    assert [st[:3] for st in adapters["q"].setters] == [(None, None, None)] * 2
    (ri, rbuf, rsrc, *_), b, (ii, ibuf, isrc, *_) = adapters["s"].setters
    held = 1 if sampling == "sampled" else 0
    assert ri.dtype == np.intp and ri.tolist() == [5 + 6 * held, 3 + 6 * held] and rsrc is lay.buffer["r"]
    assert ii.dtype == np.intp and ii.tolist() == [3 + 4 * held, 1 + 4 * held] and isrc is lay.buffer["i"]
    assert rbuf.dtype == np.float64 and ibuf.dtype == np.int32 and b[:3] == (None, None, None)
    assert rbuf.tolist() == [s[4], s[5]] and ibuf.tolist() == [s[8], s[9]]


@pytest.mark.parametrize("status, fails", [(0, False), (1, False), (2, True), (3, True), (4, True)])
def test_a_transfer_call_worse_than_a_warning_raises_with_its_kind_of_call(tmp_path, monkeypatch, status, fails):
    lay, slaves, adapters, _ = _bound(tmp_path, monkeypatch, "untyped", "sampled")
    slaves["s"].status = status
    for method, call in (("get_outputs", "fmi2GetXxx"), ("set_inputs", "fmi2SetXxx")):
        slaves["s"].calls.clear()
        if not fails:
            getattr(adapters["s"], method)()
            assert len(slaves["s"].calls) == (2 if method == "get_outputs" else 3)
            continue
        with pytest.raises(FMICallException) as info:
            getattr(adapters["s"], method)()
        assert info.value.function == call and info.value.status == status
        assert len(slaves["s"].calls) == 1   # the first call failed: none after it


def test_an_exception_out_of_a_call_names_the_call():
    err = ValueError("broken")

    def raises(*args):
        raise err

    with pytest.raises(im.FmuCallRaised) as info:
        im._call_each("fmi2SetXxx", [(lambda *a: 0, (1,)), (raises, (2, 3))])
    assert info.value.call == "fmi2SetXxx" and info.value.error is err and info.value.__cause__ is err
    seen = []
    im._call_each("fmi2GetXxx", [(lambda *a: seen.append(a) or 1, (4, 5))])
    assert seen == [(4, 5)]


def test_the_arguments_of_a_typed_fallback_are_ctypes_objects(tmp_path):
    slave = CSlave(77, {})
    a = im.InstanceAdapter("g", slave, 1, _fmu(tmp_path), False)
    vrs = (ctypes.c_uint * 2)(3, 4)
    values = np.array([0.5, 2.5])
    comp, refs, n, ptr = a._arguments(slave.typed["fmi2SetReal"], vrs, values.ctypes.data, ctypes.c_double)
    assert comp.value == 77 and refs is vrs and n.value == 2 and (ptr[0], ptr[1]) == (0.5, 2.5)
    assert a.keep == []
    comp, refs, n, ptr = a._arguments(lambda *args: 0, vrs, values.ctypes.data + 8, ctypes.c_double)
    assert comp.value == 77 and refs is vrs and n.value == 2 and ptr[0] == 2.5 and a.keep == []


def _fmu(tmp_path):
    f = tmp_path / "X.fmu"
    f.write_bytes(b"x")
    return f


# -- open: a new instance, or the slave a session kept ---------------------------------------

class Rec:
    """A slave that records each call (its arguments and the FMI call in progress then)."""

    def __init__(self, current, fail=()):
        self.component, self.calls, self.current, self.fail = 4321, [], current, set(fail)

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)

        def call(*args, **kw):
            self.calls.append((name, args, kw, self.current[1]))
            if name in self.fail:
                raise RuntimeError(f"{name} refused")
        return call


def _inst(tmp_path):
    return SimpleNamespace(name="g", model_description=SimpleNamespace(generationTool="PythonFMU 0.7.0"),
                           fmu=_fmu(tmp_path), decimation=3, parameters={"k": 2},
                           variables={"k": SimpleNamespace(type="Real", valueReference=4)})


SET_UP = [("setupExperiment", (), {"startTime": 0.5, "stopTime": 2.0}, "fmi2SetupExperiment"),
          ("setReal", ([4], [2.0]), {}, "setting parameters"),
          ("enterInitializationMode", (), {}, "fmi2EnterInitializationMode")]


def test_open_instantiates_a_new_slave_and_sets_it_up(tmp_path, monkeypatch):
    inst, current, made = _inst(tmp_path), [], []
    slave = Rec(current)
    monkeypatch.setattr(im, "extract", lambda f: (made.append(("extract", f)), "/unpacked")[1])
    monkeypatch.setattr(wmr_cosim.fmi, "new_slave", lambda md, d, name: (made.append((md, d, name)), slave)[1])
    cb = SimpleNamespace(targets={}, functions="the callbacks")
    a = im.InstanceAdapter.open(inst, "sys.toml", cb, None, current, 0.5, 2.0)
    assert made == [("extract", inst.fmu), (inst.model_description, "/unpacked", "g")]
    assert slave.calls == [("instantiate", (), {"callbacks": "the callbacks", "loggingOn": True}, "instantiate"),
                           *SET_UP]
    assert cb.targets == {"g": a} and current == ["g", "fmi2EnterInitializationMode"]
    assert (a.name, a.slave, a.comp, a.decimation, a.hold_gil) == ("g", slave, 4321, 3, True)
    assert a.fmu_key == im.fmu_key(inst.fmu) and a.initialized and not a.fatal
    inst.model_description.generationTool = "Dymola"
    assert im.InstanceAdapter.open(inst, "sys.toml", cb, None, [], 0.5, 2.0).hold_gil is False


def test_open_resets_the_slave_a_session_kept(tmp_path, monkeypatch):
    inst, current, asked = _inst(tmp_path), [], []
    kept = Rec(current)
    monkeypatch.setattr(im, "extract", lambda f: pytest.fail("a kept slave is not extracted again"))
    session = SimpleNamespace(take=lambda name, fmu: (asked.append((name, fmu)), kept)[1])
    cb = SimpleNamespace(targets={}, functions="the callbacks")
    a = im.InstanceAdapter.open(inst, "sys.toml", cb, session, current, 0.5, 2.0)
    assert asked == [("g", inst.fmu)] and a.slave is kept and cb.targets == {"g": a}
    assert kept.calls == [("reset", (), {}, "fmi2Reset"), *SET_UP]
    assert (a.name, a.comp, a.decimation, a.hold_gil, a.fmu_key) == ("g", 4321, 3, True, im.fmu_key(inst.fmu))
    # none kept: a new one
    fresh = Rec(current)
    monkeypatch.setattr(im, "extract", lambda f: "/unpacked")
    monkeypatch.setattr(wmr_cosim.fmi, "new_slave", lambda md, d, name: fresh)
    session.take = lambda name, fmu: None
    assert im.InstanceAdapter.open(inst, "sys.toml", cb, session, current, 0.5, 2.0).slave is fresh
    assert [c[0] for c in fresh.calls] == ["instantiate", "setupExperiment", "setReal", "enterInitializationMode"]


def test_open_names_a_failed_instantiation_with_the_fmus_message(tmp_path, monkeypatch):
    inst, current = _inst(tmp_path), []
    cb = SimpleNamespace(targets={}, functions="the callbacks")

    class Refuses(Rec):
        def instantiate(self, **kw):   # logs through the callbacks, as an FMU does, then fails
            self.calls.append(("instantiate", (), kw, self.current[1]))
            cb.targets["g"].log.append((3, "licence missing"))
            raise RuntimeError("fmi2Instantiate returned NULL")

    slave = Refuses(current)
    monkeypatch.setattr(im, "extract", lambda f: "/unpacked")
    monkeypatch.setattr(wmr_cosim.fmi, "new_slave", lambda md, d, name: slave)
    with pytest.raises(UserError, match=r"^sys\.toml: instance 'g': X\.fmu failed to instantiate "
                                        r"\(fmi2Instantiate returned NULL\) licence missing; check the FMU "
                                        r"with `fmpy validate`$") as info:
        im.InstanceAdapter.open(inst, "sys.toml", cb, None, current, 0.5, 2.0)
    assert info.value.instance == "g" and info.value.time == 0.5
    assert [c[0] for c in slave.calls] == ["instantiate", "freeLibrary"] and cb.targets == {}


@pytest.mark.parametrize("refused", ["setupExperiment", "setReal", "enterInitializationMode"])
def test_an_instance_whose_set_up_fails_is_freed(tmp_path, monkeypatch, refused):
    inst, current = _inst(tmp_path), []
    slave = Rec(current, fail=[refused])
    monkeypatch.setattr(im, "extract", lambda f: "/unpacked")
    monkeypatch.setattr(wmr_cosim.fmi, "new_slave", lambda md, d, name: slave)
    with pytest.raises(RuntimeError, match=f"^{refused} refused$"):
        im.InstanceAdapter.open(inst, "sys.toml", SimpleNamespace(targets={}, functions=None), None,
                                current, 0.5, 2.0)
    names = [c[0] for c in slave.calls]
    assert names[-1] == "freeInstance" and "terminate" not in names and names[-2] == refused


# -- the logger's callbacks -----------------------------------------------------------------

def test_the_logger_replaces_bytes_that_are_no_utf8(monkeypatch, capsys):
    import fmpy.logging

    monkeypatch.setattr(fmpy.logging, "addLoggerProxy", lambda cb: None)
    cb = im.Callbacks(True)
    cb.targets["g\ufffd"] = SimpleNamespace(log=[])
    cb.functions.logger(None, b"g\xff", 2, b"", b"bad \xfe byte")
    assert cb.targets["g\ufffd"].log == [(2, "bad \ufffd byte")]
    assert capsys.readouterr().err == "[DISCARD] g\ufffd: bad \ufffd byte\n"


def test_with_debug_every_message_is_printed_with_its_status(monkeypatch, capsys):
    import fmpy.logging

    monkeypatch.setattr(fmpy.logging, "addLoggerProxy", lambda cb: None)
    cb = im.Callbacks(True)
    for status in range(7):
        cb.functions.logger(None, b"plant", status, b"", b"m%d" % status)
    assert capsys.readouterr().err.splitlines() == [
        "[OK] plant: m0", "[WARNING] plant: m1", "[DISCARD] plant: m2", "[ERROR] plant: m3",
        "[FATAL] plant: m4", "[PENDING] plant: m5", "[PENDING] plant: m6"]


def test_the_callbacks_allocate_and_free_memory_and_go_through_fmpys_proxy(monkeypatch):
    import fmpy.logging

    proxied = []
    monkeypatch.setattr(fmpy.logging, "addLoggerProxy", proxied.append)
    cb = im.Callbacks(False)
    assert len(proxied) == 1 and proxied[0]._obj is cb.functions
    assert cb.functions.allocateMemory and cb.functions.freeMemory
    p = cb.functions.allocateMemory(4, 8)
    assert p and ctypes.string_at(p, 32) == bytes(32)   # calloc: zeroed
    cb.functions.freeMemory(p)


@pytest.mark.parametrize("hold_gil", [False, True])
def test_the_step_function_is_the_raw_fmi2DoStep(tmp_path, monkeypatch, hold_gil):
    slave = SimpleNamespace(component=1)
    monkeypatch.setattr(im, "raw", lambda *args: ("raw", *args))
    a = im.InstanceAdapter("g", slave, 1, _fmu(tmp_path), hold_gil)
    assert a.do_step_function() == ("raw", slave, "fmi2DoStep", hold_gil)
