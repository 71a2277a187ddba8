"""Instruction counts (valgrind callgrind) of one FMU call, split into pythonfmu's part and ours.

Load-independent, unlike every timing on a shared machine. For each FMU of the paper loop and
a pythonfmu FMU that does nothing (``bench_fmu_layers.NULL_SCRIPT``), a fresh process under
callgrind calls ``fmi2SetReal`` (all inputs), ``fmi2DoStep`` and ``fmi2GetReal`` (all outputs)
``--calls`` times as our master does (``ctypes.PyDLL``, arguments built once), collecting only
inside those three functions. Per step (the three calls) it prints the instructions:

- ``total``: everything inside the three FMI functions;
- ``python``: inside ``PyObject_CallMethod``, pythonfmu's calls of the slave's Python methods
  (the slave class and the component, with CPython's method look-up and argument tuple);
- ``pythonfmu``: total - python: pythonfmu's C++ around them (``PyGILState_Ensure``/``Release``,
  the value-reference and value lists built with ``Py_BuildValue``, the log-buffer check
  ``clearLogBuffer``, cppfmu's wrappers);
- the inclusive counts of ``Py_BuildValue``, ``clearLogBuffer`` and ``PyGILState_*``.

ctypes' own cost (before the FMI function is entered) is not in these counts.

``--python``: the same split without pythonfmu, from Python: per step, the instructions of the
component's own work (``bench_fmu_layers.component_call``) and of the slave class's
``set_real``/``do_step``/``get_real`` called directly (the difference is our slave layer's own
cost), each loop run inside ``functools.reduce`` (collected there; an empty loop's count is
taken off). Usage:
.venv/bin/python benchmarks/callgrind_fmu_calls.py [--calls N] [NAME ...]; takes about a minute
per FMU. Asserts nothing.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench_fmu_layers as layers  # noqa: E402

#: pythonfmu 0.7.0's C++ methods behind fmi2SetReal, fmi2DoStep and fmi2GetReal (the fmi2 entry
#: points themselves jump into them, so callgrind attributes nothing to the entry points)
ENTRIES = ("PySlaveInstance::SetReal", "PySlaveInstance::Step", "PySlaveInstance::GetReal")
PARTS = {"python": "PyObject_CallMethod", "python_objargs": "PyObject_CallMethodObjArgs",
         "Py_BuildValue": "Py_BuildValue",
         "clearLogBuffer": "PySlaveInstance::clearLogBuffer", "PyGILState_Ensure": "PyGILState_Ensure",
         "PyGILState_Release": "PyGILState_Release"}


def child(name: str, fmu: Path, calls: int) -> None:
    """Under callgrind: the calls of one FMU (null: the do-nothing FMU with the plant's counts)."""
    loop, t0 = layers.slaves_in_loop(200)
    slave, u = loop["WmrPlant" if name == "NullFmu" else name]
    s, md = layers.load_fmu(fmu, name)
    params = {}
    if name != "NullFmu" and slave.params_class is not None:
        defaults = type(slave).params_class().as_dict()
        params = {k: v for k, v in slave._values.items() if v != defaults.get(k)}
    layers.set_start(s, md, params)
    n_out = len(slave._out_vrs) if name == "NullFmu" else None
    sr, do, gr = layers.fmpy_calls(s, md, u or [0.0], len(u), n_out)
    if u:
        sr(0.0)
    do(0.0)
    n0 = round(t0 / layers.H)
    for k in range(calls):
        t = (n0 + k) * layers.H   # the grid points as our master passes them (t0 + k * H is ulps off)
        if u:
            sr(t)
        do(t)
        gr(t)
    # pythonfmu 0.7.0 may abort at interpreter exit (docs/interop.md, "Aborts at exit"), and
    # callgrind then writes no profile: leave at once.
    sys.stdout.flush()
    os._exit(0)


def python_child(what: str, name: str, calls: int) -> None:
    """Under callgrind: ``calls`` steps of the component (``what`` = component) or of the
    slave's three calls (slave) or nothing (empty), inside functools.reduce."""
    from functools import reduce

    loop, t0 = layers.slaves_in_loop(200)
    s, u = loop[name]
    H = layers.H
    n0 = round(t0 / H)   # times (n0 + k) * H: the grid points, as our master passes them
    if what == "component":
        comp = layers.component_call(name, s)

        def body(acc, k):
            comp((n0 + k) * H, u)
            return acc
    elif what == "slave":
        ivr, ovr, set_real, do_step, get_real = list(s._in_vrs), list(s._out_vrs), s.set_real, s.do_step, s.get_real

        def body(acc, k):
            if u:
                set_real(ivr, list(u))
            do_step((n0 + k) * H, H)
            get_real(ovr)
            return acc
    else:
        def body(acc, k):
            (n0 + k) * H
            return acc
    reduce(body, range(calls), 0)
    sys.stdout.flush()
    os._exit(0)


def measure_python(name: str, calls: int, folder: Path) -> dict:
    env = child_env()
    row = {}
    for what in ("empty", "component", "slave"):
        out = folder / f"callgrind.py.{what}.{name}.out"
        subprocess.run(["valgrind", "--tool=callgrind", "--collect-atstart=no", "--toggle-collect=functools_reduce",
                        f"--callgrind-out-file={out}", os.path.realpath(sys.executable), __file__,
                        "--python-child", what, name, str(calls)], check=True, env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        report = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)],
                                check=True, capture_output=True, text=True).stdout
        row[what] = inclusive(report, "functools_reduce") / calls
    row["component"] -= row["empty"]
    row["slave"] -= row["empty"]
    row["layer"] = row["slave"] - row["component"]
    return row


