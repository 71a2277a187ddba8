"""The stepping engine: runs a validated :class:`wmr_cosim.master.system.System` over fmpy's FMU2Slave.

Algorithm
---------
* Time is ``t_k = t0 + k*h`` with an integer step count ``k``: it never drifts.
* Set-up, per instance: extract the FMU (once per file and process), instantiate,
  ``setupExperiment(t0, t_stop)``, set the system file's values by value reference,
  ``enterInitializationMode``.  Then, in execution order, the connected inputs are set
  from the producers' current outputs (start values for producers that come later) and
  the instance's outputs are read; then every instance exits initialization, the same
  exchange runs once more (outputs may change when initialization ends) and the row
  for ``t0`` is recorded.
* Gauss-Seidel (default): for each macro step, in :meth:`System.execution_order`, each
  instance gets its inputs from the newest outputs (already at ``t_{k+1}`` for producers
  that stepped before it in this macro step, at ``t_k`` for the others), steps, and its
  outputs are read.  In a feedback loop the instance that comes later sees the earlier
  one's new outputs, the earlier one sees the later one's outputs of the previous step:
  that is the loop's one-step delay.
* Jacobi: all inputs are set from the outputs at ``t_k``, then all instances step,
  then all outputs are read (every connection has a one-step delay; order is irrelevant).
* Decimation ``n``: the instance steps only when ``k % n == 0``, from ``t_k`` with step
  ``n*h`` (shortened to end exactly at the stop time).  As in libcosim, the outputs of
  that step (the FMU's values at ``t_{k+n}``) are visible to the others and recorded
  from ``t_{k+1}`` on and hold until its next step: a zero-order hold, which is what a
  sampled controller does; a decimated plant's outputs run up to ``(n-1)*h`` ahead.
* After every macro step the recorded variables are appended to the results.

Hot path
--------
Value references are resolved once.  All outputs live in three global arrays (Real,
Integer, Boolean); each instance reads its outputs with one ``fmi2GetReal`` (and
``fmi2GetInteger``/``fmi2GetBoolean`` only if it has such outputs) straight into its
slice, and sets its inputs with one ``fmi2SetReal`` from a buffer gathered by
``numpy.take`` (or straight from the producer's slice when the inputs are one contiguous
run of it).  The global arrays follow the results' columns (instances in system-file
order, each instance's variables by value reference), so with every output recorded a row
is one copy.  All ctypes arrays, pointers and call arguments are created once; the transfer
calls go through functions without ``argtypes``, and FMUs made by pythonfmu (Python in this
interpreter) are called through ``ctypes.PyDLL``, which keeps the GIL rather than handing
it over for every call.  Time spent inside FMU calls is sampled per instance (one call in
:data:`TIMING_STRIDE`, scaled to all calls) so the master's own overhead is known
(:class:`RunStats`) without clocking every call.

Failures
--------
An FMU returning discard, error or fatal, raising in its slave code, or producing a NaN
or infinite output stops the run with a :class:`wmr_cosim.master.errors.SimulationError` naming
the instance, the time and (for NaN/inf) the variable.  Ctrl-C stops the run too and
re-raises :class:`KeyboardInterrupt`.  In both cases the CSV holds every completed step.
When every real value is recorded, NaN/inf is looked for in the recorded rows a block
(up to 512 steps) at a time, before the block is written: the report and the rows on disk
are those of a per-step test, but a block that accepts a NaN input silently may have
stepped on with it until the end of the block (ours refuse it at once).
"""
from __future__ import annotations

import atexit
import ctypes
import math
import shutil
import signal
import threading
import sys
import tempfile
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import SimulationError, UserError
from .results import CsvRecorder, write_mat
from .system import System

_KIND_OF_TYPE = {"Real": "r", "Integer": "i", "Enumeration": "i", "Boolean": "b"}

#: The time inside FMU calls is measured on one macro step in this many (a power of two).
TIMING_STRIDE = 8


class _FmuCallRaised(Exception):
    """A Python exception out of an FMI call: a pythonfmu FMU, called with the GIL held
    (``_raw(..., hold_gil=True)``), that returned with a Python error still set."""

    def __init__(self, call: str, error: Exception):
        super().__init__(call, error)
        self.call, self.error = call, error


