"""System files: a declarative TOML description of a co-simulation, loaded and validated.

:func:`load_system` reads a TOML system file (stdlib :mod:`tomllib`), resolves each FMU
against its ``modelDescription.xml`` (read with :func:`fmpy.read_model_description`) and
checks the whole system before anything runs.  The result is a :class:`System`, whose
:meth:`System.run` drives the FMUs (see :mod:`wmr_cosim.master.engine`).

System file schema
==================

Paths are relative to the folder holding the system file.  Times are in seconds.
An FMU is found by :func:`resolve_fmu`: ``--fmus DIR`` first (by file name), then the
path in the file, then ``$WMR_COSIM_FMU_PATH`` (by file name).  Every table and key is checked: an unknown key is an error, so a typo never goes
unnoticed.

.. code-block:: toml

    [system]
    name = "iafc_circle"        # optional; default: the file name without .toml
    start = 0.0                 # optional, s; default 0
    stop = 20.0                 # required, s; stop - start must be a multiple of step
    step = 0.001                # required, s; the base communication step h
    algorithm = "gauss-seidel"  # optional: "gauss-seidel" (default) or "jacobi"
    sampling = "sampled"        # optional: "sampled" (default) or "newest"; see Timing below
    order = ["trajectory", "disturbance", "controller", "plant"]
                                # optional: explicit Gauss-Seidel order, every instance once
    output = "results/iafc_circle.csv"
                                # optional; default: results/<name>.csv under the current
                                # working directory

    [instances.plant]           # one table per instance; the declaration order matters
    fmu = "../build/fmus/WmrPlant.fmu"   # required
    decimation = 1              # optional: step every n base steps with step n*h
    record = ["x", "y", "phi"]  # optional: variables to record; default all outputs,
                                # [] records nothing of this instance
    [instances.plant.parameters]   # optional: start values set before initialization
    m = 10.0                    # parameters, or inputs that are not connected

    [instances.controller]
    fmu = "../build/fmus/IafcController.fmu"

    connections = [             # a top-level array (put it before the first table)
        "plant.x -> controller.x",   # one output to one input
        "trajectory -> controller",  # shorthand: every output of trajectory that has a
        "plant -> controller",       #   same-named input in controller
        "controller => plant",       # `=>`: passed within the macro step (see Timing)
    ]

``connections`` may also hold inline tables ``{from = "plant.x", to = "controller.x"}``
(either side without a variable name for the shorthand), with ``same_step = true`` for ``=>``.

Timing
======

With ``sampling = "sampled"`` (the default) the system is a sampled-data system, whatever the
algorithm: over the macro step [t_k, t_k+1] every input holds the value its producer's output
had at t_k (before anything stepped in this macro step). Two kinds of connection are passed
within the macro step instead, from the producer's step to the consumer's:

- a connection written ``a.y => b.u`` (or ``same_step = true``): the value ``a`` computed in
  this macro step from its inputs at t_k, e.g. a discrete controller's command u_k, computed
  from y(t_k) and r(t_k), which the plant applies over [t_k, t_k+1];
- a connection out of an output that the FMU declares to depend on its inputs at the same
  instant (ModelStructure ``dependencies``): its value computed in this step is its value at
  t_k (a static gain, a unit conversion).

Producers of such connections step before their consumers (the derived order does so; an
explicit ``order`` that does not is an error, and so is a cycle of them). Gauss-Seidel and
Jacobi then give the same results: Jacobi steps in stages, each stage from the values at t_k
and the same-step values of the stages before it.

``sampling = "newest"`` is the earlier behaviour: each input takes the newest value there is
when its instance steps, and ``=>`` makes no difference. With Gauss-Seidel that is a preview:
an instance that steps after its producer in the macro step reads the producer's output at
t_k+1 (the reference at t_k+1, a disturbance at t_k+1). With Jacobi every input is the
output after the previous macro step (libcosim's and ecos' scheme; a controller's command
reaches the plant one step late).

Validation
==========

Every check raises :class:`wmr_cosim.master.errors.UserError` with a one-line message that names
the system file, the instance and the variable and says what to do: a missing FMU
file, a file that is not an FMU, an FMU of a kind the master does not run (an FMI version
or interface type not in :data:`wmr_cosim.fmi.kinds.KINDS`: FMI 2.0 co-simulation), an
unknown instance or variable, a wrong causality (a connection must go from an output to an
input; values may be set on parameters and unconnected inputs), a type or unit mismatch,
an input fed twice (the rules of every connection are :mod:`wmr_cosim.master.connections`),
and an algebraic loop. FMUs are read by :func:`wmr_cosim.fmi.read_fmu`.

An input nobody feeds is not an error: a :class:`wmr_cosim.master.errors.SystemWarning` is issued
and kept in :attr:`System.warnings`, and the input keeps its start value.

Algebraic loops come from the FMUs' ``ModelStructure``: an output depends at the same
instant on the inputs listed in its ``dependencies`` attribute.  FMI 2.0 says an output
*without* that attribute depends on every input, so an FMU that wants to be part of a
feedback loop must declare ``dependencies=""`` on its outputs that do not feed through.
A cycle of such same-instant dependencies through the connections is an algebraic loop
that a non-iterative master cannot solve; the message lists it.
"""
from __future__ import annotations

import copy
import math
import os
import re
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

# feedthrough, feedthrough_outputs and variable_unit are also this module's names (as before).
from wmr_cosim.fmi import INTERFACES, feedthrough, feedthrough_outputs, read_fmu, transfer_type, variable_unit

from .algorithms import ALGORITHMS  # the names a system file may give
from .connections import ConnectionChecker, in_step_cycle_message
from .toml_files import name_in, read_toml, section, unknown_keys
from .errors import SystemWarning, UserError

