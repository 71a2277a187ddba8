"""The parser and the error handling of ``wmr-cosim`` (see :mod:`wmr_cosim.cli` for the layout).

Imported by :func:`wmr_cosim.cli.main` inside its Ctrl-C guard: importing this module imports
numpy and the master, which takes a noticeable part of a second on a busy machine."""
from __future__ import annotations

import argparse
import os
import sys

from wmr_cosim import __version__

from wmr_cosim.master.errors import UserError, os_error

from . import check, docs, fmus, hil, info, paper, run, ssp, sweep

#: The subcommands' registration, in the order ``wmr-cosim --help`` lists them (and the
#: invalid-choice error names them): that of the single parser this replaced.
_REGISTER = (run.register, fmus.register, ssp.register_export, paper.register, ssp.register_import,
             sweep.register, hil.register, info.register, check.register, docs.register)


#: ``--help`` examples of the commands whose module gives none (argparse epilogs).
EXAMPLES = {
    None: """examples:
  wmr-cosim examples my_study && wmr-cosim run my_study/systems/iafc_circle.toml
  wmr-cosim build && wmr-cosim run systems/iafc_circle.toml && wmr-cosim plot results/iafc_circle.csv
  wmr-cosim info build/fmus/WmrPlant.fmu
  wmr-cosim COMMAND --help""",
    "validate": "example:\n  wmr-cosim validate systems/iafc_circle.toml --fmus build/fmus",
    "build": "examples:\n  wmr-cosim build\n  wmr-cosim build --out my_fmus\n  wmr-cosim build --fmi-version 3",
    "examples": ("examples:\n  wmr-cosim examples my_study     # then: wmr-cosim run my_study/systems/iafc_circle.toml\n"
                 "  wmr-cosim examples my_study3 --fmi-version 3     # the same with FMI 3.0 FMUs"),
    "host-env": ("example:\n  wmr-cosim host-env > fmu_host.env && . ./fmu_host.env   "
                 "# then start the C/C++ FMI host in this shell"),
    "export-ssp": "example:\n  wmr-cosim export-ssp systems/iafc_circle.toml iafc.ssp",
    "import-ssp": ("examples:\n  wmr-cosim import-ssp model.ssp imported/model.toml\n"
                   "  wmr-cosim import-ssp model.ssp imported/model.toml --step 1e-3 --stop-time 10"),
    "paper": "examples:\n  wmr-cosim paper --out my_paper\n  wmr-cosim paper --quick --out /tmp/paper",
    "sweep": ("examples:\n  wmr-cosim sweep studies/disturbance_sweep.toml\n"
              "  wmr-cosim sweep STUDY.toml --workers 2\n  wmr-cosim sweep STUDY.toml --scheduler tcp://HOST:8786"),
    "emulate-hardware": ("example:\n  wmr-cosim emulate-hardware --port 47600 --lockstep --params-from "
                         "systems/iafc_circle.toml &\n  wmr-cosim run systems/iafc_circle_hil.toml"),
    "check-hardware": ("example:\n  wmr-cosim emulate-hardware --port 47600 &\n"
                       "  wmr-cosim check-hardware --host 127.0.0.1 --port 47600 --mode both"),
}


def _add_examples(parser: argparse.ArgumentParser, sub) -> None:
    """Give every parser without an epilog its :data:`EXAMPLES` (kept as written)."""
    for name, p in [(None, parser), *sub.choices.items()]:
        if not p.epilog and EXAMPLES.get(name):
            p.epilog = EXAMPLES[name]
            p.formatter_class = argparse.RawDescriptionHelpFormatter


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmr-cosim",
                                description="FMI 2.0 co-simulation of a wheeled mobile robot")
    p.add_argument("--debug", action="store_true", help="show tracebacks and FMU log messages")
    p.add_argument("--version", action="version", version=f"wmr-cosim {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in _REGISTER:
        register(sub)
    _add_examples(p, sub)
    return p


def main(argv: list[str] | None = None, *, as_program: bool = False) -> int:
    """``wmr-cosim`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    ``as_program`` (the ``wmr-cosim`` script or ``python -m``): it does not return; it leaves
    with ``os._exit`` after the atexit handlers and a flush of stdout/stderr, so pythonfmu's C++
    exit code, which can abort a finished run (docs/interop.md), never runs
    (:mod:`wmr_cosim.master.exit`)."""
    if as_program:
        from wmr_cosim.master.exit import run_then_exit

        run_then_exit(lambda: main(sys.argv[1:]))
    try:
        # the parser imports what some commands' options need (hil.robot's defaults): a Ctrl-C
        # while it is built is the same "interrupted" as any other, not a traceback
        args = _parser().parse_args(argv)
    except KeyboardInterrupt:
        print("wmr-cosim: interrupted", file=sys.stderr)
        return 130
    try:
        return args.handler(args)
    except UserError as e:
        if args.debug:
            raise
        print(f"wmr-cosim: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:   # before or after a run's loop (the loop reports its own)
        if args.debug:
            raise
        print("wmr-cosim: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:   # `wmr-cosim ... | head`: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())   # no error at exit's flush
        return 0
    except OSError as e:
        if args.debug or e.filename is None:
            raise
        print(f"wmr-cosim: error: {os_error(e)}", file=sys.stderr)
        return 2
    except Exception as e:
        # Errors of the optional modules (build, SSP, host-env) that describe a user
        # problem are ValueError/RuntimeError subclasses with one-line messages.
        if args.debug or not _is_user_problem(e):
            raise
        print(f"wmr-cosim: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2


def _is_user_problem(e: Exception) -> bool:
    names = {c.__name__ for c in type(e).__mro__}
    return bool(names & {"SspError", "HostEnvError"}) or (
        type(e) is ValueError and type(e).__module__ == "builtins")