@dataclass
class RunStats:
    """What a run did and how long it took.

    Times are wall-clock seconds.  ``overhead`` is the stepping loop's time outside FMU
    calls (gathering inputs, recording, writing the CSV, bookkeeping), i.e. the
    master's own cost.
    """

    steps: int = 0                 # base steps completed
    n_steps: int = 0               # base steps requested
    step: float = 0.0              # base step h [s]
    t_end: float = 0.0             # simulation time reached [s]
    setup_time: float = 0.0        # extract, instantiate, initialize
    loop_time: float = 0.0         # the stepping loop, recording included
    fmu_time: float = 0.0          # inside FMU calls during the loop
    fmu_time_by_instance: dict[str, float] = field(default_factory=dict)
    record_time: float = 0.0       # handing rows to the CSV writer during the loop
    finish_time: float = 0.0       # after the loop: last rows to disk, FMUs freed
    realtime_factor: float | None = None
    overruns: int = 0              # macro steps that finished after their wall-clock slot
    worst_lateness: float = 0.0    # s
    stopped_by: str | None = None  # None, "error" or "interrupt"
    results_path: Path | None = None

    @property
    def overhead(self) -> float:
        return max(self.loop_time - self.fmu_time, 0.0)

    @property
    def overhead_per_step_us(self) -> float:
        return self.overhead / self.steps * 1e6 if self.steps else float("nan")

    @property
    def realtime_ratio(self) -> float:
        """Simulated time over wall time of the loop (how much faster than real time)."""
        return (self.steps * self.step) / self.loop_time if self.loop_time > 0 else float("inf")

    def summary(self) -> list[str]:
        lines = [
            f"{self.steps} steps of {self.step:g} s to t = {self.t_end:g} s in "
            f"{self.loop_time:.3f} s wall ({self.realtime_ratio:.1f}x real time), "
            f"set-up {self.setup_time:.3f} s, finish {self.finish_time:.3f} s",
            f"inside FMUs {self.fmu_time:.3f} s (sampled; "
            + ", ".join(f"{k} {v:.3f}" for k, v in self.fmu_time_by_instance.items())
            + f"); master overhead {self.overhead_per_step_us:.1f} us/step "
            f"({100 * self.overhead / self.loop_time if self.loop_time else 0:.0f} %), "
            f"of which CSV {1e6 * self.record_time / max(self.steps, 1):.1f} us/step",
        ]
        if self.realtime_factor is not None:
            lines.append(f"real-time pacing x{self.realtime_factor:g}: {self.overruns} overruns, "
                         f"worst lateness {1e3 * self.worst_lateness:.3f} ms")
        return lines


# ---------------------------------------------------------------------------------------
# FMU extraction: once per file (path, size, mtime) and process.

_EXTRACTED: dict[tuple, str] = {}


def _extract(fmu: Path) -> str:
    st = fmu.stat()
    key = (str(fmu), st.st_size, st.st_mtime_ns)
    d = _EXTRACTED.get(key)
    if d is None:
        import fmpy

        d = fmpy.extract(str(fmu), tempfile.mkdtemp(prefix=f"wmrcosim_{fmu.stem}_"))
        _EXTRACTED[key] = str(d)
    return _EXTRACTED[key]


@atexit.register
def _remove_extracted() -> None:
    for d in _EXTRACTED.values():
        shutil.rmtree(d, ignore_errors=True)
    _EXTRACTED.clear()


# ---------------------------------------------------------------------------------------


class _Slot:
    """One instance at run time: its slave, value references and preallocated buffers."""

    def __init__(self, name: str, slave, decimation: int):
        self.name = name
        self.slave = slave
        self.comp = slave.component
        self.decimation = decimation
        self.log: deque = deque(maxlen=20)
        self.getters: list[tuple] = []   # (fmi function, its arguments: component, vrs, n, values)
        self.setters: list[tuple] = []   # (take index or None, buffer, source, fmi function, arguments)
        self.real_slice = (0, 0)
        self.real_names: list[str] = []
        self.initialized = False
        self.fatal = False
        self.fmu_key: tuple | None = None   # (path, size, mtime) of its FMU, for Session

    def last_log(self) -> str:
        for status, msg in reversed(self.log):
            if status >= 2:
                return msg
        return self.log[-1][1] if self.log else ""


