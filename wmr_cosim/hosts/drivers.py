"""Run FMUs and SSP archives in FMI hosts other than fmpy: libcosimpy (libcosim) and ecospy (ecos).

Both are C++ co-simulation libraries with ctypes wrappers from PyPI. They load our
pythonfmu FMUs fine inside a Python process (libpython is already loaded globally). By
default each run still happens in a **subprocess** (``isolated=True``), with the
environment of :func:`wmr_cosim.hosts.env.host_env`, because:

* a crash inside a native host (pythonfmu segfaults when a slave's import fails) must not
  take the caller (e.g. pytest) down with it;
* pythonfmu imports every slave script by module name into one interpreter; a fresh
  process per run cannot collide with FMUs the caller has loaded;
* ecos' ``proxy=True`` mode runs every FMU in its own native ``proxyfmu`` process, which
  needs ``LD_PRELOAD``/``PYTHONHOME``/``PYTHONPATH`` from ``host_env()`` to load Python.

The worker writes the results to an ``.npz`` file that the caller reads back.

Results are ``{"time": t, "instance.variable": values, ...}`` (numpy arrays of length
``n + 1``: the initial sample at ``start`` and one after each of the ``n`` steps), for the
Real and Integer outputs of every instance (or those named in ``outputs``).

Semantics of both hosts (what an fmpy reference must do to match them): a fixed-step
**Jacobi** scheme — every FMU steps from the inputs set before the step, then all outputs
are copied to the connected inputs. Initial values are applied before initialisation mode;
outputs read during initialisation are copied to the inputs once before the first step.

This module imports only the standard library and numpy at import time; the hosts are
imported inside the worker.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from time import perf_counter as _perf_counter
from typing import Any, Iterable

import numpy as np

__all__ = ["HOSTS", "HostUnavailable", "HostError", "host_version", "require_host",
           "ecos_executable", "run_fmu", "run_ssp"]

HOSTS = ("libcosimpy", "ecospy")
#: benchmark hook: an isolated worker appends the seconds its stepping loop took (ecospy: with the
#: reading of the recorded outputs after every step) as a JSON line to the file this names
TIMING_ENV = "WMR_COSIM_HOST_TIMING"
_TIMING: dict[str, float] = {}
_EXIT_UNAVAILABLE = 4
_EXIT_ERROR = 3


class HostUnavailable(RuntimeError):
    """The requested FMI host cannot be used here (not installed, or a native library is missing).

    Attributes
    ----------
    host : str
        ``"libcosimpy"`` or ``"ecospy"``.
    reason : str
        What is missing and how to install it.
    """

    def __init__(self, reason: str, host: str = ""):
        super().__init__(reason)
        self.reason = reason
        self.host = host


class HostError(RuntimeError):
    """The host is available but the run failed (load, initialisation or a step)."""


_INSTALL_HINT = {
    "libcosimpy": "install it with `pip install libcosimpy`",
    "ecospy": "install it with `pip install ecospy` and the Debian package libtbb12 "
              "(`apt-get install -y libtbb12`)",
}


# --------------------------------------------------------------------------- host import

def _import_host(host: str):
    """Import a host's Python package in this process; raise HostUnavailable if impossible."""
    if host not in HOSTS:
        raise ValueError(f"unknown FMI host {host!r}; choose one of {HOSTS}")
    try:
        if host == "libcosimpy":
            from libcosimpy import CosimExecution as _ce  # noqa: F401
            from libcosimpy._internal import libcosimc
            libcosimc()
        else:
            import ecospy  # noqa: F401  (loads libecosc.so, which needs libtbb.so.12)
    except (ImportError, OSError) as exc:
        raise HostUnavailable(f"{host} cannot be loaded: {exc}; {_INSTALL_HINT[host]}", host) from exc


def host_version(host: str) -> str | None:
    """Return the installed version of ``host`` (from package metadata), or None if absent."""
    from importlib import metadata
    try:
        return metadata.version(host)
    except metadata.PackageNotFoundError:
        return None


