"""What the command modules share: the ``--fmus`` help, the ``--debug`` option of every
subcommand, and loading a system file with its warnings printed."""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from wmr_cosim.master.errors import SystemWarning

FMUS_HELP = ("folder of FMUs, used by file name before the system file's paths (repeatable; "
             "$WMR_COSIM_FMU_PATH is looked in after them)")


def add_debug(parser: argparse.ArgumentParser, help: str | None = None) -> None:
    """``--debug`` after the subcommand too; SUPPRESS leaves the top-level default (False) alone
    when it is not given there."""
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help=help or "show tracebacks instead of one-line errors")


def add_fmus(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fmus", action="append", default=[], type=Path, metavar="DIR", help=FMUS_HELP)


def load(path: Path, values=None, fmu_dirs=(), sampling: str | None = None):
    """The system file at ``path`` (with ``--sampling`` applied before its checks); its warnings
    go to stderr as ``warning: ...`` lines."""
    from wmr_cosim.master.system import load_system

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SystemWarning)
        system = load_system(path, fmu_dirs=fmu_dirs, sampling=sampling)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    return with_checked_values(system, values) if values else system


def with_checked_values(system, values: dict):
    """``system.with_values(values)``, a name the FMU lacks reported with the near names it has
    (:func:`wmr_cosim.master.near_names.unknown_value_target`)."""
    from wmr_cosim.master.errors import UserError
    from wmr_cosim.master.near_names import unknown_value_target

    for key in values:
        message = unknown_value_target(system, str(key))
        if message:
            raise UserError(message)
    return system.with_values(values)
