"""``wmr-cosim export-ssp`` and ``import-ssp``: a system file to an SSP archive and back. The SSP
module is imported when they run.

Two registration functions, not one: ``wmr-cosim --help`` lists ``paper`` between the two
commands (the order they were added in), and the command line stays as it was."""
from __future__ import annotations

import sys
from pathlib import Path

from .common import add_debug, add_fmus, load


def register_export(sub) -> None:
    """Add ``export-ssp`` to the subparsers ``sub``."""
    e = sub.add_parser("export-ssp", help="write a system file as an SSP 1.0 archive")
    e.add_argument("system", type=Path, metavar="SYSTEM.toml", help="the system file to export")
    e.add_argument("ssp", type=Path, metavar="OUT.ssp", help="the SSP archive to write (the FMUs inside)")
    add_fmus(e)
    add_debug(e)
    e.set_defaults(handler=_cmd_export_ssp)


def register_import(sub) -> None:
    """Add ``import-ssp`` to the subparsers ``sub``."""
    i = sub.add_parser("import-ssp", help="turn an SSP 1.0/2.0 archive into a system file")
    i.add_argument("ssp", type=Path, metavar="IN.ssp", help="the SSP archive to read")
    i.add_argument("toml", type=Path, metavar="OUT.toml", help="the system file to write (the FMUs extracted beside it)")
    i.add_argument("--step", type=float, metavar="H",
                   help="base communication step [s] (default: the archive's libcosim or "
                        "OMSimulator annotation)")
    i.add_argument("--stop-time", type=float, metavar="T",
                   help="stop time [s] (default: the archive's DefaultExperiment stopTime, else "
                        "start + 1 s)")
    i.add_argument("--parameter-set", metavar="NAME",
                   help="apply only the parameter sets of this name (default: every binding)")
    add_debug(i)
    i.set_defaults(handler=_cmd_import_ssp)


def _cmd_export_ssp(args) -> int:
    from wmr_cosim.master.ssp import export_ssp
    from wmr_cosim.master.ssp.timing import host_note
    from wmr_cosim.master.system import system_to_dict

    system = load(args.system, fmu_dirs=args.fmus)
    spec = system_to_dict(system)
    print(export_ssp(spec, args.ssp, name=system.name))
    note = host_note(spec, args.ssp)   # what other tools make of our timing
    if note:
        print(f"wmr-cosim: note: {note}", file=sys.stderr)
    return 0


def _cmd_import_ssp(args) -> int:
    print(_imported(args.ssp, args.toml, step=args.step, stop_time=args.stop_time,
                    parameter_set=args.parameter_set))
    return 0


def _imported(ssp: Path, toml: Path, **options) -> Path:
    """``ssp`` imported as the system file ``toml`` (its FMUs extracted beside it, which it
    refers to relatively); the import's notes, and what other hosts do with the timing of an
    archive of ours, go to stderr."""
    from wmr_cosim.master.ssp import import_ssp
    from wmr_cosim.master.ssp.timing import host_note
    from wmr_cosim.master.system import write_system_toml

    notes: list[str] = []
    spec = import_ssp(ssp, toml.parent, notes=notes, **options)
    for note in notes + [n for n in [host_note(spec, ssp)] if n]:
        print(f"wmr-cosim: note: {note}", file=sys.stderr)
    # Without our annotation, the default sampled timing: every input holds its producer's
    # output at t_k, as libcosim and ecos step an SSP.
    return write_system_toml(spec, toml, name=toml.stem)


def validate_archive(args, validate) -> int:
    """``wmr-cosim validate ARCHIVE.ssp``: the archive imported to a temporary folder (its notes
    printed), then ``validate`` of that system file, reported under the archive's name."""
    import argparse
    import contextlib
    import io
    import tempfile

    with tempfile.TemporaryDirectory(prefix="wmr-cosim-validate-") as tmp:
        toml = _imported(args.system, Path(tmp) / (args.system.stem + ".toml"), step=args.step)
        out, err = io.StringIO(), io.StringIO()
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                return validate(argparse.Namespace(**{**vars(args), "system": toml}))
        finally:   # what it said, under the archive's name (the temporary file is gone)
            print(err.getvalue().replace(str(toml), str(args.system)), end="", file=sys.stderr)
            print(out.getvalue().replace(str(toml), str(args.system)), end="")