def require_host(host: str) -> str:
    """Check that ``host`` can be loaded, in a subprocess (a failing native load cannot crash us).

    Returns
    -------
    str
        The host's version.

    Raises
    ------
    HostUnavailable
        With the reason (package missing, or e.g. ``libtbb.so.12`` missing for ecospy).
    """
    if host not in HOSTS:
        raise ValueError(f"unknown FMI host {host!r}; choose one of {HOSTS}")
    version = host_version(host)
    if version is None:
        raise HostUnavailable(f"{host} is not installed in {sys.prefix}; {_INSTALL_HINT[host]}", host)
    code = f"import wmr_cosim.hosts.drivers as e; e._import_host({host!r})"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise HostUnavailable(f"{host} {version} is installed but cannot be loaded: {last}; "
                              f"{_INSTALL_HINT[host]}", host)
    return version


def ecos_executable(name: str, scratch_dir: str | os.PathLike) -> Path:
    """Return an executable path to one of ecospy's native programs (``ecos``, ``proxyfmu``).

    The ecospy 0.7.2 wheel stores ``binaries/ecos`` and ``binaries/proxyfmu`` with mode
    0644, so pip installs them non-executable. Rather than change the installed package,
    this copies the program to ``scratch_dir`` with mode 0755 when needed.

    Raises
    ------
    HostUnavailable
        If ecospy or the program is not installed.
    """
    from importlib.util import find_spec

    spec = find_spec("ecospy")
    if spec is None or not spec.origin:
        raise HostUnavailable(f"ecospy is not installed; {_INSTALL_HINT['ecospy']}", "ecospy")
    src = Path(spec.origin).parent / "binaries" / name
    if not src.is_file():
        raise HostUnavailable(f"ecospy has no native program {src}", "ecospy")
    if os.access(src, os.X_OK):
        return src
    scratch = Path(scratch_dir)
    scratch.mkdir(parents=True, exist_ok=True)
    dst = scratch / name
    if not dst.is_file() or dst.stat().st_size != src.stat().st_size:
        import shutil
        shutil.copyfile(src, dst)
    dst.chmod(0o755)
    return dst


# --------------------------------------------------------------------------- helpers

def _n_steps(start: float, stop: float, step: float) -> int:
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step must be a positive number, got {step!r}")
    if not stop > start:
        raise ValueError(f"stop ({stop}) must be greater than start ({start})")
    n = round((stop - start) / step)
    if abs(n * step - (stop - start)) > 1e-9 * max(1.0, abs(stop)):
        raise ValueError(f"(stop - start) = {stop - start} is not a whole number of steps of {step}")
    return int(n)


def _ns(seconds: float, what: str) -> int:
    ns = round(seconds * 1e9)
    if abs(ns - seconds * 1e9) > 1e-3:
        raise HostError(f"libcosim counts time in whole nanoseconds; {what} = {seconds!r} s is not")
    return int(ns)


def _typed(variables: dict[str, dict[str, str]], values: dict[str, Any], where: str) -> list:
    out = []
    for var, value in (values or {}).items():
        if var not in variables:
            raise ValueError(f"{where}: no variable {var!r}")
        info = variables[var]
        if info["causality"] not in ("parameter", "input"):
            raise ValueError(f"{where}: {var!r} has causality {info['causality']!r}; only parameters "
                             "and inputs can be given values")
        typ = info["type"]
        if typ == "Real":
            value = float(value)
        elif typ in ("Integer", "Enumeration"):
            typ, value = "Integer", int(value)
        elif typ == "Boolean":
            value = bool(value)
        else:
            value = str(value)
        out.append([var, typ, value])
    return out


def _record_list(instances: dict[str, dict[str, dict[str, str]]], outputs: Iterable[str] | None) -> list:
    rec = []
    if outputs is None:
        for inst, variables in instances.items():
            for var, info in variables.items():
                if info["causality"] == "output" and info["type"] in ("Real", "Integer"):
                    rec.append([inst, var, info["type"]])
        return rec
    for ref in outputs:
        inst, _, var = ref.partition(".")
        if inst not in instances or var not in instances[inst]:
            raise ValueError(f"cannot record {ref!r}: no such instance.variable")
        typ = instances[inst][var]["type"]
        if typ not in ("Real", "Integer"):
            raise ValueError(f"cannot record {ref!r}: only Real and Integer variables are recorded")
        rec.append([inst, var, typ])
    return rec


