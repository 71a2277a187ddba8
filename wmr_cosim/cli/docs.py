"""``wmr-cosim docs [PAGE]``: the documentation shipped in the wheel (``wmr_cosim.docs``), so
that the pages ``--help`` and error messages name (docs/hil.md, ...) are there without a checkout."""
from __future__ import annotations

import argparse

from .common import add_debug


def register(sub) -> None:
    """Add ``docs`` to the subparsers ``sub``."""
    d = sub.add_parser("docs", help="list the documentation pages, or print where one is installed",
                       epilog="examples:\n  wmr-cosim docs\n  wmr-cosim docs hil\n"
                              "  wmr-cosim docs hil --show | less")
    d.formatter_class = argparse.RawDescriptionHelpFormatter
    d.add_argument("page", nargs="?", metavar="PAGE",
                   help="a page's name, e.g. hil for docs/hil.md (default: list every page)")
    d.add_argument("--show", action="store_true", help="print the page's text instead of its path")
    add_debug(d)
    d.set_defaults(handler=_cmd_docs)


def _title(path) -> str:
    first = path.read_text(encoding="utf-8").lstrip().split("\n", 1)[0]
    return first.lstrip("# ").strip()


def _cmd_docs(args) -> int:
    from wmr_cosim.master.examples import shipped_doc, shipped_files

    if args.page is None:
        for path in shipped_files("docs"):
            print(f"{path.stem:<14} {_title(path)}\n{'':<14} {path}")
        return 0
    path = shipped_doc(args.page)
    print(path.read_text(encoding="utf-8") if args.show else path, end="" if args.show else "\n")
    return 0
