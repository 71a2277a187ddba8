"""``wmr-cosim run``, ``validate`` and ``plot``: simulate a system file, check one, plot a result.

Where ``run`` writes, a rule a user can predict:

* the CSV is ``--out FILE``, else the system file's ``[system] output`` (relative to the system
  file), else ``results/NAME.csv`` in the current folder;
* the rows go to ``NAME.partial.csv`` beside it while the run lasts, renamed to ``NAME.csv``
  when it finishes: a finished run replaces the CSV; a failed or interrupted one leaves the
  CSV as it was and keeps every simulated step in ``NAME.partial.csv``, and says so
  (:mod:`wmr_cosim.master.results`);
* before the run, a ``note:`` line on stderr says where the results go when the system file's
  ``output`` (not ``--out``) is outside the current folder, or replaces an existing CSV named
  after another system file (a copied file that kept its ``output``). ``--quiet`` drops the
  notes; the last line of a finished run names the CSV.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wmr_cosim.master.errors import UserError

from .common import add_debug, add_fmus, load


RUN_EPILOG = """examples:
  wmr-cosim run systems/iafc_circle.toml
  wmr-cosim run systems/iafc_circle.toml --set disturbance.constant_r=0 --out results/run.csv
  wmr-cosim run systems/iafc_circle.toml --stop-time 5 --output-interval 0.01 --output-variables plant.x,plant.y
  wmr-cosim run systems/iafc_circle_hil.toml --realtime --summary results/hil.json

The rows go to NAME.partial.csv while the run lasts and become NAME.csv when it finishes; a failed or
interrupted run keeps the last good NAME.csv and every simulated step in NAME.partial.csv.
"""
PLOT_EPILOG = """examples:
  wmr-cosim plot results/iafc_circle.csv                         # trajectory, errors, torques, IN
  wmr-cosim plot results/iafc_circle.csv results/afc_circle.csv  # overlaid, one legend entry per file
  wmr-cosim plot results/run.csv --variables plant.x,controller.tau_r
