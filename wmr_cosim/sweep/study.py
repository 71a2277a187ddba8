"""Robustness studies: parameter sweeps and Monte Carlo runs of system files, on Dask.

``wmr-cosim sweep STUDY.toml`` (or :func:`run_study`) expands a study file into runs,
checks every run before the first one starts, executes them on Dask distributed (a
``LocalCluster`` of worker processes by default, or an existing scheduler), computes
the metrics of each run on the worker and writes one table of all runs as they finish.

Study file schema
=================

Paths are relative to the study file.  Every table and key is checked; an unknown key,
parameter, distribution or an empty range is a :class:`wmr_cosim.master.errors.UserError` naming
the study file and the entry, raised before any run.

.. code-block:: toml

    [study]
    name = "disturbance_sweep"   # optional; default: the file name without .toml
    stop = 20.0                  # optional: override every system's stop time [s]
    step = 0.001                 # optional: override every system's base step [s]
    metrics_from = 5.0           # optional: start of the metric window [s] (Table 1: 5 s)
    samples = 20                 # random studies: draws of the distribution parameters
    seed = 0                     # random studies: seed of the sampler (default 0)
    output = "../results/disturbance_sweep.parquet"
                                 # optional; default results/<name>.parquet under the
                                 # current folder (.csv if pyarrow is not installed)
    figure = "../results/disturbance_sweep.png"   # optional; default beside the output
    metrics = ["table1", "max_position_error", "rms_torque", "time_saturated"]
                                 # optional; default all four
    instances = { plant = "plant", trajectory = "trajectory", controller = "controller" }
                                 # optional: which instances the metrics read

    [systems]                    # label = system file; every combination runs on each
    IAFC = "../systems/iafc_circle.toml"
    "F&L" = "../systems/fl_circle.toml"

    [parameters.constant]        # one swept parameter = one column of the table
    set = ["disturbance.constant_r", "disturbance.constant_l"]  # "inst.var" or a list
    values = [0.0, 6.0, 12.0]    # grid: explicit values, or
    # linspace = [0.0, 12.0, 5]  # grid: start, stop, count (both ends included)
    # logspace = [0.1, 5.0, 4]   # grid: geometric, start, stop, count

    [parameters.noise]
    set = "plant.noise_accel_std"
    distribution = "uniform"     # random: uniform (low, high), normal (mean, std),
    low = 0.0                    #   lognormal (mean, sigma of log), loguniform (low,
    high = 0.5                   #   high), integers (low, high inclusive), choice (values)

    [parameters.controller]
    set = "controller.fmu"       # "inst.fmu" swaps the instance's FMU (values are FMU
    values = ["../build/fmus/AfcController.fmu", "../build/fmus/IafcController.fmu"]

The runs are: every system x every combination of the grid parameters x (for a random
study, one that has distribution parameters) ``samples`` draws.  Draw ``j`` is the same
for every system and grid point (common random numbers: controllers are compared on the
same disturbances), and the draws depend only on ``seed`` and the parameter order.

Metrics (per run)
=================
``x_pct``, ``y_pct``, ``phi_pct``, ``avg_pct``: Table 1's percentage deviations
(:func:`wmr_cosim.components.metrics.table1_row`) over ``t >= metrics_from``;
``max_position_error`` [m] (:func:`wmr_cosim.components.metrics.max_position_error`, same window);
``rms_torque`` [N m]: RMS of both wheels' motor commands over the same window;
``time_saturated`` [s]: the controller's ``time_saturated`` output at the end.

Results
=======
One table, a row per run: ``run_id`` (a hash of everything that defines the run: the
system label, the system file's content without its ``fmu`` paths and ``output``, the
content of every FMU it uses, the values, times and sample; so moving the files or
editing a comment keeps it, changing an FMU or a parameter does not),
``system``, ``sample`` (-1 in grid studies), one column per parameter (an FMU swap
shows the FMU's file name), the metrics, ``status`` ("ok" or "error"), ``message``,
``wall_time`` (the run on its worker, metrics included), ``setup_time`` and ``loop_time``
(the engine's set-up and stepping loop) [s] and ``worker``.  It is rewritten atomically after every finished run,
so a killed study loses nothing that finished, and a rerun skips every run whose
``run_id`` is in the table (rows of runs the study no longer has are dropped).  A run
that fails (an FMU error, a NaN) is a row with status "error": it is not retried.

Execution
=========
Each Dask worker keeps one :class:`wmr_cosim.master.engine.Session`: it loads each FMU once and
resets and re-initializes its instances for the next run instead of unpacking and
instantiating them again.  ``workers=0`` runs everything in this process, one after
another (the same session reuse; ``reuse=False`` instantiates per run as ``wmr-cosim
run`` does).

What a worker gets (nothing by hand but ``pip install wmr-cosim==<this version>``; see
the README, "Running on a cluster"): the study's system files as text and its FMUs as
bytes, read once on the client and keyed by their SHA-256; a worker plugin
(:func:`_files_plugin`, also run on workers that join later) writes them under the
worker's ``local_directory`` (``wmr-cosim-files/<sha256>/<file name>``), and a run names
its files by hash only, so no client path is used on a worker
(:func:`wmr_cosim.master.system.load_system_text`).  The
task function and the checks are pickled by value: the scheduler needs only dask and
distributed, and a worker that lacks wmr_cosim (or one of its modules) or runs another
wmr-cosim version fails the study at once with a one-line
:class:`wmr_cosim.master.errors.UserError` naming it, instead of dying on the task and
leaving the client waiting.  Every worker is checked before the first run
(:func:`check_workers`); a worker that joins later is checked by its first task.

A worker that dies takes only its running tasks with it; Dask reruns them elsewhere and
the table gets each run once.  A run whose workers keep dying (Dask's
``distributed.scheduler.allowed-failures``, default 3, then ``KilledWorker``) is an error
row.  With no worker on the scheduler for :data:`NO_WORKERS_TIMEOUT` seconds the study
stops with a message (what finished is in the table; rerun to resume).  Scheduler and
workers must run this client's Python minor version (checked: the task code is bytecode).
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import sys
import threading
import time
import tomllib
import uuid
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from wmr_cosim.master.errors import SystemWarning, UserError
from wmr_cosim.master.toml_files import unknown_keys

_STUDY_KEYS = {"name", "stop", "step", "metrics_from", "samples", "seed", "output", "figure",
               "metrics", "instances"}
_TOP_KEYS = {"study", "systems", "parameters"}
_GRID_KINDS = ("values", "linspace", "logspace")
#: distribution -> its keys
DISTRIBUTIONS = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "lognormal": ("mean", "sigma"),
    "loguniform": ("low", "high"),
    "integers": ("low", "high"),
    "choice": ("values",),
}
METRICS = ("table1", "max_position_error", "rms_torque", "time_saturated")
COLUMN_UNITS = {"x_pct": "%", "y_pct": "%", "phi_pct": "%", "avg_pct": "%", "max_position_error": "m",
                "rms_torque": "N.m", "time_saturated": "s"}


def _axis_label(metric: str) -> str:
    unit = COLUMN_UNITS.get(metric)
    return f"{metric} [{unit}]" if unit else metric
METRIC_COLUMNS = {"table1": ("x_pct", "y_pct", "phi_pct", "avg_pct"),
                  "max_position_error": ("max_position_error",),
                  "rms_torque": ("rms_torque",), "time_saturated": ("time_saturated",)}
_ROLES = ("plant", "trajectory", "controller")


@dataclass
class Parameter:
    """One swept parameter: ``name`` (its column), ``targets`` ("inst.var"), and either
    grid ``values`` or a ``distribution`` with its ``args``."""

    name: str
    targets: list[str]
    values: list | None = None
    distribution: str | None = None
    args: dict = field(default_factory=dict)

    @property
    def is_fmu(self) -> bool:
        return self.targets[0].endswith(".fmu")


@dataclass
class Study:
    """A loaded, checked study (see the module docstring); :func:`load_study` builds it."""

    path: Path
    name: str
    systems: dict[str, Path]
    parameters: list[Parameter]
    stop: float | None
    step: float | None
    metrics_from: float
    samples: int
    seed: int
    output: Path
    figure: Path
    metrics: list[str]
    roles: dict[str, str]
    runs: list[dict] = field(default_factory=list)
    fmu_dirs: list[Path] = field(default_factory=list)
    #: What the workers get: {sha256: (file name, bytes)} of every system file and FMU
    files: dict[str, tuple[str, bytes]] = field(default_factory=dict, repr=False)
    #: {sha256: the client's path} of the same files (serial runs use them in place)
    file_paths: dict[str, Path] = field(default_factory=dict, repr=False)

    @property
    def random(self) -> bool:
        return any(p.distribution for p in self.parameters)

    @property
    def columns(self) -> list[str]:
        """The table's columns in order."""
        cols = ["run_id", "system", "sample"] + [p.name for p in self.parameters]
        for m in self.metrics:
            cols.extend(METRIC_COLUMNS[m])
        return cols + ["status", "message", "wall_time", "setup_time", "loop_time", "worker"]


