"""The errors and warnings every layer reports to the user (this module imports nothing of ours).

A :class:`UserError` is a problem the user can fix (a wrong system file, a failing FMU,
a bad command-line value).  Its message is one line that names the file, the instance
and the variable where they apply, and says what to do; the CLI prints it without a
traceback and exits with status 2.  It lives here, below :mod:`wmr_cosim.fmi` and
:mod:`wmr_cosim.master`, so that the FMU reader can raise the very class the master
raises (:mod:`wmr_cosim.master.errors` re-exports it).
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


class SystemWarning(UserWarning):
    """A system-file problem that does not stop a run (e.g. an unconnected input)."""
