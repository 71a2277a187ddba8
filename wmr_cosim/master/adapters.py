"""Adapters of the kinds other than FMI 2.0 co-simulation: FMI 3.0 co-simulation, and FMI 2.0 and
3.0 Model Exchange, integrated by the master (:mod:`.solvers`).

FMI 2.0 co-simulation instances keep :class:`~.instance.InstanceAdapter` and its ctypes transfer
calls untouched; :func:`adapter_class` picks the class of an instance from its
:class:`wmr_cosim.fmi.Kind` (``kind.adapter``). The adapters here go through fmpy's own methods
(FMU3Slave, FMU2Model, FMU3Model) and offer the algorithms the same plan as the fast one: their
``setters``, ``getters`` and ``do_step_function()`` are Python callables with the ctypes calls'
signatures (a status out, 0 for OK), so Gauss-Seidel and Jacobi run them unchanged.

Values: every output the run reads goes into the layout's arrays (``r``: Float64, Float32, Int64,
UInt32, UInt64; ``i``: the smaller integers and enumerations; ``b``: Boolean); inputs are taken
from the producers' slots as the layout says (held at t_k or passed within the step).

Model Exchange over one macro step [t, t + h] (FMI 2.0 section 3.2.3 and FMI 3.0 section 3.2):
the inputs are set at t (in event mode if a discrete input changed, after which the event
iteration runs), the integrator restarts if any input changed, then the integrator runs to the
next of t + h and the FMU's nextEventTime; after each integrator step ``completedIntegratorStep``
(when the FMU needs it) may ask for a step event; at a time, state or step event the master
enters event mode and iterates ``newDiscreteStates`` / ``updateDiscreteStates`` until no new
discrete states are needed (at most ``max_event_iterations``), then returns to continuous-time
mode and restarts the integrator. ``terminateSimulation`` from any of these stops the run with one
line naming the instance and the time (:class:`StopRun`), the rows so far kept.
"""
from __future__ import annotations

import numpy as np

from wmr_cosim.fmi import transfer_type

from .instance import InstanceAdapter, extract, fmu_key, in_this_interpreter, instantiate_or_fail
from .layout import KIND_OF_TYPE

#: FMI 3.0 type -> the fmpy method suffix (getFloat64, setInt32, ...).
_FMI3_CALL = {"Float64": "Float64", "Float32": "Float32", "Int8": "Int8", "UInt8": "UInt8",
              "Int16": "Int16", "UInt16": "UInt16", "Int32": "Int32", "UInt32": "UInt32",
              "Int64": "Int64", "UInt64": "UInt64", "Boolean": "Boolean", "String": "String",
              "Enumeration": "Int64"}
_FMI2_CALL = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
              "String": "String"}


class StopRun(Exception):
    """An FMU asked to end the run (terminateSimulation: ``terminated``, the run then ends with
    its rows kept and no error) or did what the master cannot follow; the message says which
    and when."""

    def __init__(self, message: str, terminated: bool = False, time: float = float("nan")):
        super().__init__(message)
        self.terminated, self.time = terminated, time


def _deferred(step):
    """``step`` (a do-step function) with a termination at the very end of its step held back to
    the next call: the outputs at that time are valid and make the last row, as in fmpy and fmusim."""
    pending: list = []

    def do_step(comp, t, h, flag) -> int:
        if pending:
            raise pending[0]
        try:
            return step(comp, t, h, flag)
        except StopRun as e:
            if e.terminated and e.time >= t + h - 1e-12 * max(1.0, abs(t + h)):
                pending.append(e)
                return 0
            raise

    return do_step


def adapter_class(inst):
    """The adapter class of ``inst`` (a :class:`~.system.Instance`), by its kind's ``adapter``."""
    kind = inst.kind
    if kind is None or kind.adapter == "fmi2-cs":
        return InstanceAdapter
    return ModelExchangeAdapter if kind.model_exchange else CoSimulation3Adapter


def _python_value(sv, value):
    t = transfer_type(sv)
    if t in ("Integer", "Integer64", "Enumeration"):
        return int(value)
    if t == "Boolean":
        return bool(value)
    if t == "String":
        return str(value)
    return float(value)


