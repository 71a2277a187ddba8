"""Ending a process that ran pythonfmu FMUs without running their C++ exit code.

pythonfmu 0.7.0's export library releases its static ``std::shared_ptr<PyState>`` twice when
a process exits: once in the object's static destructor, once more in the library's
``__attribute__((destructor))`` function (``docs/interop.md``, "Aborts at exit"). The second
release writes into freed memory, and the process may then abort ("free(): corrupted unsorted
chunks", exit status 134) after its work is done. Our FMUs defuse this themselves (their slave
script registers the library's reset as an exit handler, ``fmus/build.py``), but other
pythonfmu FMUs do not, so our own commands leave with :func:`os._exit` once everything that
must happen at exit has happened: non-daemon threads joined, ``atexit`` handlers run (they
remove the extracted FMUs and temporary folders, stop multiprocessing children, flush
logging), stdout and stderr flushed, Python's and the C library's buffers. The C library's exit handlers and static destructors,
where the fault lives, are then never run.

What is skipped: interpreter finalisation (objects still alive are not destroyed, so a file
object that is never closed is not flushed; ours are all closed) and C-level exit handlers.
"""
from __future__ import annotations

import atexit
import os
import sys
import threading
import traceback
from typing import Callable, NoReturn

__all__ = ["exit_process", "run_then_exit"]

#: Exit status of a process whose stdout could not be flushed at exit (as CPython's).
STATUS_FLUSH_FAILED = 120


def exit_process(status: int) -> NoReturn:
    """Do what Python's shutdown would do for a finished program, then ``os._exit(status)``.

    Non-daemon threads are joined (``threading._shutdown``, as the interpreter does), the
    ``atexit`` handlers run (an exception in one is printed and the others still run), and
    stdout/stderr are flushed; if stdout cannot be flushed (e.g. a closed pipe) and ``status``
    is 0, the status becomes 120, as with a normal interpreter exit.
    """
    try:
        shutdown = getattr(threading, "_shutdown", None)
        if shutdown is not None:
            shutdown()
        atexit._run_exitfuncs()
    except BaseException:  # e.g. Ctrl-C while joining a thread: report, still leave
        traceback.print_exc()
        status = status or 1
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):
            if stream is sys.stdout and status == 0:
                status = STATUS_FLUSH_FAILED
    _flush_c_stdio()
    os._exit(status)


def _flush_c_stdio() -> None:
    """``fflush(NULL)``: what native code (an FMU, a host library) printed through C stdio and
    is still in its buffers (stdout is fully buffered on a pipe) would be lost by os._exit."""
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except Exception:
        pass


def run_then_exit(main: Callable[[], int | None]) -> NoReturn:
    """Call ``main()`` as a program's entry point would and leave through :func:`exit_process`.

    The status is what ``sys.exit(main())`` would give: ``main``'s return value (None is 0),
    the code of a :class:`SystemExit` (a message is printed to stderr, status 1), 130 after an
    uncaught :class:`KeyboardInterrupt` and 1 after any other exception, whose traceback is
    printed through :data:`sys.excepthook`.
    """
    try:
        status = _status(main())
    except SystemExit as e:
        status = _status(e.code)
    except KeyboardInterrupt:
        sys.excepthook(*sys.exc_info())
        status = 130
    except BaseException:
        sys.excepthook(*sys.exc_info())
        status = 1
    exit_process(status)


def _status(code) -> int:
    if code is None:
        return 0
    if isinstance(code, int):
        return code & 0xFF
    print(code, file=sys.stderr)
    return 1