#: FMI types the master can pass through connections (FMI 3.0 types by
#: :func:`wmr_cosim.fmi.transfer_type`: Float64 and Float32 are Real, ...).
TRANSFER_TYPES = ("Real", "Integer", "Boolean", "Enumeration", "Integer64")

#: The most base steps a run may have (its rows are reserved before the first step).
MAX_STEPS = 10**9
#: Folders (os.pathsep-separated) in which an FMU missing at its path is looked up by file name.
FMU_PATH_ENV = "WMR_COSIM_FMU_PATH"
_SYSTEM_KEYS = {"name", "start", "stop", "step", "algorithm", "sampling", "order", "output"}
#: The values of ``[system] sampling`` (see the module docstring, Timing).
SAMPLINGS = ("sampled", "newest")
_INSTANCE_KEYS = {"fmu", "decimation", "record", "parameters", "interface", "solver"}
_TOP_KEYS = {"system", "instances", "connections"}
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class Connection:
    """One output feeding one input: ``src_instance.src_variable -> dst_instance.dst_variable``;
    ``same_step``: written ``=>``, passed within the macro step (module docstring, Timing)."""

    src_instance: str
    src_variable: str
    dst_instance: str
    dst_variable: str
    same_step: bool = False

    def __str__(self) -> str:
        arrow = "=>" if self.same_step else "->"
        return f"{self.src_instance}.{self.src_variable} {arrow} {self.dst_instance}.{self.dst_variable}"


@dataclass
class Instance:
    """One FMU instance of a system.

    Attributes
    ----------
    name : str
        Instance name, unique in the system.
    fmu : pathlib.Path
        Absolute path of the .fmu file.
    parameters : dict
        Values (already converted to the variable's Python type) set before initialization.
    decimation : int
        The instance steps every ``decimation`` base steps, with step ``decimation * h``.
    record : list of str
        Variables recorded in the results (default: all outputs).
    model_description : fmpy.model_description.ModelDescription
        The FMU's parsed model description.
    """

    name: str
    fmu: Path
    parameters: dict[str, Any]
    decimation: int
    record: list[str]
    model_description: Any = field(repr=False)
    #: Its :class:`wmr_cosim.fmi.Kind` (FMI version and interface type); None: FMI 2.0 co-simulation.
    kind: Any = field(default=None, repr=False)
    #: Model Exchange only: the integrator's settings (:mod:`wmr_cosim.master.solvers`).
    solver: Any = field(default=None, repr=False)

    def __post_init__(self):
        self._variables = {v.name: v for v in self.model_description.modelVariables}

    @property
    def variables(self) -> dict[str, Any]:
        """Model variables by name (fmpy ScalarVariable objects)."""
        return self._variables

    @property
    def inputs(self) -> list[str]:
        return [v.name for v in self.model_description.modelVariables if v.causality == "input"]

    @property
    def outputs(self) -> list[str]:
        return [v.name for v in self.model_description.modelVariables if v.causality == "output"]

    def unit(self, variable: str) -> str | None:
        """The unit of ``variable`` (its own or its declared type's), or None."""
        return variable_unit(self.variables[variable])


