"""``wmr-cosim build``, ``examples`` and ``host-env``: the FMUs, the shipped examples, and what a
non-Python FMI host needs to load them. The modules behind them are imported when they run."""
from __future__ import annotations

import sys
from pathlib import Path

from .common import add_debug


def register(sub) -> None:
    """Add ``build``, ``examples`` and ``host-env`` to the subparsers ``sub``."""
    b = sub.add_parser("build", help="build the project's FMUs")
    b.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default build/fmus under the current folder, build/fmus3 "
                        "with --fmi-version 3)")
    b.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, metavar="{2,3}",
                   help="build FMI 2.0 (pythonfmu, the default) or FMI 3.0 (pythonfmu3) "
                        "co-simulation FMUs of the same blocks")
    add_debug(b)
    b.set_defaults(handler=_cmd_build)

    ex = sub.add_parser("examples", help="copy the shipped systems and studies into a folder and "
                        "build their FMUs there")
    ex.add_argument("dir", type=Path, metavar="DIR", help="the folder to copy systems/, studies/ and build/fmus/ into")
    ex.add_argument("--no-build", action="store_true", help="copy only; build later with "
                    "`wmr-cosim build --out DIR/build/fmus` (with --fmi-version 3: "
                    "`wmr-cosim build --fmi-version 3 --out DIR/build/fmus3`)")
    ex.add_argument("--force", action="store_true", help="overwrite files that exist")
    ex.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, metavar="{2,3}",
                    help="build FMI 2.0 FMUs into DIR/build/fmus (the default), or FMI 3.0 ones "
                         "(pythonfmu3) into DIR/build/fmus3, where the copied systems then point")
    add_debug(ex)
    ex.set_defaults(handler=_cmd_examples)

    h = sub.add_parser("host-env", help="print the environment a non-Python FMI host needs")
    add_debug(h)
    h.set_defaults(handler=_cmd_host_env)


def _require_pythonfmu3(command: str) -> None:
    import importlib.util

    from wmr_cosim.errors import UserError

    if importlib.util.find_spec("pythonfmu3") is None:
        raise UserError(f"wmr-cosim {command} --fmi-version 3: pythonfmu3 is not installed in {sys.executable}; "
                        f"install it with `{sys.executable} -m pip install \"pythonfmu3>=0.3.4\"` "
                        f"(or the wmr-cosim[interop] extra)")


def _cmd_build(args) -> int:
    from wmr_cosim.fmus.build import build_all

    if args.fmi_version == 3:
        _require_pythonfmu3("build")
    for p in build_all(args.out, fmi_version=args.fmi_version):
        print(p)
    return 0


def _cmd_examples(args) -> int:
    from wmr_cosim.master.examples import copy_examples

    if args.fmi_version == 3 and not args.no_build:
        _require_pythonfmu3("examples")
    for p in copy_examples(args.dir, force=args.force, build=not args.no_build,
                           fmi_version=args.fmi_version):
        print(p)
    print(f"next: wmr-cosim run {args.dir / 'systems' / 'iafc_circle.toml'}", file=sys.stderr)
    return 0


def _cmd_host_env(args) -> int:
    from wmr_cosim.hosts.env import host_env_lines

    for line in host_env_lines():
        print(line)
    return 0
