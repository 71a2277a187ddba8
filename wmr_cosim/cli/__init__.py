"""The ``wmr-cosim`` command line.

Subcommands: ``paper``, ``run``, ``validate``, ``plot``, ``build``, ``examples``, ``host-env``,
``export-ssp``, ``import-ssp``, ``sweep``, ``emulate-hardware``; ``--version``.  Exit status 0 on success, 2 on a user error (one line on stderr, no
traceback unless ``--debug``), 130 when interrupted by Ctrl-C (results kept).
The modules behind ``build``, ``host-env`` and the SSP commands are imported only when
those commands run, so the rest works without them.
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from wmr_cosim import __version__

from wmr_cosim.master.errors import SystemWarning, UserError, os_error

FMUS_HELP = ("folder of FMUs, used by file name before the system file's paths (repeatable; "
             "$WMR_COSIM_FMU_PATH is looked in after them)")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wmr-cosim",
                                description="FMI 2.0 co-simulation of a wheeled mobile robot")
    p.add_argument("--debug", action="store_true", help="show tracebacks and FMU log messages")
    p.add_argument("--version", action="version", version=f"wmr-cosim {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="simulate a system file")
    r.add_argument("system", type=Path, metavar="SYSTEM.toml")
    r.add_argument("--stop-time", type=float, metavar="T", help="stop time [s]")
    r.add_argument("--step", type=float, metavar="H", help="base communication step [s]")
    r.add_argument("--sampling", choices=("sampled", "newest"), default=None,
                   help="override the system file's timing: 'sampled' (inputs held at t_k, '=>' within "
                        "the step) or 'newest' (the earlier schedule, Gauss-Seidel's preview)")
    r.add_argument("--set", action="append", default=[], metavar="INST.VAR=VALUE",
                   help="set a parameter or unconnected input (repeatable)")
    r.add_argument("--out", type=Path, metavar="FILE", help="results CSV (default from the system file)")
    r.add_argument("--mat", action="store_true", help="also write a .mat file next to the CSV")
    r.add_argument("--realtime", type=float, nargs="?", const=1.0, default=None, metavar="F",
                   help="pace to the wall clock, F simulated seconds per second (default 1)")
    r.add_argument("--fmus", action="append", default=[], type=Path, metavar="DIR", help=FMUS_HELP)
    r.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    r.add_argument("--summary", type=Path, metavar="FILE.json",
                   help="write the run summary as JSON (steps, times, overhead, pacing, hardware links, "
                        "how the run ended), also when it fails or is interrupted")
    r.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks and FMU log messages")

    v = sub.add_parser("validate", help="check a system file without running it")
    v.add_argument("system", type=Path, metavar="SYSTEM.toml")
    v.add_argument("--fmus", action="append", default=[], type=Path, metavar="DIR", help=FMUS_HELP)
    v.add_argument("--debug", action="store_true", default=argparse.SUPPRESS)

    pl = sub.add_parser("plot", help="plot a results CSV (PNG and PDF)")
    pl.add_argument("results", type=Path, metavar="RESULT.csv")
    pl.add_argument("--out", type=Path, metavar="DIR", help="folder for the figures (default: the CSV's)")
    pl.add_argument("--debug", action="store_true", default=argparse.SUPPRESS)

    b = sub.add_parser("build", help="build the project's FMUs")
    b.add_argument("--out", type=Path, default=Path("build/fmus"), metavar="DIR",
                   help="output folder (default build/fmus under the current folder)")
    b.add_argument("--debug", action="store_true", default=argparse.SUPPRESS)

    ex = sub.add_parser("examples", help="copy the shipped systems and studies into a folder and "
                        "build their FMUs there")
    ex.add_argument("dir", type=Path, metavar="DIR")
    ex.add_argument("--no-build", action="store_true", help="copy only; build later with "
                    "`wmr-cosim build --out DIR/build/fmus`")
    ex.add_argument("--force", action="store_true", help="overwrite files that exist")
    ex.add_argument("--debug", action="store_true", default=argparse.SUPPRESS)

    h = sub.add_parser("host-env", help="print the environment a non-Python FMI host needs")
    h.add_argument("--debug", action="store_true", default=argparse.SUPPRESS)

    e = sub.add_parser("export-ssp", help="write a system file as an SSP 1.0 archive")
    e.add_argument("system", type=Path, metavar="SYSTEM.toml")
    e.add_argument("ssp", type=Path, metavar="OUT.ssp")
    e.add_argument("--fmus", action="append", default=[], type=Path, metavar="DIR", help=FMUS_HELP)
    e.add_argument("--debug", action="store_true", default=argparse.SUPPRESS)

    pa = sub.add_parser("paper", help="reproduce the paper: Table 1, Figures 5-8, report")
    pa.add_argument("--out", type=Path, default=Path("results/paper"), metavar="DIR")
    pa.add_argument("--quick", action="store_true", help="8 s runs instead of 20 s (for tests)")
    pa.add_argument("--quiet", action="store_true", help="no progress display")
    pa.add_argument("--debug", action="store_true", default=argparse.SUPPRESS)

    i = sub.add_parser("import-ssp", help="turn an SSP 1.0/2.0 archive into a system file")
    i.add_argument("ssp", type=Path, metavar="IN.ssp")
    i.add_argument("toml", type=Path, metavar="OUT.toml")
    i.add_argument("--step", type=float, metavar="H",
                   help="base communication step [s] (default: the archive's libcosim or "
                        "OMSimulator annotation)")
    i.add_argument("--stop-time", type=float, metavar="T",
                   help="stop time [s] (default: the archive's DefaultExperiment stopTime, else "
                        "start + 1 s)")
    i.add_argument("--parameter-set", metavar="NAME",
                   help="apply only the parameter sets of this name (default: every binding)")
    i.add_argument("--debug", action="store_true", default=argparse.SUPPRESS)

    sw = sub.add_parser("sweep", help="run a study (parameter sweep / Monte Carlo) on Dask")
    sw.add_argument("study", type=Path, metavar="STUDY.toml")
    sw.add_argument("--workers", type=_count, default=None, metavar="N",
                    help="LocalCluster worker processes (default: CPU count; 0: in this process)")
    sw.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                    help=f"use an existing Dask cluster (its workers need only `pip install "
                         f"wmr-cosim=={__version__}` on the same Python; README: Running on a cluster)")
    sw.add_argument("--fmus", action="append", default=[], type=Path, metavar="DIR", help=FMUS_HELP)
    sw.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    sw.add_argument("--debug", action="store_true", default=argparse.SUPPRESS)

    eh = sub.add_parser("emulate-hardware", help="serve the plant behind the RemotePlant UDP protocol "
                        "(docs/hil.md), with fault injection")
    eh.add_argument("--port", type=_port, required=True, metavar="P", help="UDP port (0: any free port; printed)")
    eh.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, loopback only)")
    eh.add_argument("--lockstep", action="store_true", help="step once per command (default: real time)")
    eh.add_argument("--period", type=float, default=1e-3, metavar="S", help="real-time plant step [s] (default 0.001)")
    eh.add_argument("--loss", type=float, default=0.0, metavar="PCT", help="percent of datagrams dropped, each way")
    eh.add_argument("--delay", type=float, default=0.0, metavar="S", help="delay of every reply [s]")
    eh.add_argument("--jitter", type=float, default=0.0, metavar="S", help="extra uniform random delay [s]")
    eh.add_argument("--disconnect-at", type=float, default=None, metavar="T",
                    help="emulator time [s] from which the link is dead")
    eh.add_argument("--seed", type=int, default=0, help="seed of the fault generator")
    eh.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S s of wall clock")
    eh.add_argument("--params-from", type=Path, default=None, metavar="SYSTEM.toml",
                    help="take the plant parameters of instance 'plant' from a system file")
    eh.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="set a WmrPlant parameter (repeatable; after --params-from)")
    eh.add_argument("--priority", type=int, default=10, metavar="P",
                    help="SCHED_FIFO priority while serving, when the OS allows it (0: normal; default 10)")
    eh.add_argument("--cpu", type=int, default=None, metavar="N", help="pin the emulator to CPU N")
    eh.add_argument("--spin", type=float, default=2.5e-4, metavar="S",
                    help="spin (poll without sleeping) this long before each tick or expected command "
                         "[s] (default 0.00025; 0: always sleep)")
    eh.add_argument("--summary", type=Path, metavar="FILE.json", help="write the emulator's counters and "
                    "timing as JSON when it stops")
    eh.add_argument("--debug", action="store_true", default=argparse.SUPPRESS)
    return p


def _count(text: str) -> int:
    """A number of workers for argparse: >= 0."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"{n}: give 0 (in this process) or more workers")
    return n