def _array_starts(sv) -> list:
    """The start values of the whole variable ``sv`` is (an element of), as Python values."""
    array = getattr(sv, "array", None)
    if array is None:
        return [_python_value(sv, sv.start if sv.start is not None else 0)]
    starts = str(array.start).split() if array.start is not None else ["0"] * sv.size
    if len(starts) == 1:
        starts = starts * sv.size
    return [_python_value(sv, _bool_text(v)) for v in starts]


def _bool_text(v: str):
    return {"true": 1, "false": 0}.get(v.lower(), v) if isinstance(v, str) else v


def _gather(svs) -> tuple[list[int], int, np.ndarray | None]:
    """For variables ``svs`` (scalars or FMI 3.0 array elements): the value references to pass
    (each array once), the number of values they hold, and where each of ``svs`` is among them
    (None when that is simply in order, one value each)."""
    offsets: dict[int, int] = {}
    n = 0
    for sv in svs:
        if sv.valueReference not in offsets:
            offsets[sv.valueReference] = n
            n += getattr(sv, "size", 1)
    picks = np.array([offsets[sv.valueReference] + getattr(sv, "index", 0) for sv in svs],
                     dtype=np.intp)
    if n == len(svs) == len(offsets) and np.array_equal(picks, np.arange(n)):
        return list(offsets), n, None
    return list(offsets), n, picks