# --------------------------------------------------------------------------- public API

def run_fmu(host: str, fmu: str | os.PathLike, *, step: float, stop: float, start: float = 0.0,
            parameters: dict[str, Any] | None = None, inputs: dict[str, float] | None = None,
            instance: str = "model", outputs: Iterable[str] | None = None,
            isolated: bool = True, proxy: bool = False, timeout: float = 600.0) -> dict[str, np.ndarray]:
    """Run one FMU in an external FMI host with fixed parameters and constant (or no) inputs.

    Parameters
    ----------
    host : {"libcosimpy", "ecospy"}
    fmu : path-like
        FMI 2.0 co-simulation FMU.
    step, stop, start : float
        Communication step and time span [s]; ``(stop - start)/step`` must be whole.
        libcosim needs ``start == 0`` here (libcosimpy creates executions at t = 0) and
        step/stop in whole nanoseconds.
    parameters, inputs : dict, optional
        ``{variable: value}``; both are set as initial values before initialisation. An
        unconnected input keeps its value for the whole run.
    instance : str
        Instance name; the result keys are ``f"{instance}.{variable}"``.
    outputs : iterable of str, optional
        ``"instance.variable"`` names to record; default every Real/Integer output.
    isolated : bool
        Run the host in a subprocess with :func:`wmr_cosim.hosts.env.host_env` (default).
    proxy : bool
        ecospy only: run the FMU out of process in ecos' native ``proxyfmu`` worker (needs
        ``isolated=True``, which provides the libpython environment).
    timeout : float
        Seconds before an isolated run is killed.

    Returns
    -------
    dict[str, numpy.ndarray]
        ``"time"`` and one array per recorded variable, each of length ``n + 1``.

    Raises
    ------
    HostUnavailable
        The host is not installed or cannot load.
    HostError
        The run failed; the message carries the host's own error.
    """
    from wmr_cosim.master.ssp import read_model_variables

    fmu = Path(fmu).resolve()
    variables = read_model_variables(fmu)
    if "." in instance or not instance:
        raise ValueError(f"instance name {instance!r} must be non-empty and contain no '.'")
    values = _typed(variables, {**(parameters or {}), **(inputs or {})}, f"{fmu} ({instance})")
    if proxy and host != "ecospy":
        raise ValueError("proxy=True is an ecospy feature (ecos' proxyfmu)")
    if proxy and not isolated:
        raise ValueError("proxy=True needs isolated=True (proxyfmu needs the host_env() environment)")
    req = {
        "host": host, "mode": "fmu", "path": str(fmu), "instance": instance,
        "values": values, "start": float(start), "step": float(step),
        "n": _n_steps(float(start), float(stop), float(step)),
        "record": _record_list({instance: variables}, outputs), "proxy": bool(proxy),
    }
    return _dispatch(req, isolated, timeout)


