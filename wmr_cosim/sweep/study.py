"""The study file: its schema (below), :func:`load_study` and the checks of every table and key.

``wmr-cosim sweep STUDY.toml`` (or :func:`wmr_cosim.sweep.run_study`) expands a study file
into runs (:mod:`wmr_cosim.sweep.expand`), checks every run before the first one starts,
executes them on Dask distributed (a ``LocalCluster`` of worker processes by default, or an
existing scheduler; :mod:`wmr_cosim.sweep.backends`), computes the metrics of each run on
the worker (:mod:`wmr_cosim.sweep.metrics`) and writes one table of all runs as they finish
(:mod:`wmr_cosim.sweep.table`).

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
``workers=0`` runs everything in this process, one after another; otherwise on Dask, where
each worker keeps its FMUs loaded across runs and gets the study's files shipped by content
hash.  What a worker needs, and what happens when one dies or is missing:
:mod:`wmr_cosim.sweep.backends`.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from wmr_cosim.master.errors import UserError
from wmr_cosim.master.toml_files import name_in, read_toml, section, unknown_keys

from .expand import DISTRIBUTIONS, GRID_KINDS, distribution_args, expand, grid_values
from .metrics import METRICS
from .model import Parameter, Study
from .table import default_suffix

__all__ = ["Parameter", "Study", "load_study"]

_STUDY_KEYS = {"name", "stop", "step", "metrics_from", "samples", "seed", "output", "figure",
               "metrics", "instances"}
_TOP_KEYS = {"study", "systems", "parameters"}
_ROLES = ("plant", "trajectory", "controller")


def load_study(path: str | Path, fmu_dirs=()) -> Study:
    """Read a study file, expand it into runs and check every run (nothing runs).

    ``fmu_dirs`` (``--fmus DIR``) are looked in first for the systems' FMUs, by file name."""
    path = Path(path)
    doc = read_toml(path, "study file")
    unknown_keys(path, "the top level", doc, _TOP_KEYS)
    sd = section(path, doc, "study", _STUDY_KEYS)
    name = name_in(path, sd, "study")
    stop = _opt_number(path, sd, "stop", positive=True)
    step = _opt_number(path, sd, "step", positive=True)
    metrics_from = _opt_number(path, sd, "metrics_from")
    metrics_from = 5.0 if metrics_from is None else metrics_from
    seed = sd.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise UserError(f"{path}: [study] seed = {seed!r} must be an integer >= 0")
    metrics = _metrics(path, sd)
    roles = _roles(path, sd)
    systems = _systems(path, doc)
    params_doc = doc.get("parameters", {})
    if not isinstance(params_doc, dict):
        raise UserError(f"{path}: 'parameters' must hold tables [parameters.NAME]")
    parameters = [_parse_parameter(path, n, spec) for n, spec in params_doc.items()]
    samples = _samples(path, sd, parameters)
    output, figure = _output_and_figure(path, sd, name)
    study = Study(path=path, name=name, systems=systems, parameters=parameters, stop=stop,
                  step=step, metrics_from=metrics_from, samples=samples or 1, seed=seed,
                  output=output, figure=figure, metrics=list(metrics), roles=roles,
                  fmu_dirs=[Path(d).resolve() for d in fmu_dirs])
    study.runs = expand(study)
    return study


# ---------------------------------------------------------------------------------------
# The tables and keys of a study file, each checked


def _opt_number(path: Path, table: dict, key: str, positive: bool = False):
    if key not in table:
        return None
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or (positive and v <= 0):
        raise UserError(f"{path}: [study] {key} = {v!r} must be a "
                        f"{'positive ' if positive else ''}number of seconds")
    return float(v)


