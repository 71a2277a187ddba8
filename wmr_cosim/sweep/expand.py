"""Expanding a study into runs: grid values, distributions (their checks and seeded draws),
every combination as a run dict, and the check of every run before the first one starts.

The runs are: every system x every combination of the grid parameters x (for a random
study) ``samples`` draws.  Draw ``j`` is the same for every system and grid point (common
random numbers), and the draws depend only on ``seed`` and the parameter order.  A run is a
plain dict (what a worker receives): it names its system file and FMUs by content hash only
(:mod:`wmr_cosim.sweep.run_ids`).
"""
from __future__ import annotations

import copy
import itertools
import math
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from wmr_cosim.master.errors import SystemWarning, UserError
from wmr_cosim.master.near_names import unknown_value_target

from .metrics import metric_reads
from .model import Parameter, Study
from .run_ids import run_id, ship, system_digest

GRID_KINDS = ("values", "linspace", "logspace")
#: distribution -> its keys
DISTRIBUTIONS = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "lognormal": ("mean", "sigma"),
    "loguniform": ("low", "high"),
    "integers": ("low", "high"),
    "choice": ("values",),
}


# ---------------------------------------------------------------------------------------
# Grids and distributions


def grid_values(where: str, kind: str, rng) -> list[float]:
    """The values of ``linspace`` or ``logspace = [start, stop, count]`` (both ends included)."""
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
    return [float(v) for v in vals]


def distribution_args(where: str, dist: str, spec: dict) -> dict:
    """The keys of distribution ``dist`` from the parameter table ``spec``, checked."""
    args = {}
    for k in DISTRIBUTIONS[dist]:
        if k not in spec:
            raise UserError(f"{where}: distribution {dist!r} needs "
                            f"{' and '.join(DISTRIBUTIONS[dist])}")
        args[k] = spec[k]
    _check_distribution(where, dist, args)
    return args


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


def draw(rng: np.random.Generator, p: Parameter, n: int) -> list:
    """``n`` draws of ``p``'s distribution (plain floats, or ints for ``integers``)."""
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


# ---------------------------------------------------------------------------------------
# Expansion


class _Checks:
    """What the run checks have seen (systems with their FMUs swapped, values tried), so a
    system is built and a value is tried once per study, not once per run."""

    def __init__(self) -> None:
        self.loaded: dict = {}
        self.checked: dict = {}


def expand(study: Study) -> list[dict]:
    """Every run as a plain dict (what a worker receives); every one checked here.  Fills
    ``study.files`` and ``study.file_paths`` with what the runs use."""
    from wmr_cosim.master.system import load_system

    grid = [p for p in study.parameters if p.values is not None]
    rand = [p for p in study.parameters if p.distribution]
    rng = np.random.default_rng(study.seed)
    draws = {p.name: draw(rng, p, study.samples) for p in rand}
    samples = range(study.samples) if rand else [-1]
    checks = _Checks()
    shas: dict[Path, str] = {}
    runs, seen = [], set()
    for label, sys_path in study.systems.items():
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SystemWarning)
                base = load_system(sys_path, fmu_dirs=study.fmu_dirs)
        except UserError as e:
            raise UserError(f"{study.path}: [systems] {label}: {e}") from None
        system_sha = ship(study, sys_path, shas)
        shipped = {"system_sha": system_sha,
                   "system_digest": system_digest(study.files[system_sha][1]),
                   "instance_fmus": {n: ship(study, i.fmu, shas) for n, i in base.instances.items()}}
        if study.stop is not None or study.step is not None:
            try:
                base = base.with_times(stop=study.stop, step=study.step)
            except UserError as e:
                raise UserError(f"{study.path}: [study] stop/step for system {label}: {e}") from None
        for combo in itertools.product(*[p.values for p in grid]):
            for j in samples:
                chosen = dict(zip([p.name for p in grid], combo))
                chosen.update({p.name: draws[p.name][j] for p in rand})
                run = _make_run(study, label, sys_path, j, chosen)
                check_run(study, base, run, checks)
                _name_files_by_hash(study, run, shipped, shas)
                if run["run_id"] not in seen:
                    seen.add(run["run_id"])
                    runs.append(run)
    return runs


def _make_run(study: Study, label: str, sys_path: Path, sample: int, chosen: dict) -> dict:
    """The run of system ``label`` with the parameter values ``chosen`` ({name: value}),
    its FMUs still named by the client's paths (what the checks need)."""
    values, fmus = {}, {}
    for p in study.parameters:
        for t in p.targets:
            if p.is_fmu:
                fmus[t[:-4]] = chosen[p.name]
            else:
                values[t] = chosen[p.name]
    return {"system": label, "system_file": sys_path.name, "sample": sample,
            "params": {p.name: (Path(chosen[p.name]).name if p.is_fmu else chosen[p.name])
                       for p in study.parameters},
            "values": values, "fmus": fmus, "stop": study.stop, "step": study.step,
            "metrics_from": study.metrics_from, "metrics": study.metrics,
            "roles": study.roles}


