"""``wmr-cosim sweep``: run a study on Dask (:mod:`wmr_cosim.sweep`, imported when it runs).

Ctrl-C (SIGINT) and SIGTERM (``kill``, a batch system's time limit) stop a study the same way,
once the run in progress has finished (a run in this process at once, between two steps; a
second signal stops at once): the finished runs stay in the table, one line says ``interrupted; finished runs are in TABLE
(rerun to resume)``. The exit status is 130 after SIGINT and 143 after SIGTERM (128 + the
signal's number, the shell's convention), so a script or batch system can tell a user's Ctrl-C
from its own stop.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from wmr_cosim import __version__

from .common import add_debug, add_fmus


def register(sub) -> None:
    """Add ``sweep`` to the subparsers ``sub``."""
    sw = sub.add_parser("sweep", help="run a study (parameter sweep / Monte Carlo) on Dask")
    sw.add_argument("study", type=Path, metavar="STUDY.toml", help="the study file (what to vary, which systems, metrics)")
    sw.add_argument("--workers", type=_count, default=None, metavar="N",
                    help="LocalCluster worker processes (default: CPU count; 0: in this process)")
    sw.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                    help=f"use an existing Dask cluster (its workers need only this wmr-cosim's wheel, "
                         f"`pip install wmr_cosim-{__version__}-py3-none-any.whl`, on the same Python; "
                         f"docs/sweeps.md: Running on a cluster)")
    add_fmus(sw)
    sw.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    add_debug(sw)
    sw.set_defaults(handler=_cmd_sweep)


class _Stop:
    """SIGINT and SIGTERM during a study: the first one is noted and stops the study when the
    run in progress has finished and is in the table (:meth:`after_run`, run_study's
    ``on_result``), since an interrupt raised inside an FMU's Python code (a reset between two
    runs, say) would fail that run instead; a run stepping in this process is told at once
    through its own SIGINT handler and ends between two steps. A second signal interrupts at
    once."""

    def __init__(self):
        self.signum: int | None = None
        self.old: dict[int, object] = {}

    def install(self) -> "_Stop":
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self.old[signum] = signal.signal(signum, self._on_signal)
        return self

    def restore(self) -> None:
        for signum, handler in self.old.items():
            signal.signal(signum, handler)

    def _on_signal(self, signum, frame):
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum
        on_int = signal.getsignal(signal.SIGINT)
        if signum == signal.SIGTERM and callable(on_int) and on_int != self._on_signal:
            on_int(signal.SIGINT, frame)   # a run's handler: it stops between two steps

    def after_run(self, row, n_done, client) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt

    @property
    def status(self) -> int:
        """130 after SIGINT, 143 after SIGTERM (128 + the signal's number)."""
        return 128 + int(self.signum if self.signum is not None else signal.SIGINT)


def _count(text: str) -> int:
    """A number of workers for argparse: >= 0."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"{n}: give 0 (in this process) or more workers")
    return n


def _cmd_sweep(args) -> int:
    from wmr_cosim.sweep import load_study, run_study

    study = load_study(args.study, fmu_dirs=args.fmus)
    stop = _Stop().install()
    try:
        res = run_study(study, workers=args.workers, scheduler=args.scheduler,
                        progress=False if args.quiet else None, on_result=stop.after_run)
    except KeyboardInterrupt:
        print(f"wmr-cosim: interrupted; finished runs are in {study.output} (rerun to resume)",
              file=sys.stderr)
        return stop.status
    finally:
        stop.restore()
    failed = sum(r.get("status") != "ok" for r in res.rows)   # this time and before
    if not args.quiet:
        print(f"{len(res.rows)} runs ({res.executed} now, {res.skipped} from before, "
              f"{res.failed} failed now) in {res.wall_time:.1f} s", file=sys.stderr)
    print(res.table)
    if res.figure:
        print(res.figure)
    if failed:
        first = next(r for r in res.rows if r.get("status") != "ok")
        print(f"wmr-cosim: error: {study.path}: {failed} of {len(res.rows)} runs failed (see the status and "
              f"message columns of {res.table}); the first: {first.get('message', '')[:300]}", file=sys.stderr)
        return 1
    return 0
