"""An FMU instance's plumbing (master/instance.py) on its own (issue 30, mutation testing): the
extraction cache (once per file, size and mtime; a broken archive a message), the FMU log kept
per instance and printed with --debug, which message a failure quotes, how an instance is freed
(after fatal: the library only), the raw FMI functions (typed, untyped, GIL kept) and their
fallbacks, a failed instantiation, the values set per type. Stand-ins for slaves record calls;
the raw-function tests call libc's strlen through the same code paths."""
from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import shutil
from collections import deque
from pathlib import Path
from types import SimpleNamespace

import pytest

from wmr_cosim.master import instance as im
from wmr_cosim.master.errors import UserError


@pytest.fixture
def fresh_cache(monkeypatch):
    cache: dict = {}
    monkeypatch.setattr(im, "_EXTRACTED", cache)
    return cache


def _archive(path: Path) -> Path:
    """A small FMU-shaped archive (fmpy.extract only unpacks it): no FMU built for these tests."""
    import zipfile

    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        z.writestr("resources/data.txt", "x")
    return path


def test_an_fmu_is_extracted_once_per_file_size_and_mtime(tmp_path, fresh_cache, monkeypatch):
    import fmpy

    fmu = _archive(tmp_path / "Gain.fmu")
    calls = []
    original = fmpy.extract
    monkeypatch.setattr(fmpy, "extract", lambda f, target: (calls.append(f), original(f, target))[1])
    d1 = im.extract(fmu)
    assert im.extract(fmu) == d1 and calls == [str(fmu)]
    assert Path(d1, "modelDescription.xml").is_file() and Path(d1).name.startswith("wmrcosim_Gain_")
    st = fmu.stat()
    assert im.fmu_key(fmu) == (str(fmu), st.st_size, st.st_mtime_ns)
    os.utime(fmu, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))   # the file changed
    d2 = im.extract(fmu)
    assert d2 != d1 and len(calls) == 2 and set(fresh_cache.values()) == {d1, d2}
    im.remove_extracted()
    assert fresh_cache == {} and not Path(d1).exists() and not Path(d2).exists()


def test_a_broken_archive_is_a_message_and_leaves_nothing(tmp_path, fresh_cache, monkeypatch):
    import tempfile

    bad = tmp_path / "Bad.fmu"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    made = []
    original = tempfile.mkdtemp
    monkeypatch.setattr(tempfile, "mkdtemp", lambda **kw: (made.append(original(**kw)), made[-1])[1])
    with pytest.raises(UserError, match=rf"^{bad}: cannot unpack the FMU \(.+\); rebuild or download it again$"):
        im.extract(bad)
    assert len(made) == 1 and not Path(made[0]).exists() and fresh_cache == {}


def test_an_archive_with_backslash_paths_is_a_message_and_leaves_nothing(tmp_path, fresh_cache, monkeypatch):
    # zip tools on Windows may store "binaries\win64\x.dll": fmpy refuses such a path with a
    # plain Exception, which must become the same one-line message, its folder removed
    import tempfile
    import zipfile

    fmu = tmp_path / "Win.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        z.writestr("binaries\\win64\\Win.dll", "x")
    made = []
    original = tempfile.mkdtemp
    monkeypatch.setattr(tempfile, "mkdtemp", lambda **kw: (made.append(original(**kw)), made[-1])[1])
    with pytest.raises(UserError, match=rf"^{fmu}: cannot unpack the FMU \(Illegal path binaries\\win64\\Win\.dll "
                                        r"found in .+\); rebuild or download it again$"):
        im.extract(fmu)
    assert len(made) == 1 and not Path(made[0]).exists() and fresh_cache == {}