def _make_callbacks(slots_by_name: dict[str, _Slot], debug: bool):
    """fmi2CallbackFunctions whose logger stores each instance's last messages."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    def logger(env, instance_name, status, category, message):
        name = instance_name.decode(errors="replace") if instance_name else "?"
        text = " ".join((message or b"").decode(errors="replace").split())
        slot = slots_by_name.get(name)
        if slot is not None:
            slot.log.append((status, text))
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
    return cb


def _pointer(array: np.ndarray, offset: int, ctype):
    return ctypes.cast(array.ctypes.data + offset * array.itemsize, ctypes.POINTER(ctype))


def run(system: System, *, stop_time: float | None = None, step: float | None = None,
        start_time: float | None = None, values: dict[str, Any] | None = None,
        out: str | Path | None = None, mat: bool | str | Path = False,
        realtime: float | None = None, progress: bool | None = None,
        debug: bool = False, session: "Session | None" = None) -> np.ndarray:
    """Simulate ``system`` and return the recorded results as a structured array.

    Parameters
    ----------
    system : System
    stop_time, step, start_time : float, optional
        Override the system file's times [s].
    values : dict, optional
        ``{"instance.variable": value}`` set before initialization (like ``--set``).
    out : path or False, optional
        The results CSV; default the system's ``output``; ``False``: keep the results in
        memory only (no file; what a study's runs do).
    mat : bool or path
        Also write a .mat file (True: next to the CSV).
    realtime : float, optional
        Pace the steps to the wall clock, ``realtime`` simulated seconds per wall second
        (1.0 is real time); overruns are counted in :attr:`System.stats`.
    progress : bool, optional
        Show a tqdm progress bar (after 1 s); default: only if stderr is a terminal.
    debug : bool
        Print every FMU log message to stderr.
    session : Session, optional
        Reuse the FMU instances this session kept from its earlier runs (reset and
        re-initialized instead of instantiated) and keep them for the next run; see
        :class:`Session`.  Without it every instance is instantiated and freed here.

    Statistics of the run (:class:`RunStats`) are left in ``system.stats``.
    """
    if start_time is not None or stop_time is not None or step is not None:
        system_run = system.with_times(start=start_time, stop=stop_time, step=step)
    else:
        system_run = system
    if values:
        system_run = system_run.with_values(values)
    if realtime is not None and not (realtime > 0 and math.isfinite(realtime)):
        raise UserError(f"{system.path}: realtime factor {realtime} must be a positive number")
    stats = RunStats(realtime_factor=realtime)
    system.stats = stats
    try:
        if out is False:
            out_path = None
        else:
            out_path = Path(out) if out is not None else system_run.output
        return _run(system_run, stats, out_path, mat, realtime, progress,
                    session.debug if session is not None else debug, session)
    finally:
        system_run.stats = stats


def _run(system: System, stats: RunStats, out_path: Path | None, mat, realtime, progress, debug,
         session=None):
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave, fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

    t_setup = time.perf_counter()
    t0, h = system.start, system.step
    n_steps = system.n_steps
    stats.n_steps, stats.step, stats.t_end = n_steps, h, t0
    names = list(system.instances)
    if system.algorithm == "jacobi":
        order = names
    else:
        order = system.execution_order()

    # -- global layout of the output values ------------------------------------------
    # Every variable an instance must read (connected outputs and recorded variables)
    # gets a position in the global array of its kind.
    position: dict[tuple[str, str], tuple[str, int]] = {}
    per_kind_vars: dict[str, list[tuple[str, Any]]] = {"r": [], "i": [], "b": []}
    needed: dict[str, list[str]] = {n: [] for n in names}
    for c in system.connections:
        needed[c.src_instance].append(c.src_variable)
    for n, inst in system.instances.items():
        needed[n].extend(inst.record)
    for n in names:
        inst = system.instances[n]
        # In the results' column order, each instance's variables by value reference: an FMU
        # that declares its outputs in that order then gets one getReal of exactly its
        # outputs, which our slaves answer without per-value work, and with every output
        # recorded (the default) a row is one copy of the value array.
        for var in sorted(dict.fromkeys(needed[n]), key=lambda v: inst.variables[v].valueReference):
            sv = inst.variables[var]
            kind = _KIND_OF_TYPE[sv.type]
            position[(n, var)] = (kind, len(per_kind_vars[kind]))
            per_kind_vars[kind].append((n, sv))
    values = {
        "r": np.zeros(len(per_kind_vars["r"]), dtype=np.float64),
        "i": np.zeros(len(per_kind_vars["i"]), dtype=np.int32),
        "b": np.zeros(len(per_kind_vars["b"]), dtype=np.int32),
    }
    for kind, entries in per_kind_vars.items():
        for j, (_, sv) in enumerate(entries):
            values[kind][j] = _start_value(sv)
    ctype = {"r": fmi2Real, "i": fmi2Integer, "b": fmi2Boolean}

    # -- recorder --------------------------------------------------------------------
    col_names, col_units = ["time"], ["s"]
    rec_real_idx, rec_other = [], []   # other: (column, kind, index)
    for n in names:
        inst = system.instances[n]
        for var in inst.record:
            kind, j = position[(n, var)]
            col = len(col_names)
            col_names.append(f"{n}.{var}")
            col_units.append(inst.unit(var))
            if kind == "r":
                rec_real_idx.append((col, j))
            else:
                rec_other.append((col, kind, j))
    # Real columns are filled with one np.take when they form one block after the
    # time column (the usual case); otherwise by index.
    real_cols = [c for c, _ in rec_real_idx]
    real_block = real_cols == list(range(1, 1 + len(real_cols)))
    n_real = len(per_kind_vars["r"])
    # Every real value recorded, in position order: a row is data[k, 1:] = values.
    real_identity = real_block and [j for _, j in rec_real_idx] == list(range(n_real))
    rec_take = np.array([j for _, j in rec_real_idx], dtype=np.intp)
    rec_cols = np.array(real_cols, dtype=np.intp)
    if out_path is None:
        recorder = _MemoryRecorder(col_names, n_steps + 1)
    else:
        recorder = CsvRecorder(out_path, col_names, col_units, n_steps + 1)
    stats.results_path = recorder.path
    data = recorder.data

    slots: dict[str, _Slot] = {}
    if session is not None:
        callbacks = session.callbacks
        session.log_targets.clear()
    else:
        callbacks = _make_callbacks(slots, debug)
    current: list = [None, "set-up"]   # the instance and FMI call in progress, for messages
    t = t0
    old_sigint = None
    wall0 = None
    bar = None
    fmu_time: dict[str, float] = {}
    t_rec = 0.0
    ordered: list = []   # the stepping order, once the loop is set up
    try:
        # -- instantiate and initialize ---------------------------------------------
        for n in names:
            inst = system.instances[n]
            md = inst.model_description
            current[:] = [n, "instantiate"]
            reused = session.take(n, inst.fmu) if session is not None else None
            if reused is not None:
                slot = _Slot(n, reused, inst.decimation)
                slot.fmu_key = _fmu_key(inst.fmu)
                slot.hold_gil = _in_this_interpreter(md)
                slots[n] = slot
                session.log_targets[n] = slot
                current[1] = "fmi2Reset"
                reused.reset()
                _setup_instance(reused, inst, slot, current, t0, t0 + n_steps * h)
                continue
            unzip = _extract(inst.fmu)
            slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=n)
            slot = _Slot(n, slave, inst.decimation)
            slot.fmu_key = _fmu_key(inst.fmu)
            slot.hold_gil = _in_this_interpreter(md)
            slots[n] = slot
            if session is not None:
                session.log_targets[n] = slot
            try:
                slave.instantiate(callbacks=callbacks, loggingOn=True)
            except Exception as e:
                slave.freeLibrary()
                del slots[n]
                raise SimulationError(f"{system.path}: instance '{n}': {inst.fmu.name} failed to "
                                      f"instantiate ({e}) {slot.last_log()}".rstrip()
                                      + "; check the FMU with `fmpy validate`", instance=n,
                                      time=t0) from None
            slot.comp = slave.component
            _setup_instance(slave, inst, slot, current, t0, t0 + n_steps * h)

        # -- buffers: getters (one call per kind) and setters (gathered inputs) ------
        getfn = {"r": "fmi2GetReal", "i": "fmi2GetInteger", "b": "fmi2GetBoolean"}
        setfn = {"r": "fmi2SetReal", "i": "fmi2SetInteger", "b": "fmi2SetBoolean"}
        for n in names:
            inst, slot = system.instances[n], slots[n]
            # The arguments of the transfer calls, built once as ctypes objects for a
            # function without argtypes (see _raw_untyped).
            ccomp = ctypes.c_void_p(slot.comp)
            by_kind: dict[str, list[tuple[int, int]]] = {}
            for var in sorted(dict.fromkeys(needed[n]), key=lambda v: inst.variables[v].valueReference):
                kind, j = position[(n, var)]
                by_kind.setdefault(kind, []).append((j, inst.variables[var].valueReference))
            for kind, entries in by_kind.items():
                js = [j for j, _ in entries]
                # positions of one instance are consecutive by construction
                assert js == list(range(js[0], js[0] + len(js)))
                vrs = (fmi2ValueReference * len(entries))(*[vr for _, vr in entries])
                slot.getters.append((_raw_untyped(slot.slave, getfn[kind], slot.hold_gil),
                                     (ccomp, vrs, ctypes.c_size_t(len(entries)),
                                      _pointer(values[kind], js[0], ctype[kind]))))
                if kind == "r":
                    slot.real_slice = (js[0], js[0] + len(js))
                    slot.real_names = [per_kind_vars["r"][j][1].name for j in js]
            inputs: dict[str, list[tuple[int, int]]] = {}
            for c in system.inputs_of(n):
                kind, j = position[(c.src_instance, c.src_variable)]
                inputs.setdefault(kind, []).append((j, inst.variables[c.dst_variable].valueReference))
            for kind, entries in inputs.items():
                # Sorting by source position makes a shorthand connection one contiguous
                # run of the producer's slice, which is passed without a copy.
                entries.sort()
                js = [j for j, _ in entries]
                vrs = (fmi2ValueReference * len(entries))(*[vr for _, vr in entries])
                if js == list(range(js[0], js[0] + len(js))):
                    slot.setters.append((None, None, None, _raw_untyped(slot.slave, setfn[kind], slot.hold_gil),
                                         (ccomp, vrs, ctypes.c_size_t(len(entries)),
                                          _pointer(values[kind], js[0], ctype[kind]))))
                else:
                    # Gathered anyway: in the receiver's value-reference order (see above).
                    entries.sort(key=lambda e: e[1])
                    js = [j for j, _ in entries]
                    vrs = (fmi2ValueReference * len(entries))(*[vr for _, vr in entries])
                    buf = np.zeros(len(entries), dtype=values[kind].dtype)
                    slot.setters.append((np.array(js, dtype=np.intp), buf, values[kind],
                                         _raw_untyped(slot.slave, setfn[kind], slot.hold_gil),
                                         (ccomp, vrs, ctypes.c_size_t(len(entries)), _pointer(buf, 0, ctype[kind]))))

        def set_inputs(slot):
            for idx, buf, src, fn, args in slot.setters:
                if idx is not None:
                    src.take(idx, out=buf)
                try:
                    status = fn(*args)
                except Exception as e:
                    raise _FmuCallRaised("fmi2SetXxx", e) from e
                if status > 1:
                    raise FMICallException("fmi2SetXxx", status)

        def get_outputs(slot):
            for fn, args in slot.getters:
                try:
                    status = fn(*args)
                except Exception as e:
                    raise _FmuCallRaised("fmi2GetXxx", e) from e
                if status > 1:
                    raise FMICallException("fmi2GetXxx", status)

        vreal = values["r"]

        def check_finite(slot, when, vals=None):
            """Raise for the slot's first non-finite real output in ``vals`` (default: the
            current outputs)."""
            vals = vreal if vals is None else vals
            a, b = slot.real_slice
            if b > a:
                bad = [nm for nm, v in zip(slot.real_names, vals[a:b]) if not math.isfinite(v)]
                if bad:
                    stats.stopped_by = "error"
                    raise SimulationError(
                        f"{system.path}: instance '{slot.name}', variable '{bad[0]}': output is "
                        f"{vals[a + slot.real_names.index(bad[0])]} at t = {when:.9g} s; the run "
                        f"stopped, results up to t = {stats.t_end:.9g} s are in {recorder.path}; "
                        f"check the block's parameters and inputs before that time",
                        instance=slot.name, time=when, variable=bad[0],
                        results_path=recorder.path)

        # With every real value recorded (the default), NaN/inf outputs are looked for in
        # the recorded rows, a block at a time before the block goes to the CSV, instead of
        # once per macro step (a dot product per step costs 0.6 us, a block test 0.02 us per
        # row). The first bad row is reported exactly as the per-step test would have done it
        # (the first instance in execution order, its time) and the rows from it on are
        # dropped, so the results on disk are the same. In between, the FMUs may have stepped
        # on with the bad value: ours refuse a non-finite input at once, and then the failed
        # call is attributed back to the output (see the except clause below).
        row_check = real_identity and system.algorithm != "jacobi"
        checked = [1]   # rows before this one are known finite

        def check_rows(end):
            start = checked[0]
            if end <= start:
                return
            ok = np.isfinite(data[start:end, 1:1 + n_real]).all(axis=1)
            if ok.all():
                checked[0] = end
                return
            bad = start + int(np.argmin(ok))
            recorder.rows = bad
            stats.steps, stats.t_end = bad - 1, t0 + (bad - 1) * h
            for slot_ in ordered:
                check_finite(slot_, t0 + bad * h, data[bad, 1:1 + n_real])

        # Initial exchange in execution order: each instance sees the outputs of the
        # ones before it (start values of those after it).
        for n in order:
            slot = slots[n]
            current[:] = [n, "initial exchange"]
            set_inputs(slot)
            get_outputs(slot)
        for n in names:
            current[:] = [n, "fmi2ExitInitializationMode"]
            slots[n].slave.exitInitializationMode()
        # Outputs may change when initialization ends (an FMU that computes them from
        # its parameters then), so exchange once more: the row recorded at t0 and the
        # inputs of the first step are then consistent.
        for n in order:
            current[:] = [n, "reading outputs after initialization"]
            get_outputs(slots[n])
        for n in order:
            current[:] = [n, "exchange after initialization"]
            set_inputs(slots[n])
            get_outputs(slots[n])
            check_finite(slots[n], t0)

        row = data[0]
        row[0] = t0
        row[rec_cols] = vreal[rec_take]
        for col, kind, j in rec_other:
            row[col] = values[kind][j]
        recorder.rows = 1
        recorder.flush()
        stats.setup_time = time.perf_counter() - t_setup

        # -- the stepping loop ------------------------------------------------------
        # Everything the loop touches is bound to locals once: attribute and global
        # look-ups are a measurable part of a few-microsecond step.
        ordered = [slots[n] for n in order]
        plan = [(s, s.name, s.decimation, s.decimation * h, s.setters, s.getters, s.comp,
                 _raw(s.slave, "fmi2DoStep", s.hold_gil), s.real_slice[0], s.real_slice[1])
                for s in ordered]
        fmu_time.update({s.name: 0.0 for s in ordered})
        # Time inside the FMU calls is measured on one call in TIMING_STRIDE of each
        # instance (the last of each group, so not the first call, which warms caches up)
        # and scaled to all its calls: a clock read around every call would add about
        # 0.5 us per step to the loop it measures. Short runs are timed on every call.
        spent = [0.0] * len(plan)
        timed_calls = [0] * len(plan)
        stride_mask = TIMING_STRIDE - 1 if n_steps >= 64 * TIMING_STRIDE else 0
        jacobi = system.algorithm == "jacobi"
        flush_every = max(1, min(512, round(0.01 / h))) if realtime else 512
        bar = _progress_bar(n_steps, progress)
        perf = time.perf_counter
        sleep = time.sleep
        isfinite = math.isfinite
        n_take = len(rec_take)
        pace = realtime is not None
        # Ctrl-C would raise KeyboardInterrupt inside an FMU's Python code, which
        # pythonfmu turns into a fatal error.  So the first Ctrl-C only sets a flag that
        # stops the run between two macro steps; a second one interrupts at once.
        stop_flag = [False]
        if threading.current_thread() is threading.main_thread():
            def on_sigint(signum, frame):
                if stop_flag[0]:
                    raise KeyboardInterrupt
                stop_flag[0] = True

            old_sigint = signal.signal(signal.SIGINT, on_sigint)
        wall0 = perf()
        for k in range(n_steps):
            if stop_flag[0]:
                raise KeyboardInterrupt
            t = t0 + k * h
            if jacobi:
                # All inputs from the outputs at t_k, then all steps, then all outputs.
                # (Timed on every step: Jacobi is the slower, checking algorithm anyway.)
                active = [(i, p) for i, p in enumerate(plan) if k % p[2] == 0]
                for i, p in active:
                    current[:] = [p[1], "fmi2SetXxx"]
                    ta = perf()
                    set_inputs(p[0])
                    spent[i] += perf() - ta
                    timed_calls[i] += 1
                for i, (slot, name, dec, hn, setters, getters, comp, do_step, a, b) in active:
                    current[:] = [name, "fmi2DoStep"]
                    if k + dec > n_steps:
                        hn = (n_steps - k) * h
                    ta = perf()
                    try:
                        status = do_step(comp, t, hn, 1)
                    except Exception as e:
                        raise _FmuCallRaised("fmi2DoStep", e) from e
                    spent[i] += perf() - ta
                    if status > 1:
                        raise FMICallException("fmi2DoStep", status)
                for i, (slot, name, dec, hn, setters, getters, comp, do_step, a, b) in active:
                    current[:] = [name, "fmi2GetXxx"]
                    ta = perf()
                    get_outputs(slot)
                    spent[i] += perf() - ta
                    if b > a and not isfinite(vreal[a:b] @ vreal[a:b]):
                        check_finite(slot, t + hn)
            else:
                i = -1
                timed_step = k & stride_mask == stride_mask
                for slot, name, dec, hn, setters, getters, comp, do_step, a, b in plan:
                    i += 1
                    if dec == 1:
                        timed = timed_step
                    elif k % dec:
                        continue
                    else:
                        timed = (k // dec) & stride_mask == stride_mask
                    current[0] = name
                    # Gather before starting the clock: numpy's work is the master's.
                    for idx, buf, src, fn, args in setters:
                        if idx is not None:
                            src.take(idx, out=buf)
                    if timed:
                        ta = perf()
                    # (A try block costs nothing until something raises; `call` is a local.)
                    try:
                        call = "fmi2SetXxx"
                        for idx, buf, src, fn, args in setters:
                            status = fn(*args)
                            if status > 1:
                                current[1] = call
                                raise FMICallException(call, status)
                        if k + dec > n_steps:
                            hn = (n_steps - k) * h
                        call = "fmi2DoStep"
                        status = do_step(comp, t, hn, 1)
                        if status > 1:
                            current[1] = call
                            raise FMICallException(call, status)
                        call = "fmi2GetXxx"
                        for fn, args in getters:
                            status = fn(*args)
                            if status > 1:
                                current[1] = call
                                raise FMICallException(call, status)
                    except FMICallException:
                        raise
                    except Exception as e:
                        raise _FmuCallRaised(call, e) from e
                    if timed:
                        spent[i] += perf() - ta
                        timed_calls[i] += 1
                # One cheap finiteness test per macro step over every output (a NaN or inf
                # makes the dot product non-finite); the per-instance check, in execution
                # order, then names the first instance that produced it. A later instance
                # that rejected such an input is attributed back here too (see below).
                if not row_check and not isfinite(vreal @ vreal):
                    for slot in ordered:
                        check_finite(slot, t + h)
            # Record the row for t_{k+1}.
            t_next = t0 + (k + 1) * h
            if real_identity and not rec_other:
                data[k + 1, 0] = t_next
                data[k + 1, 1:] = vreal
            else:
                row = data[k + 1]
                row[0] = t_next
                if real_block:
                    vreal.take(rec_take, out=row[1:1 + n_take])
                else:
                    row[rec_cols] = vreal[rec_take]
                for col, kind, j in rec_other:
                    row[col] = values[kind][j]
            recorder.rows = k + 2
            stats.steps = k + 1
            stats.t_end = t_next
            if (k + 1) % flush_every == 0:
                tr = perf()
                if row_check:
                    check_rows(k + 2)
                recorder.flush()
                t_rec += perf() - tr
                if bar is not None:
                    bar.update(flush_every)
            if pace:
                target = wall0 + (k + 1) * h / realtime
                now = perf()
                if now < target:
                    sleep(target - now)
                else:
                    late = now - target
                    # Lateness below 50 us is scheduling noise, not an overrun.
                    if late > 5e-5:
                        stats.overruns += 1
                        if late > stats.worst_lateness:
                            stats.worst_lateness = late
        stats.loop_time = perf() - wall0
        if row_check:
            check_rows(recorder.rows)
        if bar is not None:
            bar.update(n_steps - bar.n)
    except FMICallException as e:
        stats.stopped_by = "error"
        inst_name, call = current
        # If an earlier instance's NaN/inf output is why this call failed, name that output:
        # in a row not yet checked, or among this macro step's outputs.
        if ordered and row_check:
            check_rows(recorder.rows)
        if ordered and not math.isfinite(float(vreal @ vreal)):
            for s_ in ordered:
                check_finite(s_, t + h)
        slot = slots.get(inst_name)
        if slot is not None and e.status >= 4:
            slot.fatal = True
        detail = slot.last_log() if slot is not None else ""
        status = ["ok", "warning", "discard", "error", "fatal", "pending"][min(e.status, 5)]
        raise SimulationError(
            f"{system.path}: instance '{inst_name}': {call.replace('Xxx', 'Real')} returned {status} "
            + (f"in the step from t = {t:.9g} s" if call.endswith("DoStep") else f"at t = {t:.9g} s")
            + (f" ({detail[:300]})" if detail else "")
            + f"; the run stopped, results up to t = {stats.t_end:.9g} s are in {recorder.path}",
            instance=inst_name, time=t, results_path=recorder.path) from None
    except _FmuCallRaised as e:
        stats.stopped_by = "error"
        inst_name = current[0]
        slot = slots.get(inst_name)
        detail = slot.last_log() if slot is not None else ""
        raise SimulationError(
            f"{system.path}: instance '{inst_name}': {e.call.replace('Xxx', 'Real')} failed in the "
            f"master with {type(e.error).__name__}: {' '.join(str(e.error).split())} at t = {t:.9g} s: "
            f"the FMU returned with a Python error set (a pythonfmu slave breaking pythonfmu's "
            f"contract, e.g. get_real returning a tuple)" + (f" ({detail[:300]})" if detail else "")
            + f"; the run stopped, results up to t = {stats.t_end:.9g} s are in {recorder.path}",
            instance=inst_name, time=t, results_path=recorder.path) from None
    except KeyboardInterrupt:
        stats.stopped_by = "interrupt"
        if ordered and row_check:
            check_rows(recorder.rows)   # a NaN before the interrupt is the better report
        raise
    finally:
        if old_sigint is not None:
            signal.signal(signal.SIGINT, old_sigint)
        if wall0 is not None and stats.loop_time == 0.0:
            stats.loop_time = time.perf_counter() - wall0
        if wall0 is not None:
            for (slot, name, dec, *_), dt, n_timed in zip(plan, spent, timed_calls):
                # The sampled time, scaled to all of the instance's calls (see TIMING_STRIDE).
                calls = -(-stats.steps // dec)
                fmu_time[name] = dt * calls / n_timed if n_timed else 0.0
        stats.fmu_time_by_instance = fmu_time
        stats.fmu_time = sum(fmu_time.values())
        stats.record_time = t_rec
        if bar is not None:
            bar.close()
        t_fin = time.perf_counter()
        try:
            recorder.close()
        finally:
            if session is not None:
                session.give_back(slots, ok=stats.stopped_by is None and wall0 is not None
                                  and stats.steps == n_steps)
            else:
                _free(slots)
            stats.finish_time = time.perf_counter() - t_fin
    results = recorder.structured()
    if mat:
        mat_path = out_path.with_suffix(".mat") if mat is True else Path(mat)
        write_mat(mat_path, results, dict(zip(col_names, col_units)))
    return results


def _setup_instance(slave, inst, slot, current, t_start, t_stop) -> None:
    """setupExperiment, the system file's values, enterInitializationMode."""
    slot.comp = slave.component
    current[1] = "fmi2SetupExperiment"
    slave.setupExperiment(startTime=t_start, stopTime=t_stop)
    current[1] = "setting parameters"
    _set_values(slave, inst)
    current[1] = "fmi2EnterInitializationMode"
    slave.enterInitializationMode()
    slot.initialized = True


