"""Benchmark: our FMUs in FMI hosts other than our master, before and after they keep native
host threads' Python thread states (fmus/thread_states.py; docs/interop.md, "What a native host
pays per call").

    python benchmarks/bench_hosts.py [--rounds 5] [--steps 4000] [--fmu NAME ...] [--no-calls] [--no-ssp]
                                     [--hosts fmpy,chost,libcosimpy,ecospy] [--baseline-fmus DIR]
                                     [--variants before,after]

*Before* is the same FMUs with ``WMR_COSIM_FMU_THREAD_STATES=off`` in the environment of every
process that runs them (pythonfmu 0.7.0's own behaviour: a Python thread state created and
deleted around each FMI call on a thread that has none), *after* is the default;
``--baseline-fmus DIR`` adds *built before*: FMUs built from the sources before the change. Each
number is the median of ``--rounds`` fresh processes, the variants interleaved, so that they see
the same machine load (the load average is printed beside them).

1. Per call, each FMU alone (every FMU of ``fmus/build.py``'s REGISTRY but RemotePlant, which
   needs a robot), microseconds per step of the stepping loop:
   * ``fmpy``: fmpy's ``FMU2Slave`` in a Python process, fmi2SetReal(all Real inputs, their
     start values) + fmi2DoStep + fmi2GetReal(all Real outputs) through fmpy's ctypes functions;
   * ``C host``: the same three calls from ``tests/interop/c_host/host.c`` (a native program,
     mode single);
   * ``libcosimpy``, ``ecospy``: ``wmr_cosim.hosts.run_fmu`` (isolated worker), the seconds of
     its stepping loop (``WMR_COSIM_HOST_TIMING``) per step: the host's doStep and reads of
     every output (ecospy: our driver reads each output through ecospy after every step).
2. The shipped system, ``wmr-cosim export-ssp systems/iafc_circle.toml`` (the paper loop, 20 s
   at 1 ms), whole-process wall time: ``wmr-cosim run`` of the same file with ``algorithm =
   "jacobi"`` (the hosts' scheme) against ``run_ssp`` in libcosimpy and ecospy (their worker
   process: start, load, 20 000 steps, results), recording every output as our master does, and
   recording none (``outputs=[]``: the host and the FMUs alone; ecospy's outputs are read one
   by one through its Python API after every step, about 1 us each), and recording every output
   every step with the host's own file writer (``run_ssp(output_dir=)``: libcosim's file observer,
   ecos' CSV writer; both write 6 significant digits, our CSV every bit): the equal work to ours;
   with each run's CPU (its process and the children it waited for: our CSV writer, a host's
   worker), which on a loaded machine is the fairer measure; each host's largest
   difference from our master's results; and whether every run's results, before and after,
   are bit for bit the same.

The targets of issue 20 are evaluated at the end: per call from the C host within 2x of fmpy's
in-process cost; the SSP in each host within 1.5x of our master's wall time.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SWITCH = "WMR_COSIM_FMU_THREAD_STATES"
#: variant -> (value of SWITCH, folder of the FMUs; None: build/fmus); main() may add "built before"
VARIANTS: dict[str, tuple[str, Path | None]] = {"before": ("off", None), "after": ("on", None)}
STEP = 1e-3

FMPY_LOOP = r"""
import shutil, sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference
path, n = sys.argv[1], int(sys.argv[2])
md = read_model_description(path)
unzipped = extract(path)
s = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName="m")
s.instantiate()
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
ins = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
ivr = (fmi2ValueReference * len(ins))(*[v.valueReference for v in ins])
ival = (fmi2Real * max(1, len(ins)))(*[float(v.start or 0.0) for v in ins])
ovr, oval = (fmi2ValueReference * len(outs))(*outs), (fmi2Real * len(outs))()
c, ni, no = s.component, len(ins), len(outs)
set_real, do_step, get_real = s.dll.fmi2SetReal, s.dll.fmi2DoStep, s.dll.fmi2GetReal
t0 = time.perf_counter()
for k in range(n):
    if ni:
        set_real(c, ivr, ni, ival)
    do_step(c, k * 1e-3, 1e-3, 1)
    get_real(c, ovr, no, oval)
