"""One FMU instance at run time: :class:`InstanceAdapter` owns the slave and its fast transfer calls.

An adapter extracts the FMU (once per file and process), instantiates it (or takes a reset
slave from a :class:`~wmr_cosim.master.session.Session`), sets it up (setupExperiment, the
system file's values, enterInitializationMode) and, bound to a
:class:`~wmr_cosim.master.layout.ValueLayout`, builds its transfer calls once: one
``fmi2GetXxx`` per kind straight into its slice of the global arrays, one ``fmi2SetXxx`` per
kind from the producers' slices (without a copy when they are one contiguous run) or from a
buffer gathered by ``numpy.take``. All ctypes arrays, pointers and call arguments are created
once; the calls go through functions without ``argtypes`` (see :func:`raw_untyped`), and FMUs
made by pythonfmu are called through ``ctypes.PyDLL``, which keeps the GIL.
"""
from __future__ import annotations

import atexit
import ctypes
import shutil
import sys
import tempfile
from collections import deque
from pathlib import Path

import numpy as np


class FmuCallRaised(Exception):
    """A Python exception out of an FMI call: a pythonfmu FMU, called with the GIL held
    (``raw(..., hold_gil=True)``), that returned with a Python error still set."""

    def __init__(self, call: str, error: Exception):
        super().__init__(call, error)
        self.call, self.error = call, error


# ---------------------------------------------------------------------------------------
# FMU extraction: once per file (path, size, mtime) and process.

_EXTRACTED: dict[tuple, str] = {}


def extract(fmu: Path) -> str:
    key = fmu_key(fmu)
    d = _EXTRACTED.get(key)
    if d is None:
        import fmpy

        from .errors import UserError

        target = tempfile.mkdtemp(prefix=f"wmrcosim_{fmu.stem}_")
        try:
            d = fmpy.extract(str(fmu), target)
        # the archive changed or broke since it was read (BadZipFile, OSError), or fmpy refused a
        # member's path with a plain Exception ("binaries\\win64\\x.dll", as some zip tools write)
        except Exception as e:
            shutil.rmtree(target, ignore_errors=True)
            raise UserError(f"{fmu}: cannot unpack the FMU ({e}); rebuild or download it again") from None
        except BaseException:   # Ctrl-C while unpacking: no half-unpacked folder left in TMPDIR
            shutil.rmtree(target, ignore_errors=True)
            raise
        _EXTRACTED[key] = str(d)
    return _EXTRACTED[key]


@atexit.register
def remove_extracted() -> None:
    for d in _EXTRACTED.values():
        shutil.rmtree(d, ignore_errors=True)
    _EXTRACTED.clear()


def fmu_key(fmu: Path) -> tuple:
    st = Path(fmu).stat()
    return (str(fmu), st.st_size, st.st_mtime_ns)


# ---------------------------------------------------------------------------------------