def _port(text: str) -> int:
    """A UDP port for argparse: 0-65535."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is not a UDP port; give 1-65535 (0: any free port)")
    return port


def _parse_sets(items: list[str]) -> dict[str, str]:
    values = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or "." not in key:
            raise UserError(f"--set {item!r}: expected INSTANCE.VARIABLE=VALUE, e.g. --set plant.m=10")
        values[key.strip()] = value.strip()
    return values


def _load(path: Path, values=None, fmu_dirs=()):
    from wmr_cosim.master.system import load_system

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SystemWarning)
        system = load_system(path, values=values, fmu_dirs=fmu_dirs)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    return system


def _cmd_run(args) -> int:
    system = _load(args.system, _parse_sets(args.set), args.fmus)
    if args.sampling is not None:
        system = system.with_timing(sampling=args.sampling)
    progress = False if args.quiet else None
    try:
        system.run(stop_time=args.stop_time, step=args.step, out=args.out, mat=args.mat,
                   realtime=args.realtime, progress=progress, debug=args.debug)
    except KeyboardInterrupt:
        st = system.stats
        _write_summary(args, system)
        where = f"; results up to t = {st.t_end:.9g} s are in {st.results_path}" if st else ""
        print(f"wmr-cosim: interrupted{where}", file=sys.stderr)
        return 130
    except Exception as e:
        _write_summary(args, system, " ".join(str(e).split()) or type(e).__name__)
        if not args.quiet and system.stats is not None and system.stats.links:
            # What the link did up to the failure helps more than anything with a HIL error.
            for line in system.stats.summary()[-len(system.stats.links):]:
                print(line, file=sys.stderr)
        raise
    _write_summary(args, system)
    if not args.quiet:
        for line in system.stats.summary():
            print(line, file=sys.stderr)
        print(f"results: {system.stats.results_path}", file=sys.stderr)
        if args.summary:
            print(f"summary: {args.summary}", file=sys.stderr)
    return 0


def _write_summary(args, system, error: str | None = None) -> None:
    """``--summary FILE.json``: the run's :meth:`RunStats.to_dict`, when a run was started."""
    if args.summary is None or system.stats is None:
        return
    try:
        system.stats.write_json(args.summary, system=args.system, error=error)
    except OSError as e:
        print(f"wmr-cosim: warning: cannot write the summary {args.summary} ({e.strerror or e})", file=sys.stderr)