def _name_files_by_hash(study: Study, run: dict, shipped: dict, shas: dict[Path, str]) -> None:
    """From here on the run names its files by content hash only (what a worker gets); the
    client's paths stay in ``study.file_paths``.  Then its id, over those contents."""
    run["fmus"] = {n: ship(study, Path(f), shas) for n, f in run["fmus"].items()}
    run.update(shipped)
    run["files"] = {sha: study.files[sha][0] for sha in
                    (shipped["system_sha"], *shipped["instance_fmus"].values(), *run["fmus"].values())}
    run["run_id"] = run_id(run)


# ---------------------------------------------------------------------------------------
# The run checks


def entry_of(study: Study, target: str) -> str:
    """The study file's entry that sets ``target`` (for messages)."""
    for p in study.parameters:
        if target in p.targets or target == p.name:
            return f"[parameters.{p.name}]"
    return "[study]"


def check_run(study: Study, base, run: dict, checks: _Checks) -> None:
    """Raise a UserError naming the study entry if this run cannot start."""
    key = (run["system"], tuple(sorted(run["fmus"].items())))
    system = checks.loaded.get(key)
    if system is None:
        try:
            system = with_fmus(base, run["fmus"])
        except UserError as e:
            inst = next(iter(run["fmus"]))
            raise UserError(f"{study.path}: {entry_of(study, inst + '.fmu')}: {e}") from None
        checks.loaded[key] = system
        _check_system(study, system, run)
    # with_values checks names, causality and types; one value per target at a time so
    # the message names the entry.
    for target, value in run["values"].items():
        ck = (key, target, repr(value))
        if ck in checks.checked:
            continue
        try:
            near = unknown_value_target(system, target)
            if near:
                raise UserError(near)
            system.with_values({target: value})
        except UserError as e:
            raise UserError(f"{study.path}: {entry_of(study, target)} sets {target} = "
                            f"{value!r} on system {run['system']}: {e}") from None
        checks.checked[ck] = True


def _check_system(study: Study, system, run: dict) -> None:
    """The system of ``run`` records what the metrics read, and the metric window starts
    within its time span."""
    for inst, reads in metric_reads(study.metrics, run["roles"]).items():
        if inst not in system.instances:
            raise UserError(f"{study.path}: [study] instances: system {run['system']} "
                            f"({system.path}) has no instance '{inst}' for the metrics; "
                            f"name it in [study] instances")
        _check_recorded(study, system, run, system.instances[inst], reads)
    if not system.start <= study.metrics_from < system.stop:
        raise UserError(f"{study.path}: [study] metrics_from = {study.metrics_from} s must "
                        f"lie in [start, stop) = [{system.start}, {system.stop}) s of "
                        f"system {run['system']}")


def _check_recorded(study: Study, system, run: dict, inst, reads) -> None:
    """Every variable a metric of the study reads is an output of ``inst``'s FMU and recorded;
    the message names the FMU, the metric and what to do."""
    for var, metric in reads:
        if var in inst.record:
            continue
        what = f"metric '{metric}'" if metric != "every metric" else "every metric"
        if var not in inst.variables or inst.variables[var].causality != "output":
            drop = (f"drop '{metric}' from [study] metrics or " if metric != "every metric" else "")
            raise UserError(f"{study.path}: system {run['system']}: {what} reads {inst.name}.{var} "
                            f"but {inst.fmu.name} (instance '{inst.name}') has no output '{var}'; "
                            f"{drop}use an FMU with that output")
        raise UserError(f"{study.path}: system {run['system']}: {what} reads {inst.name}.{var} "
                        f"but {system.path} does not record it; add '{var}' to "
                        f"[instances.{inst.name}] record")


def with_fmus(system, fmus: Mapping[str, str | Path]):
    """A copy of ``system`` whose instances ``{name: fmu path}`` use other FMUs (same
    parameters, decimation; recording every output), checked like the system file; its
    warnings (an input nobody feeds) are in the copy's ``warnings``, not issued."""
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
    # Quietly, as the study and its workers load the system itself: an input nobody feeds
    # (SystemWarning) is kept in new.warnings, not issued again for every swapped system.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SystemWarning)
        _check_connections(new)
    return new