def run_ssp(host: str, ssp_path: str | os.PathLike, *, step: float | None = None,
            stop: float | None = None, outputs: Iterable[str] | None = None,
            isolated: bool = True, timeout: float = 600.0,
            output_dir: str | os.PathLike | None = None) -> dict[str, np.ndarray]:
    """Run an SSP 1.0 archive in an external FMI host.

    Parameters
    ----------
    host : {"libcosimpy", "ecospy"}
    ssp_path : path-like
        An ``.ssp`` archive (as written by :func:`wmr_cosim.master.ssp.export_ssp`).
    step, stop : float, optional
        Default: the archive's step (``osp:FixedStepAlgorithm``) and ``stopTime``. The start
        time is the archive's ``startTime``.
    outputs, isolated, timeout :
        As for :func:`run_fmu`.
    output_dir : path-like, optional
        The host writes the recorded outputs itself, every step, into files in this folder,
        with its own file writer (libcosim: its file observer with a ``LogConfig.xml`` of those
        variables, one CSV per instance; ecos: its CSV writer, one ``results.csv``), instead of
        this driver reading them after every step; the result then holds ``"time"`` only.

    Returns
    -------
    dict[str, numpy.ndarray]
        ``"time"`` and ``"instance.variable"`` arrays of length ``n + 1``.

    Notes
    -----
    The parameter set applied is ``initialValues`` when the archive has one (ecos applies
    a set only by name; libcosim applies each component's first set).
    """
    from wmr_cosim.master.ssp import PARAMETER_SET_NAME, import_ssp, read_model_variables

    ssp_path = Path(ssp_path).resolve()
    with tempfile.TemporaryDirectory(prefix="wmr_ssp_") as tmp:
        system = import_ssp(ssp_path, tmp, default_step=step)
        instances = {name: read_model_variables(spec["fmu"]) for name, spec in system["instances"].items()}
    step = float(system["step"] if step is None else step)
    stop = system.get("stop") if stop is None else stop
    if stop is None:
        raise ValueError(f"{ssp_path}: no stopTime in the archive; pass stop=")
    has_params = any(spec.get("parameters") for spec in system["instances"].values())
    req = {
        "host": host, "mode": "ssp", "path": str(ssp_path), "start": float(system["start"]),
        "step": step, "n": _n_steps(float(system["start"]), float(stop), step),
        "record": _record_list(instances, outputs),
        "parameter_set": PARAMETER_SET_NAME if has_params else None,
        "files": None if output_dir is None else str(Path(output_dir).resolve()),
    }
    return _dispatch(req, isolated, timeout)


# --------------------------------------------------------------------------- dispatch

def _dispatch(req: dict, isolated: bool, timeout: float) -> dict[str, np.ndarray]:
    if not isolated:
        return _run_request(req)
    from .env import host_env

    with tempfile.TemporaryDirectory(prefix="wmr_host_") as tmp:
        req_file = Path(tmp) / "request.json"
        out_file = Path(tmp) / "result.npz"
        err_file = Path(tmp) / "error.json"
        req = {**req, "out": str(out_file), "err": str(err_file)}
        req_file.write_text(json.dumps(req))
        try:
            proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), str(req_file)],
                                  env=host_env(), cwd=tmp, capture_output=True, text=True,
                                  timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            raise HostError(f"{req['host']}: run of {req['path']} timed out after {timeout} s") from exc
        if proc.returncode == 0 and out_file.is_file():
            with np.load(out_file) as data:
                return {k: data[k] for k in data.files}
        msg = None
        if err_file.is_file():
            msg = json.loads(err_file.read_text())
        if proc.returncode == _EXIT_UNAVAILABLE and msg:
            raise HostUnavailable(msg["message"], req["host"])
        detail = msg["message"] if msg else f"worker exited with status {proc.returncode}"
        if proc.returncode < 0:
            detail += f" (killed by signal {-proc.returncode}: the native host crashed)"
        tail = "\n".join((proc.stderr or "").strip().splitlines()[-15:])
        raise HostError(f"{req['host']}: run of {req['path']} failed: {detail}"
                        + (f"\n--- host stderr (last lines) ---\n{tail}" if tail else ""))


def _run_request(req: dict) -> dict[str, np.ndarray]:
    _import_host(req["host"])
    if req["host"] == "libcosimpy":
        return _run_libcosim(req)
    return _run_ecos(req)


# --------------------------------------------------------------------------- libcosim

def _run_libcosim(req: dict) -> dict[str, np.ndarray]:
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    n, step = req["n"], req["step"]
    step_ns = _ns(step, "step")
    keep = []  # objects whose C side must outlive the run
    ex = _libcosim_execution(req, step_ns, keep)
    if req.get("files"):
        _libcosim_file_observer(ex, req, keep)
        obs, plan = None, []
    else:
        obs, plan = _libcosim_observer(ex, req, n, keep)
    t0 = _perf_counter()
    stepped = ex.step(n)
    _TIMING["stepping_s"] = _perf_counter() - t0
    if not stepped:
        raise HostError(f"libcosim: stepping failed: {get_last_error_message()}")
    time, results = _libcosim_samples(obs, plan, n + 1) if plan else (None, {})
    if time is None:
        time = req["start"] + step * np.arange(n + 1)
    del keep
    return {"time": time, **results}


