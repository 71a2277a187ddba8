"""Take the FMUs to a Python that has only fmpy and pythonfmu, and check they work there.

    python tests/fmus/fmpy_only_check.py FMU_DIR [--venv DIR] [--steps N]

Runs with the project's Python (the one whose fmpy gives the reference results) from any
working directory; needs nothing but the standard library itself and fmpy in that Python.
It prints what it does and exits 1 on any failure (3 when it cannot make the venv, e.g.
without access to PyPI):

1. makes a fresh venv (``--venv DIR``: kept and reused on later calls; default: a temporary
   one) and ``pip install fmpy pythonfmu`` into it, nothing else;
2. before any deploy, runs every FMU of FMU_DIR there: an FMU whose resources/requirements.txt
   names a package the venv lacks must fail at instantiation with the FMU's one-line message
   (the module, that Python, the fix), shown also through ``python -m fmpy simulate`` (exit
   status not 0, no result file: never NaN rows), and the others must give the project's results;
3. ``python -m pythonfmu deploy -f X.fmu`` with the venv's Python for every FMU;
4. runs every FMU in the venv with its default parameters and with the non-default ones of
   ``CASES`` (for the fuzzy blocks ones that make them compute their IN table with
   scikit-fuzzy), and the same runs with the project's Python; the outputs must be finite and
   equal to the project's to ``TOLERANCE``, and a case may import only what the FMU's
   requirements.txt lists.

Both runs drive the FMUs with fmpy's FMI 2.0 wrapper (``FMU2Slave``) and the same inputs (smooth
deterministic signals), one process per Python. RemotePlant needs a hardware endpoint to step:
it is deployed and instantiated, and its outputs before initialisation compared.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

TOLERANCE = 1e-12
H = 1e-3
STEPS = 400

#: FMU name -> its non-default parameter sets (label -> {parameter: value}); the default
#: parameters are always run as well. Every FMU of FMU_DIR must have an entry.
CASES: dict[str, dict[str, dict]] = {
    "WmrPlant": {"noise, payload, friction, delay": dict(
        noise_accel_std=0.05, noise_torque_std=0.02, noise_seed=7, payload_mass=5.0, payload_inertia=0.4,
        payload_time=0.05, friction_viscous=0.01, friction_coulomb=0.2, substeps=2, phi0=0.3,
        accel_delay_steps=2)},
    "Trajectory": {"figure8": dict(shape="figure8", radius=1.5, rate=0.4),
                   "waypoints": dict(shape="waypoints", waypoints="0,0; 1,1; 2,0; 3,1", speed=0.4)},
    "Disturbance": {"constant, harmonic, bumps": dict(
        constant_r=6.0, harmonic_amplitude=2.0, bump_amplitude=1.0, bump_rate=20.0, bump_seed=3)},
    "IafcController": {"IN_max 0.5 (table computed)": dict(IN_max=0.5),
                       "IN_min 0.1, limits, filter": dict(IN_min=0.1, IN_max=0.4, input_scale=2.0,
                                                          tau_max=2.0, afc_filter_tc=0.01)},
    "AfcController": {"IN_fixed, filter, limit": dict(IN_fixed=0.3, afc_filter_tc=0.01, tau_max=2.0)},
    "FlController": {"gains": dict(k1=4.0, k2=20.0, k3=8.0, k4=15.0)},
    "RacController": {"gains, alpha": dict(Kpx=12.0, Kdphi=8.0, alpha=0.5, alpha_on_feedforward=True)},
    "DobController": {"cutoff": dict(dob_cutoff=50.0)},
    "Rac": {"gains, alpha": dict(Kpx=12.0, Kdphi=8.0, alpha_on_feedforward=True)},
    "InertiaEstimator": {"IN_max 0.5 (table computed)": dict(IN_max=0.5, input_scale=1.5),
                         "fixed": dict(source="fixed", IN_fixed=0.3)},
    "Afc": {"filter, limit": dict(afc_filter_tc=0.01, tau_max=2.0)},
    "RemotePlant": {},  # instantiated only (INSTANTIATE_ONLY): no parameters take effect
}
#: FMUs that are only instantiated (their outputs before initialisation compared), not stepped
INSTANTIATE_ONLY = {"RemotePlant": "needs a hardware endpoint to initialise and step"}


def inputs_at(k: int, n: int) -> list[float]:
    """The n inputs before step k: smooth, distinct, deterministic (a controller's heading
    error phi_r - phi reaches about 1 rad, so the fuzzy blocks use much of their table)."""
    t = k * H
    return [1.0 + 0.5 * math.sin((3.0 + 0.7 * j) * t + 0.9 * j) for j in range(n)]


def third_party(module_names, before=()) -> list[str]:
    """The top-level names among ``module_names``, not among those of ``before``, of modules from
    outside the standard library
    and the FMU's own resources (its package, its pythonfmu copy); modules made at run time
    without a file (Cython's ``cython_runtime``) do not count."""
    tops = set()
    for name in module_names:
        top = name.split(".")[0]
        if top in sys.stdlib_module_names or top.startswith(("_", "wmrfmu_")) or top == "pythonfmu":
            continue  # "_": private extension modules (scipy's _csparsetools), _sysconfigdata_*
        if getattr(sys.modules.get(top), "__file__", None):
            tops.add(top)
    return sorted(tops - {name.split(".")[0] for name in before})


def measure(unzipped: str, job_path: str, out_path: str) -> None:
    """Without any FMI host: load the FMU's slave class as pythonfmu 0.7.0 does (its resources
    folder first on sys.path, the module of slavemodule.txt), drive it through the methods the
    FMI calls reach, and record the modules outside the standard library that each case of the
    job imports first (cases run in order in this one process)."""
    resources = Path(unzipped) / "resources"
    seen = set(sys.modules)
    sys.path.insert(0, str(resources))
    module = __import__((resources / "slavemodule.txt").read_text().strip())
    imported_by_load = third_party(set(sys.modules) - seen, seen)
    seen = set(sys.modules)
    job = json.loads(Path(job_path).read_text())
    cls = getattr(module, job["class"])
    results = []
    for case in job["cases"]:
        slave = cls(instance_name="measure", resources=str(resources), visible=False, logger=0)
        by_name = {v.name: (vr, type(v).__name__) for vr, v in slave.vars.items()}
        ins = [vr for vr, v in slave.vars.items() if v.causality.name == "input"]
        setters = {"Integer": slave.set_integer, "Boolean": slave.set_boolean, "String": slave.set_string}
        ok = True
        if case["steps"] >= 0:
            slave.setup_experiment(0.0)
            slave.enter_initialization_mode()
            for name, value in case["params"].items():
                vr, kind = by_name[name]
                setters.get(kind, slave.set_real)([vr], [value])
            slave.exit_initialization_mode()
            for k in range(case["steps"]):
                if ins:
                    slave.set_real(ins, inputs_at(k, len(ins)))
                ok = slave.do_step(k * H, H) and ok
        new = set(sys.modules) - seen
        results.append({"label": case["label"], "ok": ok, "imported": third_party(new, seen)})
        seen |= new
    Path(out_path).write_text(json.dumps({"load": imported_by_load, "cases": results}))


# ---------------------------------------------------------------------------------------------
# The driver: runs in the Python under test (only fmpy needed), one job file in, one result out.
# ---------------------------------------------------------------------------------------------

def drive(job_path: str, out_path: str) -> None:
    import numpy as np  # fmpy's own dependency
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    job = json.loads(Path(job_path).read_text())
    results = []
    for case in job["cases"]:
        before = None
        res = {"fmu": case["fmu"], "label": case["label"], "ok": False, "error": None, "outputs": None,
               "logs": [], "instantiate_s": None, "imported": []}
        results.append(res)
        logs = res["logs"]
        fmu = None
        try:
            md = read_model_description(case["path"])
            unzip = extract(case["path"], unzipdir=tempfile.mkdtemp(prefix="fmpy_only_"))
            variables = {v.name: v for v in md.modelVariables}
            ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
            outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
            from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                                   fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
            from fmpy import calloc, free

            def logger(env, instance, status, category, message):
                logs.append(message.decode("utf-8", "replace"))
            callbacks = fmi2CallbackFunctions()
            callbacks.logger = fmi2CallbackLoggerTYPE(logger)
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            res["_keep"] = callbacks  # alive as long as the instance
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                            instanceName="check")
            before = set(sys.modules)  # fmpy's own lazy imports are done
            t0 = time.perf_counter()
            try:
                fmu.instantiate(callbacks=callbacks, loggingOn=True)
            except Exception as e:  # noqa: BLE001 - NULL from fmi2Instantiate
                res["error"] = f"instantiate: {e}"
                fmu = None
                continue
            res["instantiate_s"] = time.perf_counter() - t0
            rows = []
            if case["steps"] < 0:  # instantiate only
                rows.append(fmu.getReal(outs))
            else:
                fmu.setupExperiment(startTime=0.0)
                fmu.enterInitializationMode()
                for name, value in case["params"].items():
                    v = variables[name]
                    setter = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
                              "String": fmu.setString}[v.type]
                    setter([v.valueReference], [value])
                fmu.exitInitializationMode()
                rows.append(fmu.getReal(outs))
                for k in range(case["steps"]):
                    if ins:
                        fmu.setReal(ins, inputs_at(k, len(ins)))
                    fmu.doStep(k * H, H)
                    rows.append(fmu.getReal(outs))
            res["outputs"] = np.array(rows, dtype=float).tolist()
            res["ok"] = bool(np.isfinite(np.array(rows, dtype=float)).all())
            if not res["ok"]:
                res["error"] = "outputs not finite"
        except Exception as e:  # noqa: BLE001 - reported, the next case runs
            res["error"] = f"{type(e).__name__}: {e}"
        finally:
            if fmu is not None:
                try:
                    fmu.terminate()
                    fmu.freeInstance()
                except Exception as e:  # noqa: BLE001
                    logs.append(f"(terminate/free failed: {e})")
            # Modules outside the standard library this case imported first (in this process).
            if before is not None:
                res["imported"] = third_party(set(sys.modules) - before, before)
    import importlib.metadata
    distributions = importlib.metadata.packages_distributions()
    for r in results:
        r.pop("_keep", None)
        r["imported"] = {m: distributions.get(m, []) for m in r["imported"]}
    # Output values are written with repr (json), exact for floats.
    Path(out_path).write_text(json.dumps({"python": sys.executable, "version": sys.version.split()[0],
                                          "results": results}, allow_nan=True))
    sys.stdout.flush()
    sys.stderr.flush()
    # A process that hosted pythonfmu FMUs can abort in interpreter shutdown (docs/interop.md):
    # the results are on disk, leave at once.
    os._exit(0)