def _metrics(path: Path, sd: dict) -> list:
    metrics = sd.get("metrics", list(METRICS))
    if not isinstance(metrics, list) or not metrics:
        raise UserError(f"{path}: [study] metrics must be a non-empty list of {', '.join(METRICS)}")
    for m in metrics:
        if m not in METRICS:
            raise UserError(f"{path}: [study] metrics: unknown metric {m!r}; "
                            f"the metrics are {', '.join(METRICS)}")
    return metrics


def _roles(path: Path, sd: dict) -> dict[str, str]:
    """``[study] instances``: which instance is the plant, trajectory and controller."""
    roles = dict(zip(_ROLES, _ROLES))
    inst = sd.get("instances", {})
    if not isinstance(inst, dict):
        raise UserError(f"{path}: [study] instances must be a table, e.g. {{plant = \"plant\"}}")
    for k, v in inst.items():
        if k not in _ROLES or not isinstance(v, str):
            raise UserError(f"{path}: [study] instances: {k!r} = {v!r}; the keys are "
                            f"{', '.join(_ROLES)}, each an instance name")
        roles[k] = v
    return roles


def _systems(path: Path, doc: dict) -> dict[str, Path]:
    systems_doc = doc.get("systems")
    if not isinstance(systems_doc, dict) or not systems_doc:
        raise UserError(f"{path}: no [systems] table; add one, e.g. IAFC = \"../systems/iafc_circle.toml\"")
    systems = {}
    for label, file in systems_doc.items():
        if not isinstance(file, str):
            raise UserError(f"{path}: [systems] {label}: must be a system file path string")
        systems[label] = (path.parent / file).resolve()
    return systems


def _samples(path: Path, sd: dict, parameters: list[Parameter]):
    """``[study] samples``: required by a study with distribution parameters, refused by others."""
    samples = sd.get("samples")
    if any(p.distribution for p in parameters):
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise UserError(f"{path}: [study] samples = {samples!r}: a study with distribution "
                            f"parameters needs samples = N (an integer >= 1)")
    elif samples is not None:
        raise UserError(f"{path}: [study] samples is only for studies with distribution "
                        f"parameters; remove it or give a parameter a distribution")
    return samples


def _output_and_figure(path: Path, sd: dict, name: str) -> tuple[Path, Path]:
    ext = default_suffix()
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
    return output, figure


def _parse_parameter(path: Path, name: str, spec: Any) -> Parameter:
    where = f"{path}: [parameters.{name}]"
    if not isinstance(spec, dict):
        raise UserError(f"{where}: must be a table with set = \"instance.variable\" and values")
    dist = spec.get("distribution")
    # a distribution's own arguments (choice's ``values``) are not a grid of their own
    own = DISTRIBUTIONS.get(dist, ()) if isinstance(dist, str) else ()
    kinds = [k for k in GRID_KINDS if k in spec and k not in own] + (["distribution"] if "distribution" in spec else [])
    allowed = {"set", *GRID_KINDS, "distribution", *own}
    # a list or table given as the distribution is refused here too (it is no name, and a
    # look-up in DISTRIBUTIONS would raise TypeError: unhashable)
    if dist is not None and (not isinstance(dist, str) or dist not in DISTRIBUTIONS):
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
        p.distribution, p.args = dist, distribution_args(where, dist, spec)
    elif kind == "values":
        p.values = _listed_values(path, where, spec["values"], bool(fmu_targets))
    else:
        p.values = grid_values(where, kind, spec[kind])
    return p


def _listed_values(path: Path, where: str, vals: Any, fmu_swap: bool) -> list:
    """``values = [...]``; an FMU swap's are FMU paths, relative to the study file."""
    if not isinstance(vals, list):
        raise UserError(f"{where}: values must be a list")
    if not vals:
        raise UserError(f"{where}: values is empty; give at least one value")
    if fmu_swap:
        if not all(isinstance(v, str) for v in vals):
            raise UserError(f"{where}: the values of an FMU swap are FMU file paths")
        vals = [str((path.parent / v).resolve()) for v in vals]
    return list(vals)