def _cmd_validate(args) -> int:
    system = _load(args.system, fmu_dirs=args.fmus)
    order = " -> ".join(system.execution_order())
    print(f"{args.system}: OK, {len(system.instances)} instances, {len(system.connections)} "
          f"connections, {system.n_steps} steps of {system.step:g} s, {system.algorithm} "
          f"order {order}")
    return 0


def _cmd_plot(args) -> int:
    from wmr_cosim.figures.plot import plot_results

    for p in plot_results(args.results, args.out):
        print(p)
    return 0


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


def _cmd_export_ssp(args) -> int:
    from wmr_cosim.master.ssp import export_ssp
    from wmr_cosim.master.system import system_to_dict

    system = _load(args.system, fmu_dirs=args.fmus)
    print(export_ssp(system_to_dict(system), args.ssp, name=system.name))
    return 0


def _cmd_import_ssp(args) -> int:
    from wmr_cosim.master.ssp import import_ssp
    from wmr_cosim.master.system import write_system_toml

    # The FMUs are extracted beside the new system file, which refers to them relatively.
    notes: list[str] = []
    spec = import_ssp(args.ssp, args.toml.parent, step=args.step, stop_time=args.stop_time,
                      parameter_set=args.parameter_set, notes=notes)
    for note in notes:
        print(f"wmr-cosim: note: {note}", file=sys.stderr)
    # The default sampled timing: every input holds its producer's output at t_k, as libcosim and
    # ecos step an SSP (an SSP has no notion of a value passed within the macro step).
    print(write_system_toml(spec, args.toml, name=args.toml.stem))
    return 0