def _libcosim_execution(req: dict, step_ns: int, keep: list):
    """The execution of one FMU (its initial values set) or of an SSP archive; what must
    outlive it goes into ``keep``."""
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    if req["mode"] != "fmu":
        try:
            return CosimExecution.from_ssp_file(req["path"], step_size=step_ns)
        except AssertionError as exc:
            raise HostError(f"libcosim could not load {req['path']}: {get_last_error_message()}") from exc
    if req["start"] != 0.0:
        raise HostError("libcosimpy creates single-FMU executions at t = 0; use start=0")
    ex = CosimExecution.from_step_size(step_size=step_ns)
    slave = CosimLocalSlave(fmu_path=req["path"], instance_name=req["instance"])
    keep.append(slave)
    idx = ex.add_local_slave(slave)
    if idx < 0:
        raise HostError(f"libcosim could not load {req['path']}: {get_last_error_message()}")
    refs = {v.name.decode(): (v.reference, v.type) for v in ex.slave_variables(idx)}
    for var, typ, value in req["values"]:
        vr = refs[var][0]
        ok = {"Real": ex.real_initial_value, "Integer": ex.integer_initial_value,
              "Boolean": ex.boolean_initial_value, "String": ex.string_initial_value}[typ](idx, vr, value)
        if not ok:
            raise HostError(f"libcosim: setting {req['instance']}.{var} = {value!r} failed: "
                            f"{get_last_error_message()}")
    return ex


def _libcosim_observer(ex, req: dict, n: int, keep: list) -> tuple[Any, list]:
    """A time-series observer of the recorded variables (in ``keep``), and the plan of what it
    records: (instance, variable, type, slave index, value reference) each."""
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    slaves = {s.name.decode(): s.index for s in ex.slave_infos()}
    refs_by_slave = {name: {v.name.decode(): v.reference for v in ex.slave_variables(i)}
                     for name, i in slaves.items()}
    obs = CosimObserver.create_time_series(buffer_size=n + 2)
    keep.append(obs)
    if not ex.add_observer(obs):
        raise HostError(f"libcosim: adding the observer failed: {get_last_error_message()}")
    plan = []
    for inst, var, typ in req["record"]:
        if inst not in slaves:
            raise HostError(f"libcosim: no instance {inst!r} in {req['path']} (has {sorted(slaves)})")
        si, vr = slaves[inst], refs_by_slave[inst][var]
        vt = CosimVariableType.REAL if typ == "Real" else CosimVariableType.INTEGER
        if not obs.start_time_series(si, vr, vt):
            raise HostError(f"libcosim: cannot observe {inst}.{var}: {get_last_error_message()}")
        plan.append((inst, var, typ, si, vr))
    return obs, plan


def _libcosim_file_observer(ex, req: dict, keep: list) -> None:
    """libcosim's file observer, writing the recorded variables of each instance to a CSV in
    ``req["files"]`` every step (a ``LogConfig.xml`` there names them; libcosimpy 0.0.6 has the
    C function but not its Python wrapper)."""
    from ctypes import POINTER, c_char_p
    from xml.sax.saxutils import quoteattr

    from libcosimpy._internal import get_last_error_message, libcosimc, wrap_function
    from libcosimpy.CosimObserver import CosimObserver

    folder = Path(req["files"])
    folder.mkdir(parents=True, exist_ok=True)
    by_instance: dict[str, list[str]] = {}
    for inst, var, _typ in req["record"]:
        by_instance.setdefault(inst, []).append(var)
    lines = ["<simulators>"]
    for inst, names in by_instance.items():
        lines.append(f'  <simulator name={quoteattr(inst)} decimationFactor="1">')
        lines += [f"    <variable name={quoteattr(v)}/>" for v in names]
        lines.append("  </simulator>")
    cfg = folder / "LogConfig.xml"
    cfg.write_text("\n".join(lines + ["</simulators>", ""]))
    create = wrap_function(lib=libcosimc(), funcname="cosim_file_observer_create_from_cfg",
                           argtypes=[c_char_p, c_char_p], restype=POINTER(CosimObserver))
    ptr = create(str(folder).encode(), str(cfg).encode())
    if not ptr:
        raise HostError(f"libcosim: creating the file observer failed: {get_last_error_message()}")
    obs = CosimObserver(CosimObserver._CosimObserver__create_key, ptr)   # its key is private
    keep.append(obs)
    if not ex.add_observer(obs):
        raise HostError(f"libcosim: adding the file observer failed: {get_last_error_message()}")