def test_ctrl_c_while_unpacking_leaves_no_folder(tmp_path, fresh_cache, monkeypatch):
    # Ctrl-C lands in fmpy.extract: the half-unpacked folder goes, the interrupt goes on
    # (the catalogue's Ctrl-C one second into `wmr-cosim paper` checks TMPDIR is left empty)
    import tempfile

    import fmpy

    fmu = _archive(tmp_path / "Gain.fmu")
    made = []
    original = tempfile.mkdtemp
    monkeypatch.setattr(tempfile, "mkdtemp", lambda **kw: (made.append(original(**kw)), made[-1])[1])

    def interrupted(f, target):
        Path(target, "half.txt").write_text("x")
        raise KeyboardInterrupt
    monkeypatch.setattr(fmpy, "extract", interrupted)
    with pytest.raises(KeyboardInterrupt):
        im.extract(fmu)
    assert len(made) == 1 and not Path(made[0]).exists() and fresh_cache == {}


def test_a_broken_archive_is_a_message_even_if_its_folder_cannot_be_removed(tmp_path, fresh_cache, monkeypatch):
    bad = tmp_path / "Bad.fmu"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    removed, original = [], shutil.rmtree

    def rmtree(path, ignore_errors=False):   # a folder that cannot be removed (busy, read-only)
        removed.append(path)
        if not ignore_errors:
            raise PermissionError(errno.EACCES, "Permission denied", path)
    monkeypatch.setattr(shutil, "rmtree", rmtree)
    with pytest.raises(UserError, match=rf"^{bad}: cannot unpack the FMU "):
        im.extract(bad)
    assert len(removed) == 1 and Path(removed[0]).name.startswith("wmrcosim_Bad_") and fresh_cache == {}
    original(removed[0])


def test_folders_removed_already_are_no_error_at_exit(tmp_path, fresh_cache):
    kept = tmp_path / "kept"
    kept.mkdir()
    fresh_cache.update({("a.fmu", 1, 2): str(tmp_path / "gone"), ("b.fmu", 1, 2): str(kept)})
    im.remove_extracted()   # "gone" was removed by someone else: no error, the other one removed
    assert fresh_cache == {} and not kept.exists()


class Slave:
    """Records the calls an adapter makes; ``fail``: the names that raise."""

    def __init__(self, fail=()):
        self.component, self.calls, self.fail = 1234, [], set(fail)

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)

        def call(*args, **kw):
            self.calls.append((name, *args))
            if name in self.fail:
                raise RuntimeError(f"{name} refused")
        return call


def _adapter(tmp_path, slave=None, **kw):
    f = tmp_path / "X.fmu"
    f.write_bytes(b"x")
    a = im.InstanceAdapter("g", slave or Slave(), kw.pop("decimation", 2), f, kw.pop("hold_gil", False))
    return a


def test_a_new_adapter(tmp_path):
    a = _adapter(tmp_path)
    assert (a.name, a.comp, a.decimation, a.hold_gil) == ("g", 1234, 2, False)
    assert a.fmu_key == im.fmu_key(tmp_path / "X.fmu")
    assert a.log.maxlen == 20 and list(a.log) == [] and a.getters == [] and a.setters == []
    assert a.real_slice == (0, 0) and a.real_names == [] and a.initialized is False and a.fatal is False


@pytest.mark.parametrize("log, last_log, last_error", [
    ([], "", ""),
    ([(0, "ok"), (1, "careful")], "careful", ""),
    ([(0, "ok"), (3, "bad input"), (1, "careful")], "bad input", "bad input"),
    ([(2, "discarded"), (4, "fatal now"), (0, "after")], "fatal now", "fatal now"),
    ([(3, "error first"), (2, "then a discard"), (0, "after")], "then a discard", "then a discard"),
    ([(0, "first"), (1, "second"), (0, "third")], "third", ""),
])
def test_which_message_a_failure_quotes(tmp_path, log, last_log, last_error):
    a = _adapter(tmp_path)
    a.log.extend(log)
    assert (a.last_log(), a.last_error()) == (last_log, last_error)


@pytest.mark.parametrize("initialized, fatal, fail, calls", [
    (True, False, (), ["terminate", "freeInstance"]),
    (False, False, (), ["freeInstance"]),
    (True, True, (), ["freeLibrary"]),     # after fmi2Fatal: no call into the instance
    (True, False, ("terminate",), ["terminate", "freeInstance"]),
    (True, False, ("terminate", "freeInstance"), ["terminate", "freeInstance"]),
    (True, True, ("freeLibrary",), ["freeLibrary"]),
])
def test_how_an_instance_is_freed(tmp_path, initialized, fatal, fail, calls):
    slave = Slave(fail)
    a = _adapter(tmp_path, slave)
    a.initialized, a.fatal = initialized, fatal
    a.free()
    assert [c[0] for c in slave.calls] == calls