class InstanceAdapter:
    """One instance at run time: its slave, value references and preallocated buffers."""

    def __init__(self, name: str, slave, decimation: int, fmu: Path, hold_gil: bool):
        self.name = name
        self.slave = slave
        self.comp = slave.component
        self.decimation = decimation
        self.hold_gil = hold_gil
        self.fmu_key = fmu_key(fmu)   # (path, size, mtime) of its FMU, for Session
        self.log: deque = deque(maxlen=20)
        self.getters: list[tuple] = []   # (fmi function, its arguments: component, vrs, n, values)
        self.setters: list[tuple] = []   # (take index or None, buffer, source, fmi function, arguments)
        self.keep: list = []   # the value-reference arrays the prebuilt arguments point to (_arguments)
        self.real_slice = (0, 0)
        self.real_names: list[str] = []
        self.initialized = False
        self.fatal = False

    @classmethod
    def open(cls, inst, system_path, callbacks, session, current, t_start: float, t_stop: float):
        """Instantiate ``inst`` (or reuse a slave ``session`` kept) and set it up; ``current``
        tracks the FMI call in progress for error messages."""
        from wmr_cosim.fmi import new_slave

        name, md = inst.name, inst.model_description
        current[:] = [name, "instantiate"]
        hold_gil = in_this_interpreter(md)
        reused = session.take(name, inst.fmu) if session is not None else None
        if reused is not None:
            adapter = cls(name, reused, inst.decimation, inst.fmu, hold_gil)
            callbacks.targets[name] = adapter
            current[1] = "fmi2Reset"
            reused.reset()
        else:
            # fmpy's slave class of the FMU's kind (wmr_cosim.fmi.kinds); the transfer calls
            # below are FMI 2.0's (fmi2GetReal, ...), the one API of the kinds supported.
            slave = new_slave(md, extract(inst.fmu), name)
            adapter = cls(name, slave, inst.decimation, inst.fmu, hold_gil)
            callbacks.targets[name] = adapter
            instantiate_or_fail(adapter, callbacks, system_path, inst, t_start,
                                lambda: slave.instantiate(callbacks=callbacks.functions, loggingOn=True))
        try:
            adapter.setup(inst, current, t_start, t_stop)
        except BaseException:
            adapter.free()   # not yet among the run's adapters, which the run's end frees
            raise
        return adapter

    def setup(self, inst, current, t_start: float, t_stop: float) -> None:
        """setupExperiment, the system file's values, enterInitializationMode."""
        slave = self.slave
        self.comp = slave.component
        current[1] = "fmi2SetupExperiment"
        slave.setupExperiment(startTime=t_start, stopTime=t_stop)
        current[1] = "setting parameters"
        set_values(slave, inst)
        current[1] = "fmi2EnterInitializationMode"
        slave.enterInitializationMode()
        self.initialized = True

    def bind(self, inst, inputs, layout) -> None:
        """Build the transfer calls of this instance over ``layout``'s arrays; ``inputs`` are
        the connections into it."""
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

        ctype = {"r": fmi2Real, "i": fmi2Integer, "b": fmi2Boolean}
        getfn = {"r": "fmi2GetReal", "i": "fmi2GetInteger", "b": "fmi2GetBoolean"}
        setfn = {"r": "fmi2SetReal", "i": "fmi2SetInteger", "b": "fmi2SetBoolean"}
        values = layout.values
        by_kind: dict[str, list[tuple[int, int]]] = {}
        for var in layout.read_order(inst, self.name):
            kind, j = layout.position[(self.name, var)]
            by_kind.setdefault(kind, []).append((j, inst.variables[var].valueReference))
        for kind, entries in by_kind.items():
            js = [j for j, _ in entries]
            # positions of one instance are consecutive by construction
            assert js == list(range(js[0], js[0] + len(js)))
            vrs = (fmi2ValueReference * len(entries))(*[vr for _, vr in entries])
            fn = raw_untyped(self.slave, getfn[kind], self.hold_gil)
            self.getters.append((fn, self._arguments(fn, vrs, _address(values[kind], js[0]), ctype[kind])))
            if kind == "r":
                self.real_slice = (js[0], js[0] + len(js))
                self.real_names = [layout.per_kind["r"][j][1].name for j in js]
        # A connection read at t_k takes its value from the held half of its kind's buffer,
        # one passed within the macro step from the live half (see layout).
        values = layout.buffer
        into: dict[str, list[tuple[int, int]]] = {}
        for c in inputs:
            kind, j = layout.source(c)
            into.setdefault(kind, []).append((j, inst.variables[c.dst_variable].valueReference))
        for kind, entries in into.items():
            # Sorting by source position makes a shorthand connection one contiguous run of
            # the producer's slice, which is passed without a copy.
            entries.sort()
            js = [j for j, _ in entries]
            fn = raw_untyped(self.slave, setfn[kind], self.hold_gil)
            if js == list(range(js[0], js[0] + len(js))):
                vrs = (fmi2ValueReference * len(entries))(*[vr for _, vr in entries])
                self.setters.append((None, None, None, fn,
                                     self._arguments(fn, vrs, _address(values[kind], js[0]), ctype[kind])))
            else:
                # Gathered anyway: in the receiver's value-reference order (see layout).
                entries.sort(key=lambda e: e[1])
                js = [j for j, _ in entries]
                vrs = (fmi2ValueReference * len(entries))(*[vr for _, vr in entries])
                buf = np.zeros(len(entries), dtype=values[kind].dtype)
                self.setters.append((np.array(js, dtype=np.intp), buf, values[kind], fn,
                                     self._arguments(fn, vrs, _address(buf, 0), ctype[kind])))

    def _arguments(self, fn, vrs, address: int, ctype) -> tuple:
        """The arguments of transfer call ``fn`` (component, value references, count, values),
        built once. For a ctypes function without ``argtypes`` (raw_untyped's) ctypes' own
        argument objects, which hold values, not references: ``vrs`` is kept by the adapter,
        the values' array by the layout."""
        if isinstance(fn, ctypes._CFuncPtr) and fn.argtypes is None:
            self.keep.append(vrs)
            return (_argument(self.comp), _argument(ctypes.addressof(vrs)), _count(len(vrs)), _argument(address))
        return (ctypes.c_void_p(self.comp), vrs, ctypes.c_size_t(len(vrs)),
                ctypes.cast(address, ctypes.POINTER(ctype)))

    def set_inputs(self) -> None:
        for idx, buf, src, fn, args in self.setters:
            if idx is not None:
                src.take(idx, out=buf)
        _call_each("fmi2SetXxx", [(fn, args) for *_, fn, args in self.setters])

    def get_outputs(self) -> None:
        _call_each("fmi2GetXxx", self.getters)

    def do_step_function(self):
        return raw(self.slave, "fmi2DoStep", self.hold_gil)

    def exit_initialization(self) -> None:
        self.slave.exitInitializationMode()

    def last_error(self) -> str:
        """The FMU's last logged message of status discard or worse, or ""."""
        return next((msg for status, msg in reversed(self.log) if status >= 2), "")

    def last_log(self) -> str:
        for status, msg in reversed(self.log):
            if status >= 2:
                return msg
        return self.log[-1][1] if self.log else ""

    def free(self) -> None:
        try:
            if self.initialized and not self.fatal:
                self.slave.terminate()
        except Exception:  # a failed FMU may refuse terminate; freeing it still matters
            pass
        try:
            if not self.fatal:
                self.slave.freeInstance()
            else:
                self.slave.freeLibrary()
        except Exception:
            pass