# ---------------------------------------------------------------------------------------
# Loading and checking


def load_study(path: str | Path, fmu_dirs=()) -> Study:
    """Read a study file, expand it into runs and check every run (nothing runs).

    ``fmu_dirs`` (``--fmus DIR``) are looked in first for the systems' FMUs, by file name."""
    from wmr_cosim.master.toml_files import read_toml

    path = Path(path)
    doc = read_toml(path, "study file")
    unknown_keys(path, "the top level", doc, _TOP_KEYS)
    sd = doc.get("study", {})
    if not isinstance(sd, dict):
        raise UserError(f"{path}: 'study' must be a table [study]")
    unknown_keys(path, "[study]", sd, _STUDY_KEYS)
    name = sd.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise UserError(f"{path}: [study] name must be a non-empty string")
    stop = _opt_number(path, sd, "stop", positive=True)
    step = _opt_number(path, sd, "step", positive=True)
    metrics_from = _opt_number(path, sd, "metrics_from")
    metrics_from = 5.0 if metrics_from is None else metrics_from
    seed = sd.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise UserError(f"{path}: [study] seed = {seed!r} must be an integer >= 0")
    metrics = sd.get("metrics", list(METRICS))
    if not isinstance(metrics, list) or not metrics:
        raise UserError(f"{path}: [study] metrics must be a non-empty list of {', '.join(METRICS)}")
    for m in metrics:
        if m not in METRICS:
            raise UserError(f"{path}: [study] metrics: unknown metric {m!r}; "
                            f"the metrics are {', '.join(METRICS)}")
    roles = dict(zip(_ROLES, _ROLES))
    inst = sd.get("instances", {})
    if not isinstance(inst, dict):
        raise UserError(f"{path}: [study] instances must be a table, e.g. {{plant = \"plant\"}}")
    for k, v in inst.items():
        if k not in _ROLES or not isinstance(v, str):
            raise UserError(f"{path}: [study] instances: {k!r} = {v!r}; the keys are "
                            f"{', '.join(_ROLES)}, each an instance name")
        roles[k] = v

    systems_doc = doc.get("systems")
    if not isinstance(systems_doc, dict) or not systems_doc:
        raise UserError(f"{path}: no [systems] table; add one, e.g. IAFC = \"../systems/iafc_circle.toml\"")
    systems = {}
    for label, file in systems_doc.items():
        if not isinstance(file, str):
            raise UserError(f"{path}: [systems] {label}: must be a system file path string")
        systems[label] = (path.parent / file).resolve()

    params_doc = doc.get("parameters", {})
    if not isinstance(params_doc, dict):
        raise UserError(f"{path}: 'parameters' must hold tables [parameters.NAME]")
    parameters = [_parse_parameter(path, n, spec) for n, spec in params_doc.items()]
    is_random = any(p.distribution for p in parameters)
    samples = sd.get("samples")
    if is_random:
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise UserError(f"{path}: [study] samples = {samples!r}: a study with distribution "
                            f"parameters needs samples = N (an integer >= 1)")
    elif samples is not None:
        raise UserError(f"{path}: [study] samples is only for studies with distribution "
                        f"parameters; remove it or give a parameter a distribution")

    try:
        import pyarrow  # noqa: F401
        ext = ".parquet"
    except ImportError:
        ext = ".csv"
    out = sd.get("output")
    if out is None:
        output = Path("results") / f"{name}{ext}"
    elif isinstance(out, str) and out:
        output = path.parent / out
        if output.suffix == ".parquet" and ext == ".csv":
            output = output.with_suffix(".csv")
        elif output.suffix not in (".parquet", ".csv"):
            raise UserError(f"{path}: [study] output = {out!r} must end in .parquet or .csv")
    else:
        raise UserError(f"{path}: [study] output must be a file name string")
    fig = sd.get("figure")
    figure = output.with_suffix(".png") if fig is None else path.parent / str(fig)

    study = Study(path=path, name=name, systems=systems, parameters=parameters, stop=stop,
                  step=step, metrics_from=metrics_from, samples=samples or 1, seed=seed,
                  output=output, figure=figure, metrics=list(metrics), roles=roles,
                  fmu_dirs=[Path(d).resolve() for d in fmu_dirs])
    study.runs = _expand(study)
    return study


def _parse_parameter(path: Path, name: str, spec: Any) -> Parameter:
    where = f"{path}: [parameters.{name}]"
    if not isinstance(spec, dict):
        raise UserError(f"{where}: must be a table with set = \"instance.variable\" and values")
    kinds = [k for k in _GRID_KINDS if k in spec] + (["distribution"] if "distribution" in spec else [])
    dist = spec.get("distribution")
    allowed = {"set", *_GRID_KINDS, "distribution"} | (set(DISTRIBUTIONS.get(dist, ())) if dist else set())
    if dist is not None and dist not in DISTRIBUTIONS:
        raise UserError(f"{where}: unknown distribution {dist!r}; use one of "
                        f"{', '.join(DISTRIBUTIONS)}")
    unknown_keys(path, f"[parameters.{name}]", spec, allowed)
    targets = spec.get("set")
    if isinstance(targets, str):
        targets = [targets]
    if (not isinstance(targets, list) or not targets
            or not all(isinstance(t, str) and "." in t for t in targets)):
        raise UserError(f"{where}: set = {spec.get('set')!r} must name \"instance.variable\" "
                        f"(or a list of them)")
    fmu_targets = [t for t in targets if t.endswith(".fmu")]
    if fmu_targets and len(targets) > 1:
        raise UserError(f"{where}: an FMU swap ({fmu_targets[0]}) must be the only target")
    if len(kinds) != 1:
        raise UserError(f"{where}: give exactly one of values, linspace, logspace or "
                        f"distribution (found {', '.join(kinds) or 'none'})")
    p = Parameter(name=name, targets=targets)
    kind = kinds[0]
    if kind == "distribution":
        if fmu_targets:
            raise UserError(f"{where}: an FMU swap takes values = [...], not a distribution")
        args = {}
        for k in DISTRIBUTIONS[dist]:
            if k not in spec:
                raise UserError(f"{where}: distribution {dist!r} needs "
                                f"{' and '.join(DISTRIBUTIONS[dist])}")
            args[k] = spec[k]
        _check_distribution(where, dist, args)
        p.distribution, p.args = dist, args
        return p
    if kind == "values":
        vals = spec["values"]
        if not isinstance(vals, list):
            raise UserError(f"{where}: values must be a list")
        if not vals:
            raise UserError(f"{where}: values is empty; give at least one value")
        if fmu_targets:
            if not all(isinstance(v, str) for v in vals):
                raise UserError(f"{where}: the values of an FMU swap are FMU file paths")
            vals = [str((path.parent / v).resolve()) for v in vals]
        p.values = list(vals)
        return p
    rng = spec[kind]
    if (not isinstance(rng, list) or len(rng) != 3
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in rng)
            or not isinstance(rng[2], int)):
        raise UserError(f"{where}: {kind} = {rng!r} must be [start, stop, count] with an "
                        f"integer count")
    a, b, n = rng
    if n < 1:
        raise UserError(f"{where}: {kind} = {rng!r} is an empty range (count {n}); "
                        f"give a count >= 1")
    if kind == "logspace":
        if not (a > 0 and b > 0):
            raise UserError(f"{where}: logspace = {rng!r} needs start and stop > 0")
        vals = np.geomspace(a, b, n)
    else:
        vals = np.linspace(a, b, n)
    p.values = [float(v) for v in vals]
    return p