@dataclass
class System:
    """A validated co-simulation system; build it with :func:`load_system`.

    Attributes
    ----------
    path : pathlib.Path
        The system file.
    name : str
    instances : dict of str to Instance
        In declaration order.
    connections : list of Connection
        Shorthand connections already expanded, in file order.
    start, stop, step : float
        Start and stop time and base communication step [s].
    algorithm : str
        ``"gauss-seidel"`` or ``"jacobi"``.
    sampling : str
        ``"sampled"`` (default) or ``"newest"`` (module docstring, Timing).
    order : list of str or None
        The explicit Gauss-Seidel order from the file, or None for the derived one
        (see :meth:`execution_order`).
    output : pathlib.Path
        Where :meth:`run` writes the CSV by default.
    warnings : list of str
        Non-fatal findings of validation (unconnected inputs).
    """

    path: Path
    name: str
    instances: dict[str, Instance]
    connections: list[Connection]
    start: float
    stop: float
    step: float
    algorithm: str
    order: list[str] | None
    output: Path
    sampling: str = "sampled"
    warnings: list[str] = field(default_factory=list)
    #: Statistics of the last :meth:`run` (a :class:`wmr_cosim.master.engine.RunStats`), or None.
    stats: Any = field(default=None, repr=False, compare=False)

    # -- queries ---------------------------------------------------------------------

    @property
    def n_steps(self) -> int:
        """Number of base steps from start to stop."""
        return steps_between(self.start, self.stop, self.step)

    def execution_order(self) -> list[str]:
        """The Gauss-Seidel order of the instances.

        The rule: an explicit ``order`` in the system file wins.  Otherwise the instances
        are sorted topologically on the graph whose edges go from the producer of a
        connection to its consumer, after condensing every strongly connected component
        (a feedback loop) to one node; among nodes that are ready at the same time, and
        inside a strongly connected component, the declaration order in the system file
        decides, except that with ``sampling = "sampled"`` the producer of a connection passed
        within the step (:meth:`in_step`) steps before its consumer.  With ``"newest"``, in the
        loop ``controller <-> plant`` the one declared first steps first and sees the other's
        outputs from the previous step.
        """
        if self.order is not None:
            return list(self.order)
        return derived_order(list(self.instances), self.connections, self.in_step_connections())

    def in_step(self, c: Connection) -> bool:
        """True if ``c`` carries the value computed in the macro step, False if the value at
        t_k (``sampling = "sampled"``; with ``"newest"``, False: the algorithm decides)."""
        if self.sampling != "sampled":
            return False
        return c.same_step or c.src_variable in feedthrough_outputs(
            self.instances[c.src_instance].model_description)

    def in_step_connections(self) -> list[Connection]:
        return [c for c in self.connections if self.in_step(c)]

    def stages(self) -> dict[str, int]:
        """Per instance, its stage within a macro step: 0 without in-step inputs, else one
        more than the latest stage among their producers (Jacobi steps stage by stage)."""
        order = self.execution_order()
        stage = {n: 0 for n in order}
        for n in order:
            for c in self.inputs_of(n):
                if self.in_step(c) and c.src_instance != n:
                    stage[n] = max(stage[n], stage[c.src_instance] + 1)
        return stage

    def inputs_of(self, instance: str) -> list[Connection]:
        return [c for c in self.connections if c.dst_instance == instance]

    # -- modification ---------------------------------------------------------------

    def with_values(self, values: dict[str, Any]) -> "System":
        """A copy with ``{"instance.variable": value}`` set, checked like the file's
        parameters; string values (from a command line) are converted to the variable's
        type."""
        new = copy.copy(self)
        new.instances = {n: copy.copy(i) for n, i in self.instances.items()}
        for inst in new.instances.values():
            inst.parameters = dict(inst.parameters)
        connected = {(c.dst_instance, c.dst_variable) for c in new.connections}
        for key, value in values.items():
            inst_name, _, var = str(key).partition(".")
            if not var:
                raise UserError(f"{self.path}: --set '{key}': expected instance.variable=value, "
                                f"e.g. plant.m=10")
            inst = _get_instance(new.path, new.instances, inst_name, f"--set {key}")
            inst.parameters[var] = _check_value(new.path, inst, var, value, connected,
                                                from_text=isinstance(value, str))
        new.stats = None
        return new

    def with_times(self, *, start: float | None = None, stop: float | None = None,
                   step: float | None = None) -> "System":
        """A copy with other start/stop/step times, checked like the file's."""
        new = copy.copy(self)
        new.start = self.start if start is None else float(start)
        new.stop = self.stop if stop is None else float(stop)
        new.step = self.step if step is None else float(step)
        _check_times(new.path, new.start, new.stop, new.step)
        new.stats = None
        return new

    def with_timing(self, *, sampling: str | None = None, algorithm: str | None = None) -> "System":
        """A copy with another ``sampling`` and/or ``algorithm``, checked like the file's."""
        new = copy.copy(self)
        if sampling is not None:
            if sampling not in SAMPLINGS:
                raise UserError(f"{self.path}: sampling = {sampling!r} is unknown; use 'sampled' or 'newest'")
            new.sampling = sampling
        if algorithm is not None:
            if algorithm not in ALGORITHMS:
                raise UserError(f"{self.path}: algorithm = {algorithm!r} is unknown; "
                                f"use one of {', '.join(repr(a) for a in ALGORITHMS)}")
            new.algorithm = algorithm
        _check_in_step(new)
        new.stats = None
        return new

    def run(self, **kwargs):
        """Simulate; see :func:`wmr_cosim.master.engine.run` for the arguments.  Returns the
        results as a numpy structured array and writes them to the CSV file."""
        from .engine import run
        return run(self, **kwargs)

    def validate(self) -> None:
        """Re-run the checks that depend on the connections (done by :func:`load_system`)."""
        _check_connections(self)


# ---------------------------------------------------------------------------------------
# Loading


def load_system(path: str | Path, *, values: dict[str, Any] | None = None,
                fmu_dirs: Iterable[str | Path] = (), sampling: str | None = None) -> System:
    """Read, resolve and validate a TOML system file.

    Parameters
    ----------
    path : str or Path
        The system file.
    values : dict, optional
        Extra ``{"instance.variable": value}`` settings, as with ``--set``.
    fmu_dirs : folders, optional
        Looked in first for each FMU, by its file name (``--fmus DIR``); see :func:`resolve_fmu`.
    sampling : str, optional
        Instead of the file's ``[system] sampling`` (``--sampling``), before the checks.

    Raises
    ------
    wmr_cosim.master.errors.UserError
        On any problem, with a one-line message (see the module docstring).
    """
    path = Path(path)
    doc = read_toml(path, "system file")
    if sampling is not None and isinstance(doc.get("system"), dict):   # before the checks
        doc = {**doc, "system": {**doc["system"], "sampling": sampling}}
    system = _build(path, doc, [Path(d) for d in fmu_dirs])
    if values:
        system = system.with_values(values)
    return system