class _MemoryRecorder:
    """The recorder of a run without a CSV (``out=False``): rows stay in memory."""

    path = None
    background = False

    def __init__(self, names, n_rows: int):
        from .results import row_store

        self.names = list(names)
        self.data = row_store(n_rows, len(self.names))
        self.rows = 0

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass

    def structured(self):
        from .results import structured_view

        return structured_view(self.data[:self.rows], self.names)


def _fmu_key(fmu: Path) -> tuple:
    st = Path(fmu).stat()
    return (str(fmu), st.st_size, st.st_mtime_ns)


class Session:
    """FMU instances kept alive across runs, for many runs of similar systems (studies).

    ``run(system, session=s)`` takes, for every instance, a slave this session kept
    from an earlier run of an instance of the same name and FMU file (path, size and
    modification time), calls ``fmi2Reset`` on it and sets it up as a new instance
    would be (setupExperiment, the run's values, initialization); only when there is
    none is the FMU instantiated.  After a run that completed, its instances are
    terminated and kept; after a failed or interrupted run they are freed (a slave in
    an error state is never reused).  A different FMU under the same instance name
    (a controller swap) is a different slave; both are kept.

    Not thread-safe: one run at a time per session.  :meth:`close` frees every slave
    (also on ``with Session() as s:`` exit).

    Attributes
    ----------
    instantiated, reused : int
        How many instances were created and how many reused, over the session's life.
    """

    def __init__(self, debug: bool = False):
        self.debug = debug
        self.log_targets: dict[str, _Slot] = {}
        self.callbacks = _make_callbacks(self.log_targets, debug)
        self._pool: dict[tuple, list] = {}
        self.instantiated = 0
        self.reused = 0

    def take(self, name: str, fmu: Path):
        """A kept slave for instance ``name`` of ``fmu``, or None (then one is made)."""
        pool = self._pool.get((name, _fmu_key(fmu)))
        if pool:
            self.reused += 1
            return pool.pop()
        self.instantiated += 1
        return None

    def give_back(self, slots: dict[str, _Slot], ok: bool) -> None:
        """After a run: keep its slaves (terminated) if it completed, else free them."""
        for slot in slots.values():
            keep = ok and slot.initialized and not slot.fatal
            if keep:
                try:
                    slot.slave.terminate()
                except Exception:
                    keep = False
            if keep:
                self._pool.setdefault((slot.name, slot.fmu_key), []).append(slot.slave)
            else:
                _free({slot.name: slot})

    def close(self) -> None:
        """Free every kept slave."""
        for slaves in self._pool.values():
            for slave in slaves:
                try:
                    slave.freeInstance()
                except Exception:
                    pass
        self._pool.clear()

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _raw(slave, name: str, hold_gil: bool = False):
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