def _check_distribution(where: str, dist: str, args: dict) -> None:
    if dist == "choice":
        if not isinstance(args["values"], list) or not args["values"]:
            raise UserError(f"{where}: distribution 'choice' needs a non-empty values list")
        return
    for k, v in args.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise UserError(f"{where}: {k} = {v!r} must be a finite number")
    if dist in ("uniform", "loguniform", "integers") and not args["low"] <= args["high"]:
        raise UserError(f"{where}: low = {args['low']} > high = {args['high']}: an empty range")
    if dist == "loguniform" and not args["low"] > 0:
        raise UserError(f"{where}: loguniform needs low > 0")
    if dist == "integers" and not all(isinstance(args[k], int) for k in ("low", "high")):
        raise UserError(f"{where}: integers needs integer low and high")
    if dist == "normal" and args["std"] < 0 or dist == "lognormal" and args["sigma"] < 0:
        raise UserError(f"{where}: the spread must be >= 0")


def _draw(rng: np.random.Generator, p: Parameter, n: int) -> list:
    a = p.args
    if p.distribution == "uniform":
        return [float(v) for v in rng.uniform(a["low"], a["high"], n)]
    if p.distribution == "normal":
        return [float(v) for v in rng.normal(a["mean"], a["std"], n)]
    if p.distribution == "lognormal":
        return [float(v) for v in rng.lognormal(a["mean"], a["sigma"], n)]
    if p.distribution == "loguniform":
        return [float(v) for v in np.exp(rng.uniform(math.log(a["low"]), math.log(a["high"]), n))]
    if p.distribution == "integers":
        return [int(v) for v in rng.integers(a["low"], a["high"], n, endpoint=True)]
    idx = rng.integers(0, len(a["values"]), n)
    return [a["values"][i] for i in idx]


def _expand(study: Study) -> list[dict]:
    """Every run as a plain dict (what a worker receives); every one checked here."""
    from wmr_cosim.master.system import load_system

    grid = [p for p in study.parameters if p.values is not None]
    rand = [p for p in study.parameters if p.distribution]
    rng = np.random.default_rng(study.seed)
    draws = {p.name: _draw(rng, p, study.samples) for p in rand}
    samples = range(study.samples) if rand else [-1]
    loaded: dict = {}
    checked: dict = {}
    shas: dict[Path, str] = {}
    runs, seen = [], set()
    for label, sys_path in study.systems.items():
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SystemWarning)
                base = load_system(sys_path, fmu_dirs=study.fmu_dirs)
        except UserError as e:
            raise UserError(f"{study.path}: [systems] {label}: {e}") from None
        system_sha = _ship(study, sys_path, shas)
        system_digest = _system_digest(study.files[system_sha][1])
        instance_fmus = {n: _ship(study, i.fmu, shas) for n, i in base.instances.items()}
        if study.stop is not None or study.step is not None:
            try:
                base = base.with_times(stop=study.stop, step=study.step)
            except UserError as e:
                raise UserError(f"{study.path}: [study] stop/step for system {label}: {e}") from None
        for combo in itertools.product(*[p.values for p in grid]):
            for j in samples:
                chosen = dict(zip([p.name for p in grid], combo))
                chosen.update({p.name: draws[p.name][j] for p in rand})
                values, fmus = {}, {}
                for p in study.parameters:
                    for t in p.targets:
                        if p.is_fmu:
                            fmus[t[:-4]] = chosen[p.name]
                        else:
                            values[t] = chosen[p.name]
                run = {"system": label, "system_file": sys_path.name, "sample": j,
                       "params": {p.name: (Path(chosen[p.name]).name if p.is_fmu else chosen[p.name])
                                  for p in study.parameters},
                       "values": values, "fmus": fmus, "stop": study.stop, "step": study.step,
                       "metrics_from": study.metrics_from, "metrics": study.metrics,
                       "roles": study.roles}
                _check_run(study, base, run, loaded, checked)
                # From here on the run names its files by content hash only (what a worker
                # gets); the client's paths stay in study.file_paths.
                run["fmus"] = {n: _ship(study, Path(f), shas) for n, f in fmus.items()}
                run.update(system_sha=system_sha, system_digest=system_digest,
                           instance_fmus=instance_fmus)
                run["files"] = {sha: study.files[sha][0] for sha in
                                (system_sha, *instance_fmus.values(), *run["fmus"].values())}
                run["run_id"] = _run_id(run)
                if run["run_id"] not in seen:
                    seen.add(run["run_id"])
                    runs.append(run)
    return runs


def _entry_of(study: Study, target: str) -> str:
    for p in study.parameters:
        if target in p.targets or target == p.name:
            return f"[parameters.{p.name}]"
    return "[study]"


def _check_run(study: Study, base, run: dict, loaded: dict, checked: dict) -> None:
    """Raise a UserError naming the study entry if this run cannot start."""
    key = (run["system"], tuple(sorted(run["fmus"].items())))
    system = loaded.get(key)
    if system is None:
        try:
            system = with_fmus(base, run["fmus"])
        except UserError as e:
            inst = next(iter(run["fmus"]))
            raise UserError(f"{study.path}: {_entry_of(study, inst + '.fmu')}: {e}") from None
        loaded[key] = system
        roles = run["roles"]
        need = {roles["plant"]: ("x", "y", "phi"), roles["trajectory"]: ("x_r", "y_r", "phi_r")}
        if "rms_torque" in study.metrics or "time_saturated" in study.metrics:
            need[roles["controller"]] = ("tau_r", "tau_l", "time_saturated")
        for inst, vars_ in need.items():
            if inst not in system.instances:
                raise UserError(f"{study.path}: [study] instances: system {run['system']} "
                                f"({system.path}) has no instance '{inst}' for the metrics; "
                                f"name it in [study] instances")
            missing = [v for v in vars_ if v not in system.instances[inst].record]
            if missing:
                raise UserError(f"{study.path}: system {run['system']}: the metrics need "
                                f"{inst}.{missing[0]} recorded ({system.path})")
        if not system.start <= study.metrics_from < system.stop:
            raise UserError(f"{study.path}: [study] metrics_from = {study.metrics_from} s must "
                            f"lie in [start, stop) = [{system.start}, {system.stop}) s of "
                            f"system {run['system']}")
    # with_values checks names, causality and types; one value per target at a time so
    # the message names the entry.
    for target, value in run["values"].items():
        ck = (key, target, repr(value))
        if ck in checked:
            continue
        try:
            system.with_values({target: value})
        except UserError as e:
            raise UserError(f"{study.path}: {_entry_of(study, target)} sets {target} = "
                            f"{value!r} on system {run['system']}: {e}") from None
        checked[ck] = True