def _build(path: Path, doc: dict, fmu_dirs: list[Path]) -> System:
    unknown_keys(path, "the top level", doc, _TOP_KEYS)
    sysdoc = section(path, doc, "system", _SYSTEM_KEYS)
    name = name_in(path, sysdoc, "system")
    start = _number(path, sysdoc, "start", 0.0)
    if "stop" not in sysdoc or "step" not in sysdoc:
        raise UserError(f"{path}: [system] needs 'stop' and 'step' (in seconds), "
                        f"e.g. stop = 20.0 and step = 0.001")
    stop = _number(path, sysdoc, "stop", None)
    step = _number(path, sysdoc, "step", None)
    _check_times(path, start, stop, step)
    algorithm = sysdoc.get("algorithm", "gauss-seidel")
    if algorithm not in ALGORITHMS:
        raise UserError(f"{path}: [system] algorithm = {algorithm!r} is unknown; "
                        f"use one of {', '.join(repr(a) for a in ALGORITHMS)}")
    sampling = sysdoc.get("sampling", "sampled")
    if sampling not in SAMPLINGS:
        raise UserError(f"{path}: [system] sampling = {sampling!r} is unknown; use \"sampled\" "
                        f"(inputs held at their values at t_k; `=>` connections within the step) "
                        f"or \"newest\" (each input the newest value when its instance steps)")
    output = sysdoc.get("output")
    if output is None:
        output_path = Path("results") / f"{name}.csv"
    elif isinstance(output, str) and output:
        output_path = path.parent / output
    else:
        raise UserError(f"{path}: [system] output must be a file name string")

    instdoc = doc.get("instances")
    if not isinstance(instdoc, dict) or not instdoc:
        raise UserError(f"{path}: no instances; add at least one [instances.NAME] table "
                        f"with fmu = \"path/to/model.fmu\"")
    md_cache: dict[tuple, Any] = {}
    instances: dict[str, Instance] = {}
    for inst_name, spec in instdoc.items():
        instances[inst_name] = _build_instance(path, inst_name, spec, md_cache, fmu_dirs)

    order = sysdoc.get("order")
    if order is not None:
        if not isinstance(order, list) or not all(isinstance(o, str) for o in order):
            raise UserError(f"{path}: [system] order must be a list of instance names")
        for o in order:
            _get_instance(path, instances, o, "[system] order")
        missing = [n for n in instances if n not in order]
        dupes = sorted({o for o in order if order.count(o) > 1})
        if missing or dupes:
            what = (f"misses {', '.join(missing)}" if missing else
                    f"lists {', '.join(dupes)} more than once")
            raise UserError(f"{path}: [system] order {what}; list every instance exactly once")

    connections = _parse_connections(path, doc.get("connections", []), instances)
    system = System(path=path, name=name, instances=instances, connections=connections,
                    start=start, stop=stop, step=step, algorithm=algorithm, order=order,
                    output=output_path, sampling=sampling)
    _check_connections(system)
    return system


def _build_instance(path: Path, name: str, spec: Any, md_cache: dict, fmu_dirs: list[Path]) -> Instance:
    where = f"{path}: instance '{name}'"
    if not _NAME_RE.match(name):
        raise UserError(f"{where}: the name must be an identifier (letters, digits, _), "
                        f"not starting with a digit")
    if not isinstance(spec, dict):
        raise UserError(f"{where}: must be a table [instances.{name}] with fmu = \"...\"")
    unknown_keys(path, f"[instances.{name}]", spec, _INSTANCE_KEYS)
    if "fmu" not in spec or not isinstance(spec["fmu"], str):
        raise UserError(f"{where}: needs fmu = \"path/to/model.fmu\" (relative to the system file)")
    fmu = resolve_fmu(path.parent, spec["fmu"], fmu_dirs, where)
    interface = spec.get("interface")
    if interface is not None and interface not in INTERFACES:
        raise UserError(f"{where}: interface = {interface!r} is unknown; use "
                        f"{' or '.join(repr(i) for i in INTERFACES)} (or leave it out)")
    if (fmu, interface) not in md_cache:
        md_cache[(fmu, interface)] = read_fmu(fmu, where, interface)
    read = md_cache[(fmu, interface)]
    inst = Instance(name=name, fmu=fmu, parameters={}, decimation=1, record=[],
                    model_description=read.model_description, kind=read.kind)
    _instance_solver(path, inst, spec)

    decimation = spec.get("decimation", 1)
    if isinstance(decimation, bool) or not isinstance(decimation, int) or decimation < 1:
        raise UserError(f"{where}: decimation = {decimation!r} must be an integer >= 1 "
                        f"(the instance steps every n base steps)")
    inst.decimation = decimation

    params = spec.get("parameters", {})
    if not isinstance(params, dict):
        raise UserError(f"{where}: parameters must be a table [instances.{name}.parameters]")
    for var, value in params.items():
        # Connections are not known yet; the check that a set input is not also
        # connected is done in _check_connections.
        inst.parameters[var] = _check_value(path, inst, var, value, set(), from_text=False)

    record = spec.get("record")
    variables = inst.variables
    if record is None:
        inst.record = [v for v in inst.outputs if transfer_type(variables[v]) in TRANSFER_TYPES]
    else:
        if not isinstance(record, list) or not all(isinstance(r, str) for r in record):
            raise UserError(f"{where}: record must be a list of variable names, e.g. [\"x\", \"y\"]")
        for r in record:
            sv = _get_variable(path, inst, r, "is listed in record")
            if transfer_type(sv) not in TRANSFER_TYPES:
                raise UserError(f"{where}, variable '{r}': a {sv.type} cannot be recorded; "
                                f"record Real, Integer, Boolean or Enumeration variables")
        inst.record = list(dict.fromkeys(record))
    return inst


def _instance_solver(path: Path, inst: Instance, spec: dict) -> None:
    """``[instances.NAME.solver]``: only for a Model Exchange instance (see :mod:`.solvers`)."""
    from .solvers import solver_settings

    solver = spec.get("solver")
    where = f"{path}: instance '{inst.name}'"
    if inst.kind is not None and inst.kind.model_exchange:
        inst.solver = solver_settings(where, solver if solver is not None else {})
    elif solver is not None:
        raise UserError(f"{where}: a solver is given but {inst.fmu.name} runs as "
                        f"{inst.kind.label if inst.kind else 'co-simulation'}; remove [instances."
                        f"{inst.name}.solver] or add interface = \"ModelExchange\"")


def fmu_search_path(fmu_dirs: Iterable[str | Path] = ()) -> tuple[list[Path], list[Path]]:
    """(folders looked in before the system file's path, folders looked in after it)."""
    env = [Path(d) for d in os.environ.get(FMU_PATH_ENV, "").split(os.pathsep) if d]
    return [Path(d) for d in fmu_dirs], env