print(1e6 * (time.perf_counter() - t0) / n)
s.terminate()
s.freeInstance()
shutil.rmtree(unzipped, ignore_errors=True)
"""


def env_for(variant: str, **extra) -> dict:
    env = {**os.environ, SWITCH: VARIANTS[variant][0], **extra}
    env.pop("PYTHONUNBUFFERED", None)
    return env


def children_cpu() -> float:
    """CPU seconds of the waited-for child processes so far (a run's process and its own children:
    our CSV writer, a host's worker)."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3]) if Path("/proc/loadavg").exists() else "?"


# ------------------------------------------------------------------------------ per call

def fmpy_us(fmu: Path, n: int, variant: str) -> float:
    p = subprocess.run([sys.executable, "-c", FMPY_LOOP, str(fmu), str(n)], capture_output=True,
                       text=True, timeout=600, env=env_for(variant))
    if p.returncode != 0:
        raise RuntimeError(f"fmpy loop on {fmu} failed:\n{p.stderr[-2000:]}")
    return float(p.stdout.split()[0])


def chost_us(exe: Path, unpacked: Path, n: int, variant: str) -> float:
    from tests.interop import c_host
    from wmr_cosim.hosts.env import host_env

    starts = _input_starts(unpacked)
    p = c_host.run_host(exe, unpacked, step=STEP, n_steps=n, inputs=starts, timing=True,
                        env=host_env(env_for(variant)), timeout=600)
    us = c_host.parse_timing(p.stdout)
    if p.returncode != 0 or us is None:
        raise RuntimeError(f"C host on {unpacked} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return us


def _input_starts(unpacked: Path) -> dict[str, float]:
    from fmpy import read_model_description

    md = read_model_description(str(unpacked / "modelDescription.xml"))
    return {v.name: float(v.start or 0.0) for v in md.modelVariables if v.causality == "input" and v.type == "Real"}


def host_step_us(host: str, fmu: Path, n: int, variant: str, timing_file: Path) -> float:
    from wmr_cosim.hosts.drivers import TIMING_ENV, run_fmu

    timing_file.unlink(missing_ok=True)
    saved = dict(os.environ)
    os.environ.update(env_for(variant, **{TIMING_ENV: str(timing_file)}))
    try:
        run_fmu(host, fmu, step=STEP, stop=n * STEP)
    finally:
        os.environ.clear()
        os.environ.update(saved)
    rec = json.loads(timing_file.read_text().splitlines()[-1])
    return 1e6 * rec["stepping_s"] / rec["n"]


# ------------------------------------------------------------------------------ the shipped SSP

def jacobi_system(tmp: Path, fmus: Path) -> Path:
    text = (ROOT / "systems" / "iafc_circle.toml").read_text()
    text = text.replace('"../build/fmus/', f'"{fmus.as_posix()}/')
    text = text.replace('algorithm = "gauss-seidel"', 'algorithm = "jacobi"')
    # What the hosts run: an SSP has no same-step connection (export-ssp writes `=>` as a
    # plain one), so every input holds its producer's output of the previous communication point.
    text = text.replace('"controller => plant"', '"controller -> plant"')
    if "=>" in text:
        raise SystemExit(f"bench_hosts: {ROOT / 'systems' / 'iafc_circle.toml'} has a same-step connection the "
                         "SSP cannot carry; update jacobi_system()")
    text = text.replace('output = "../results/', f'output = "{tmp.as_posix()}/')
    path = tmp / "iafc_circle_jacobi.toml"
    path.write_text(text)
    return path


def _wmr_cosim() -> list[str]:
    exe = Path(sys.executable).with_name("wmr-cosim")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "wmr_cosim.cli"]


def ours_s(system: Path, out: Path, variant: str) -> float:
    t0 = time.perf_counter()
    p = subprocess.run(_wmr_cosim() + ["run", str(system), "--quiet", "--out", str(out)],
                       capture_output=True, text=True, timeout=1200, env=env_for(variant))
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"wmr-cosim run failed:\n{p.stderr[-2000:]}")
    return wall


def _kind(outputs) -> str:
    """A run's recording: "all" (every output, read by our driver or written by our master),
    "files" (every output, written by the host's own file writer), "none"."""
    return "all" if outputs is None else "files" if outputs == "files" else "none"