def with_fmus(system, fmus: dict[str, str]):
    """A copy of ``system`` whose instances ``{name: fmu path}`` use other FMUs (same
    parameters, decimation; recording every output), checked like the system file."""
    if not fmus:
        return system
    from wmr_cosim.master.system import _build_instance, _check_connections

    new = copy.copy(system)
    new.instances = dict(system.instances)
    md_cache: dict = {}
    for name, fmu in fmus.items():
        if name not in system.instances:
            raise UserError(f"{system.path}: unknown instance '{name}'; the instances are "
                            f"{', '.join(system.instances)}")
        old = system.instances[name]
        spec = {"fmu": str(Path(fmu).resolve()), "decimation": old.decimation,
                "parameters": dict(old.parameters)}
        new.instances[name] = _build_instance(system.path, name, spec, md_cache, [])
        inst = new.instances[name]
        for c in system.connections:
            for i, v, caus in ((c.src_instance, c.src_variable, "output"),
                               (c.dst_instance, c.dst_variable, "input")):
                if i == name and (v not in inst.variables or inst.variables[v].causality != caus):
                    raise UserError(f"{system.path}: instance '{name}': {Path(fmu).name} has no "
                                    f"{caus} '{v}' for connection {c}; swap in an FMU with the "
                                    f"same interface")
    new.stats = None
    _check_connections(new)
    return new