def resolve_fmu(base: Path, ref: str, fmu_dirs: Iterable[str | Path] = (), where: str = "") -> Path:
    """The FMU file an ``fmu = "..."`` entry means, as an absolute path.

    Looked up in this order: by file name in each of ``fmu_dirs`` (``--fmus DIR``: use these
    FMUs whatever the system file says); at ``ref`` relative to ``base`` (the system file's
    folder); by file name in each folder of ``$WMR_COSIM_FMU_PATH`` (os.pathsep-separated: a
    fallback for system files moved away from their FMUs).  Raises :class:`UserError` naming
    every place looked in when there is no such file.
    """
    first, last = fmu_search_path(fmu_dirs)
    name = Path(ref).name
    candidates = [d / name for d in first] + [base / ref] + [d / name for d in last]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    tried = ", ".join(str(c) for c in candidates)
    raise UserError(f"{where or base}: FMU file {ref} not found (looked in {tried}); build the FMUs "
                    f"(`wmr-cosim build --out DIR`) and pass --fmus DIR (or set {FMU_PATH_ENV}), "
                    f"or fix the fmu path, which is relative to the system file")


# ---------------------------------------------------------------------------------------
# Checks


def _check_times(path: Path, start: float, stop: float, step: float) -> None:
    for label, v in (("start", start), ("stop", stop), ("step", step)):
        if not math.isfinite(v):
            raise UserError(f"{path}: {label} = {v} must be a finite number of seconds")
    if step <= 0:
        raise UserError(f"{path}: step = {step} s must be > 0")
    if stop <= start:
        raise UserError(f"{path}: stop = {stop} s must be after start = {start} s")
    steps_between(start, stop, step, path)


def steps_between(start: float, stop: float, step: float, path: Path | None = None) -> int:
    """The integer number of steps ``h`` from ``start`` to ``stop``; a UserError if that
    span is not a whole number of steps (to within 1e-9 of a step)."""
    n = round((stop - start) / step)
    if n > MAX_STEPS:
        raise UserError(f"{path}: (stop - start) / step = {n:.3g} steps, more than a run can hold "
                        f"({MAX_STEPS:.0e}, {MAX_STEPS / 3.6e6 / 24:.0f} days at 1 kHz); "
                        f"shorten the run or take a larger step")
    if abs((stop - start) - n * step) > 1e-9 * step or n < 1:
        raise UserError(f"{path}: stop - start = {stop - start} s is not a whole number of "
                        f"steps of {step} s; choose stop = start + n*step")
    return n


class _FileConnections(ConnectionChecker):
    """The connection rules (:mod:`wmr_cosim.master.connections`) in a system file's words,
    plus the master's own: a type it can pass, matching units, and an input that is not also
    given a value."""

    def __init__(self, path: Path, instances: dict[str, Instance]):
        super().__init__()
        self.path, self.instances = path, instances

    def target(self, c: Connection) -> tuple[str, str]:
        return (c.dst_instance, c.dst_variable)

    def type(self, variable) -> str:
        return transfer_type(variable)

    def check_types(self, c: Connection, src, dst) -> None:
        super().check_types(c, src, dst)
        where = f"{self.path}: connection {c}"
        if transfer_type(src) not in TRANSFER_TYPES:
            raise UserError(f"{where}: {src.type} connections are not supported; "
                            f"connect Real, Integer, Boolean or Enumeration variables")
        u_src, u_dst = variable_unit(src), variable_unit(dst)
        if u_src is not None and u_dst is not None and u_src != u_dst:
            raise UserError(f"{where}: unit mismatch, {c.src_instance}.{c.src_variable} is in "
                            f"[{u_src}] but {c.dst_instance}.{c.dst_variable} expects [{u_dst}]; "
                            f"connect matching quantities or insert a conversion block")

    def check_feed(self, c: Connection, dst) -> None:
        super().check_feed(c, dst)
        if c.dst_variable in self.instances[c.dst_instance].parameters:
            raise UserError(f"{self.path}: instance '{c.dst_instance}', variable '{c.dst_variable}': "
                            f"the input is connected and also given a value; remove the value "
                            f"or the connection")

    def not_from_output(self, c: Connection, src) -> UserError:
        return UserError(f"{self.path}: instance '{c.src_instance}', variable '{c.src_variable}': "
                         f"connection {c} starts at a variable of causality {src.causality}; a "
                         f"connection must start at an output")

    def not_into_input(self, c: Connection, dst) -> UserError:
        return UserError(f"{self.path}: instance '{c.dst_instance}', variable '{c.dst_variable}': "
                         f"connection {c} ends at a variable of causality {dst.causality}; a "
                         f"connection must end at an input")

    def type_mismatch(self, c: Connection, src, dst) -> UserError:
        return UserError(f"{self.path}: connection {c}: type mismatch, {c.src_instance}."
                         f"{c.src_variable} is {src.type} but {c.dst_instance}.{c.dst_variable} is "
                         f"{dst.type}; connect variables of the same type")

    def fed_twice(self, c: Connection, first: Connection) -> UserError:
        return UserError(f"{self.path}: instance '{c.dst_instance}', variable '{c.dst_variable}': "
                         f"input fed twice, by {first.src_instance}.{first.src_variable} "
                         f"and {c.src_instance}.{c.src_variable}; remove one connection")