def ssp_s(host: str, ssp: Path, variant: str, timing_file: Path, outputs=None,
          output_dir: Path | None = None) -> tuple[float, float, dict]:
    from wmr_cosim.hosts.drivers import TIMING_ENV, run_ssp

    timing_file.unlink(missing_ok=True)
    saved = dict(os.environ)
    os.environ.update(env_for(variant, **{TIMING_ENV: str(timing_file)}))
    try:
        t0 = time.perf_counter()
        res = run_ssp(host, ssp, outputs=outputs, output_dir=output_dir)
        wall = time.perf_counter() - t0
    finally:
        os.environ.clear()
        os.environ.update(saved)
    rec = json.loads(timing_file.read_text().splitlines()[-1])
    return wall, rec["stepping_s"], res


def max_diff(res: dict, csv: Path) -> tuple[float, float, int]:
    """(largest absolute difference, largest difference relative to the output's largest
    magnitude (at least 1), outputs compared) of a host's results from our master's CSV."""
    import numpy as np

    with open(csv) as f:
        header = [h.rsplit(" [", 1)[0] for h in f.readline().rstrip("\n").split(",")]
    ours = np.loadtxt(csv, delimiter=",", skiprows=1)
    worst, worst_rel, compared = 0.0, 0.0, 0
    for j, name in enumerate(header):
        if name in res and name != "time":
            d = float(np.max(np.abs(np.asarray(res[name], dtype=float) - ours[:, j])))
            worst = max(worst, d)
            worst_rel = max(worst_rel, d / max(1.0, float(np.max(np.abs(ours[:, j])))))
            compared += 1
    return worst, worst_rel, compared


def identical(a: dict, b: dict) -> bool:
    import numpy as np

    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


# ------------------------------------------------------------------------------ main

def med(xs) -> float:
    return statistics.median(xs)