def _raw_untyped(slave, name: str, hold_gil: bool = False):
    """Like :func:`_raw`, but a function object without ``argtypes``, for arguments that are
    all ctypes objects built once (component, value references, count, value pointer).

    The transfer calls pass the same arguments every step; converting them through
    ``argtypes`` costs about 0.3 us per call, a tenth of a getReal into a pythonfmu FMU.
    Falls back to :func:`_raw`'s function (which accepts the same ctypes objects).
    """
    typed = getattr(slave, "_functions", {}).get(name)
    dll = getattr(slave, "dll", None)
    if dll is None or typed is None:
        return _raw(slave, name, hold_gil)
    fn = getattr((ctypes.PyDLL if hold_gil else ctypes.CDLL)(dll._name, handle=dll._handle), name)
    fn.restype = typed.restype   # fmi2Status, an int
    return fn


def _in_this_interpreter(md) -> bool:
    """True for an FMU whose code runs as Python in the host's interpreter (pythonfmu)."""
    return (md.generationTool or "").startswith("PythonFMU")


def _start_value(sv) -> float | int:
    s = sv.start
    if s is None:
        return 0
    if sv.type == "Boolean":
        return 1 if str(s).lower() in ("true", "1") else 0
    if sv.type in ("Integer", "Enumeration"):
        return int(s)
    return float(s)


def _set_values(slave, inst) -> None:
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


def _free(slots: dict[str, _Slot]) -> None:
    for slot in slots.values():
        try:
            if slot.initialized and not slot.fatal:
                slot.slave.terminate()
        except Exception:  # a failed FMU may refuse terminate; freeing it still matters
            pass
        try:
            if not slot.fatal:
                slot.slave.freeInstance()
            else:
                slot.slave.freeLibrary()
        except Exception:
            pass


def _progress_bar(total: int, progress: bool | None):
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    from tqdm import tqdm

    # delay=1: runs shorter than about a second never show a bar.
    return tqdm(total=total, unit="step", delay=1.0, file=sys.stderr, leave=False,
                mininterval=0.25)
