"""The stepping engine: runs a validated :class:`wmr_cosim.master.system.System` over fmpy's FMU2Slave.

:func:`run` is the entry point; the work is done by parts that each live in a module of
their own (see :mod:`wmr_cosim.master.execution` for the list). What they do together:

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
* Each macro step is one call of the system's algorithm (:mod:`.algorithms`):
  Gauss-Seidel (default) steps the instances in :meth:`System.execution_order` on the
  newest outputs, Jacobi steps all on the outputs at ``t_k``.
* Decimation ``n``: the instance steps only when ``k % n == 0``, from ``t_k`` with step
  ``n*h`` (shortened to end exactly at the stop time).  As in libcosim, the outputs of
  that step (the FMU's values at ``t_{k+n}``) are visible to the others and recorded
  from ``t_{k+1}`` on and hold until its next step: a zero-order hold, which is what a
  sampled controller does; a decimated plant's outputs run up to ``(n-1)*h`` ahead.
* After every macro step the observers run (:mod:`.observers`): the recorded variables are
  appended to the results, outputs are checked for NaN/inf, the wall clock is paced.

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
re-raises :class:`KeyboardInterrupt`.  In both cases every completed step is on disk, in
``NAME.partial.csv`` beside the CSV, and the CSV itself (the last finished run's) is left as it
was: a run writes its rows to ``NAME.partial.csv`` and renames it to ``NAME.csv`` only when it
has finished (:mod:`wmr_cosim.master.results`, "Where a run's rows go").
When every real value is recorded, NaN/inf is looked for in the recorded rows a block
(up to 512 steps) at a time, before the block is written: the report and the rows on disk
are those of a per-step test, but a block that accepts a NaN input silently may have
stepped on with it until the end of the block (ours refuse it at once).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .errors import UserError
from .execution import Execution
from .instance import remove_extracted as _remove_extracted  # noqa: F401  (used by wmr_cosim.sweep)
from .observers.timing import TIMING_STRIDE  # noqa: F401  (part of this module's interface)
from .results import write_mat
from .session import Session
from .stats import RunStats

__all__ = ["run", "RunStats", "Session", "TIMING_STRIDE"]


def run(system, *, stop_time: float | None = None, step: float | None = None,
        start_time: float | None = None, values: dict[str, Any] | None = None,
        out: str | Path | None = None, mat: bool | str | Path = False,
        realtime: float | None = None, pacing=None, progress: bool | None = None,
        debug: bool = False, session: Session | None = None,
        output_interval: float | None = None) -> np.ndarray:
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
        (1.0 is real time); lateness percentiles and overruns are in :attr:`System.stats`
        (``stats.pacing``).
    pacing : PacingOptions or dict, optional
        How a paced run keeps its deadlines: spin margin, SCHED_FIFO priority, CPU, garbage
        collector (:class:`wmr_cosim.master.observers.pacing.PacingOptions`; a dict sets some
        fields); default from the ``WMR_COSIM_RT_*`` environment variables.
    progress : bool, optional
        Show a tqdm progress bar (after 1 s); default: only if stderr is a terminal.
    debug : bool
        Print every FMU log message to stderr.
    session : Session, optional
        Reuse the FMU instances this session kept from its earlier runs (reset and
        re-initialized instead of instantiated) and keep them for the next run; see
        :class:`Session`.  Without it every instance is instantiated and freed here.

    output_interval : float, optional
        The CSV gets the rows at t0 + j * output_interval only (a multiple of the step,
        :func:`output_every`); the returned results keep every step.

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
        every = 1 if output_interval is None else output_every(system_run, output_interval)
        ex = Execution(system_run, stats, out_path, realtime, progress,
                       session.debug if session is not None else debug, session, pacing=pacing)
        ex.recorder.every = every
        results = ex.run()
        if out_path is not None:   # finished: NAME.partial.csv becomes NAME.csv (results.py)
            stats.results_path = ex.recorder.commit()
    finally:
        system_run.stats = stats
    if mat:
        mat_path = out_path.with_suffix(".mat") if mat is True else Path(mat)
        write_mat(mat_path, results, dict(zip(ex.layout.columns, ex.layout.units)))
    return results


def output_every(system, interval: float) -> int:
    """The number of steps in ``interval`` [s], a whole multiple of the system's step, else a
    one-line :class:`UserError`."""
    h = system.step
    ratio = float(interval) / h if math.isfinite(float(interval)) else math.nan
    n = round(ratio) if math.isfinite(ratio) else 0
    if n < 1 or abs(ratio - n) > 1e-9 * n:
        low = max(1, math.floor(ratio)) if math.isfinite(ratio) else 1
        raise UserError(f"{system.path}: --output-interval {interval:g} s is not a whole multiple of the "
                        f"step {h:g} s; give k times the step, e.g. {low * h:g} or {(low + 1) * h:g}")
    return n
