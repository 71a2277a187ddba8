"""Errors and warnings the master reports to its user.

A :class:`UserError` is a problem the user can fix (a wrong system file, a failing FMU,
a bad command-line value).  Its message is one line that names the system file, the
instance and the variable where they apply, and says what to do; the CLI prints it
without a traceback and exits with status 2.
"""
from __future__ import annotations


class UserError(Exception):
    """A problem in the user's input or model, reported as a single line."""

    def __init__(self, message: str):
        # A message is printed as one line on stderr; fold anything multi-line.
        super().__init__(" ".join(str(message).split("\n")))

    @property
    def message(self) -> str:
        return str(self)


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


class SystemWarning(UserWarning):
    """A system-file problem that does not stop a run (e.g. an unconnected input)."""
