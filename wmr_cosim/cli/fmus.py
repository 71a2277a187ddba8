"""``wmr-cosim build``, ``examples`` and ``host-env``: the FMUs, the shipped examples, and what a
non-Python FMI host needs to load them. The modules behind them are imported when they run."""
from __future__ import annotations

import sys
from pathlib import Path

from .common import add_debug


def register(sub) -> None:
    """Add ``build``, ``examples`` and ``host-env`` to the subparsers ``sub``."""
    b = sub.add_parser("build", help="build the project's FMUs")
    b.add_argument("--out", type=Path, default=Path("build/fmus"), metavar="DIR",
                   help="output folder (default build/fmus under the current folder)")
    add_debug(b)
    b.set_defaults(handler=_cmd_build)

    ex = sub.add_parser("examples", help="copy the shipped systems and studies into a folder and "
                        "build their FMUs there")
    ex.add_argument("dir", type=Path, metavar="DIR", help="the folder to copy systems/, studies/ and build/fmus/ into")
    ex.add_argument("--no-build", action="store_true", help="copy only; build later with "
                    "`wmr-cosim build --out DIR/build/fmus`")
    ex.add_argument("--force", action="store_true", help="overwrite files that exist")
    add_debug(ex)
    ex.set_defaults(handler=_cmd_examples)

    h = sub.add_parser("host-env", help="print the environment a non-Python FMI host needs")
    add_debug(h)
    h.set_defaults(handler=_cmd_host_env)


def _cmd_build(args) -> int:
    from wmr_cosim.fmus.build import build_all

    for p in build_all(args.out):
        print(p)
    return 0


def _cmd_examples(args) -> int:
    from wmr_cosim.master.examples import copy_examples

    for p in copy_examples(args.dir, force=args.force, build=not args.no_build):
        print(p)
    print(f"next: wmr-cosim run {args.dir / 'systems' / 'iafc_circle.toml'}", file=sys.stderr)
    return 0


def _cmd_host_env(args) -> int:
    from wmr_cosim.hosts.env import host_env_lines

    for line in host_env_lines():
        print(line)
    return 0
