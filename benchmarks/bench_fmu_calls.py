"""Benchmark: the FMUs called directly, without the master: pythonfmu 0.7.0 (FMI 2.0) against
pythonfmu3 (FMI 3.0), the same blocks built both ways.

Prints, for each FMI version, the CPU time (``time.process_time``) per call of doStep, of a get
of all outputs and of a set of all inputs on each FMU of the paper's loop, and the four FMUs of the paper's loop called in sequence (set where
there are inputs, doStep, get; us per macro step and the real-time factor at h = 1 ms). Each
number is the median of several fresh processes (the FMU libraries loaded anew), with the load
(``uptime``) beside it. Builds the FMUs into build/fmus/ and build/fmus3/ first (idempotent).

    python benchmarks/bench_fmu_calls.py [--processes 5] [--calls 20000]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from ctypes import byref
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOOP = ("Trajectory", "Disturbance", "IafcController", "WmrPlant")
H = 1e-3


def load(path: Path, version: int):
    """An initialised instance and its raw calls: (fmu, doStep(t), get(), set())."""
    from fmpy import extract, read_model_description

    md = read_model_description(str(path))
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    kw = dict(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName=path.stem)
    if version == 2:
        from fmpy.fmi2 import FMU2Slave, fmi2Real as Real, fmi2ValueReference as Ref

        s = FMU2Slave(**kw)
        s.instantiate(loggingOn=True)
        s.setupExperiment(startTime=0.0)
        get_, set_ = s.dll.fmi2GetReal, s.dll.fmi2SetReal
    else:
        from fmpy.fmi3 import FMU3Slave, fmi3Float64 as Real, fmi3ValueReference as Ref

        s = FMU3Slave(**kw)
        s.instantiate(loggingOn=True)
        get_, set_ = s.dll.fmi3GetFloat64, s.dll.fmi3SetFloat64
    s.enterInitializationMode()
    s.exitInitializationMode()
    c, oa, ov = s.component, (Ref * len(outs))(*outs), (Real * len(outs))()
    ia, iv = (Ref * len(ins))(*ins), (Real * max(1, len(ins)))(*([0.1] * max(1, len(ins))))
    n_out, n_in = len(outs), len(ins)
    if version == 2:
        do, step = s.dll.fmi2DoStep, (lambda t: do(c, t, H, 1))
        get = (lambda: get_(c, oa, n_out, ov))
        put = (lambda: set_(c, ia, n_in, iv)) if n_in else None
    else:
        from fmpy.fmi3 import fmi3Boolean, fmi3Float64

        flags, last = [fmi3Boolean() for _ in range(3)], fmi3Float64()
        refs = [byref(f) for f in flags] + [byref(last)]
        do, step = s.dll.fmi3DoStep, (lambda t: do(c, t, H, True, *refs))
        get = (lambda: get_(c, oa, n_out, ov, n_out))
        put = (lambda: set_(c, ia, n_in, iv, n_in)) if n_in else None
    return s, step, get, put


def _cpu_us(f, n: int) -> float:
    t0 = time.process_time()
    for _ in range(n):
        f()
    return 1e6 * (time.process_time() - t0) / n


def child(version: int, n: int) -> dict:
    """One fresh process's numbers for one FMI version (us of CPU time)."""
    out = ROOT / "build" / ("fmus3" if version == 3 else "fmus")
    result = {}
    for name in LOOP:
        s, step, get, put = load(out / f"{name}.fmu", version)
        k = iter(range(10 ** 9))
        result[f"{name} doStep"] = _cpu_us(lambda: step(next(k) * H), n)
        result[f"{name} get all outputs"] = _cpu_us(get, n)
        if put is not None:
            result[f"{name} set all inputs"] = _cpu_us(put, n)
        s.terminate()
        s.freeInstance()
    blocks = [load(out / f"{name}.fmu", version) for name in LOOP]
    t0 = time.process_time()
    for k in range(n):
        t = k * H
        for _, step, get, put in blocks:
            if put is not None:
                put()
            step(t)
            get()
    result["4 FMUs in sequence, per step"] = 1e6 * (time.process_time() - t0) / n
    for s, *_ in blocks:
        s.terminate()
        s.freeInstance()
    return result


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", type=int, default=5, help="fresh processes per FMI version (median)")
    parser.add_argument("--calls", type=int, default=20000, help="calls (steps) per measurement")
    parser.add_argument("--child", type=int, choices=(2, 3), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.calls)))
        os._exit(0)  # pythonfmu's exit order (docs/interop.md): leave without its static destructors
    from wmr_cosim.fmus.build import build_all

    for version in (2, 3):
        build_all(names=LOOP, fmi_version=version)
    runs: dict[int, list[dict]] = {2: [], 3: []}
    print(f"before: {_uptime()}")
    for _ in range(args.processes):
        for version in (2, 3):  # alternated, so a change of load hits both
            p = subprocess.run([sys.executable, __file__, "--child", str(version), "--calls", str(args.calls)],
                               capture_output=True, text=True, check=True)
            runs[version].append(json.loads(p.stdout.strip().splitlines()[-1]))
    print(f"after:  {_uptime()}")
    print(f"median of {args.processes} fresh processes, {args.calls} calls each, CPU time (process_time)")
    print(f"{'call':44s} {'pythonfmu 0.7.0':>16s} {'pythonfmu3 0.3.4':>17s} {'ratio':>6s}")
    for key in runs[2][0]:
        a, b = (statistics.median(r[key] for r in runs[v]) for v in (2, 3))
        print(f"{key:44s} {a:13.2f} us {b:14.2f} us {b / a:6.2f}")
    for version in (2, 3):
        per_step = statistics.median(r["4 FMUs in sequence, per step"] for r in runs[version])
        print(f"FMI {version}.0: the paper's loop without the master at {1e3 * H / per_step * 1e3:.1f}x real time "
              f"(h = 1 ms, CPU time)")


if __name__ == "__main__":
    main()