# ---------------------------------------------------------------------------------------------
# The check, run by the project's Python
# ---------------------------------------------------------------------------------------------

class CheckFailed(Exception):
    pass


class NoVenv(Exception):
    """The venv could not be made (no venv module, PyPI unreachable): exit status 3."""


def say(msg: str = "") -> None:
    print(msg, flush=True)


def venv_python(venv: Path) -> Path:
    return venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def make_venv(venv: Path, base_python: str) -> tuple[Path, bool]:
    """The venv's Python; creates the venv with fmpy and pythonfmu unless it exists (marker)."""
    marker = venv / ".fmpy_only_check"
    py = venv_python(venv)
    if marker.is_file() and py.is_file():
        say(f"reusing venv {venv} ({marker.read_text().strip()})")
        return py, True
    if venv.exists():
        shutil.rmtree(venv)
    t0 = time.perf_counter()
    try:
        run([base_python, "-m", "venv", str(venv)], timeout=600)
        run([str(py), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "fmpy", "pythonfmu"],
            timeout=1200)
    except (CheckFailed, subprocess.TimeoutExpired) as e:
        raise NoVenv(f"cannot make a venv with fmpy and pythonfmu in {venv}: {e}") from None
    installed = run([str(py), "-m", "pip", "list", "--format=freeze", "--disable-pip-version-check"]).stdout
    marker.write_text(" ".join(installed.split()) + "\n")
    say(f"created venv {venv} with pip install fmpy pythonfmu in {time.perf_counter() - t0:.1f} s")
    say(f"  it holds: {' '.join(installed.split())}")
    return py, False