def _check_connections(system: System) -> None:
    """The connection rules (causality, types, units, double feeding, set-and-connected
    inputs), then unconnected inputs, loops and the connections passed within the step."""
    path = system.path
    rules = _FileConnections(path, system.instances)
    for c in system.connections:
        rules.check(c, system.instances[c.src_instance].variables[c.src_variable],
                    system.instances[c.dst_instance].variables[c.dst_variable])
    fed = rules.fed
    system.warnings = []
    for inst in system.instances.values():
        for var in inst.inputs:
            if (inst.name, var) in fed or var in inst.parameters:
                continue
            start = inst.variables[var].start
            msg = (f"{path}: instance '{inst.name}', variable '{var}': input not connected, "
                   f"its start value {start} is used; connect it or set it under "
                   f"[instances.{inst.name}.parameters] to silence this")
            system.warnings.append(msg)
            warnings.warn(msg, SystemWarning, stacklevel=4)
    loop = find_algebraic_loop(system)
    if loop:
        chain = " -> ".join(loop + [loop[0]])
        assumed = _undeclared_in_loop(system, loop)
        hint = (f" ({', '.join(assumed)} declare no ModelStructure dependencies, which FMI 2.0 "
                f"reads as depending on every input; declare dependencies=\"\" on outputs that do "
                f"not feed through)" if assumed else "")
        raise UserError(f"{path}: algebraic loop {chain}: each output in it depends on an input "
                        f"at the same instant{hint}; break the loop with a block that has state "
                        f"or a delay")
    _check_in_step(system)


def _check_in_step(system: System) -> None:
    """Connections passed within the macro step need their producer to step first: no cycle
    of them, and an explicit order that respects them."""
    import networkx as nx

    path = system.path
    marked = [c for c in system.connections if c.same_step or system.in_step(c)]
    g = nx.DiGraph()
    for c in marked:
        if c.src_instance == c.dst_instance:
            raise UserError(f"{path}: connection {c}: an instance cannot pass a value to itself within "
                            f"the macro step; write '->' (the value at t_k)")
        g.add_edge(c.src_instance, c.dst_instance)
    try:
        cycle = nx.find_cycle(g)
    except nx.NetworkXNoCycle:
        cycle = None
    if cycle:
        raise UserError(in_step_cycle_message(system, cycle, marked))
    if system.order is not None and system.sampling == "sampled":
        pos = {n: i for i, n in enumerate(system.order)}
        for c in marked:
            if pos[c.src_instance] > pos[c.dst_instance]:
                raise UserError(f"{path}: [system] order steps '{c.dst_instance}' before '{c.src_instance}' "
                                f"but connection {c} passes a value within the macro step; put "
                                f"'{c.src_instance}' first or write '->'")


def _check_value(path: Path, inst: Instance, var: str, value: Any, connected: set,
                 *, from_text: bool) -> Any:
    """Check that ``value`` may be set on ``inst.var``, convert it to its type and check it
    against the variable's FMI ``min``/``max`` (and that a Real is finite)."""
    sv = _get_variable(path, inst, var, "is given a value", "value")
    value = _converted_value(path, inst, var, sv, value, connected, from_text=from_text)
    if transfer_type(sv) in ("Real", "Integer", "Integer64") and not isinstance(value, bool):
        _check_range(path, inst, sv, value)
    return value


def _check_range(path: Path, inst: Instance, sv, value) -> None:
    where = f"{path}: instance '{inst.name}', variable '{sv.name}'"
    if isinstance(value, float) and not math.isfinite(value):
        raise UserError(f"{where}: value {value!r} is not finite; give a finite number")
    low = float(sv.min) if sv.min is not None else -math.inf
    high = float(sv.max) if sv.max is not None else math.inf
    if not low <= value <= high:
        unit = f" {inst.unit(sv.name)}" if transfer_type(sv) == "Real" and inst.unit(sv.name) else ""
        bounds = (f"[{sv.min}, {sv.max}]" if sv.min is not None and sv.max is not None else
                  f">= {sv.min}" if sv.min is not None else f"<= {sv.max}")
        raise UserError(f"{where}: value {value!r} is out of its range {bounds}{unit} "
                        f"({inst.fmu.name}'s min/max); give a value in range")


def _converted_value(path: Path, inst: Instance, var: str, sv, value: Any, connected: set,
                     *, from_text: bool) -> Any:
    where = f"{path}: instance '{inst.name}', variable '{var}'"
    if sv.causality not in ("parameter", "input") or sv.variability == "constant":
        raise UserError(f"{where}: has causality {sv.causality} and variability "
                        f"{sv.variability}; only parameters and inputs can be given a value")
    if (inst.name, var) in connected:
        raise UserError(f"{where}: the input is connected and also given a value; remove the "
                        f"value or the connection")
    t = transfer_type(sv)
    if t == "Integer64":
        t = "Integer"
    bad = UserError(f"{where}: value {value!r} is not a valid {sv.type}; give a "
                    + {"Real": "number", "Integer": "whole number", "Enumeration": "whole number",
                       "Boolean": "true or false", "String": "string"}.get(t, "value"))
    if from_text:
        text = str(value).strip()
        try:
            if t == "Real":
                return float(text)
            if t in ("Integer", "Enumeration"):
                return int(text)
            if t == "Boolean":
                if text.lower() in ("true", "1"):
                    return True
                if text.lower() in ("false", "0"):
                    return False
                raise bad
            return text
        except ValueError:
            raise bad from None
    if t == "Real" and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if t in ("Integer", "Enumeration") and isinstance(value, int) and not isinstance(value, bool):
        return value
    if t == "Boolean" and isinstance(value, bool):
        return value
    if t == "String" and isinstance(value, str):
        return value
    raise bad