def test_set_up_and_exit_initialization_call_the_slave(tmp_path):
    slave = Slave()
    a = _adapter(tmp_path, slave)
    inst = SimpleNamespace(parameters={}, variables={})
    current = ["g", "instantiate"]
    a.setup(inst, current, 0.5, 2.0)
    assert slave.calls == [("setupExperiment",), ("enterInitializationMode",)]
    assert a.initialized and a.comp == 1234 and current == ["g", "fmi2EnterInitializationMode"]
    a.exit_initialization()
    assert slave.calls[-1] == ("exitInitializationMode",)


def test_the_values_are_set_per_type_with_their_conversions():
    class Rec:
        def __init__(self):
            self.calls = []

        def __getattr__(self, name):
            return lambda vrs, vals: self.calls.append((name, list(vrs), list(vals)))

    sv = lambda t, vr: SimpleNamespace(type=t, valueReference=vr)   # noqa: E731
    inst = SimpleNamespace(
        variables={"k": sv("Real", 4), "n": sv("Integer", 2), "mode": sv("Enumeration", 7),
                   "on": sv("Boolean", 1), "name": sv("String", 9), "c": sv("Real", 3)},
        parameters={"k": 2, "n": 3.0, "mode": "2", "on": 1, "name": 5, "c": "1.5"})
    slave = Rec()
    im.set_values(slave, inst)
    assert slave.calls == [("setReal", [4, 3], [2.0, 1.5]), ("setInteger", [2, 7], [3, 2]),
                           ("setBoolean", [1], [True]), ("setString", [9], ["5"])]
    assert [type(v) for v in slave.calls[0][2] + slave.calls[1][2] + slave.calls[2][2] + slave.calls[3][2]] == [
        float, float, int, int, bool, str]
    slave = Rec()
    im.set_values(slave, SimpleNamespace(variables={}, parameters={}))
    assert slave.calls == []


@pytest.mark.parametrize("tool, python", [("PythonFMU 0.7.0", True), ("pythonfmu", False), (None, False),
                                          ("Dymola PythonFMU", False), ("", False)])
def test_which_fmus_run_in_this_interpreter(tool, python):
    assert im.in_this_interpreter(SimpleNamespace(generationTool=tool)) is python


def test_a_failed_instantiation_frees_the_library_and_says_so(tmp_path):
    slave = Slave()
    a = _adapter(tmp_path, slave)
    a.log.append((3, "licence missing"))
    cb = SimpleNamespace(targets={"g": a})
    inst = SimpleNamespace(fmu=Path("/x/Plant.fmu"))

    def boom():
        raise RuntimeError("fmi2Instantiate returned NULL")

    with pytest.raises(UserError, match=r"^sys\.toml: instance 'g': Plant\.fmu failed to instantiate "
                                        r"\(fmi2Instantiate returned NULL\) licence missing; check the FMU "
                                        r"with `fmpy validate`$") as info:
        im.instantiate_or_fail(a, cb, "sys.toml", inst, 0.25, boom)
    assert slave.calls == [("freeLibrary",)] and cb.targets == {}
    assert info.value.instance == "g" and info.value.time == 0.25
    ok = []
    cb.targets["g"] = a
    im.instantiate_or_fail(a, cb, "sys.toml", inst, 0.0, lambda: ok.append(1))
    assert ok == [1] and cb.targets == {"g": a} and slave.calls == [("freeLibrary",)]


def test_fmu_call_raised_keeps_the_call_and_the_error():
    e = ValueError("x")
    r = im.FmuCallRaised("fmi2DoStep", e)
    assert (r.call, r.error, r.args) == ("fmi2DoStep", e, ("fmi2DoStep", e))


# -- the raw functions, through libc's strlen ----------------------------------------------