def run(cmd, check=True, **kw) -> subprocess.CompletedProcess:
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    if check and p.returncode != 0:
        raise CheckFailed(f"`{' '.join(map(str, cmd))}` exited {p.returncode}:\n{p.stdout}{p.stderr}")
    return p


def requirement_names(fmu: Path) -> list[str]:
    """The distribution names of the FMU's resources/requirements.txt."""
    with zipfile.ZipFile(fmu) as z:
        text = z.read("resources/requirements.txt").decode()
    names = []
    for line in text.splitlines():
        line = line.split(" #")[0].strip()
        if line and not line.startswith("#"):
            names.append(re.split(r"[<>=!~;\[ ]", line, maxsplit=1)[0])
    return names


def normalise(distribution: str) -> str:
    return re.sub(r"[-_.]+", "-", distribution).lower()


def installed_distributions(py: Path, names) -> dict[str, str | None]:
    code = ("import importlib.metadata as m, json, sys\n"
            "out = {}\n"
            "for n in sys.argv[1:]:\n"
            "    try: out[n] = m.version(n)\n"
            "    except m.PackageNotFoundError: out[n] = None\n"
            "print(json.dumps(out))")
    return json.loads(run([py, "-c", code, *names]).stdout)


def run_cases(py: Path, cases: list[dict], tmp: Path, tag: str) -> dict:
    job, out = tmp / f"job_{tag}.json", tmp / f"out_{tag}.json"
    job.write_text(json.dumps({"cases": cases}))
    t0 = time.perf_counter()
    p = run([py, Path(__file__).resolve(), "--drive", job, out], check=False, timeout=1200)
    if p.returncode != 0 or not out.is_file():
        raise CheckFailed(f"the driver in {py} exited {p.returncode} without results:\n{p.stdout}{p.stderr}")
    result = json.loads(out.read_text())
    result["seconds"] = time.perf_counter() - t0
    result["stderr"] = p.stderr
    return result