def find_algebraic_loop(system: System) -> list[str]:
    """One cycle of same-instant dependencies, as ``["a.y", "b.u", "b.y", "a.u"]``; [] if none.

    Nodes are instance variables; edges run along every connection (output -> input) and,
    inside an FMU, from each input to each output that depends on it (ModelStructure
    ``dependencies``; a missing attribute means every input, per FMI 2.0).  Of the loops,
    the one through the variable named first is reported, as a shortest cycle through it.
    """
    import networkx as nx

    g = nx.DiGraph()
    for c in system.connections:
        g.add_edge(f"{c.src_instance}.{c.src_variable}", f"{c.dst_instance}.{c.dst_variable}")
    for inst in system.instances.values():
        for inp, outs in feedthrough(inst.model_description).items():
            g.add_node(f"{inst.name}.{inp}")
            g.add_edges_from((f"{inst.name}.{inp}", f"{inst.name}.{o}") for o in outs)
    rank = {n: i for i, n in enumerate(g)}
    loops = [c for c in nx.strongly_connected_components(g) if len(c) > 1]
    if not loops:
        return []
    start = min((min(c, key=rank.__getitem__) for c in loops), key=rank.__getitem__)
    comp = g.subgraph(next(c for c in loops if start in c))
    back = [nx.shortest_path(comp, nxt, start) for nxt in comp.successors(start)]
    return [start] + min(back, key=len)[:-1]


def _undeclared_in_loop(system: System, loop: list[str]) -> list[str]:
    out = []
    for node in loop:
        inst_name, var = node.split(".", 1)
        md = system.instances[inst_name].model_description
        for u in md.outputs:
            if u.variable.name == var and u.dependencies is None:
                out.append(f"{inst_name}.{var}")
    return out


def derived_order(names: list[str], connections: Iterable[Connection],
                  in_step: Iterable[Connection] = ()) -> list[str]:
    """Producers before consumers on the condensation of the instance graph; ties and
    the inside of feedback loops by declaration order, except that inside a loop the
    producers of ``in_step`` connections come before their consumers (see System.execution_order)."""
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(names)
    g.add_edges_from((c.src_instance, c.dst_instance) for c in connections
                     if c.src_instance != c.dst_instance)
    rank = {n: i for i, n in enumerate(names)}
    cond = nx.condensation(g)
    first = {c: min(rank[n] for n in cond.nodes[c]["members"]) for c in cond}
    order: list[str] = []
    inner = nx.DiGraph()
    inner.add_edges_from((c.src_instance, c.dst_instance) for c in in_step
                         if c.src_instance != c.dst_instance)
    for c in nx.lexicographical_topological_sort(cond, key=first.__getitem__):
        members = cond.nodes[c]["members"]
        sub = nx.DiGraph()
        sub.add_nodes_from(members)
        sub.add_edges_from(e for e in inner.edges if e[0] in members and e[1] in members)
        if nx.is_directed_acyclic_graph(sub):
            order.extend(nx.lexicographical_topological_sort(sub, key=rank.__getitem__))
        else:   # reported by validation (_check_in_step)
            order.extend(sorted(members, key=rank.__getitem__))
    return order


# ---------------------------------------------------------------------------------------
# Parsing helpers


def _parse_connections(path: Path, entries: Any, instances: dict[str, Instance]) -> list[Connection]:
    if not isinstance(entries, list):
        raise UserError(f"{path}: connections must be a list, e.g. "
                        f"connections = [\"plant.x -> controller.x\"]")
    rules = _FileConnections(path, instances)
    result: list[Connection] = []
    for entry in entries:
        same_step = False
        if isinstance(entry, str):
            arrow = "=>" if "=>" in entry and "->" not in entry else "->"
            left, found, right = entry.partition(arrow)
            if not found:
                raise UserError(f"{path}: connection {entry!r} has no '->'; write "
                                f"\"producer.output -> consumer.input\" or \"producer -> consumer\" "
                                f"('=>' for a value passed within the macro step)")
            src, dst = left.strip(), right.strip()
            same_step = arrow == "=>"
        elif isinstance(entry, dict) and {"from", "to"} <= set(entry) <= {"from", "to", "same_step"}:
            src, dst = str(entry["from"]).strip(), str(entry["to"]).strip()
            same_step = entry.get("same_step", False)
            if not isinstance(same_step, bool):
                raise UserError(f"{path}: connection {entry!r}: same_step must be true or false")
        else:
            raise UserError(f"{path}: connection {entry!r} must be a string \"a.x -> b.x\" (or "
                            f"\"a.x => b.x\") or a table {{from = \"a.x\", to = \"b.x\"}}")
        label = f"{src} {'=>' if same_step else '->'} {dst}"
        s_inst, _, s_var = src.partition(".")
        d_inst, _, d_var = dst.partition(".")
        s = _get_instance(path, instances, s_inst, f"connection {label}")
        d = _get_instance(path, instances, d_inst, f"connection {label}")
        if bool(s_var) != bool(d_var):
            raise UserError(f"{path}: connection {label}: name a variable on both sides, or on "
                            f"neither for the same-name shorthand")
        if not s_var:
            d_inputs = set(d.inputs)
            matched = [o for o in s.outputs if o in d_inputs]
            if not matched:
                raise UserError(f"{path}: connection {label}: no output of '{s_inst}' has the "
                                f"name of an input of '{d_inst}'; connect variables explicitly")
            result.extend(Connection(s_inst, o, d_inst, o, same_step) for o in matched)
            continue
        conn = Connection(s_inst, s_var, d_inst, d_var, same_step)   # str(conn) == label
        # Each end's causality is checked as it is read (before the next lookup), so a file
        # with several problems reports the first one written; _check_connections checks again.
        rules.check_source(conn, _get_variable(path, s, s_var, f"in connection {label}", "output"))
        rules.check_target(conn, _get_variable(path, d, d_var, f"in connection {label}", "input"))
        result.append(conn)
    return result


def _get_instance(path: Path, instances: dict[str, Instance], name: str, context: str) -> Instance:
    if name not in instances:
        known = ", ".join(instances)
        raise UserError(f"{path}: {context}: unknown instance '{name}'; the instances are {known}")
    return instances[name]