def main(argv=None) -> int:
    from wmr_cosim.fmus.build import REGISTRY, build_all

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="fresh processes per number (median)")
    ap.add_argument("--steps", type=int, default=4000, help="steps per per-call measurement")
    ap.add_argument("--fmu", action="append", help="only these FMUs (repeatable; default all but RemotePlant)")
    ap.add_argument("--no-calls", action="store_true", help="skip the per-call measurements")
    ap.add_argument("--no-ssp", action="store_true", help="skip the shipped SSP")
    ap.add_argument("--hosts", default="fmpy,chost,libcosimpy,ecospy", help="per-call hosts (comma separated)")
    ap.add_argument("--variants", default="before,after", help="FMU variants to measure (comma separated)")
    ap.add_argument("--baseline-fmus", type=Path, metavar="DIR",
                    help="also measure FMUs built without the change (variant 'built before'), e.g. "
                         "git archive 082f51c fmus | tar -x -C /tmp/base && python /tmp/base/fmus/build.py --out DIR")
    args = ap.parse_args(argv)

    fmus = ROOT / "build" / "fmus"
    build_all(fmus)
    for v in ("before", "after"):
        VARIANTS[v] = (VARIANTS[v][0], fmus)
    if args.baseline_fmus:
        VARIANTS["built before"] = ("on", args.baseline_fmus.resolve())
    for v in [v for v in VARIANTS if v not in args.variants.split(",") and v != "built before"]:
        del VARIANTS[v]
    names = args.fmu or [n for n in REGISTRY if n != "RemotePlant"]
    hosts = args.hosts.split(",")
    from tests.interop import c_host
    from wmr_cosim.hosts.drivers import HostUnavailable, require_host

    external = []
    for host in ("libcosimpy", "ecospy"):
        try:
            require_host(host)
            external.append(host)
        except HostUnavailable as e:
            print(f"skipping {host}: {e.reason}")
    if c_host.gcc() is None:
        print("skipping the C host: gcc is not installed")
    hosts = [h for h in hosts if h in external or h == "fmpy" or (h == "chost" and c_host.gcc())]
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores; load at start {load()}")
    targets = []
    with tempfile.TemporaryDirectory(prefix="wmr_bench_hosts_") as tmp:
        tmp = Path(tmp)
        timing = tmp / "timing.jsonl"
        if not args.no_calls:
            exe = c_host.compile_host(tmp) if "chost" in hosts else None
            unpacked = {(n, v): c_host.unpack(d / f"{n}.fmu", tmp / "unpacked" / v / n)
                        for n in names for v, (_, d) in VARIANTS.items()}
            calls: dict[tuple[str, str, str], list[float]] = {}
            for r in range(args.rounds):
                for name in names:
                    for variant, (_, d) in VARIANTS.items():
                        for host in hosts:
                            if host == "fmpy":
                                us = fmpy_us(d / f"{name}.fmu", args.steps, variant)
                            elif host == "chost":
                                us = chost_us(exe, unpacked[name, variant], args.steps, variant)
                            else:
                                us = host_step_us(host, d / f"{name}.fmu", args.steps, variant, timing)
                            calls.setdefault((name, host, variant), []).append(us)
                print(f"  per-call round {r + 1}/{args.rounds} done, load {load()}", flush=True)
            print(f"\nus per step, one FMU alone: fmpy/C host: setReal(inputs) + doStep + getReal(outputs); "
                  f"libcosimpy/ecospy: the host's step of the FMU with reading its outputs "
                  f"(median of {args.rounds} fresh processes, {args.steps} steps; load now {load()})")
            cols = [(h, v) for h in hosts for v in VARIANTS]
            width = max(len(f"{h} {v}") for h, v in cols) + 2
            print(f"{'FMU':18s}" + "".join(f"{h + ' ' + v:>{width}s}" for h, v in cols))
            for name in names:
                print(f"{name:18s}" + "".join(f"{med(calls[name, h, v]):{width}.1f}" for h, v in cols))
            if "fmpy" in hosts and "chost" in hosts:
                for variant in VARIANTS:
                    ratios = {n: med(calls[n, "chost", variant]) / med(calls[n, "fmpy", variant]) for n in names}
                    worst = max(ratios, key=ratios.get)
                    print(f"C host / fmpy, {variant}: {min(ratios.values()):.2f}x .. {ratios[worst]:.2f}x "
                          f"(worst {worst})")
                    if variant == "after":
                        targets.append((f"per call from the C host within 2x of fmpy in-process (worst "
                                        f"{worst}: {ratios[worst]:.2f}x)", ratios[worst] <= 2.0))
        if not args.no_ssp:
            ssps, systems = {}, {}
            for variant, (_, d) in VARIANTS.items():
                ssps[variant] = tmp / variant.replace(" ", "_") / "iafc_circle.ssp"
                ssps[variant].parent.mkdir(exist_ok=True)
                p = subprocess.run(_wmr_cosim() + ["export-ssp", str(ROOT / "systems" / "iafc_circle.toml"),
                                                   str(ssps[variant]), "--fmus", str(d)],
                                   capture_output=True, text=True, timeout=300)
                if p.returncode != 0:
                    raise RuntimeError(f"export-ssp failed:\n{p.stderr}")
                systems[variant] = jacobi_system(ssps[variant].parent, d)
            runs = ([("wmr-cosim run", None)] + [(h, None) for h in external] + [(h, "files") for h in external]
                    + [(h, []) for h in external])
            walls: dict[tuple, list[float]] = {}
            cpus: dict[tuple, list[float]] = {}   # CPU of the run's processes (ours: with the writer)
            stepping: dict[tuple, list[float]] = {}
            diffs: dict[str, tuple[float, float, int]] = {}
            first: dict[tuple, object] = {}
            same = {}
            for r in range(args.rounds):
                for variant in VARIANTS:
                    csv = tmp / f"ours_{variant.replace(' ', '_')}_{r}.csv"
                    for who, outputs in runs:
                        key = (who, _kind(outputs))
                        cpu0 = children_cpu()
                        if who == "wmr-cosim run":
                            walls.setdefault((key, variant), []).append(ours_s(systems[variant], csv, variant))
                            res = csv.read_bytes()
                        elif outputs == "files":   # equal work: the host's own file writer, every output
                            folder = tmp / f"{who}_files_{variant.replace(' ', '_')}_{r}"
                            wall, steps_s, res = ssp_s(who, ssps[variant], variant, timing, None, folder)
                            walls.setdefault((key, variant), []).append(wall)
                            stepping.setdefault((key, variant), []).append(steps_s)
                        else:
                            wall, steps_s, res = ssp_s(who, ssps[variant], variant, timing, outputs)
                            walls.setdefault((key, variant), []).append(wall)
                            stepping.setdefault((key, variant), []).append(steps_s)
                            if outputs is None:
                                d = max_diff(res, csv)
                                old = diffs.get(who, (0.0, 0.0, d[2]))
                                diffs[who] = (max(old[0], d[0]), max(old[1], d[1]), d[2])
                        cpus.setdefault((key, variant), []).append(children_cpu() - cpu0)
                        if outputs is None:  # every run, before and after, bit for bit the same
                            ref = first.setdefault(key, res)
                            ok = ref == res if isinstance(res, bytes) else identical(ref, res)
                            same[key] = same.get(key, True) and ok
                print(f"  SSP round {r + 1}/{args.rounds} done, load {load()}", flush=True)
            print(f"\nshipped SSP (systems/iafc_circle.toml exported: 20 s at 1 ms, 4 FMUs, Jacobi), whole "
                  f"process [s] and its CPU (with its children's), median of {args.rounds} (load now {load()}); 'all outputs': every "
                  f"output recorded every step (as our master does; the host: read by our driver), 'its file writer': "
                  f"every output written every step by the host (libcosim's file observer, ecos' CSV writer), "
                  f"'no outputs': the host's run_ssp(outputs=[]):")
            print(f"{'':30s}" + "".join(f"{v:>14s}" for v in VARIANTS) + f"{'after/ours':>12s}"
                  + f"{'CPU after':>11s}{'/ours':>7s}" + "   stepping loop " + " / ".join(VARIANTS) + " [s]")
            ours_after = med(walls[("wmr-cosim run", "all"), "after"])
            ours_cpu = med(cpus[("wmr-cosim run", "all"), "after"])
            for who, outputs in runs:
                key = (who, _kind(outputs))
                label = who + ("" if who == "wmr-cosim run" else {"all": ", all outputs", "files": ", its file writer",
                                                                  "none": ", no outputs"}[key[1]])
                a = med(walls[key, "after"])
                extra = ""
                if (key, "after") in stepping:
                    extra = "   " + " / ".join(f"{med(stepping[key, v]):.2f}" for v in VARIANTS)
                c = med(cpus[key, "after"])
                print(f"{label:30s}" + "".join(f"{med(walls[key, v]):14.2f}" for v in VARIANTS)
                      + f"{a / ours_after:11.2f}x{c:11.2f}{c / ours_cpu:6.2f}x{extra}")
                if who != "wmr-cosim run" and key[1] == "files":
                    targets.append((f"wmr-cosim ahead of {who} on equal work (every output to a file every "
                                    f"step; {who} {a / ours_after:.2f}x our wall time, {c / ours_cpu:.2f}x our CPU)",
                                    a / ours_after > 1.0 and c / ours_cpu > 1.0))
                if who != "wmr-cosim run" and outputs is None:
                    targets.append((f"SSP in {who} within 1.5x of our master's wall time, every output "
                                    f"recorded ({a / ours_after:.2f}x)", a / ours_after <= 1.5))
            for who, (d, rel, n) in diffs.items():
                print(f"{who}: largest difference from our master's Jacobi run over {n} outputs: {d:.1e} "
                      f"({rel:.1e} of the output's largest magnitude)")
                targets.append((f"{who} equal to our master's Jacobi run to 1e-12 (relative to each output's "
                                f"magnitude: {rel:.1e}; absolute {d:.1e})", rel <= 1e-12))
            for key, ok in same.items():
                print(f"{key[0]}: results of every run ({', '.join(VARIANTS)}) bit for bit identical: {ok}")
                targets.append((f"{key[0]}: results before and after bit for bit identical", ok))
    if targets:
        print("\ntargets (issue 20):")
        for what, ok in targets:
            print(f"  {'met    ' if ok else 'NOT met'}  {what}")
    print(f"load at end {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