class GenericAdapter(InstanceAdapter):
    """The part common to the adapters over fmpy's methods (module docstring)."""

    fmi3 = True

    @classmethod
    def open(cls, inst, system_path, callbacks, session, current, t_start: float, t_stop: float):
        from wmr_cosim.fmi import new_slave

        name, md = inst.name, inst.model_description
        current[:] = [name, "instantiate"]
        reused = session.take(name, inst.fmu) if session is not None else None
        slave = reused if reused is not None else new_slave(md, extract(inst.fmu), name, inst.kind)
        adapter = cls(name, slave, inst.decimation, inst.fmu, in_this_interpreter(md))
        adapter.inst, adapter.current, adapter.fmi3 = inst, current, inst.kind.fmi3
        callbacks.targets[name] = adapter
        if reused is not None:
            current[1] = "reset"
            reused.reset()
        else:
            instantiate_or_fail(adapter, callbacks, system_path, inst, t_start,
                                lambda: adapter.instantiate(callbacks))
        adapter.setup(inst, current, t_start, t_stop)
        return adapter

    def instantiate(self, callbacks) -> None:
        if not self.fmi3:
            self.slave.instantiate(callbacks=callbacks.functions, loggingOn=True)
            return
        log = self.log

        def log_message(env, status, category, message):
            log.append((int(status), " ".join((message or b"").decode(errors="replace").split())))

        self._log_message = log_message   # fmpy keeps the ctypes callback; this keeps the closure
        self.slave.instantiate(loggingOn=True, logMessage=log_message, **self.instantiate_options())

    def instantiate_options(self) -> dict:
        return {}

    def setup(self, inst, current, t_start: float, t_stop: float) -> None:
        slave = self.slave
        self.comp = None
        self.t_start = t_start
        if not self.fmi3:
            current[1] = "fmi2SetupExperiment"
            slave.setupExperiment(startTime=t_start, stopTime=t_stop)
        current[1] = "setting parameters"
        self.set_variables([(inst.variables[v], value) for v, value in inst.parameters.items()])
        current[1] = "EnterInitializationMode"
        if self.fmi3:
            slave.enterInitializationMode(startTime=t_start, stopTime=t_stop)
        else:
            slave.enterInitializationMode()
        self.initialized = True

    def _method(self, sv, prefix: str):
        table = _FMI3_CALL if self.fmi3 else _FMI2_CALL
        return getattr(self.slave, prefix + table[sv.type])

    def set_variables(self, pairs) -> None:
        """Set (variable, value) pairs, batched per call; an element of an FMI 3.0 array sets
        the whole array (its other elements at their start values)."""
        groups: dict = {}
        for sv, value in pairs:
            fn = self._method(sv, "set")
            arrays = groups.setdefault(fn, {})
            full = arrays.get(sv.valueReference)
            if full is None:
                full = arrays[sv.valueReference] = _array_starts(sv)
            full[getattr(sv, "index", 0)] = _python_value(sv, value)
        for fn, arrays in groups.items():
            fn(list(arrays), [v for full in arrays.values() for v in full])

    def bind(self, inst, inputs, layout) -> None:
        """The transfer plan over ``layout`` (see :meth:`InstanceAdapter.bind`)."""
        values = layout.values
        groups: dict = {}
        for var in layout.read_order(inst, self.name):
            sv = inst.variables[var]
            kind, j = layout.position[(self.name, var)]
            groups.setdefault((self._method(sv, "get"), kind), []).append((sv, j))
            if kind == "r":
                lo, hi = self.real_slice
                self.real_slice = (j, j + 1) if hi == lo else (min(lo, j), max(hi, j + 1))
        self._getters = []
        for (fn, kind), entries in groups.items():
            vrs, n, picks = _gather([sv for sv, _ in entries])
            self._getters.append((fn, vrs, n, picks, values[kind],
                                  np.array([j for _, j in entries], dtype=np.intp)))
        a, b = self.real_slice
        self.real_names = [layout.per_kind["r"][j][1].name for j in range(a, b)]
        into: dict = {}
        for c in inputs:
            sv = inst.variables[c.dst_variable]
            kind, j = layout.source(c)
            discrete = sv.variability != "continuous" or transfer_type(sv) != "Real"
            into.setdefault((self._method(sv, "set"), kind, discrete), []).append((sv, j))
        self._setters = []
        for (fn, kind, discrete), entries in into.items():
            vrs, _, picks = _gather([sv for sv, _ in entries])
            full = [v for vr in vrs for v in _array_starts(next(sv for sv, _ in entries
                                                                 if sv.valueReference == vr))]
            self._setters.append((fn, vrs, layout.buffer[kind],
                                  np.array([j for _, j in entries], dtype=np.intp), discrete,
                                  [None], picks, full))
        self.getters = [(self._get_outputs, ())]
        self.setters = [(None, None, None, self._set_inputs, ())] if self._setters else []

    def _get_outputs(self) -> int:
        for fn, vrs, n, picks, array, js in self._getters:
            if picks is None:
                array[js] = fn(vrs)
            else:
                array[js] = np.asarray(fn(vrs, n))[picks]
        return 0

    def _set_inputs(self) -> int:
        for fn, vrs, buffer, js, discrete, last, picks, full in self._setters:
            vals = buffer.take(js).tolist()
            if vals != last[0]:
                if picks is None:
                    fn(vrs, vals)
                else:   # whole arrays: the connected elements over the others' start values
                    for p, v in zip(picks, vals):
                        full[p] = v
                    fn(vrs, full)
                last[0] = vals
        return 0

    def set_inputs(self) -> None:
        self._set_inputs()

    def get_outputs(self) -> None:
        self._get_outputs()

    def exit_initialization(self) -> None:
        self.slave.exitInitializationMode()

    def stop(self, what: str, t: float, terminated: bool = False) -> StopRun:
        self.current[1] = what
        return StopRun(f"{what} at t = {t:.9g} s", terminated, t)


class CoSimulation3Adapter(GenericAdapter):
    """An FMI 3.0 co-simulation instance: instantiated with ``eventModeUsed = false`` and
    ``earlyReturnAllowed = false``, so the FMU handles its events inside the step (FMI 3.0
    section 4.2: allowed, and what an FMU with ``hasEventMode`` does then) and steps to the end
    of every step; terminateSimulation ends the run with its rows, and an early return anyway
    (which FMI 3.0 does not allow then) stops it with one line naming the FMU."""

    def instantiate_options(self) -> dict:
        return {"eventModeUsed": False, "earlyReturnAllowed": False}

    def do_step_function(self):
        do_step = self.slave.doStep

        def step(comp, t, h, flag) -> int:
            _, terminate, early, last = do_step(t, h)
            if terminate:
                raise self.stop("the FMU asked to terminate the simulation (fmi3DoStep)", last, terminated=True)
            if early:
                self.current[1] = "fmi3DoStep"
                raise StopRun(f"{self.inst.fmu.name}: fmi3DoStep from t = {t:.9g} s to "
                              f"{t + h:.9g} s returned early at {last:.9g} s although the master "
                              f"instantiated it with earlyReturnAllowed = false (early returns "
                              f"are not run); report it to the FMU's exporter", False, last)
            return 0

        return _deferred(step)