def _call_each(call: str, calls) -> None:
    """Call each (function, arguments); a status worse than warning or a Python error raises."""
    from fmpy.fmi1 import FMICallException

    for fn, args in calls:
        try:
            status = fn(*args)
        except Exception as e:
            raise FmuCallRaised(call, e) from e
        if status > 1:
            raise FMICallException(call, status)


class Callbacks:
    """fmi2CallbackFunctions whose logger stores each instance's last messages in the
    adapter registered under its name in ``targets``."""

    def __init__(self, debug: bool):
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        self.targets: dict[str, InstanceAdapter] = {}
        targets = self.targets

        def logger(env, instance_name, status, category, message):
            name = instance_name.decode(errors="replace") if instance_name else "?"
            text = " ".join((message or b"").decode(errors="replace").split())
            adapter = targets.get(name)
            if adapter is not None:
                adapter.log.append((status, text))
            if debug:
                label = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"][min(status, 5)]
                print(f"[{label}] {name}: {text}", file=sys.stderr)

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            # fmpy's C proxy formats printf-style messages before they reach Python.
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(cb))
        except Exception:  # the proxy is optional; messages then arrive unformatted
            pass
        self.functions = cb


def _address(array: np.ndarray, offset: int) -> int:
    return array.ctypes.data + offset * array.itemsize


