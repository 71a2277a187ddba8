"""``wmr-cosim paper``: reproduce the paper (:mod:`wmr_cosim.paper`, imported when it runs)."""
from __future__ import annotations

from pathlib import Path

from .common import add_debug


def register(sub) -> None:
    """Add ``paper`` to the subparsers ``sub``."""
    pa = sub.add_parser("paper", help="reproduce the paper: Table 1, Figures 5-8, report")
    pa.add_argument("--out", type=Path, default=Path("results/paper"), metavar="DIR",
                    help="folder for the report, Table 1, the figures, the run CSVs (runs/) and the FMUs "
                         "(fmus/) (default results/paper under the current folder)")
    pa.add_argument("--quick", action="store_true", help="8 s runs instead of 20 s (for tests)")
    pa.add_argument("--quiet", action="store_true", help="no progress display")
    add_debug(pa)
    pa.set_defaults(handler=_cmd_paper)


def _cmd_paper(args) -> int:
    from wmr_cosim.paper import main_paper

    for p in main_paper(args.out, quick=args.quick, progress=False if args.quiet else None):
        print(p)
    return 0
