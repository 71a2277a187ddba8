"""One run of a system: :class:`Execution` owns the instances, the loop and the observers.

The parts it puts together, each in a module of its own:

- :mod:`.layout`: where every exchanged and recorded value lives;
- :mod:`.instance`: an adapter per FMU instance (instantiate or reuse, set-up, transfer calls);
- :mod:`.algorithms`: the macro step (Gauss-Seidel, Jacobi), chosen by the system file;
- :mod:`.observers`: what runs around the steps (FMU-time sampling, NaN/inf watch, results
  rows, progress bar, real-time pacing);
- :mod:`.errors`: every message of a failed run.
"""
from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import numpy as np

from .algorithms import ALGORITHMS
from .errors import fmu_call_failed, fmu_call_raised, fmu_stopped
from .adapters import StopRun, adapter_class
from .instance import Callbacks, FmuCallRaised, InstanceAdapter
from .layout import ValueLayout
from . import observers
from .observers import Observer
from .results import CsvRecorder, MemoryRecorder


class Execution:
    """Set up, step and finish one run of ``system`` (use :func:`wmr_cosim.master.engine.run`).

    Attributes the algorithms and observers use: ``system``, ``stats``, ``t0``, ``h``,
    ``n_steps``, ``algorithm``, ``layout``, ``recorder``, ``adapters`` (by name), ``ordered``
    (in stepping order, once set up), ``current`` ([instance, FMI call] in progress),
    ``realtime``, ``pacing``, ``progress``, ``block_steps``, ``timer`` and ``finiteness``
    (observers), ``pace`` (the Pacer's wait factory, None unless paced).
    """

    def __init__(self, system, stats, out_path: Path | None, realtime, progress, debug, session,
                 pacing=None):
        self.system, self.stats, self.session = system, stats, session
        if realtime is not None:   # a bad option fails here, before any file or process exists
            pacing = observers.pacing.PacingOptions.resolve(pacing)
        self.t0, self.h, self.n_steps = system.start, system.step, system.n_steps
        stats.n_steps, stats.step, stats.t_end = self.n_steps, self.h, self.t0
        self.algorithm = ALGORITHMS[system.algorithm]()
        self.order = self.algorithm.order(system)
        self.layout = ValueLayout(system)
        cols = self.layout.columns
        # Paced: the rows are always formatted by the writer process (never in the loop's slack).
        self.recorder = (MemoryRecorder(cols, self.n_steps + 1) if out_path is None else
                         CsvRecorder(out_path, cols, self.layout.units, self.n_steps + 1,
                                     background=True if realtime is not None else None))
        stats.results_path = self.recorder.path
        if session is not None:
            self.callbacks = session.callbacks
            session.log_targets.clear()
        else:
            self.callbacks = Callbacks(debug)
        self.adapters: dict[str, InstanceAdapter] = {}
        self.ordered: list[InstanceAdapter] = []
        self.current: list = [None, "set-up"]
        self.realtime, self.progress = realtime, progress
        self.pacing = pacing  # PacingOptions when paced (see observers.pacing)
        self.pace = None      # set by the Pacer: pace(wall0) -> the wait after each step
        self.block_steps = max(1, min(512, round(0.01 / self.h))) if realtime else 512
        self.k = 0            # the macro step in progress (for messages)
        self.wall0 = None     # wall clock at the first step
        self.observers: list[Observer] = [o for o in (cls.create(self) for cls in observers.OBSERVERS)
                                          if o is not None]

    # -- the run ------------------------------------------------------------------------

    def run(self):
        """Simulate; returns the results as a structured array (see :func:`engine.run`)."""
        from fmpy.fmi1 import FMICallException

        stats = self.stats
        t_setup = time.perf_counter()
        old_sigint = None
        try:
            self._open()
            self._initialize()
            stats.setup_time = time.perf_counter() - t_setup
            self.ordered = [self.adapters[n] for n in self.order]
            for o in self.observers:
                o.started()
            step = self.algorithm.prepare(self)
            old_sigint = self._catch_sigint()
            # The finiteness tests square the outputs: a huge finite value (1e200) overflows
            # there, which is not a fault (the per-value test then finds nothing) and must not
            # print numpy's RuntimeWarning.
            with np.errstate(over="ignore"):
                self._loop(step)
        except FMICallException as e:
            if not self._terminated_by_fmu(e.status):
                self._failed(e.status, self.current[1], None)
        except FmuCallRaised as e:
            if not self._terminated_by_fmu(None, e.error):
                self._failed(None, e.call, e.error)
        except StopRun as e:   # from an instance's set-up or initialization (event iteration)
            if not self._terminated_by_fmu(None, e):
                self._failed(None, self.current[1], e)
        except KeyboardInterrupt:
            stats.stopped_by = "interrupt"
            self.finiteness.explain_failure(self._t(), interrupted=True)   # a NaN first is the better report
            raise
        finally:
            if old_sigint is not None:
                signal.signal(signal.SIGINT, old_sigint)
            self._finish()
        return self.recorder.structured()

    def _t(self) -> float:
        return self.t0 + self.k * self.h

    def _open(self) -> None:
        """Instantiate (or reuse) and set up every instance, then build its transfer calls."""
        system = self.system
        t_stop = self.t0 + self.n_steps * self.h
        for n, inst in system.instances.items():
            # The adapter of the instance's kind (FMI 2.0 co-simulation: InstanceAdapter).
            self.adapters[n] = adapter_class(inst).open(inst, system.path, self.callbacks,
                                                        self.session, self.current, self.t0, t_stop)
        for n, inst in system.instances.items():
            self.adapters[n].bind(inst, system.inputs_of(n), self.layout)

    def _initialize(self) -> None:
        """The initial exchange, exitInitializationMode, and the row at t0."""
        # In execution order, whatever order the algorithm steps in (Jacobi with "newest": the
        # file's): each instance sees the outputs of the ones before it (start values of those
        # after it), so a chain of direct feedthroughs is consistent in the row at t0.
        current, adapters, order = self.current, self.adapters, self.system.execution_order()
        # (Connections read at t_k take the held copy: refreshed before each transfer here,
        # so every instance sees the newest values, as in the rows recorded at t0.)
        hold = self.layout.hold
        for n in order:
            current[:] = [n, "initial exchange"]
            hold()
            adapters[n].set_inputs()
            adapters[n].get_outputs()
        for n in adapters:
            current[:] = [n, "fmi2ExitInitializationMode"]
            adapters[n].exit_initialization()
        # Outputs may change when initialization ends (an FMU that computes them from its
        # parameters then), so exchange once more: the row recorded at t0 and the inputs of
        # the first step are then consistent.
        for n in order:
            current[:] = [n, "reading outputs after initialization"]
            adapters[n].get_outputs()
        for n in order:
            current[:] = [n, "exchange after initialization"]
            hold()
            adapters[n].set_inputs()
            adapters[n].get_outputs()
            self.finiteness.check_instance(adapters[n], self.t0)
        layout, rec = self.layout, self.recorder
        row = rec.data[0]
        row[0] = self.t0
        row[layout.rec_cols] = layout.values["r"][layout.rec_take]
        for col, kind, j in layout.rec_other:
            row[col] = layout.values[kind][j]
        rec.rows = 1
        rec.flush()

    def _catch_sigint(self):
        """Ctrl-C would raise KeyboardInterrupt inside an FMU's Python code, which pythonfmu
        turns into a fatal error. So the first Ctrl-C only sets a flag that stops the run
        between two macro steps; a second one interrupts at once."""
        self.stop_flag = stop_flag = [False]
        if threading.current_thread() is not threading.main_thread():
            return None

        def on_sigint(signum, frame):
            if stop_flag[0]:
                raise KeyboardInterrupt
            stop_flag[0] = True

        return signal.signal(signal.SIGINT, on_sigint)

    def _loop(self, step) -> None:
        stats = self.stats
        per_step = [o.on_step for o in self.observers if o.on_step is not None]
        per_block = [o.block for o in self.observers if type(o).block is not Observer.block]
        every = self.block_steps
        stop_flag = getattr(self, "stop_flag", [False])
        perf = time.perf_counter
        t_rec = 0.0
        k = 0
        self.wall0 = wall0 = perf()
        # A paced run waits for the next release last, so the block work is done in the
        # step's slack, not at the start of the next step.
        pace = self.pace(wall0) if self.pace is not None else None
        try:
            for k in range(self.n_steps):
                if stop_flag[0]:
                    raise KeyboardInterrupt
                step(k)
                for hook in per_step:
                    hook(k)
                if (k + 1) % every == 0:
                    tr = perf()
                    for hook in per_block:
                        hook(k + 2)
                    t_rec += perf() - tr
                if pace is not None:
                    pace(k)
            stats.loop_time = perf() - wall0
            for hook in per_block:
                hook(self.recorder.rows, final=True)
        finally:
            self.k = k
            stats.record_time = t_rec

    def _terminated_by_fmu(self, status: int | None, error: Exception | None = None) -> bool:
        """True (and the run ends as "terminated", its rows kept) if the instance in progress
        asked to end the simulation: terminateSimulation (:class:`~.adapters.StopRun`), or an
        FMI 2.0 co-simulation doStep that returned discard with fmi2Terminated set."""
        name = self.current[0]
        adapter = self.adapters.get(name)
        if isinstance(error, StopRun):
            if not error.terminated:
                return False
            what = str(error)
        elif status == 2 and adapter is not None and self.current[1] == "fmi2DoStep":
            from fmpy.fmi2 import fmi2Terminated

            from .instance import in_this_interpreter

            # pythonfmu 0.7.0 sets fmi2Terminated after every discard (a NaN input, a lost
            # hardware link): there a discard is a failure, never a request to end the run.
            if in_this_interpreter(self.system.instances[name].model_description):
                return False
            try:
                if not adapter.slave.getBooleanStatus(fmi2Terminated):
                    return False
            except Exception:  # an FMU without fmi2GetBooleanStatus: a plain discard
                return False
            what = f"the FMU asked to terminate the simulation (fmi2DoStep, fmi2Terminated) at t = {self._t():.9g} s"
        else:
            return False
        self.stats.stopped_by = "terminated"
        self.stats.terminated = f"instance '{name}': {what}"
        return True

    def _failed(self, status: int | None, call: str, error: Exception | None) -> None:
        """Report a failed FMI call (``status``) or a Python error out of one (``error``);
        a NaN/inf output that explains it is reported instead."""
        self.stats.stopped_by = "error"
        t = self._t()
        self.finiteness.explain_failure(t)
        name = self.current[0]
        adapter = self.adapters.get(name)
        if adapter is not None and status is not None and status >= 4:
            adapter.fatal = True
        detail = adapter.last_log() if adapter is not None else ""
        if isinstance(error, StopRun):
            raise fmu_stopped(self, name, error, detail) from None
        if error is None:
            raise fmu_call_failed(self, name, call, status, t, detail) from None
        raise fmu_call_raised(self, name, call, error, t, detail) from None

    def _finish(self) -> None:
        stats = self.stats
        if self.wall0 is not None and stats.loop_time == 0.0:
            stats.loop_time = time.perf_counter() - self.wall0
        # Every observer undoes what it changed (the pacer: the thread's real-time priority), also
        # when one before it fails or a second Ctrl-C lands here; the first error is raised after
        # the results are closed.
        pending = None
        for o in self.observers:
            try:
                o.finished()
            except BaseException as e:
                pending = pending or e
        t_fin = time.perf_counter()
        try:
            self.recorder.close()
        finally:
            if self.session is not None:
                ok = stats.stopped_by is None and self.wall0 is not None and stats.steps == self.n_steps
                self.session.give_back(self.adapters, ok=ok)
            else:
                for adapter in self.adapters.values():
                    adapter.free()
            stats.finish_time = time.perf_counter() - t_fin
        if pending is not None:
            raise pending
