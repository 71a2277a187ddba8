"""Errors and warnings the master reports to its user.

:class:`UserError` and :class:`SystemWarning` are defined in :mod:`wmr_cosim.errors` (the lowest
layer, so that :mod:`wmr_cosim.fmi` raises the same class) and re-exported here; this module adds
:class:`SimulationError` and the messages of a failed run.  A user error's message is one line
that names the system file, the instance and the variable where they apply, and says what to do;
the CLI prints it without a traceback and exits with status 2.
"""
from __future__ import annotations

import errno as _errno

from wmr_cosim.errors import SystemWarning, UserError

__all__ = ["UserError", "SystemWarning", "SimulationError", "nonfinite_output", "fmu_call_failed",
           "fmu_call_raised", "instantiate_failed", "os_error"]


class SimulationError(UserError):
    """An FMU failed during a run (error status, exception, NaN/inf output) or the run
    was interrupted.  The results up to the last completed step are on disk.

    Attributes
    ----------
    instance : str or None
        The failing instance.
    time : float
        Simulation time [s] of the step that failed.
    variable : str or None
        The offending variable, when one is known (NaN/inf outputs).
    results_path : pathlib.Path or None
        The CSV holding every step completed before the failure.
    """

    def __init__(self, message: str, *, instance=None, time=float("nan"), variable=None,
                 results_path=None):
        super().__init__(message)
        self.instance = instance
        self.time = time
        self.variable = variable
        self.results_path = results_path


# ---------------------------------------------------------------------------------------
# The messages of a failed run, in one place. ``ex`` is the run's execution: its system
# file, its stats (how far the run got) and its recorder (where the results so far are).

_STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]


def _kept(ex) -> str:
    return f"the run stopped, results up to t = {ex.stats.t_end:.9g} s are in {ex.recorder.path}"


def nonfinite_output(ex, instance: str, variable: str, value: float, when: float,
                     cause: str = "") -> SimulationError:
    """A NaN/inf output; ``cause``: what the FMU logged as an error before (then the real reason)."""
    if cause:
        return SimulationError(
            f"{ex.system.path}: instance '{instance}': the FMU reported: {cause[:300]} (so its output "
            f"'{variable}' is {value} at t = {when:.9g} s); {_kept(ex)}",
            instance=instance, time=when, variable=variable, results_path=ex.recorder.path)
    return SimulationError(
        f"{ex.system.path}: instance '{instance}', variable '{variable}': output is {value} at "
        f"t = {when:.9g} s; {_kept(ex)}; check the block's parameters and inputs before that time",
        instance=instance, time=when, variable=variable, results_path=ex.recorder.path)


def fmu_call_failed(ex, instance: str, call: str, status: int, t: float, detail: str) -> SimulationError:
    return SimulationError(
        f"{ex.system.path}: instance '{instance}': {call.replace('Xxx', 'Real')} returned "
        f"{_STATUS[min(status, 5)]} "
        + (f"in the step from t = {t:.9g} s" if call.endswith("DoStep") else f"at t = {t:.9g} s")
        + (f" ({detail[:300]})" if detail else "") + f"; {_kept(ex)}",
        instance=instance, time=t, results_path=ex.recorder.path)


def fmu_call_raised(ex, instance: str, call: str, error: Exception, t: float, detail: str) -> SimulationError:
    return SimulationError(
        f"{ex.system.path}: instance '{instance}': {call.replace('Xxx', 'Real')} failed in the "
        f"master with {type(error).__name__}: {' '.join(str(error).split())} at t = {t:.9g} s: "
        f"the FMU returned with a Python error set (a pythonfmu slave breaking pythonfmu's "
        f"contract, e.g. get_real returning a tuple)" + (f" ({detail[:300]})" if detail else "")
        + f"; {_kept(ex)}",
        instance=instance, time=t, results_path=ex.recorder.path)


def fmu_stopped(ex, instance: str, error: Exception, detail: str) -> SimulationError:
    """An instance ended the run (:class:`wmr_cosim.master.adapters.StopRun`: terminateSimulation,
    an early return, an event iteration that does not converge)."""
    return SimulationError(
        f"{ex.system.path}: instance '{instance}': {error}" + (f" ({detail[:300]})" if detail else "")
        + f"; {_kept(ex)}", instance=instance, time=ex.t0 + ex.k * ex.h, results_path=ex.recorder.path)


def instantiate_failed(system_path, instance: str, fmu_name: str, error: Exception, detail: str,
                       t0: float) -> SimulationError:
    return SimulationError(f"{system_path}: instance '{instance}': {fmu_name} failed to "
                           f"instantiate ({error}) {detail}".rstrip()
                           + "; check the FMU with `fmpy validate`", instance=instance, time=t0)


# ---------------------------------------------------------------------------------------
# OS errors on a path: one mapping for every command (outputs that cannot be written, inputs
# that cannot be read), naming the path and saying what to do.

_OS_HINT = {
    _errno.ENOENT: "no such file or folder; check the path",
    _errno.ENOTDIR: "a part of the path is a file, not a folder; choose another path",
    _errno.EISDIR: "is a folder where a file is needed; give a file path",
    _errno.EEXIST: "exists and is not a folder; choose another path",
    _errno.EACCES: "permission denied; choose a path you may write to",
    _errno.EPERM: "operation not permitted; choose another path",
    _errno.ENOSPC: "no space left on the device; free space or choose another disk",
    _errno.EROFS: "read-only file system; choose another path",
    _errno.ENAMETOOLONG: "the name is too long; choose a shorter path",
}


def os_error(e: OSError) -> UserError:
    """A UserError for an OSError raised on a path (``e.filename``)."""
    where = e.filename if e.filename is not None else "(no path)"
    hint = _OS_HINT.get(e.errno, f"{e.strerror or type(e).__name__}; check the path")
    return UserError(f"{where}: {hint}")