def inclusive(report: str, function: str) -> int:
    """The inclusive instruction count of ``function`` (C name, or C++ name without its
    arguments) in a ``callgrind_annotate --inclusive=yes`` report: the lines ``count (pct)
    file:function [object]``, outermost level only (a recursion level ends in 'N)."""
    total = 0
    for line in report.splitlines():
        m = re.match(r"\s*([\d,]+) \([^)]*\)\s+([^:]*):(.*) \[[^\]]*\]$", line)
        if not m:
            continue
        name = m.group(3)
        if name == function or name.startswith(function + "("):
            total += int(m.group(1).replace(",", ""))
    return total


def child_env() -> dict:
    """valgrind writes nothing for a venv's python (a symlink): the children run the interpreter
    it links to, with this process's import path and the wmr_cosim it imports (an editable
    install is not on sys.path), and a fixed hash seed (the counts repeat)."""
    import wmr_cosim

    path = [str(Path(wmr_cosim.__file__).resolve().parents[1]), *(p for p in sys.path if p)]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(path), "PYTHONHASHSEED": "0"}


def measure(name: str, fmu: Path, calls: int, folder: Path) -> dict:
    out = folder / f"callgrind.{name}.out"
    toggles = [f"--toggle-collect={e}(*" for e in ENTRIES]
    env = child_env()
    subprocess.run(["valgrind", "--tool=callgrind", "--collect-atstart=no", *toggles,
                    f"--callgrind-out-file={out}", os.path.realpath(sys.executable), __file__, "--child",
                    name, str(fmu), str(calls)], check=True, capture_output=True, env=env)
    report = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)],
                            check=True, capture_output=True, text=True).stdout
    row = {"total": sum(inclusive(report, e) for e in ENTRIES) / calls}
    row.update({k: inclusive(report, f) / calls for k, f in PARTS.items()})
    # the Python calls: PyObject_CallMethod in pythonfmu 0.7.0, PyObject_CallMethodObjArgs with
    # docs/upstream/pythonfmu-fast-calls.patch (--library)
    row["python"] += row.pop("python_objargs")
    row["pythonfmu"] = row["total"] - row["python"]
    return row


def master_child(system: Path, calls: int) -> None:
    """Under callgrind: bench_master's system run by our master, its macro steps 200 to 200 +
    ``calls`` inside functools.reduce (the execution's loop replaced: no observers, no recording)."""
    import warnings
    from functools import reduce

    from wmr_cosim import master
    from wmr_cosim.master import execution

    def loop(self, step):
        for k in range(200):
            step(k)
        reduce(lambda acc, k: step(k), range(200, 200 + calls), 0)
        sys.stdout.flush()
        os._exit(0)   # as child(): no profile is lost to an abort at exit

    execution.Execution._loop = loop
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", master.SystemWarning)
        loaded = master.load_system(system)
    loaded.run(progress=False, out=False)