def make_cases(fmus: dict[str, Path], steps: int) -> list[dict]:
    cases = []
    for name, path in fmus.items():
        n = -1 if name in INSTANTIATE_ONLY else steps
        cases.append({"fmu": name, "label": "default", "path": str(path), "params": {}, "steps": n})
        for label, params in CASES[name].items():
            cases.append({"fmu": name, "label": label, "path": str(path), "params": params, "steps": n})
    return cases


def compare(got: dict, want: dict) -> float:
    """Largest |difference| of two results' outputs; inf if a shape differs."""
    a, b = got["outputs"], want["outputs"]
    if a is None or b is None or len(a) != len(b) or any(len(x) != len(y) for x, y in zip(a, b)):
        return math.inf
    worst = 0.0
    for x, y in zip(a, b):
        for u, v in zip(x, y):
            d = abs(u - v)
            if not d <= worst:  # also NaN
                worst = d if d == d else math.inf
    return worst


def check(fmu_dir: Path, venv: Path | None, steps: int, base_python: str) -> list[str]:
    failures: list[str] = []
    fmus = {p.stem: p.resolve() for p in sorted(fmu_dir.glob("*.fmu"))}
    if not fmus:
        raise CheckFailed(f"no .fmu files in {fmu_dir}")
    unknown = [n for n in fmus if n not in CASES]
    if unknown:
        raise CheckFailed(f"no non-default parameters for {', '.join(unknown)}: add them to CASES in {__file__}")
    say(f"FMUs in {fmu_dir}: {', '.join(fmus)}")
    with tempfile.TemporaryDirectory(prefix="fmpy_only_check_") as tmp:
        tmp = Path(tmp)
        py, reused = make_venv(venv or tmp / "venv", base_python)
        cases = make_cases(fmus, steps)

        say(f"\n[1] the project's run: {sys.executable}")
        ref = run_cases(Path(sys.executable), cases, tmp, "project")
        reference = {(r["fmu"], r["label"]): r for r in ref["results"]}
        for r in ref["results"]:
            if not r["ok"]:
                failures.append(f"project run {r['fmu']} [{r['label']}]: {r['error']}; logs: {r['logs']}")
            elif r["label"] != "default" and compare(r, reference[(r["fmu"], "default")]) == 0.0:
                failures.append(f"{r['fmu']} [{r['label']}]: the same outputs as with the default parameters "
                                f"(do they take effect? change them in CASES)")
        say(f"    {len(cases)} runs ({steps} steps of {H} s each) in {ref['seconds']:.1f} s")

        say(f"\n[2] before deploy, in {py}")
        requirements = {n: requirement_names(p) for n, p in fmus.items()}
        have = installed_distributions(py, sorted({d for ds in requirements.values() for d in ds}))
        lacking = {n: [d for d in ds if have[d] is None] for n, ds in requirements.items()}
        expect_fail = {n for n, ds in lacking.items() if ds}
        say("    installed: " + ", ".join(f"{d} {v or '-'}" for d, v in sorted(have.items())))
        pre = run_cases(py, [c for c in cases if c["label"] == "default"], tmp, "before")
        for r in pre["results"]:
            name = r["fmu"]
            if name in expect_fail:
                message = next((m for m in r["logs"] if "cannot instantiate" in m), None)
                lines = [ln for ln in pre["stderr"].splitlines() if ln.startswith(f"{name} FMU (instance 'check')")]
                if r["ok"] or not (r["error"] or "").startswith("instantiate"):
                    failures.append(f"{name} lacks {', '.join(lacking[name])} but did not fail at instantiation: "
                                    f"{r['error'] or 'it ran'}")
                elif message is None or not lines:
                    failures.append(f"{name} failed at instantiation without its message (logger: {r['logs']}; "
                                    f"stderr: {pre['stderr'][-2000:]})")
                else:
                    ok = all(s in lines[0] for s in (str(py), "pythonfmu deploy -f", "-m pip install"))
                    if not ok:
                        failures.append(f"{name}'s message misses the Python or the fix: {lines[0]}")
                    say(f"    {name}: instantiation refused, as it lacks {', '.join(lacking[name])}:\n      {lines[0]}")
            else:
                diff = compare(r, reference[(name, "default")])
                verdict = "OK" if r["ok"] and diff <= TOLERANCE else "FAILED"
                if verdict != "OK":
                    failures.append(f"{name} (needs only {', '.join(requirements[name])}) before deploy: "
                                    f"{r['error'] or f'max |diff| {diff:.3g}'}")
                say(f"    {name}: runs without deploy (needs {', '.join(requirements[name])}): "
                    f"max |diff| {diff:.1e} {verdict}")
        if not expect_fail:
            say("    (no FMU lacks a package in this venv" + (": reused after a deploy)" if reused else ")"))
        for name in sorted(expect_fail):
            fuzzy = next((c for c in cases if c["fmu"] == name and c["params"] and "table" in c["label"]), None)
            start = [a for k, v in (fuzzy["params"].items() if fuzzy else ()) for a in (k, str(v))]
            csv = tmp / f"{name}_before.csv"
            p = run([py, "-m", "fmpy", "simulate", fmus[name], "--stop-time", "0.01", "--output-file", csv,
                     *(["--start-values", *start] if start else [])], check=False, timeout=300)
            text = p.stdout + p.stderr
            shown = f"`fmpy simulate {name}.fmu{' --start-values ' + ' '.join(start) if start else ''}`"
            if p.returncode == 0 or csv.exists() or "cannot instantiate" not in text:
                failures.append(f"{shown} before deploy: exit {p.returncode}, result file "
                                f"{'written' if csv.exists() else 'absent'}, output:\n{text[-3000:]}")
                say(f"    {shown}: FAILED (exit {p.returncode})")
            else:
                say(f"    {shown}: exit status {p.returncode}, no result file, the message on stderr")

        say(f"\n[3] pythonfmu deploy -f, with {py}")
        for name, path in fmus.items():
            t0 = time.perf_counter()
            p = run([py, "-m", "pythonfmu", "deploy", "-f", path], check=False, timeout=1200)
            if p.returncode != 0:
                failures.append(f"pythonfmu deploy -f {path.name} exited {p.returncode}:\n{p.stdout}{p.stderr}")
            say(f"    {path.name}: {', '.join(requirements[name])} "
                f"({'exit ' + str(p.returncode) if p.returncode else 'ok'}, {time.perf_counter() - t0:.1f} s)")
        have = installed_distributions(py, sorted(have))
        say("    installed now: " + ", ".join(f"{d} {v or '-'}" for d, v in sorted(have.items())))

        say(f"\n[4] every FMU in {py}, against the project's run (|diff| <= {TOLERANCE:g})")
        got = run_cases(py, cases, tmp, "after")
        for r in got["results"]:
            key = (r["fmu"], r["label"])
            diff = compare(r, reference[key])
            ok = r["ok"] and diff <= TOLERANCE
            if not ok:
                failures.append(f"{r['fmu']} [{r['label']}] in the venv: {r['error'] or f'max |diff| {diff:.3g}'}"
                                f"; logs: {r['logs'][-5:]}")
            what = INSTANTIATE_ONLY.get(r["fmu"])
            rows = len(r["outputs"] or [])
            # What the case imported first in that process (fmpy had imported numpy already).
            declared = {normalise(d) for d in requirements[r["fmu"]]}
            undeclared = {m: ds for m, ds in r["imported"].items() if not declared & {normalise(d) for d in ds}}
            if undeclared:
                failures.append(f"{r['fmu']} [{r['label']}] imported modules its requirements.txt does not "
                                f"list: {undeclared}")
            say(f"    {r['fmu']:<17} {r['label']:<31} {rows:>4} rows  max |diff| {diff:.1e}  "
                f"{'OK' if ok and not undeclared else 'FAILED'}"
                + (f"  imported {', '.join(r['imported'])}" if r["imported"] else "")
                + (f" (instantiated only: {what})" if what else ""))
        say(f"    {len(cases)} runs in {got['seconds']:.1f} s (the project's: {ref['seconds']:.1f} s)")
    return failures


def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if argv[:1] == ["--drive"]:
        drive(*argv[1:3])
        return 0
    if argv[:1] == ["--measure"]:
        measure(*argv[1:4])
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("fmu_dir", type=Path, help="folder of built FMUs (wmr-cosim build --out DIR)")
    parser.add_argument("--venv", type=Path, help="venv to create, or reuse when this script made it")
    parser.add_argument("--steps", type=int, default=STEPS, help=f"steps per run (default {STEPS})")
    parser.add_argument("--base-python", default=sys.executable,
                        help="interpreter the venv is made from (default: this one's base)")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    try:
        failures = check(args.fmu_dir, args.venv, args.steps, args.base_python)
    except NoVenv as e:
        say(f"CANNOT CHECK: {e}")
        return 3
    except CheckFailed as e:
        failures = [str(e)]
    except subprocess.TimeoutExpired as e:
        failures = [f"timed out: {e}"]
    say()
    if failures:
        say(f"FAILED ({len(failures)}), in {time.perf_counter() - t0:.0f} s:")
        for f in failures:
            say(f"  - {f}")
        return 1
    say(f"OK: every FMU works in a Python with only fmpy + pythonfmu after pythonfmu deploy "
        f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
