"""``wmr-cosim sweep``: run a study on Dask (:mod:`wmr_cosim.sweep`, imported when it runs)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wmr_cosim import __version__

from .common import add_debug, add_fmus


def register(sub) -> None:
    """Add ``sweep`` to the subparsers ``sub``."""
    sw = sub.add_parser("sweep", help="run a study (parameter sweep / Monte Carlo) on Dask")
    sw.add_argument("study", type=Path, metavar="STUDY.toml")
    sw.add_argument("--workers", type=_count, default=None, metavar="N",
                    help="LocalCluster worker processes (default: CPU count; 0: in this process)")
    sw.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                    help=f"use an existing Dask cluster (its workers need only `pip install "
                         f"wmr-cosim=={__version__}` on the same Python; README: Running on a cluster)")
    add_fmus(sw)
    sw.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    add_debug(sw)
    sw.set_defaults(handler=_cmd_sweep)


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
    try:
        res = run_study(study, workers=args.workers, scheduler=args.scheduler,
                        progress=False if args.quiet else None)
    except KeyboardInterrupt:
        print(f"wmr-cosim: interrupted; finished runs are in {study.output} (rerun to resume)",
              file=sys.stderr)
        return 130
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