def _libcosim_samples(obs, plan: list, count: int) -> tuple[np.ndarray | None, dict[str, np.ndarray]]:
    """The ``count`` samples of each planned variable, and their times (None: nothing recorded)."""
    from ctypes import POINTER, c_double, c_int, c_int64, c_size_t, c_uint32

    from libcosimpy._internal import get_last_error_message, libcosimc, wrap_function
    from libcosimpy.CosimObserver import CosimObserver

    # libcosimpy 0.0.6's time_series_*_samples trims its result by counting zero step
    # numbers, which also drops the genuine step 0: read the samples through the C API.
    results: dict[str, np.ndarray] = {}
    time = None
    for inst, var, typ, si, vr in plan:
        ctype = c_double if typ == "Real" else c_int
        fn = wrap_function(
            lib=libcosimc(),
            funcname="cosim_observer_slave_get_real_samples" if typ == "Real"
            else "cosim_observer_slave_get_integer_samples",
            argtypes=[POINTER(CosimObserver), c_int, c_uint32, c_int64, c_size_t,
                      ctype * count, c_int64 * count, c_int64 * count],
            restype=c_int64)
        vals, steps, times = (ctype * count)(), (c_int64 * count)(), (c_int64 * count)()
        got = fn(obs.ptr(), si, vr, 0, count, vals, steps, times)
        if got != count:
            raise HostError(f"libcosim: {inst}.{var}: got {got} samples, expected {count} "
                            f"({get_last_error_message()})")
        if list(steps) != list(range(count)):
            raise HostError(f"libcosim: {inst}.{var}: unexpected step numbers {list(steps)[:5]}...")
        results[f"{inst}.{var}"] = np.array(vals[:], dtype=float if typ == "Real" else np.int64)
        if time is None:
            time = np.array(times[:], dtype=np.int64) * 1e-9
    return time, results


# --------------------------------------------------------------------------- ecos