LIBC = ctypes.util.find_library("c")


@pytest.fixture
def libc_slave():
    libc = ctypes.CDLL(LIBC)
    typed = libc.strlen
    typed.argtypes, typed.restype = [ctypes.c_char_p], ctypes.c_size_t
    # the functions come from the library already loaded (its handle), not from loading its
    # file again: a name that no longer opens shows it
    dll = SimpleNamespace(_name="/no/such/folder/libfmu.so", _handle=libc._handle)
    return SimpleNamespace(_functions={"strlen": typed}, dll=dll, strlen=lambda s: "the wrapper")


def _keeps_gil(fn) -> bool:
    return bool(fn._flags_ & ctypes._FUNCFLAG_PYTHONAPI)


@pytest.mark.skipif(LIBC is None, reason="no libc found")
def test_raw_functions(libc_slave):
    fn = im.raw(libc_slave, "strlen")
    assert fn is libc_slave._functions["strlen"] and fn(b"abc") == 3
    held = im.raw(libc_slave, "strlen", hold_gil=True)
    assert held is not fn and _keeps_gil(held) and not _keeps_gil(fn)
    assert held.argtypes == [ctypes.c_char_p] and held.restype is ctypes.c_size_t and held(b"abcd") == 4
    no_dll = SimpleNamespace(_functions=libc_slave._functions, dll=None)
    assert im.raw(no_dll, "strlen", hold_gil=True) is fn
    assert im.raw(SimpleNamespace(_functions=libc_slave._functions), "strlen", hold_gil=True) is fn
    # no ctypes function known: fmpy's wrapper method
    assert im.raw(SimpleNamespace(strlen="wrapper"), "strlen") == "wrapper"
    assert im.raw(SimpleNamespace(_functions={}, strlen="wrapper"), "strlen", hold_gil=True) == "wrapper"


@pytest.mark.skipif(LIBC is None, reason="no libc found")
@pytest.mark.parametrize("hold_gil", [False, True])
def test_raw_untyped_functions(libc_slave, hold_gil):
    fn = im.raw_untyped(libc_slave, "strlen", hold_gil)
    assert fn.argtypes is None and fn.restype is ctypes.c_size_t and _keeps_gil(fn) is hold_gil
    assert fn(ctypes.c_char_p(b"hello")) == 5
    no_dll = SimpleNamespace(_functions=libc_slave._functions, dll=None, strlen="wrapper")
    assert im.raw_untyped(no_dll, "strlen", hold_gil) is libc_slave._functions["strlen"]
    no_attribute = SimpleNamespace(_functions=libc_slave._functions, strlen="wrapper")
    assert im.raw_untyped(no_attribute, "strlen", hold_gil) is libc_slave._functions["strlen"]
    assert im.raw_untyped(SimpleNamespace(dll=libc_slave.dll, strlen="wrapper"), "strlen", hold_gil) == "wrapper"
    assert im.raw_untyped(SimpleNamespace(_functions={}, dll=libc_slave.dll, strlen="wrapper"),
                          "strlen", hold_gil) == "wrapper"


# -- the FMU log --------------------------------------------------------------------------

@pytest.mark.parametrize("debug", [False, True])
def test_the_log_is_kept_per_instance_and_printed_with_debug(monkeypatch, capsys, debug):
    import fmpy.logging

    def no_proxy(cb):
        raise OSError("no proxy here")

    monkeypatch.setattr(fmpy.logging, "addLoggerProxy", no_proxy)
    cb = im.Callbacks(debug)
    assert cb.targets == {} and cb.functions.logger
    g = SimpleNamespace(log=deque(maxlen=20))
    cb.targets["g"] = g
    cb.functions.logger(None, b"g", 3, b"logStatusError", b"  two \n words ")
    cb.functions.logger(None, b"other", 1, b"", b"not ours")
    cb.functions.logger(None, None, 9, b"", None)
    assert list(g.log) == [(3, "two words")]
    err = capsys.readouterr().err
    assert err == ("[ERROR] g: two words\n[WARNING] other: not ours\n[PENDING] ?: \n" if debug else "")