"""


def register(sub) -> None:
    """Add ``run``, ``validate`` and ``plot`` to the subparsers ``sub``."""
    r = sub.add_parser("run", help="simulate a system file", epilog=RUN_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("system", type=Path, metavar="SYSTEM.toml", help="the system file to simulate")
    r.add_argument("--start-time", type=float, metavar="T", help="start time [s] (default: the system file's start)")
    r.add_argument("--stop-time", type=float, metavar="T", help="stop time [s]")
    r.add_argument("--step", type=float, metavar="H", help="base communication step [s]")
    r.add_argument("--sampling", choices=("sampled", "newest"), default=None,
                   help="override the system file's timing: 'sampled' (inputs held at t_k, '=>' within "
                        "the step) or 'newest' (the earlier schedule, Gauss-Seidel's preview)")
    r.add_argument("--set", action="append", default=[], metavar="INST.VAR=VALUE",
                   help="set a parameter or unconnected input (repeatable)")
    r.add_argument("--out", type=Path, metavar="FILE", help="results CSV (default from the system file)")
    r.add_argument("--output-interval", type=float, metavar="DT",
                   help="write a row every DT seconds only, a whole multiple of the step (default: every step)")
    r.add_argument("--output-variables", metavar="INST.VAR,...",
                   help="record only these variables (comma-separated, e.g. plant.x,plant.y,controller.tau_r); "
                        "default: what the system file records")
    r.add_argument("--mat", action="store_true", help="also write a .mat file next to the CSV")
    r.add_argument("--realtime", type=float, nargs="?", const=1.0, default=None, metavar="F",
                   help="pace to the wall clock, F simulated seconds per second (default 1)")
    add_fmus(r)
    r.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    r.add_argument("--summary", type=Path, metavar="FILE.json",
                   help="write the run summary as JSON (steps, times, overhead, pacing, hardware links, "
                        "how the run ended), also when it fails or is interrupted")
    add_debug(r, help="show tracebacks and FMU log messages")
    r.set_defaults(handler=_cmd_run)

    v = sub.add_parser("validate", help="check a system file without running it")
    v.add_argument("system", type=Path, metavar="SYSTEM.toml",
                   help="the system file to check (or an SSP archive: checked as import-ssp "
                        "would write it)")
    v.add_argument("--sampling", choices=("sampled", "newest"), default=None,
                   help="check with this timing instead of the system file's (as run --sampling)")
    v.add_argument("--step", type=float, metavar="H",
                   help="base communication step [s] (as run --step; for an archive without "
                        "one, as import-ssp --step)")
    add_fmus(v)
    add_debug(v)
    v.set_defaults(handler=_cmd_validate)

    pl = sub.add_parser("plot", help="plot a results CSV (PNG and PDF)", epilog=PLOT_EPILOG,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    pl.add_argument("results", type=Path, metavar="RESULT.csv", nargs="+",
                    help="one CSV (the paper-style figures), or several drawn over each other (one "
                         "legend entry per file)")
    pl.add_argument("--out", type=Path, metavar="DIR", help="folder for the figures (default: the CSV's)")
    pl.add_argument("--variables", metavar="INST.VAR,...",
                    help="draw these columns against time, one panel each (comma-separated, e.g. "
                         "plant.x,controller.tau_r) instead of the paper-style figures")
    add_debug(pl, help="show tracebacks")
    pl.set_defaults(handler=_cmd_plot)


def _parse_sets(items: list[str]) -> dict[str, str]:
    values = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or "." not in key:
            raise UserError(f"--set {item!r}: expected INSTANCE.VARIABLE=VALUE, e.g. --set plant.m=10")
        values[key.strip()] = value.strip()
    return values


def _cmd_run(args) -> int:
    system = load(args.system, _parse_sets(args.set), args.fmus, sampling=args.sampling)
    if args.output_variables is not None:
        system = with_output_variables(system, args.output_variables)
    if args.start_time is not None:
        system = system.with_times(start=args.start_time)
    if args.output_interval is not None:
        from wmr_cosim.master.engine import output_every

        output_every(system.with_times(stop=args.stop_time, step=args.step), args.output_interval)
    progress = False if args.quiet else None
    if not args.quiet:
        for line in output_notes(args.system, system.output if args.out is None else None):
            print(line, file=sys.stderr)
    try:
        system.run(stop_time=args.stop_time, step=args.step, out=args.out, mat=args.mat,
                   realtime=args.realtime, progress=progress, debug=args.debug,
                   output_interval=args.output_interval)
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


def with_output_variables(system, text: str):
    """A copy of ``system`` recording only the ``INST.VAR`` names of ``text`` (comma-separated),
    each checked: an unknown instance or variable is a one-line error with the near names."""
    import copy

    from wmr_cosim.fmi import transfer_type
    from wmr_cosim.master.near_names import did_you_mean, near_names
    from wmr_cosim.master.system import TRANSFER_TYPES

    wanted: dict[str, list[str]] = {name: [] for name in system.instances}
    for item in (x.strip() for x in text.split(",")):
        inst_name, dot, var = item.partition(".")
        where = f"{system.path}: --output-variables {item!r}"
        if not item or not dot or not var:
            raise UserError(f"{where}: expected INSTANCE.VARIABLE names separated by commas, e.g. plant.x,plant.y")
        if inst_name not in system.instances:
            near = near_names(inst_name, [_Named(n) for n in system.instances])
            raise UserError(f"{where}: unknown instance '{inst_name}'; "
                            + (did_you_mean(near) + " " if near else "") + f"the instances are {', '.join(system.instances)}")
        inst = system.instances[inst_name]
        sv = inst.variables.get(var)
        if sv is None or transfer_type(sv) not in TRANSFER_TYPES:
            near = near_names(var, inst.variables)
            hint = did_you_mean(near) if near else f"its outputs are {', '.join(inst.outputs) or 'none'}"
            raise UserError(f"{where}: {inst.fmu.name} (instance '{inst_name}') has no variable '{var}' "
                            f"to record; {hint}")
        if var not in wanted[inst_name]:
            wanted[inst_name].append(var)
    new = copy.copy(system)
    new.instances = {n: copy.copy(i) for n, i in system.instances.items()}
    for name, inst in new.instances.items():
        inst.record = wanted[name]
    new.stats = None
    return new


class _Named:
    """A name with the attributes :func:`near_names` reads (instance names have no causality)."""

    def __init__(self, name: str):
        self.name, self.causality = name, None


def output_notes(system_file: Path, output: Path | None, cwd: Path | None = None) -> list[str]:
    """The ``note:`` lines before a run whose CSV is the system file's ``output`` (None: given by
    ``--out``, no note): outside the current folder, or replacing the CSV of another system."""
    if output is None:
        return []
    cwd = (cwd or Path.cwd()).resolve()
    where = output.resolve()
    notes = []
    if not where.is_relative_to(cwd):
        notes.append(f"note: {system_file}: the results go to {where}, outside the current folder "
                     f"([system] output); pass --out FILE to write elsewhere")
    if where.exists() and where.stem != Path(system_file).stem:
        notes.append(f"note: {system_file}: [system] output {output} is there and named after another "
                     f"system; this run replaces it when it finishes (pass --out FILE to keep it)")
    return notes


def _write_summary(args, system, error: str | None = None) -> None:
    """``--summary FILE.json``: the run's :meth:`RunStats.to_dict`, when a run was started."""
    if args.summary is None or system.stats is None:
        return
    try:
        system.stats.write_json(args.summary, system=args.system, error=error)
    except OSError as e:
        print(f"wmr-cosim: warning: cannot write the summary {args.summary} ({e.strerror or e})", file=sys.stderr)


def _cmd_validate(args) -> int:
    if args.system.suffix.lower() == ".ssp":   # an archive: imported to a temporary folder first
        from .ssp import validate_archive

        return validate_archive(args, _cmd_validate)
    system = load(args.system, fmu_dirs=args.fmus, sampling=args.sampling)
    if args.step is not None:
        system = system.with_times(step=args.step)
    order = " -> ".join(system.execution_order())
    print(f"{args.system}: OK, {len(system.instances)} instances, {len(system.connections)} "
          f"connections, {system.n_steps} steps of {system.step:g} s, {system.algorithm} "
          f"order {order}")
    return 0


def _cmd_plot(args) -> int:
    from wmr_cosim.figures.plot import plot_overlay, plot_results

    if len(args.results) == 1 and args.variables is None:
        written = plot_results(args.results[0], args.out)
    else:
        names = None if args.variables is None else [v.strip() for v in args.variables.split(",") if v.strip()]
        if names is not None and not names:
            raise UserError(f"--variables {args.variables!r}: give column names, e.g. plant.x,plant.y")
        written = plot_overlay(args.results, names, args.out)
    for p in written:
        print(p)
    return 0