class ModelExchangeAdapter(GenericAdapter):
    """An FMI 2.0 or 3.0 Model Exchange instance, integrated by the master (module docstring)."""

    def setup(self, inst, current, t_start: float, t_stop: float) -> None:
        super().setup(inst, current, t_start, t_stop)
        self.settings = inst.solver
        self.next_event: float | None = None
        self.continuous = False

    def _set_inputs(self) -> int:
        if not self.continuous:
            return super()._set_inputs()
        self._pending = True   # applied at the start of the step (module docstring)
        return 0

    def _apply_inputs(self, t: float) -> None:
        changed_discrete = changed = False
        for fn, vrs, buffer, js, discrete, last, *_ in self._setters:
            vals = buffer.take(js).tolist()
            if vals != last[0]:
                changed = True
                changed_discrete |= discrete
        if changed_discrete:
            self.slave.enterEventMode()
            self.continuous = False
        GenericAdapter._set_inputs(self)
        if changed_discrete:
            self._event_iteration(t, entered=True)
        elif changed:
            self.integrator.reset(t)   # the right-hand side jumped

    def exit_initialization(self) -> None:
        from .solvers import ModelCalls, make_integrator

        md, slave = self.inst.model_description, self.slave
        slave.exitInitializationMode()
        nx, nz = md.numberOfContinuousStates, md.numberOfEventIndicators
        self.calls = ModelCalls(slave, self.fmi3, nx, nz)
        self.needs_completed = bool(md.modelExchange.needsCompletedIntegratorStep)
        self._event_iteration(self.t_start, entered=True, reset=False)
        self._pending = False
        self._make = lambda t, h: make_integrator(self.calls, self.settings, t, h)
        self.integrator = None   # made at the first step, which gives the macro step

    def _event_iteration(self, t: float, entered: bool = False, reset: bool = True) -> None:
        slave = self.slave
        if not entered:
            slave.enterEventMode()
        update = slave.updateDiscreteStates if self.fmi3 else slave.newDiscreteStates
        for _ in range(self.settings.max_event_iterations):
            needed, terminate, _, _, defined, next_time = update()
            if terminate:
                raise self.stop("the FMU asked to terminate the simulation (event iteration)", t, terminated=True)
            if not needed:
                break
        else:
            raise self.stop(f"the event iteration did not converge in "
                            f"{self.settings.max_event_iterations} iterations (solver "
                            f"max_event_iterations)", t)
        self.next_event = next_time if defined else None
        slave.enterContinuousTimeMode()
        self.continuous = True
        if reset and self.integrator is not None:
            self.integrator.reset(t)

    def do_step_function(self):
        return _deferred(self._do_step)

    def _do_step(self, comp, t: float, h: float, flag) -> int:
        t_end = t + h
        eps = 1e-12 * max(1.0, abs(t_end))
        if self.integrator is None:
            self.integrator = self._make(t, h)
        if self._pending:
            self._pending = False
            self._apply_inputs(t)
        integrator, slave = self.integrator, self.slave
        for _ in range(1_000_000):
            if t >= t_end - eps:
                return 0
            t_next, time_event = t_end, False
            ne = self.next_event
            if ne is not None and ne <= t_end + eps:
                t_next, time_event = (ne, True) if ne < t_end - eps else (t_end, True)
            state_event, t_reached = integrator.step(t, t_next)
            if not state_event or abs(t_reached - t_next) <= eps:
                t_reached = t_next if not state_event else t_reached
            else:
                time_event = False
            slave.setTime(t_reached)
            step_event = False
            if self.needs_completed:
                step_event, terminate = slave.completedIntegratorStep()
                if terminate:
                    raise self.stop("the FMU asked to terminate the simulation "
                                    "(completedIntegratorStep)", t_reached, terminated=True)
            if state_event or time_event or step_event:
                self._event_iteration(t_reached)
            t = t_reached
        raise self.stop("more than a million events or integrator steps in one macro step", t)


__all__ = ["StopRun", "adapter_class", "GenericAdapter", "CoSimulation3Adapter",
           "ModelExchangeAdapter", "fmu_key", "KIND_OF_TYPE"]