def _run_ecos(req: dict) -> dict[str, np.ndarray]:
    from ecospy import EcosLib, EcosSimulation, EcosSimulationStructure

    EcosLib.set_log_level("warn")
    n, step = req["n"], req["step"]
    structure = None
    pset = None
    try:
        if req["mode"] == "fmu":
            structure = EcosSimulationStructure()
            uri = req["path"]
            if req.get("proxy"):
                # ecos starts `proxyfmu` from PATH (ecospy prepends its binaries folder); the
                # isolated worker runs in its own temporary folder, removed after the run
                exe = ecos_executable("proxyfmu", Path.cwd() / "ecos_bin")
                os.environ["PATH"] = f"{exe.parent}{os.pathsep}{os.environ.get('PATH', '')}"
                uri = f"proxyfmu://localhost?file={req['path']}"
            structure.add_model(req["instance"], uri)
            if req["values"]:
                from ecospy.EcosParameterSet import EcosParameterSet
                with EcosParameterSet() as params:
                    for var, typ, value in req["values"]:
                        key = f"{req['instance']}::{var}"
                        {"Real": params.add_real, "Integer": params.add_int,
                         "Boolean": params.add_bool, "String": params.add_string}[typ](key, value)
                    if not structure.add_parameter_set("values", params):
                        raise HostError(f"ecos: parameter set rejected: {EcosLib.get_last_error()}")
                pset = "values"
            sim = EcosSimulation(structure=structure, step_size=step)
        else:
            sim = EcosSimulation(ssp_path=req["path"], step_size=step)
            pset = req.get("parameter_set")
    except HostError:
        raise
    except Exception as exc:  # ecospy raises bare Exception with the library's message
        raise HostError(f"ecos could not load {req['path']}: {exc}") from exc
    with sim:
        if req.get("files"):   # before init: ecos sets its listeners up there
            _ecos_csv_writer(sim, req)
        if not sim.init(start_time=req["start"], parameter_set=pset):
            raise HostError(f"ecos: initialisation failed: {EcosLib.get_last_error()}")
        if req.get("files"):
            return _ecos_to_file(sim, req)
        getters = []
        count = n + 1
        time = np.empty(count)
        data: dict[str, np.ndarray] = {}
        for inst, var, typ in req["record"]:
            key = f"{inst}.{var}"
            getters.append((key, f"{inst}::{var}", sim.get_real if typ == "Real" else sim.get_integer))
            data[key] = np.empty(count, dtype=float if typ == "Real" else np.int64)

        def sample(k: int) -> None:
            time[k] = sim.get_time()
            for key, ident, g in getters:
                data[key][k] = g(ident)

        k = 0
        try:
            sample(0)
            t0 = _perf_counter()
            for k in range(1, count):
                sim.step(1)
                sample(k)
            _TIMING["stepping_s"] = _perf_counter() - t0
        except Exception as exc:
            raise HostError(f"ecos: run failed at step {k}: {exc}") from exc
        sim.terminate()
    if structure is not None:
        structure.free()
    return {"time": time, **data}


def _ecos_csv_writer(sim, req: dict) -> None:
    """ecos' CSV writer, recording ``req["record"]`` every step into ``req["files"]/results.csv``."""
    folder = Path(req["files"])
    folder.mkdir(parents=True, exist_ok=True)
    try:
        sim.add_csv_writer(str(folder / "results.csv"),
                           identifiers=[f"{inst}::{var}" for inst, var, _ in req["record"]])
    except Exception as exc:  # ecospy raises bare Exception with the library's message
        raise HostError(f"ecos: adding the CSV writer failed: {exc}") from exc


def _ecos_to_file(sim, req: dict) -> dict[str, np.ndarray]:
    """Step an initialised ecos simulation whose CSV writer records the outputs; the result
    holds the time grid only."""
    from ecospy import EcosLib

    t0 = _perf_counter()
    try:
        sim.step(req["n"])
    except Exception as exc:
        raise HostError(f"ecos: run failed: {exc} ({EcosLib.get_last_error()})") from exc
    _TIMING["stepping_s"] = _perf_counter() - t0
    sim.terminate()
    return {"time": req["start"] + req["step"] * np.arange(req["n"] + 1)}


# --------------------------------------------------------------------------- worker

def _worker(req_file: str) -> int:
    req = json.loads(Path(req_file).read_text())

    def fail(code: int, message: str) -> int:
        Path(req["err"]).write_text(json.dumps({"message": message}))
        return code

    try:
        res = _run_request(req)
    except HostUnavailable as exc:
        return fail(_EXIT_UNAVAILABLE, exc.reason)
    except Exception as exc:  # report anything to the parent, which raises HostError
        return fail(_EXIT_ERROR, f"{type(exc).__name__}: {exc}")
    timing = os.environ.get(TIMING_ENV)
    if timing:  # benchmarks/bench_hosts.py: seconds in the stepping loop, appended as a JSON line
        with open(timing, "a") as f:
            f.write(json.dumps({"host": req["host"], "mode": req["mode"], "path": req["path"],
                                "n": req["n"], **_TIMING}) + "\n")
    tmp = req["out"] + ".tmp.npz"
    np.savez(tmp, **res)
    os.replace(tmp, req["out"])
    return 0


if __name__ == "__main__":
    code = _worker(sys.argv[1])
    # The results are on disk. Skip interpreter finalisation: tearing down pythonfmu's embedded
    # slaves after the native host has unloaded them aborts at random ("corrupted double-linked
    # list", seen with libcosimpy), which would turn a finished run into a failure.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