def _run_id(run: dict) -> str:
    """16 hex digits over what defines the run: contents, never paths (so a study moved to
    another folder or machine resumes; a rebuilt FMU with other bytes reruns)."""
    ident = {k: run[k] for k in ("system", "system_digest", "instance_fmus", "fmus", "values",
                                 "stop", "step", "metrics_from", "sample")}
    text = json.dumps(ident, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def _ship(study: Study, path: Path, shas: dict[Path, str]) -> str:
    """Read ``path`` once into ``study.files`` (keyed by its SHA-256, which is returned)."""
    path = Path(path).resolve()
    sha = shas.get(path)
    if sha is None:
        try:
            data = path.read_bytes()
        except OSError as e:
            raise UserError(f"{study.path}: cannot read {path} ({e.strerror or e})") from None
        sha = shas[path] = hashlib.sha256(data).hexdigest()
        study.files.setdefault(sha, (path.name, data))
        study.file_paths.setdefault(sha, path)
    return sha


def _system_digest(text: bytes) -> str:
    """SHA-256 of a system file's content as parsed, without its ``fmu`` entries (their
    contents are hashed instead) and ``output`` (a run of a study writes no CSV)."""
    doc = tomllib.loads(text.decode("utf-8"))
    doc.get("system", {}).pop("output", None)
    for spec in doc.get("instances", {}).values():
        if isinstance(spec, dict):
            spec.pop("fmu", None)
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def _opt_number(path: Path, table: dict, key: str, positive: bool = False):
    if key not in table:
        return None
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or (positive and v <= 0):
        raise UserError(f"{path}: [study] {key} = {v!r} must be a "
                        f"{'positive ' if positive else ''}number of seconds")
    return float(v)


# ---------------------------------------------------------------------------------------
# One run (on a worker)

_WORKER: dict = {}
_WORKER_LOCK = threading.Lock()
#: Folder under a Dask worker's ``local_directory`` holding the shipped files
SHIPPED_DIR = "wmr-cosim-files"


def _worker_state(reuse: bool = True) -> dict:
    if not _WORKER:
        from wmr_cosim.master.session import Session

        _WORKER["session"] = Session()
        _WORKER["systems"] = {}
        _WORKER["runs"] = 0
        _WORKER["locate"] = _shipped_file
        if _in_dask_worker():
            import atexit

            atexit.register(_exit_without_finalization)
    return _WORKER


def _shipped_file(sha: str, name: str) -> Path:
    """Where the files plugin put a shipped file on this Dask worker."""
    from distributed import get_worker

    path = Path(get_worker().local_directory) / SHIPPED_DIR / sha / name
    if not path.is_file():
        raise RuntimeError(f"{name} (sha256 {sha[:12]}) was not shipped to this worker "
                           f"({path} is missing)")
    return path


def _in_dask_worker() -> bool:
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return False
    return True


def _exit_without_finalization() -> None:
    """A Dask worker process that ran pythonfmu FMUs aborts in interpreter finalization
    ("free(): corrupted unsorted chunks"; the FMUs ran on the worker's executor thread).
    Its work is done when atexit runs: remove the extracted FMUs and leave at once."""
    from wmr_cosim.master.instance import remove_extracted as _remove_extracted

    _remove_extracted()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def execute_run(run: dict, reuse: bool = True, state: dict | None = None) -> dict:
    """Simulate one run of a study and return its table row (what a Dask task runs).

    The run names its system file and FMUs by content hash (``run["files"]``);
    ``state["locate"](sha, name)`` gives each one's path (on a Dask worker: the files the
    plugin shipped; serially: the client's files).  With ``reuse`` the
    :class:`wmr_cosim.master.engine.Session` and loaded systems of ``state`` (default: this
    worker process's, kept for its lifetime) are reused; without, every instance is made
    and freed as in ``wmr-cosim run``.
    """
    from wmr_cosim.master.errors import UserError as _UE
    from wmr_cosim.master.system import load_system_text

    with _WORKER_LOCK:
        if state is None:
            state = _worker_state()
        # A file that is not there is the cluster's problem, not the run's: raised, no row.
        files = {sha: state["locate"](sha, name) for sha, name in run["files"].items()}
        t0 = time.perf_counter()
        row = {"run_id": run["run_id"], "system": run["system"], "sample": run["sample"],
               **run["params"]}
        try:
            key = (run["system_sha"], tuple(sorted(run["instance_fmus"].items())),
                   tuple(sorted(run["fmus"].items())))
            system = state["systems"].get(key) if reuse else None
            if system is None:
                text = files[run["system_sha"]].read_text(encoding="utf-8")
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", SystemWarning)
                    system = load_system_text(
                        text, run["system_file"],
                        {n: files[sha] for n, sha in run["instance_fmus"].items()})
                system = with_fmus(system, {n: files[sha] for n, sha in run["fmus"].items()})
                if reuse:
                    state["systems"][key] = system
            res = system.run(stop_time=run["stop"], step=run["step"], values=run["values"],
                             out=False, progress=False,
                             session=state["session"] if reuse else None)
            row.update(compute_metrics(res, run["metrics"], run["roles"], run["metrics_from"]))
            row["status"], row["message"] = "ok", ""
            row["setup_time"], row["loop_time"] = system.stats.setup_time, system.stats.loop_time
        except Exception as e:  # one failing run is a row, never the end of the study
            row.update({c: math.nan for m in run["metrics"] for c in METRIC_COLUMNS[m]})
            text = str(e) if isinstance(e, _UE) else f"{type(e).__name__}: {e}"
            row["status"], row["message"] = "error", " ".join(text.split())[:500]
            row["setup_time"] = row["loop_time"] = math.nan
        row["wall_time"] = time.perf_counter() - t0
        row["worker"] = f"{os.uname().nodename}:{os.getpid()}"
        state["runs"] += 1
        # Plain Python values only (no numpy scalars): the row may pass through a scheduler
        # that has nothing but dask installed.
        return {k: (float(v) if isinstance(v, float) else v) for k, v in row.items()}


# ---------------------------------------------------------------------------------------
# What is shipped to the workers, and the checks of the workers

#: What :func:`execute_run` imports on a worker; each is tried by :func:`check_workers`.
WORKER_MODULES = ("wmr_cosim", "wmr_cosim.sweep", "wmr_cosim.master.engine",
                  "wmr_cosim.master.system", "wmr_cosim.components.metrics", "fmpy", "pythonfmu")
#: Seconds to wait for the first worker of a ``--scheduler`` cluster, and for the checks.
WORKER_WAIT_TIMEOUT = 30.0
#: Seconds a study waits with no worker on the scheduler before it stops.
NO_WORKERS_TIMEOUT = 60.0


#: The code a worker runs outside wmr_cosim: the probe, the task that calls
#: :func:`execute_run`, and the worker plugin that writes the shipped files.  It is compiled
#: from this text into a namespace of its own (:func:`_worker_code`), so cloudpickle pickles
#: it *by value* and with no path of this machine in it: the scheduler and a worker unpickle
#: it without importing wmr_cosim, and the import happens inside, where a failure becomes an
#: answer.  (A pickled reference to ``wmr_cosim.sweep.execute_run`` that a worker
#: cannot import breaks the worker's connection instead: the worker dies, the scheduler
#: waits for another one, and the client waits forever.)
_WORKER_SOURCE = """
from distributed.diagnostics.plugin import WorkerPlugin


def probe(modules):
    import importlib, os, socket, sys

    info = {"host": socket.gethostname(), "pid": os.getpid(), "python": sys.version.split()[0],
            "version": None, "module": None, "missing": None, "error": None}
    for m in modules:
        try:
            importlib.import_module(m)
        except Exception as e:   # ImportError, or a module that fails as it imports
            info.update(module=m, missing=getattr(e, "name", None) or m,
                        error=f"{type(e).__name__}: {e}")
            break
    else:
        info["version"] = getattr(sys.modules["wmr_cosim"], "__version__", None)
    return info


def task(run, version, modules):
    info = probe(modules)
    if info["missing"] or info["version"] != version:
        from distributed import get_worker

        return {"__worker_problem__": (get_worker().address, info)}
    from wmr_cosim.sweep import execute_run

    return execute_run(run)


class WmrCosimFiles(WorkerPlugin):
    # Writes {sha256: (name, bytes)} to <local_directory>/<folder>/<sha256>/<name>.
    def __init__(self, files, folder):
        self.files, self.folder = files, folder

    def setup(self, worker):
        import os
        from pathlib import Path

        root = Path(worker.local_directory) / self.folder
        for sha, (name, data) in (self.files or {}).items():
            target = root / sha / name
            if target.is_file() and target.stat().st_size == len(data):
                continue   # content-addressed: there already (an earlier study)
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_name(f".{name}.{os.getpid()}.tmp")
            tmp.write_bytes(data)
            os.replace(tmp, target)
        self.files = None   # on disk now; the scheduler keeps the bytes for later workers
"""


def _worker_code() -> dict:
    """The namespace of :data:`_WORKER_SOURCE` (compiled anew: nothing of it is importable)."""
    ns: dict = {"__name__": "wmr_cosim_worker_code"}
    exec(compile(_WORKER_SOURCE, "<wmr-cosim worker code>", "exec"), ns)
    return ns


def _worker_functions():
    """(probe, task) of :data:`_WORKER_SOURCE`: ``probe(modules)`` imports each module and
    answers host, pid, Python, the wmr-cosim version or the first module that failed;
    ``task(run, version, modules)`` probes, then returns :func:`execute_run`'s row, or
    ``{"__worker_problem__": (worker address, probe answer)}``."""
    ns = _worker_code()
    return ns["probe"], ns["task"]


def worker_problem(address: str, info: dict, version: str) -> str | None:
    """One line on what is wrong with a worker, from its probe ``info``; None if nothing."""
    where = (f"Dask worker {address} (host {info.get('host')}, pid {info.get('pid')}, "
             f"Python {info.get('python')})")
    if info.get("missing"):
        return (f"{where} cannot import {info['module']} ({info['error']}); install "
                f"wmr-cosim=={version} in the worker's environment "
                f"(pip install wmr-cosim=={version}; README: Running on a cluster)")
    if info.get("version") != version:
        return (f"{where} runs wmr-cosim {info.get('version')} but this client runs "
                f"wmr-cosim {version}; install wmr-cosim=={version} on every worker")
    return None


def check_workers(client) -> dict[str, dict]:
    """Check the cluster before the first run: raise a :class:`UserError` naming the
    scheduler or the first worker whose Python minor version differs from this client's
    (the task code goes to them as bytecode), then the first worker that cannot import
    :data:`WORKER_MODULES` or runs another wmr-cosim version.  Returns the workers' probe
    answers by address."""
    from wmr_cosim import __version__

    _check_pythons(client)
    probe, _ = _worker_functions()
    try:
        answers = client.run(probe, list(WORKER_MODULES), on_error="return",
                             callback_timeout=WORKER_WAIT_TIMEOUT)
    except (OSError, TimeoutError) as e:
        raise UserError(f"the Dask workers did not answer the wmr-cosim check within "
                        f"{WORKER_WAIT_TIMEOUT:g} s ({type(e).__name__}: {e})") from None
    problems = []
    for addr, info in sorted(answers.items()):
        if isinstance(info, BaseException):
            problems.append(f"Dask worker {addr} could not run the wmr-cosim check "
                            f"({type(info).__name__}: {info})")
        else:
            msg = worker_problem(addr, info, __version__)
            if msg:
                problems.append(msg)
    if problems:
        more = f" (and {len(problems) - 1} more workers)" if len(problems) > 1 else ""
        raise UserError(" ".join(problems[0].split()) + more)
    return answers


def _check_pythons(client) -> None:
    """Raise a :class:`UserError` naming the scheduler or the first worker whose Python
    minor version is not this client's (Dask's own version report, no code sent)."""
    versions = client.get_versions(check=False)
    here = sys.version.split()[0]
    hosts = [("the Dask scheduler", versions["scheduler"])]
    hosts += [(f"Dask worker {a}", v) for a, v in sorted(versions["workers"].items())]
    for who, v in hosts:
        py = str(v.get("host", {}).get("python", "?")).split(".final")[0]
        if py.split(".")[:2] != here.split(".")[:2]:
            raise UserError(f"{who} runs Python {py} but this client runs Python {here}; use "
                            f"the same Python {'.'.join(here.split('.')[:2])} on the client, "
                            f"the scheduler and every worker (the study's task code goes to "
                            f"them as bytecode; README: Running on a cluster)")


def _files_plugin(files: dict[str, tuple[str, bytes]]):
    """A worker plugin writing ``{sha256: (name, bytes)}`` to
    ``<local_directory>/wmr-cosim-files/<sha256>/<name>`` on every worker, now and on each
    one that joins later (a restarted one too).  Pickled by value (see
    :data:`_WORKER_SOURCE`): it unpickles on a worker without wmr_cosim, which then fails
    its check, not its start."""
    return _worker_code()["WmrCosimFiles"](files, SHIPPED_DIR)


def compute_metrics(res, metrics, roles, t_start: float) -> dict[str, float]:
    """The study metrics of one run's results (see the module docstring)."""
    from wmr_cosim.components.metrics import max_position_error, table1_row

    p, tr, c = roles["plant"], roles["trajectory"], roles["controller"]
    t = res["time"]
    out: dict[str, float] = {}
    args = (res[f"{p}.x"], res[f"{p}.y"], res[f"{p}.phi"],
            res[f"{tr}.x_r"], res[f"{tr}.y_r"], res[f"{tr}.phi_r"])
    if "table1" in metrics:
        out.update(table1_row(t, *args, t_start=t_start))
    if "max_position_error" in metrics:
        out["max_position_error"] = max_position_error(t, args[0], args[1], args[3], args[4],
                                                       t_start=t_start)
    if "rms_torque" in metrics:
        w = t >= t_start - 1e-12
        tau_r, tau_l = res[f"{c}.tau_r"][w], res[f"{c}.tau_l"][w]
        out["rms_torque"] = float(np.sqrt(np.mean(0.5 * (tau_r ** 2 + tau_l ** 2))))
    if "time_saturated" in metrics:
        out["time_saturated"] = float(res[f"{c}.time_saturated"][-1])
    return out


# ---------------------------------------------------------------------------------------
# The table


def _have_pyarrow() -> bool:
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


def read_table(path: str | Path) -> list[dict]:
    """The rows of a study table (Parquet or CSV) as dicts.

    A missing file, or a Parquet table without pyarrow, raises UserError naming the file and
    what to do: an empty list would read as "no runs finished" (and did, in tests that looked
    for a .parquet table a study without pyarrow had written as .csv)."""
    path = Path(path)
    if not path.is_file():
        other = [q.name for q in (path.with_suffix(".csv"), path.with_suffix(".parquet")) if q != path and q.is_file()]
        hint = f" (there is {other[0]} beside it)" if other else ""
        raise UserError(f"{path}: no such study table{hint}; run the study first (wmr-cosim sweep STUDY.toml), "
                        "or give the table's path")
    if path.suffix == ".parquet":
        if not _have_pyarrow():
            raise UserError(f"{path}: reading a Parquet study table needs pyarrow: pip install 'wmr-cosim[parquet]'")
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pylist()
    import csv

    with path.open(newline="") as f:
        return [{k: v if k in TEXT_COLUMNS else _from_text(v) for k, v in r.items()}
                for r in csv.DictReader(f)]


#: Columns that are text whatever they look like: a run id is 16 hex digits, and one such as
#: "906907571952e141" reads as a float (then a resumed study would not recognise the run).
TEXT_COLUMNS = frozenset({"run_id", "system", "status", "message"})


def _from_text(v: str):
    for conv in (int, float):
        try:
            return conv(v)
        except ValueError:
            pass
    return v


def write_table(path: Path, rows: list[dict], columns: list[str]) -> None:
    """Write all rows atomically (a temporary file renamed over the table)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        cols = {c: [r.get(c) for r in rows] for c in columns}
        for c, v in cols.items():   # ints and floats in one column -> floats
            if any(isinstance(x, float) for x in v) and any(type(x) is int for x in v):
                cols[c] = [float(x) if type(x) is int else x for x in v]
        pq.write_table(pa.table(cols), tmp)
    else:
        import csv

        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------------
# Running a study


@dataclass
class StudyResult:
    """What :func:`run_study` did: the table's path and rows, runs executed now and
    skipped (already in the table), failed runs, the figure and the wall time."""

    table: Path
    rows: list[dict]
    executed: int
    skipped: int
    failed: int
    figure: Path | None
    wall_time: float


def run_study(study: Study | str | Path, *, workers: int | None = None,
              scheduler: str | None = None, progress: bool | None = None,
              figure: bool = True, reuse: bool = True,
              on_result: Callable[[dict, int, Any], None] | None = None) -> StudyResult:
    """Run every run of ``study`` not yet in its table; write the table and the figure.

    Parameters
    ----------
    study : Study or path
    workers : int, optional
        Worker processes of the LocalCluster (default: the CPU count); 0 runs the runs
        in this process, one after another.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://HOST:PORT``) instead.
    progress : bool, optional
        A tqdm bar over the runs; default: only if stderr is a terminal.
    figure : bool
        Write the summary figure at the end.
    reuse : bool
        Keep FMU instances across runs (serial runs only; workers always reuse).
    on_result : callable, optional
        Called as ``on_result(row, n_done, client)`` after each finished run is in the
        table (``client`` is None in serial mode); used by tests to interrupt a study
        or kill a worker in the middle.
    """
    if not isinstance(study, Study):
        study = load_study(study)
    t_start = time.perf_counter()
    columns = study.columns
    wanted = {r["run_id"] for r in study.runs}
    old = [r for r in read_table(study.output) if r.get("run_id") in wanted] if study.output.is_file() else []
    done = {r["run_id"] for r in old}
    skipped = len(done)
    todo = [r for r in study.runs if r["run_id"] not in done]
    rows = list(old)
    bar = _bar(len(study.runs), len(done), progress)
    state = {"n": 0, "failed": 0}

    def finished(row: dict, client) -> None:
        if row["run_id"] in done:   # a run Dask ran twice (its worker died after it) is one row
            return
        done.add(row["run_id"])
        rows.append(row)
        state["n"] += 1
        state["failed"] += row.get("status") != "ok"
        write_table(study.output, _ordered(rows, study), columns)
        if bar is not None:
            bar.update(1)
        if on_result is not None:
            on_result(row, state["n"], client)

    try:
        if todo and workers == 0 and scheduler is None:
            # Serial: a session of this call only, freed before returning (FMU instances
            # left alive until interpreter exit can abort it).
            from wmr_cosim.master.session import Session

            with Session() as session:
                local = {"session": session, "systems": {}, "runs": 0,
                         "locate": lambda sha, name: study.file_paths[sha]}
                for run in todo:
                    finished(execute_run(run, reuse=reuse, state=local), None)
        elif todo:
            _run_dask(study, todo, workers, scheduler, finished)
    finally:
        if bar is not None:
            bar.close()
    if not todo:
        write_table(study.output, _ordered(rows, study), columns)
    fig_path = None
    if figure:
        fig_path = summary_figure(study, rows)
    return StudyResult(table=study.output, rows=_ordered(rows, study), executed=state["n"],
                       skipped=skipped, failed=state["failed"], figure=fig_path,
                       wall_time=time.perf_counter() - t_start)


def _ordered(rows: list[dict], study: Study) -> list[dict]:
    rank = {r["run_id"]: i for i, r in enumerate(study.runs)}
    return sorted(rows, key=lambda r: rank.get(r["run_id"], len(rank)))


def _bar(total: int, initial: int, progress: bool | None):
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", file=sys.stderr, desc="sweep")


def _run_dask(study: Study, todo: list[dict], workers: int | None, scheduler: str | None,
              finished) -> None:
    from distributed import Client, LocalCluster

    from wmr_cosim import __version__

    cluster = None
    if scheduler is None:
        n = workers if workers else (os.cpu_count() or 1)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError) as e:
            raise UserError(f"--scheduler {scheduler}: cannot connect ({e}); check the "
                            f"address (tcp://HOST:PORT) and that the scheduler runs") from None
    plugin = None
    futures: list = []
    try:
        if scheduler is not None:
            try:
                client.wait_for_workers(1, timeout=WORKER_WAIT_TIMEOUT)
            except TimeoutError:
                raise UserError(f"--scheduler {scheduler}: no Dask worker connected within "
                                f"{WORKER_WAIT_TIMEOUT:g} s; start one with `dask worker "
                                f"{scheduler}` (README: Running on a cluster)") from None
        check_workers(client)
        files = {sha: study.files[sha] for run in todo for sha in run["files"]}
        plugin = f"wmr-cosim-files-{uuid.uuid4().hex[:12]}"
        try:
            client.register_plugin(_files_plugin(files), name=plugin)
        except Exception as e:
            raise UserError(f"cannot ship the study's {len(files)} files to the Dask workers "
                            f"({type(e).__name__}: {e})") from e
        _, task = _worker_functions()
        futures = client.map(task, todo, key=[f"wmr-run-{r['run_id']}" for r in todo],
                             pure=False, version=__version__, modules=list(WORKER_MODULES))
        _collect(client, futures, todo, finished)
    finally:
        for f in futures:
            if not f.done():
                f.cancel()
        if plugin is not None:
            try:
                client.unregister_worker_plugin(plugin)
            except Exception:  # the scheduler may be gone; it forgets the plugin with it
                pass
        client.close()
        if cluster is not None:
            cluster.close()


def _collect(client, futures: list, todo: list[dict], finished) -> None:
    """Hand each finished run's row to ``finished``; stop with a :class:`UserError` on a
    worker that cannot run the study, or when the cluster has had no worker for
    :data:`NO_WORKERS_TIMEOUT` seconds."""
    from distributed import KilledWorker, as_completed

    from wmr_cosim import __version__

    run_of = {f.key: run for f, run in zip(futures, todo)}
    pending = as_completed(futures)
    last_check = time.monotonic()
    no_workers_since = None
    known = set(client.nthreads())
    while not pending.is_empty():
        now = time.monotonic()
        if now - last_check >= 1.0:   # the cluster, once a second
            last_check = now
            try:
                workers = set(client.nthreads())
                if workers - known:   # a worker joined: its Python, before its first task
                    _check_pythons(client)
                    known |= workers
            except UserError:
                raise
            except Exception as e:
                raise UserError(f"lost the Dask scheduler ({type(e).__name__}: {e}); the "
                                f"finished runs are in the table, rerun to resume") from None
            if workers:
                no_workers_since = None
            elif no_workers_since is None:
                no_workers_since = now
            elif now - no_workers_since > NO_WORKERS_TIMEOUT:
                raise UserError(f"no Dask worker on the scheduler for {NO_WORKERS_TIMEOUT:g} s "
                                f"({pending.count()} runs not done); start workers and rerun: "
                                f"the finished runs are in the table")
        batch = pending.next_batch(block=False)
        if not batch:
            time.sleep(0.02)
            continue
        for fut in batch:
            run = run_of[fut.key]
            if fut.status in ("lost", "pending"):
                # Finished, but its result died with its worker before we fetched it: Dask
                # runs it again, and it comes back here once more (still one row).
                pending.add(fut)
                continue
            if fut.status == "cancelled":
                raise UserError(f"run {run['run_id']} ({run['system']}) was cancelled by the "
                                f"Dask scheduler; rerun to resume (finished runs are kept)")
            try:
                row = fut.result()
            except KilledWorker:
                row = _error_row(run, "KilledWorker: its worker died every time it ran it "
                                      "(Dask's allowed-failures); a crash in an FMU?")
            except Exception as exc:
                text = " ".join(str(exc).split())[:300]
                raise UserError(f"run {run['run_id']} ({run['system']}) failed on the cluster: "
                                f"{type(exc).__name__}: {text}") from exc
            del run_of[fut.key]
            fut.release()
            if "__worker_problem__" in row:
                addr, info = row["__worker_problem__"]
                raise UserError(worker_problem(addr, info, __version__))
            finished(row, client)


def _error_row(run: dict, message: str) -> dict:
    row = {"run_id": run["run_id"], "system": run["system"], "sample": run["sample"],
           **run["params"], "status": "error", "message": message, "worker": ""}
    row.update({c: math.nan for m in run["metrics"] for c in METRIC_COLUMNS[m]})
    row.update(wall_time=math.nan, setup_time=math.nan, loop_time=math.nan)
    return row


# ---------------------------------------------------------------------------------------
# The summary figure

#: Words for the metric columns on the figure's axes (units from COLUMN_UNITS).
METRIC_NAMES = {"x_pct": "x deviation (Table 1)", "y_pct": "y deviation (Table 1)",
                "phi_pct": "heading deviation (Table 1)", "avg_pct": "average deviation (Table 1)",
                "max_position_error": "largest position error", "rms_torque": "RMS motor torque",
                "time_saturated": "time saturated"}


def _metric_axis_label(metric: str) -> str:
    from wmr_cosim.figures.style import axis_label

    return axis_label(METRIC_NAMES.get(metric, metric), COLUMN_UNITS.get(metric))


def _parameter_units(study: Study) -> dict[str, str | None]:
    """The unit of each swept parameter, from the model description of the FMU of the
    instance it sets (the first system that has it); None when it has none or is unknown."""
    from wmr_cosim.master.system import load_system

    units: dict[str, str | None] = {}
    systems: dict = {}
    for p in study.parameters:
        units[p.name] = None
        if p.is_fmu:
            continue
        inst, _, var = p.targets[0].partition(".")
        for sys_path in study.systems.values():
            try:
                if sys_path not in systems:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        systems[sys_path] = load_system(sys_path, fmu_dirs=study.fmu_dirs)
                instance = systems[sys_path].instances.get(inst)
                if instance is not None and var in instance.variables:
                    units[p.name] = instance.unit(var)
                    break
            except Exception:   # a figure without a unit rather than no figure
                continue
    return units


def _parameter_axis_label(p: Parameter, unit: str | None) -> str:
    from wmr_cosim.figures.style import axis_label

    inst = {t.partition(".")[0] for t in p.targets}
    where = (f"{p.targets[0]}, " + ", ".join(t.partition(".")[2] for t in p.targets[1:])
             if len(inst) == 1 and len(p.targets) > 1 else ", ".join(p.targets))
    return axis_label(f"{p.name} ({where})", unit)


def _cell_edges(values: list, log: bool) -> np.ndarray:
    """Cell boundaries around sorted grid values (geometric midpoints on a log axis)."""
    v = np.log10(np.asarray(values, dtype=float)) if log else np.asarray(values, dtype=float)
    if len(v) == 1:
        mid = np.array([v[0] - 0.5, v[0] + 0.5]) if not log else np.array([v[0] - 0.25, v[0] + 0.25])
    else:
        inner = (v[1:] + v[:-1]) / 2
        mid = np.concatenate([[v[0] - (inner[0] - v[0])], inner, [v[-1] + (v[-1] - inner[-1])]])
    return 10 ** mid if log else mid


def summary_figure(study: Study, rows: list[dict], path: Path | None = None) -> Path | None:
    """The study at a glance, as PNG (and a PDF beside it), in the shared style of
    :mod:`wmr_cosim.figures.style`; ``avg_pct`` when Table 1 metrics are on, else the first metric.

    Two or more grid parameters: a heat map per system (small multiples) over the first two,
    each cell labelled with its value (the median over any further parameters); one grid
    parameter: the metric against it, a line per system; random studies: box plots per
    system. Axes carry the metric's unit and each parameter's unit from its FMU's model
    description; an axis whose values span a decade or more is logarithmic."""
    from wmr_cosim.figures.style import controller_kw, figure_style, legend_outside, log_spans_decades, save

    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return None
    metric = "avg_pct" if "table1" in study.metrics else METRIC_COLUMNS[study.metrics[0]][0]
    # One panel, line or box per system and swapped-in FMUs (a "controller").
    swaps = [p.name for p in study.parameters if p.is_fmu]

    def label_of(r):
        parts = ([r["system"]] if len(study.systems) > 1 or not swaps else []) + \
                [Path(str(r[n])).stem for n in swaps]
        return " ".join(parts)

    labels = list(dict.fromkeys(label_of(r) for r in ok))
    path = Path(path or study.figure)
    path.parent.mkdir(parents=True, exist_ok=True)
    grid = [p for p in study.parameters
            if p.values is not None and len(p.values) > 1 and not p.is_fmu]
    units = _parameter_units(study) if grid else {}
    values = [float(r[metric]) for r in ok if isinstance(r.get(metric), (int, float))]
    ylog = log_spans_decades(values, 1.0)
    import matplotlib.pyplot as plt

    with figure_style():
        if study.random or not grid:
            fig, ax = plt.subplots(figsize=(max(4.5, 1.4 * len(labels) + 2), 4.2))
            data = [[r[metric] for r in ok if label_of(r) == lab] for lab in labels]
            box = ax.boxplot(data, patch_artist=True, widths=0.55)
            for patch, lab, i in zip(box["boxes"], labels, range(len(labels))):
                patch.set(facecolor=controller_kw(lab, i)["color"], alpha=0.35)
            ax.set_xticks(range(1, len(labels) + 1), labels)
            if ylog:
                ax.set_yscale("log")
            ax.set_ylabel(_metric_axis_label(metric))
            ax.set_title(f"{study.name}: {len(ok)} runs" + (f", {study.samples} draws" if study.random else ""))
        elif len(grid) == 1:
            p = grid[0]
            fig, ax = plt.subplots(figsize=(7, 4.4))
            xs = list(dict.fromkeys(r[p.name] for r in ok))
            numeric = all(isinstance(x, (int, float)) for x in xs)
            if numeric:
                xs.sort()
            for i, lab in enumerate(labels):
                ys = [np.median([r[metric] for r in ok if label_of(r) == lab and r[p.name] == x] or [np.nan])
                      for x in xs]
                ax.plot(xs if numeric else range(len(xs)), ys, label=lab,
                        **{**controller_kw(lab, i), "markevery": None})   # a marker on every point
            if numeric and log_spans_decades(xs, 1.0):
                ax.set_xscale("log")
            if numeric and len(xs) <= 12:   # the swept values as the ticks
                from matplotlib.ticker import NullLocator

                ax.set_xticks(xs, [f"{x:g}" for x in xs])
                ax.xaxis.set_minor_locator(NullLocator())
            if not numeric:
                ax.set_xticks(range(len(xs)), [str(x) for x in xs], rotation=20)
            if ylog:
                ax.set_yscale("log")
            ax.set_xlabel(_parameter_axis_label(p, units.get(p.name)))
            ax.set_ylabel(_metric_axis_label(metric))
            legend_outside(fig, ncol=min(len(labels), 5))
            fig.suptitle(f"{study.name}: {len(ok)} runs")
        else:
            fig = _heatmaps(plt, study, ok, labels, label_of, metric, grid, units)
        formats = (path.suffix.lstrip(".") or "png",)
        formats += ("pdf",) if formats[0] != "pdf" else ("png",)
        save(fig, path, formats=formats)
    return path


def _heatmaps(plt, study: Study, ok: list[dict], labels: list[str], label_of, metric: str,
              grid: list[Parameter], units: dict):
    """Small multiples: a heat map of the metric per system over the first two grid parameters."""
    from matplotlib.colors import LogNorm, Normalize

    from wmr_cosim.figures.style import log_spans_decades

    # The parameter whose values span decades goes on the x axis (logarithmic).
    py, px = grid[0], grid[1]
    if log_spans_decades(py.values, 1.0) and not log_spans_decades(px.values, 1.0):
        py, px = px, py
    rest = [p for p in grid if p not in (px, py)]
    axes_vals = {}
    for p in (px, py):
        vs = list(dict.fromkeys(r[p.name] for r in ok))
        numeric = all(isinstance(v, (int, float)) for v in vs)
        axes_vals[p.name] = (sorted(vs) if numeric else vs, numeric)
    n = len(labels)
    ncol = min(n, 3)
    nrow = -(-n // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.9 * nrow + 0.8), squeeze=False)
    letters = iter("abcdefghijklmnopqrstuvwxyz")
    for k, lab in enumerate(labels):
        ax = axes[k // ncol][k % ncol]
        xs, xnum = axes_vals[px.name]
        ys, ynum = axes_vals[py.name]
        z = np.full((len(ys), len(xs)), np.nan)
        for i, yv in enumerate(ys):
            for j, xv in enumerate(xs):
                cell = [r[metric] for r in ok if label_of(r) == lab and r[px.name] == xv and r[py.name] == yv]
                if cell:
                    z[i, j] = float(np.median(cell))
        xlog = xnum and all(v > 0 for v in xs) and log_spans_decades(xs, 1.0)
        ylog = ynum and all(v > 0 for v in ys) and log_spans_decades(ys, 1.0)
        xe = _cell_edges(xs, xlog) if xnum else np.arange(len(xs) + 1) - 0.5
        ye = _cell_edges(ys, ylog) if ynum else np.arange(len(ys) + 1) - 0.5
        finite = z[np.isfinite(z)]
        if finite.size:
            lo, hi = float(finite.min()), float(finite.max())
            hi = hi if hi > lo else lo * 1.001 + 1e-12
            norm = LogNorm(lo, hi) if lo > 0 and log_spans_decades([lo, hi], 1.0) else Normalize(lo, hi)
        else:
            norm = Normalize(0, 1)
        cmap = plt.get_cmap("viridis").with_extremes(bad="0.8")
        mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(z), cmap=cmap, norm=norm, shading="flat")
        if xlog:
            ax.set_xscale("log")
        if ylog:
            ax.set_yscale("log")
        xc = xs if xnum else range(len(xs))
        yc = ys if ynum else range(len(ys))
        mid = norm.inverse(0.5) if finite.size else 0
        for i, yv in enumerate(yc):
            for j, xv in enumerate(xc):
                v = z[i, j]
                ax.text(xv, yv, "–" if not np.isfinite(v) else f"{v:.3g}", ha="center", va="center",
                        fontsize=6.5, color="white" if np.isfinite(v) and v < mid else "black")
        ax.set_xticks(list(xc), [f"{v:g}" if xnum else str(v) for v in xs])
        ax.set_yticks(list(yc), [f"{v:g}" if ynum else str(v) for v in ys])
        ax.minorticks_off()
        ax.grid(False)
        ax.set_xlabel(_parameter_axis_label(px, units.get(px.name)))
        ax.set_ylabel(_parameter_axis_label(py, units.get(py.name)))
        ax.set_title(f"({next(letters)}) {lab}", loc="left")
        fig.colorbar(mesh, ax=ax, label=_metric_axis_label(metric))
    for k in range(n, nrow * ncol):
        axes[k // ncol][k % ncol].set_visible(False)
    note = f"; median over {', '.join(p.name for p in rest)}" if rest else ""
    fig.suptitle(f"{study.name}: {len(ok)} runs, {METRIC_NAMES.get(metric, metric)} per cell "
                 f"(each panel its own colour scale{note})")
    return fig