def measure_master(calls: int, folder: Path) -> dict:
    """Instructions per macro step of bench_master's closed loop: all, inside the FMI calls
    (pythonfmu's SetReal, Step, GetReal), and the master's side (the algorithm's step and ctypes)."""
    from wmr_cosim.fmus.build import build_all

    import bench_versions

    build_all(folder / "fmus", names=["Trajectory", "WmrPlant", "Disturbance", "IafcController"])
    system = folder / "bench.toml"
    system.write_text(bench_versions.system_text(folder / "fmus", 20.0, "IafcController"))
    out = folder / "callgrind.master.out"
    subprocess.run(["valgrind", "--tool=callgrind", "--collect-atstart=no", "--toggle-collect=functools_reduce",
                    f"--callgrind-out-file={out}", os.path.realpath(sys.executable), __file__,
                    "--master-child", str(system), str(calls)], check=True, env=child_env(), cwd=folder,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    report = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)],
                            check=True, capture_output=True, text=True).stdout
    row = {"step": inclusive(report, "functools_reduce") / calls,
           "fmus": sum(inclusive(report, e) for e in ENTRIES) / calls}
    row["master"] = row["step"] - row["fmus"]
    return row


def with_library(fmu: Path, library: Path, folder: Path) -> Path:
    """A copy of ``fmu`` in ``folder`` whose linux64 binary is ``library`` (another build of
    pythonfmu's export library, e.g. with docs/upstream/pythonfmu-fast-calls.patch): for
    measurements only, never shipped."""
    import zipfile

    folder.mkdir(parents=True, exist_ok=True)
    out = folder / fmu.name
    binary = f"binaries/linux64/{fmu.stem}.so"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info, library.read_bytes() if info.filename == binary else src.read(info))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument("--python-child", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument("--master-child", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--master", action="store_true",
                    help="the master's macro step of bench_master's loop: inside the FMI calls and around them")
    ap.add_argument("--python", action="store_true", help="the Python side (component, slave) instead")
    ap.add_argument("--library", type=Path, help="use this build of libpythonfmu-export.so in copies of the FMUs")
    ap.add_argument("names", nargs="*", default=[*layers.FMUS, "NullFmu"])
    args = ap.parse_args()
    if args.child:
        child(args.child[0], Path(args.child[1]), int(args.child[2]))
        return
    if args.python_child:
        python_child(args.python_child[0], args.python_child[1], int(args.python_child[2]))
        return
    if args.master_child:
        master_child(Path(args.master_child[0]), int(args.master_child[1]))
        return
    if args.master:
        with tempfile.TemporaryDirectory(prefix="callgrind_fmu_calls_") as tmp:
            row = measure_master(args.calls, Path(tmp))
        print(f"instructions per macro step, IafcController loop, {args.calls} steps under callgrind: "
              f"{row['step']:.0f} in all, {row['fmus']:.0f} inside the FMI calls, {row['master']:.0f} the master's side")
        return
    if args.python:
        print(f"instructions per step, {args.calls} steps under callgrind, from Python (no pythonfmu)")
        print("FMU | component | slave (set, do_step, get) | slave layer's own")
        with tempfile.TemporaryDirectory(prefix="callgrind_fmu_calls_") as tmp:
            for name in [n for n in args.names if n != "NullFmu"]:
                row = measure_python(name, args.calls, Path(tmp))
                print(f"{name} | {row['component']:.0f} | {row['slave']:.0f} | {row['layer']:.0f}", flush=True)
        return
    from wmr_cosim.fmus.build import build_all

    with tempfile.TemporaryDirectory(prefix="callgrind_fmu_calls_") as tmp:
        tmp = Path(tmp)
        paths = {p.stem: p for p in build_all(tmp / "fmus", names=[n for n in args.names if n != "NullFmu"])}
        if "NullFmu" in args.names:
            paths["NullFmu"] = layers.build_null(tmp)
        if args.library is not None:
            paths = {n: with_library(p, args.library.resolve(), tmp / "swapped") for n, p in paths.items()}
        cols = ("total", "python", "pythonfmu", "Py_BuildValue", "clearLogBuffer", "PyGILState_Ensure",
                "PyGILState_Release")
        print(f"instructions per step (set, doStep, get), {args.calls} steps under callgrind"
              + (f", pythonfmu's library: {args.library}" if args.library else ""))
        print("FMU | " + " | ".join(cols))
        for name in args.names:
            row = measure(name, paths[name], args.calls, tmp)
            print(f"{name} | " + " | ".join(f"{row[c]:.0f}" for c in cols), flush=True)


if __name__ == "__main__":
    main()