def _get_variable(path: Path, inst: Instance, var: str, context: str, role: str = "any"):
    """``inst``'s variable ``var``, or a UserError naming the file, instance and variable, with the
    near names of the ``role`` it was used for (see :mod:`near_names`) or what the FMU has."""
    variables = inst.variables
    if var not in variables:
        from .near_names import did_you_mean, near_names

        near = near_names(var, variables, role)
        if near:
            hint = did_you_mean(near)
        else:
            hint = (f"its inputs are {', '.join(inst.inputs) or 'none'} and its outputs "
                    f"{', '.join(inst.outputs) or 'none'}")
            if role == "value":
                params = [n for n, v in variables.items() if v.causality == "parameter"]
                hint += f" (parameters: {', '.join(params) or 'none'})"
        raise UserError(f"{path}: instance '{inst.name}', variable '{var}' {context} but "
                        f"{inst.fmu.name} has no such variable; {hint} (`wmr-cosim info "
                        f"{inst.fmu.name}` lists its variables)")
    return variables[var]


def _number(path: Path, table: dict, key: str, default):
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{path}: [system] {key} = {value!r} must be a number of seconds")
    return float(value)


# ---------------------------------------------------------------------------------------
# Conversion to and from the engine-neutral dict (used by wmr_cosim.master.ssp) and TOML writing


def system_to_dict(system: System) -> dict:
    """The engine-neutral dict of :mod:`wmr_cosim.master.ssp`: instances (fmu, parameters,
    decimation, interface, solver), connections as ``("a.x", "b.x")`` pairs (``same_step``: those
    written ``=>``), start, stop, step, sampling, algorithm, order."""
    from .solvers import solver_table

    return {
        "instances": {
            n: {"fmu": str(i.fmu), "parameters": dict(i.parameters),
                **({"decimation": i.decimation} if i.decimation != 1 else {}),
                **({"interface": i.kind.interface} if i.kind is not None and i.kind.model_exchange
                   else {}),
                **({"solver": solver_table(i.solver)} if solver_table(i.solver) else {})}
            for n, i in system.instances.items()
        },
        "connections": [(f"{c.src_instance}.{c.src_variable}", f"{c.dst_instance}.{c.dst_variable}")
                        for c in system.connections],
        "same_step": [(f"{c.src_instance}.{c.src_variable}", f"{c.dst_instance}.{c.dst_variable}")
                      for c in system.connections if c.same_step],
        "start": system.start, "stop": system.stop, "step": system.step,
        "sampling": system.sampling, "algorithm": system.algorithm,
        **({"order": list(system.order)} if system.order is not None else {}),
    }


def write_system_toml(spec: dict, path: str | Path, *, name: str | None = None,
                      algorithm: str | None = None) -> Path:
    """Write an engine-neutral system dict (see :func:`system_to_dict`) as a system file.

    FMU paths are written relative to the file's folder when they lie below it, so
    the folder can be moved as a whole.  The result loads with :func:`load_system`.
    """
    import tomli_w

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    base = path.parent.resolve()
    system: dict[str, Any] = {}
    if name:
        system["name"] = name
    system.update(start=float(spec.get("start", 0.0)), stop=float(spec["stop"]), step=float(spec["step"]))
    algorithm = algorithm or spec.get("algorithm")
    if algorithm and algorithm != "gauss-seidel":
        system["algorithm"] = algorithm
    if spec.get("order"):
        system["order"] = list(spec["order"])
    if spec.get("sampling") and spec["sampling"] != "sampled":
        system["sampling"] = spec["sampling"]
    instances: dict[str, Any] = {}
    for inst, ispec in spec["instances"].items():
        fmu = Path(ispec["fmu"]).resolve()
        try:
            rel = os.path.relpath(fmu, base)
        except ValueError:  # another drive on Windows
            rel = str(fmu)
        entry: dict[str, Any] = {"fmu": Path(rel).as_posix() if not rel.startswith("..") else str(fmu)}
        if ispec.get("decimation", 1) != 1:
            entry["decimation"] = int(ispec["decimation"])
        if ispec.get("interface"):
            entry["interface"] = ispec["interface"]
        if ispec.get("solver"):
            entry["solver"] = dict(ispec["solver"])
        if ispec.get("parameters"):
            entry["parameters"] = dict(ispec["parameters"])
        instances[inst] = entry
    same = {tuple(c) for c in spec.get("same_step") or ()}
    doc = {"connections": [f"{a} {'=>' if (a, b) in same else '->'} {b}"
                           for a, b in spec.get("connections", [])],
           "system": system, "instances": instances}
    path.write_text("# Co-simulation system file (schema: wmr_cosim.master.system).\n\n"
                    + tomli_w.dumps(doc, multiline_strings=False))
    return path


# ---------------------------------------------------------------------------------------
# Loading from text (wmr_cosim.sweep: a Dask worker gets a system file's text and
# its FMUs as data, never the client's paths)


def load_system_text(text: str, path: str | Path, fmus: dict[str, str | Path]) -> System:
    """A system from the text of a system file whose FMUs are given, not looked up.

    ``path`` names the file in messages (and is the base of any path the text still
    resolves); ``fmus`` maps instance names to FMU files, used instead of the text's
    ``fmu = "..."`` entries (an instance not in it resolves its entry as :func:`load_system`
    does).  Checked exactly like :func:`load_system`.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"{path}: not valid TOML ({e}); fix the syntax") from None
    instances = doc.get("instances")
    if isinstance(instances, dict):
        for name, spec in instances.items():
            if isinstance(spec, dict) and name in fmus:
                spec["fmu"] = str(Path(fmus[name]).resolve())
    return _build(path, doc, [])
