"""``wmr-cosim info FMU_OR_SYSTEM``: an FMU's or a system's variables (after fmpy's ``info``).

For an FMU: its model facts (FMI version, interface, generation tool, DefaultExperiment) and one
row per variable: name, causality, variability, type, unit, start, min, max, description.
For a system file: its times, then per instance its FMU and the same rows for its inputs,
outputs and parameters, with the value the system file sets (``=`` before it), where a connected
input comes from (``<-``) and which outputs are recorded (``*``).
"""
from __future__ import annotations

from pathlib import Path

from wmr_cosim.master.errors import UserError

from .common import add_debug, add_fmus, load

EPILOG = """examples:
  wmr-cosim info build/fmus/IafcController.fmu     # every variable, units, ranges, start values
  wmr-cosim info systems/iafc_circle.toml          # each instance: values set, inputs' sources, recorded
"""

_SHOWN = ("input", "output", "parameter", "calculatedParameter", "independent", "local")


def register(sub) -> None:
    """Add ``info`` to the subparsers ``sub``."""
    import argparse

    i = sub.add_parser("info", help="list an FMU's or a system file's variables (causality, unit, "
                       "range, start value)", epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    i.add_argument("target", type=Path, metavar="FMU_OR_SYSTEM",
                   help="an .fmu file or a system file (.toml)")
    i.add_argument("--all", action="store_true", help="also list local and independent variables")
    add_fmus(i)
    add_debug(i, help="show tracebacks")
    i.set_defaults(handler=_cmd_info)


def _cmd_info(args) -> int:
    target: Path = args.target
    if target.suffix.lower() == ".toml":
        lines = system_lines(load(target, fmu_dirs=args.fmus), show_all=args.all)
    elif target.suffix.lower() == ".fmu":
        lines = fmu_lines(target, show_all=args.all)
    else:
        raise UserError(f"{target}: give an .fmu file or a system file (.toml)")
    print("\n".join(lines))
    return 0


def _text(value) -> str:
    return "" if value is None else str(value)


def variable_rows(md, show_all: bool = False, extra=None) -> list[list[str]]:
    """One row per shown variable of fmpy's ``md``: name, causality, variability, type, unit,
    start, min, max, description; ``extra(sv)`` adds cells after the start value."""
    from wmr_cosim.fmi import variable_unit

    shown = _SHOWN if show_all else _SHOWN[:4]
    order = {c: i for i, c in enumerate(shown)}
    variables = sorted((v for v in md.modelVariables if v.causality in order),
                       key=lambda v: order[v.causality])
    rows = []
    for v in variables:
        row = [v.name, v.causality, v.variability or "", v.type, _text(variable_unit(v)), _text(v.start)]
        if extra is not None:
            row.append(extra(v))
        rows.append(row + [_text(v.min), _text(v.max), " ".join((v.description or "").split())])
    return rows


def _table(header: list[str], rows: list[list[str]], indent: str = "  ") -> list[str]:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    fmt = lambda r: indent + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()  # noqa: E731
    return [fmt(header), *(fmt(r) for r in rows)]


HEADER = ["name", "causality", "variability", "type", "unit", "start", "min", "max", "description"]


def fmu_lines(path: Path, show_all: bool = False) -> list[str]:
    """What ``info`` prints for an FMU file."""
    from wmr_cosim.fmi import describe_fmu

    fmu = describe_fmu(path)
    md = fmu.model_description
    kinds = [k for k, v in (("Co-Simulation", md.coSimulation), ("Model Exchange", md.modelExchange)) if v]
    de = md.defaultExperiment
    experiment = ("none" if de is None else
                  f"start {_text(de.startTime) or '-'}, stop {_text(de.stopTime) or '-'}, "
                  f"step {_text(de.stepSize) or '-'} s")
    facts = [("FMI version", md.fmiVersion), ("interface", ", ".join(kinds) or "none"),
             ("model name", md.modelName), ("description", md.description or ""),
             ("generation tool", md.generationTool or ""), ("default experiment", experiment)]
    lines = [f"{path}"] + [f"  {k:<19}{v}" for k, v in facts]
    lines.append("variables:")
    return lines + _table(HEADER, variable_rows(md, show_all))


def system_lines(system, show_all: bool = False) -> list[str]:
    """What ``info`` prints for a system file."""
    lines = [f"{system.path}: {len(system.instances)} instances, {system.start:g} to {system.stop:g} s, "
             f"step {system.step:g} s, {system.algorithm}, sampling {system.sampling}, "
             f"output {system.output}"]
    sources = {(c.dst_instance, c.dst_variable): f"{c.src_instance}.{c.src_variable}" for c in system.connections}
    for name, inst in system.instances.items():
        recorded = set(inst.record)

        def extra(v, name=name, inst=inst):
            if (name, v.name) in sources:
                return f"<- {sources[name, v.name]}"
            if v.name in inst.parameters:
                return f"= {inst.parameters[v.name]!r}"
            return "*" if v.name in recorded else ""

        lines.append(f"instance {name}: {inst.fmu}")
        header = HEADER[:6] + ["system"] + HEADER[6:]
        lines += _table(header, variable_rows(inst.model_description, show_all, extra))
    lines.append("system: '= v' the system file's value, '<- a.y' the input's source, '*' recorded")
    return lines