# The transfer calls' arguments as ctypes' own argument objects (CArgObject), built once: ctypes
# passes one as it is, where a ctypes instance (c_void_p, an array, a POINTER, c_size_t) gets a
# new argument object from its type at every call (four allocations per fmi2GetReal). They hold
# a value, not a reference: the arrays they point into are kept by the adapter and the layout.
_argument = ctypes.c_void_p.from_param   # a pointer (int address)
_count = ctypes.c_size_t.from_param      # a size_t


def raw(slave, name: str, hold_gil: bool = False):
    """The ctypes function behind ``slave.<name>``, which returns the fmi2Status.

    fmpy's wrapper methods add a dictionary look-up and a logger test per call; the hot
    path calls the function itself and tests the status.  Falls back to the wrapper
    (which raises on failure itself) if this fmpy version keeps its functions elsewhere.

    ``hold_gil``: the same function through ``ctypes.PyDLL``, which keeps the GIL during
    the call. For an FMU whose code is Python in this interpreter (pythonfmu) each call
    takes the GIL back at once, so releasing it is pure cost (about 0.1 us per call);
    pythonfmu clears any Python error before it returns, so the call behaves the same.
    """
    fn = getattr(slave, "_functions", {}).get(name)
    if fn is None:
        return getattr(slave, name)
    if hold_gil:
        dll = getattr(slave, "dll", None)
        if dll is not None:
            held = getattr(ctypes.PyDLL(dll._name, handle=dll._handle), name)
            held.argtypes, held.restype = fn.argtypes, fn.restype
            return held
    return fn


def raw_untyped(slave, name: str, hold_gil: bool = False):
    """Like :func:`raw`, but a function object without ``argtypes``, for arguments that are
    all ctypes objects built once (component, value references, count, value pointer).

    The transfer calls pass the same arguments every step; converting them through
    ``argtypes`` costs about 0.3 us per call, a tenth of a getReal into a pythonfmu FMU.
    Falls back to :func:`raw`'s function (which accepts the same ctypes objects).
    """
    typed = getattr(slave, "_functions", {}).get(name)
    dll = getattr(slave, "dll", None)
    if dll is None or typed is None:
        return raw(slave, name, hold_gil)
    fn = getattr((ctypes.PyDLL if hold_gil else ctypes.CDLL)(dll._name, handle=dll._handle), name)
    fn.restype = typed.restype   # fmi2Status, an int
    return fn


def instantiate_or_fail(adapter, callbacks, system_path, inst, t_start: float, instantiate) -> None:
    """``instantiate()``; if it fails, free the library, forget the adapter and raise the
    one-line error naming the instance and the FMU's last log message."""
    from .errors import instantiate_failed

    try:
        instantiate()
    except Exception as e:
        adapter.slave.freeLibrary()
        del callbacks.targets[adapter.name]
        raise instantiate_failed(system_path, adapter.name, inst.fmu.name, e, adapter.last_log(),
                                 t_start) from None


def in_this_interpreter(md) -> bool:
    """True for an FMU whose code runs as Python in the host's interpreter (pythonfmu)."""
    return (md.generationTool or "").startswith("PythonFMU")


def set_values(slave, inst) -> None:
    """Set the instance's parameter and input values, batched per type."""
    groups: dict[str, tuple[list, list]] = {}
    for var, value in inst.parameters.items():
        sv = inst.variables[var]
        t = "Integer" if sv.type == "Enumeration" else sv.type
        vrs, vals = groups.setdefault(t, ([], []))
        vrs.append(sv.valueReference)
        vals.append(value)
    for t, (vrs, vals) in groups.items():
        if t == "Real":
            slave.setReal(vrs, [float(v) for v in vals])
        elif t == "Integer":
            slave.setInteger(vrs, [int(v) for v in vals])
        elif t == "Boolean":
            slave.setBoolean(vrs, [bool(v) for v in vals])
        else:
            slave.setString(vrs, [str(v) for v in vals])