def _cmd_paper(args) -> int:
    from wmr_cosim.paper import main_paper

    for p in main_paper(args.out, quick=args.quick, progress=False if args.quiet else None):
        print(p)
    return 0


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


def _cmd_emulate_hardware(args) -> int:
    import signal

    from wmr_cosim.hil.emulator import HardwareEmulator, make_params, plant_params_from

    values = plant_params_from(args.params_from) if args.params_from else {}
    for item in args.set:
        key, eq, value = item.partition("=")
        if not eq:
            raise UserError(f"--set {item!r}: expected NAME=VALUE, e.g. --set phi0=1.54")
        values[key.strip()] = value.strip()
    try:
        emu = HardwareEmulator(make_params(values), host=args.host, port=args.port, lockstep=args.lockstep,
                               period=args.period, loss=args.loss, delay=args.delay, jitter=args.jitter,
                               disconnect_at=args.disconnect_at, seed=args.seed, priority=args.priority,
                               cpu=args.cpu, spin=args.spin, freeze_gc=True)
    except OSError as e:
        raise UserError(f"emulate-hardware: cannot bind udp://{args.host}:{args.port} ({e.strerror or e})") from None
    except ValueError as e:
        raise UserError(f"emulate-hardware: {e}") from None
    why = ["duration"] if args.duration is not None else ["stop"]

    def on_sigterm(signum, frame):
        why[0] = "SIGTERM"
        emu.stop()

    old_term = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        with emu:
            try:
                _say(f"wmr-cosim: {emu.describe()}; Ctrl-C stops")
                _say(f"wmr-cosim: emulator timing: {emu.realtime_setup()}")
                emu.serve(duration=args.duration)
            except KeyboardInterrupt:
                why[0] = "Ctrl-C"
    finally:
        signal.signal(signal.SIGTERM, old_term)
    if args.summary is not None:
        try:
            emu.write_summary(args.summary, stopped_by=why[0])
        except OSError as e:
            print(f"wmr-cosim: warning: cannot write the summary {args.summary} ({e.strerror or e})",
                  file=sys.stderr)
    _say(f"wmr-cosim: emulator stopped ({why[0]}): {emu.stats.summary()}")
    return 0


def _say(line: str) -> None:
    """A line on stdout, flushed; a reader that went away (a closed pipe) is not an error."""
    try:
        print(line, flush=True)
    except (BrokenPipeError, ValueError):
        try:   # no "Exception ignored" when the interpreter flushes stdout at exit
            import os

            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass


_COMMANDS = {"sweep": _cmd_sweep, "paper": _cmd_paper, "run": _cmd_run, "validate": _cmd_validate, "plot": _cmd_plot, "build": _cmd_build, "examples": _cmd_examples,
             "host-env": _cmd_host_env, "export-ssp": _cmd_export_ssp,
             "import-ssp": _cmd_import_ssp, "emulate-hardware": _cmd_emulate_hardware}


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``wmr-cosim``; returns the exit status.

    As the program itself (the ``wmr-cosim`` script or ``python -m``: no ``argv``, and this
    function is ``__main__.main``) it does not return: it leaves with ``os._exit`` after the
    atexit handlers and a flush of stdout/stderr, so pythonfmu's C++ exit code, which can
    abort a finished run (docs/interop.md), never runs (:mod:`wmr_cosim.master.exit`)."""
    if argv is None and getattr(sys.modules.get("__main__"), "main", None) is main:
        from wmr_cosim.master.exit import run_then_exit

        run_then_exit(lambda: main(sys.argv[1:]))
    args = _parser().parse_args(argv)
    try:
        return _COMMANDS[args.command](args)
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


if __name__ == "__main__":
    sys.exit(main())
