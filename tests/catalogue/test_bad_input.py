"""The bad-input catalogue: every way a user can get an input wrong, and what they must see.

Generated from the shipped system and study files and the built FMUs (``world``), not from
hand-copied file contents: each case mutates a shipped file, an argument or an archive. Each
runs ``wmr-cosim`` in a fresh process, in an empty working folder, with an empty TMPDIR of its
own, and checks:

- the exit status (2 for a user error, 130 for an interrupt);
- no traceback, and exactly one line with ``error:``, which names the culprit (file, instance,
  variable or argument: the case's regular expression);
- results kept: a run that fails mid-way has its completed rows in NAME.partial.csv beside its CSV;
- nothing left in TMPDIR; and a time limit.
"""
from __future__ import annotations

import copy
import dataclasses
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Callable

import pytest
import tomli_w

pytestmark = pytest.mark.slow

TIME_LIMIT = 60.0   # s, per case (most take under 2 s)


@dataclasses.dataclass
class Case:
    id: str
    argv: Callable[[Path, Path], list]      # (world, case folder) -> arguments of wmr-cosim
    culprit: str                            # regular expression the error line must match
    expect: int = 2
    keeps: Callable[[Path, Path], Path] | None = None   # the CSV that must hold rows
    min_rows: int = 1
    interrupt_after: float | None = None    # send SIGINT after this many seconds
    #: or once this holds (world, case folder): a condition, not a delay that a busy machine outlasts
    interrupt_when: Callable[[Path, Path], bool] | None = None


CASES: list[Case] = []


def _rows_written(csv: Path) -> int:
    """Data rows in a CSV being written (0 before it exists): the run is in its loop."""
    try:
        return max(0, csv.read_bytes().count(b"\n") - 1)
    except FileNotFoundError:
        return 0


def case(id, argv, culprit, **kw):
    CASES.append(Case(id, argv, culprit, **kw))


def shipped(world: Path, name: str = "iafc_circle") -> dict:
    return tomllib.loads((world / "systems" / f"{name}.toml").read_text())


def write_system(world: Path, id: str, doc: dict | None = None, text: str | bytes | None = None) -> Path:
    """A variant of a shipped system beside the shipped ones (its relative FMU paths resolve)."""
    path = world / "systems" / f"case_{id}.toml"
    if doc is not None:
        text = tomli_w.dumps(doc)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


# ---------------------------------------------------------------------------------------
# System files: every mutation is validated (`validate`) and, where it loads, run.

def doc_case(id, mutate, culprit, command="validate", extra=()):
    def argv(world, here):
        doc = copy.deepcopy(shipped(world))
        mutate(doc)
        return [command, write_system(world, id, doc), *extra]
    case(f"system-{id}", argv, culprit)


def text_case(id, mutate, culprit):
    def argv(world, here):
        text = (world / "systems" / "iafc_circle.toml").read_text()
        return ["validate", write_system(world, id, text=mutate(text))]
    case(f"system-{id}", argv, culprit)


def _set(path, value):
    def mutate(doc):
        d = doc
        for k in path[:-1]:
            d = d.setdefault(k, {})
        d[path[-1]] = value
    return mutate


def _delete(path):
    def mutate(doc):
        d = doc
        for k in path[:-1]:
            d = d[k]
        del d[path[-1]]
    return mutate


# syntax and encodings
text_case("truncated", lambda t: t[: len(t) // 2] + "\n[instances", r"case_truncated\.toml: not valid TOML")
text_case("unclosed-array", lambda t: t.replace("]\n", "\n", 1), r"not valid TOML")
text_case("duplicate-key", lambda t: t.replace("stop = 20.0", "stop = 20.0\nstop = 10.0"), r"not valid TOML")
text_case("bad-string", lambda t: t.replace('name = "iafc_circle"', 'name = "iafc_circle'), r"not valid TOML")
text_case("latin1", lambda t: ("# caf\u00e9\n" + t).encode("latin-1"), r"case_latin1\.toml: the system file is not UTF-8 text")
text_case("utf16", lambda t: t.encode("utf-16"), r"case_utf16\.toml: the system file is not UTF-8")
text_case("nul-bytes", lambda t: t.replace("[system]", "[sys\x00tem]"), r"case_nul-bytes\.toml: not valid TOML")
text_case("empty", lambda t: "", r"case_empty\.toml: .*(stop|instances)")
text_case("only-comments", lambda t: "# nothing here\n" * 1000, r"case_only-comments\.toml: ")
text_case("binary", lambda t: bytes(range(256)) * 4, r"case_binary\.toml: (the system file is not UTF-8|not valid TOML)")

# keys
doc_case("unknown-top-key", _set(["extra"], 1), r"unknown key.*extra|extra")
doc_case("unknown-system-key", _set(["system", "stpo"], 1.0), r"unknown key 'stpo' in \[system\]")
doc_case("unknown-instance-key", _set(["instances", "plant", "fmuu"], "x"), r"unknown key 'fmuu' in \[instances\.plant\]")
doc_case("system-not-table", _set(["system"], 3), r"'system' must be a table")
doc_case("no-instances", _delete(["instances"]), r"no instances")
doc_case("instances-empty", _set(["instances"], {}), r"no instances")
doc_case("instance-not-table", _set(["instances", "plant"], "WmrPlant.fmu"), r"instance 'plant'")
doc_case("instance-bad-name", lambda d: d["instances"].__setitem__("my-plant", d["instances"].pop("disturbance")),
         r"instance 'my-plant': the name must be an identifier")
doc_case("instance-digit-name", lambda d: d["instances"].__setitem__("1st", d["instances"].pop("disturbance")),
         r"instance '1st'")
doc_case("name-empty", _set(["system", "name"], ""), r"name must be a non-empty string")
doc_case("name-number", _set(["system", "name"], 3), r"name must be a non-empty string")

# times
doc_case("no-stop", _delete(["system", "stop"]), r"needs 'stop' and 'step'")
doc_case("no-step", _delete(["system", "step"]), r"needs 'stop' and 'step'")
doc_case("step-zero", _set(["system", "step"], 0.0), r"step = 0\.0 s must be > 0")
doc_case("step-negative", _set(["system", "step"], -0.001), r"step = -0\.001 s must be > 0")
doc_case("step-nan", _set(["system", "step"], float("nan")), r"step = nan must be a finite")
doc_case("stop-inf", _set(["system", "stop"], float("inf")), r"stop = inf must be a finite")
doc_case("stop-before-start", _set(["system", "start"], 30.0), r"stop = 20\.0 s must be after start = 30\.0 s")
doc_case("stop-equals-start", _set(["system", "stop"], 0.0), r"must be after start")
doc_case("not-whole-steps", _set(["system", "step"], 0.0007), r"not a whole number of steps")
doc_case("step-string", _set(["system", "step"], "1ms"), r"step")
doc_case("stop-bool", _set(["system", "stop"], True), r"stop")
doc_case("too-many-steps", _set(["system", "stop"], 2.0**60), r"more than a run can hold")
doc_case("too-many-steps-1", lambda d: (d["system"].update(stop=float(2**40), step=1.0)), r"more than a run can hold")
doc_case("algorithm-unknown", _set(["system", "algorithm"], "runge-kutta"), r"algorithm = 'runge-kutta' is unknown")
doc_case("order-unknown", _set(["system", "order"], ["trajectory", "controller", "plant", "robot"]), r"robot")
doc_case("order-missing", _set(["system", "order"], ["trajectory", "controller", "plant"]), r"order misses disturbance")
doc_case("order-twice", _set(["system", "order"], ["trajectory", "controller", "plant", "plant", "disturbance"]),
         r"order lists plant more than once")
doc_case("order-not-list", _set(["system", "order"], "plant"), r"order must be a list")
doc_case("output-number", _set(["system", "output"], 3), r"output must be a file name string")
doc_case("output-empty", _set(["system", "output"], ""), r"output must be a file name string")

# FMUs
doc_case("fmu-missing", _set(["instances", "plant", "fmu"], "../build/fmus/NoSuch.fmu"),
         r"instance 'plant': FMU file .*NoSuch\.fmu not found")
doc_case("fmu-not-string", _set(["instances", "plant", "fmu"], 5), r"instance 'plant': needs fmu")
doc_case("fmu-folder", _set(["instances", "plant", "fmu"], "../build/fmus"), r"instance 'plant'")
doc_case("fmu-text", _set(["instances", "plant", "fmu"], "../broken/WmrPlant_text.fmu"),
         r"instance 'plant': .*WmrPlant_text\.fmu is not an FMU \(not a zip archive\)")
doc_case("fmu-crc", _set(["instances", "plant", "fmu"], "../broken/WmrPlant_crc.fmu"),
         r"instance 'plant': .*WmrPlant_crc\.fmu is (a damaged FMU archive|not an FMU \(damaged\))")
doc_case("fmu-crc-run", _set(["instances", "plant", "fmu"], "../broken/WmrPlant_crc.fmu"),
         r"WmrPlant_crc\.fmu", command="run")
doc_case("fmu-no-description", _set(["instances", "plant", "fmu"], "../broken/WmrPlant_nomd.fmu"),
         r"no modelDescription\.xml inside")
doc_case("fmu-fmi1", _set(["instances", "plant", "fmu"], "../broken/WmrPlant_fmi1.fmu"), r"is an FMI 1\.0 FMU")
doc_case("fmu-is-system", _set(["instances", "plant", "fmu"], "iafc_circle.toml"), r"not an FMU")
doc_case("decimation-zero", _set(["instances", "plant", "decimation"], 0), r"decimation = 0 must be an integer >= 1")
doc_case("decimation-float", _set(["instances", "plant", "decimation"], 1.5), r"decimation = 1\.5")
doc_case("decimation-bool", _set(["instances", "plant", "decimation"], True), r"decimation = True")
doc_case("record-unknown", _set(["instances", "plant", "record"], ["x", "speed"]), r"instance 'plant'.*'speed'")
doc_case("record-not-list", _set(["instances", "plant", "record"], "x"), r"record must be a list")
doc_case("record-numbers", _set(["instances", "plant", "record"], [1, 2]), r"record must be a list")

# values
doc_case("param-unknown", _set(["instances", "plant", "parameters", "mass"], 10.0),
         r"instance 'plant'.*'mass'.*has no such variable")
doc_case("param-out-of-range", _set(["instances", "plant", "parameters", "friction_viscous"], -1.0),
         r"instance 'plant', variable 'friction_viscous': value -1\.0 is out of its range")
doc_case("param-int-out-of-range", _set(["instances", "plant", "parameters", "substeps"], 0),
         r"variable 'substeps': value 0 is out of its range >= 1")
doc_case("param-nan", _set(["instances", "plant", "parameters", "m"], float("nan")), r"variable 'm': value nan is not finite")
doc_case("param-inf", _set(["instances", "disturbance", "parameters", "constant_r"], float("inf")),
         r"variable 'constant_r': value inf is not finite")
doc_case("param-string", _set(["instances", "plant", "parameters", "m"], "ten"), r"variable 'm': value 'ten' is not a valid Real")
doc_case("param-bool", _set(["instances", "plant", "parameters", "m"], True), r"variable 'm'")
doc_case("param-list", _set(["instances", "plant", "parameters", "m"], [1.0]), r"variable 'm'")
doc_case("param-int-float", _set(["instances", "plant", "parameters", "substeps"], 2.5), r"variable 'substeps'")
doc_case("param-on-output", _set(["instances", "plant", "parameters", "x"], 1.0), r"variable 'x': has causality output")
doc_case("param-connected-input", _set(["instances", "plant", "parameters", "tau_r"], 1.0),
         r"variable 'tau_r': the input is connected and also given a value")
doc_case("parameters-not-table", _set(["instances", "plant", "parameters"], [1.0]), r"parameters must be a table")
doc_case("cross-field", _set(["instances", "controller", "parameters", "IN_min"], 0.5),
         r"instance 'controller': the FMU reported: .*IN_max: must exceed IN_min", command="run")

# connections
def _conn(*entries):
    return _set(["connections"], list(entries))


doc_case("conn-unknown-instance", _conn("trajectory -> controller", "plant -> controller", "controller -> plant",
                                        "noise -> plant"), r"noise")
doc_case("conn-unknown-variable", _conn("trajectory -> controller", "plant -> controller", "controller -> plant",
                                        "disturbance.tau -> plant.tau_d_r"), r"disturbance.*'tau'")
doc_case("conn-malformed", _conn("trajectory ~> controller"), r"connection")
doc_case("conn-not-string", _conn(3), r"connection")
doc_case("conn-into-output", _conn("trajectory -> controller", "plant -> controller", "controller -> plant",
                                   "disturbance.tau_d_r -> plant.x"), r"plant.*'x'")
doc_case("conn-from-input", _conn("trajectory -> controller", "plant -> controller", "controller -> plant",
                                  "plant.tau_r -> disturbance.tau_d_r"), r"tau_r")
doc_case("conn-double-fed", _conn("trajectory -> controller", "plant -> controller", "controller -> plant",
                                  "disturbance -> plant", "disturbance.tau_d_l -> plant.tau_d_r"), r"tau_d_r")
doc_case("conn-no-match", _conn("trajectory -> controller", "plant -> controller", "controller -> plant",
                                "trajectory -> disturbance"), r"no output of 'trajectory'")
doc_case("conn-not-list", _set(["connections"], "trajectory -> controller"), r"connections")
doc_case("conn-table-missing-to", _conn({"from": "plant.x"}), r"connection")


# ---------------------------------------------------------------------------------------
# Subcommands: arguments and output paths.

def sys_path(world, name="iafc_circle"):
    return world / "systems" / f"{name}.toml"


def a_file(here: Path, name="afile") -> Path:
    p = here / name
    p.write_text("a regular file\n")
    return p


RUN = lambda world, *a: ["run", sys_path(world), "--stop-time", "0.05", "--quiet", *a]  # noqa: E731

case("run-missing-system", lambda w, h: ["run", h / "nothing.toml"], r"nothing\.toml: system file not found")
case("run-system-is-folder", lambda w, h: ["run", w / "systems"], r"systems: is a folder, not a system file")
case("validate-folder", lambda w, h: ["validate", w / "systems"], r"systems: is a folder, not a system file")
case("validate-missing", lambda w, h: ["validate", h / "x.toml"], r"x\.toml: system file not found")
case("run-set-malformed", lambda w, h: RUN(w, "--set", "plant.m"), r"--set 'plant\.m': expected INSTANCE\.VARIABLE=VALUE")
case("run-set-no-instance", lambda w, h: RUN(w, "--set", "m=1"), r"--set 'm=1'")
case("run-set-unknown-instance", lambda w, h: RUN(w, "--set", "robot.m=1"), r"robot")
case("run-set-unknown-variable", lambda w, h: RUN(w, "--set", "plant.mass=1"), r"plant.*'mass'")
case("run-set-not-number", lambda w, h: RUN(w, "--set", "plant.m=heavy"), r"variable 'm': value 'heavy' is not a valid Real")
case("run-set-out-of-range", lambda w, h: RUN(w, "--set", "plant.r=-0.1"), r"variable 'r': value -0\.1 is out of its range")
case("run-set-nan", lambda w, h: RUN(w, "--set", "plant.m=nan"), r"variable 'm': value nan is not finite")
case("run-set-output", lambda w, h: RUN(w, "--set", "plant.x=1"), r"variable 'x': has causality output")
case("run-stop-negative", lambda w, h: ["run", sys_path(w), "--stop-time", "-1"], r"stop = -1\.0 s must be after start")
case("run-stop-not-number", lambda w, h: ["run", sys_path(w), "--stop-time", "soon"], r"--stop-time: invalid float value")
case("run-step-zero", lambda w, h: ["run", sys_path(w), "--step", "0"], r"step = 0\.0 s must be > 0")
case("run-step-nan", lambda w, h: ["run", sys_path(w), "--step", "nan"], r"step = nan must be a finite")
case("run-step-not-whole", lambda w, h: ["run", sys_path(w), "--step", "0.0007"], r"not a whole number of steps")
case("run-huge-step-count", lambda w, h: ["run", sys_path(w), "--stop-time", str(2.0**40), "--step", "1"],
     r"more than a run can hold")
case("run-realtime-zero", lambda w, h: RUN(w, "--realtime", "0"), r"realtime factor 0\.0 must be a positive number")
case("run-realtime-negative", lambda w, h: RUN(w, "--realtime", "-2"), r"realtime factor -2\.0")
case("run-out-folder", lambda w, h: RUN(w, "--out", str(h)), r"cwd: is a folder where a file is needed")
case("run-out-under-file", lambda w, h: RUN(w, "--out", str(a_file(h) / "r.csv")), r"afile.*not a folder")
case("run-unknown-option", lambda w, h: RUN(w, "--speed", "2"), r"unrecognized arguments: --speed")
case("run-no-system", lambda w, h: ["run"], r"the following arguments are required: SYSTEM\.toml")
case("unknown-command", lambda w, h: ["fly"], r"invalid choice: 'fly'")
case("no-command", lambda w, h: [], r"the following arguments are required: COMMAND")

case("plot-missing", lambda w, h: ["plot", h / "r.csv"], r"r\.csv: results file not found")
case("plot-empty", lambda w, h: ["plot", a_file(h, "e.csv") and (h / "e.csv").write_text("") or h / "e.csv"],
     r"e\.csv: not a results CSV")
case("plot-no-time", lambda w, h: ["plot", (h / "t.csv").write_text("a,b\n1,2\n") and h / "t.csv"],
     r"t\.csv: not a results CSV \(no 'time \[s\]' column")
case("plot-header-only", lambda w, h: ["plot", (h / "t.csv").write_text("time [s],plant.x [m]\n") and h / "t.csv"],
     r"t\.csv: the results hold no rows")
case("plot-not-utf8", lambda w, h: ["plot", (h / "t.csv").write_bytes(b"time [s],\xe9\n0,1\n") and h / "t.csv"],
     r"t\.csv: not a results CSV")
case("plot-not-numbers", lambda w, h: ["plot", (h / "t.csv").write_text("time [s],x [m]\n0,a\n") and h / "t.csv"],
     r"t\.csv: not a results CSV")
case("plot-folder", lambda w, h: ["plot", h], r"results file not found")


def _run_then(world, here, *more):
    """A short real run first (in the case's process set-up), then the command on its CSV."""
    csv = here / "r.csv"
    subprocess.run([sys.executable, "-m", "wmr_cosim.cli", "run", sys_path(world), "--stop-time", "0.05",
                    "--quiet", "--out", csv], check=True, capture_output=True, timeout=120, cwd=here)
    return ["plot", csv, *more]


case("plot-out-under-file", lambda w, h: _run_then(w, h, "--out", a_file(h) / "figs"), r"afile.*not a folder")

case("build-out-under-file", lambda w, h: ["build", "--out", a_file(h) / "fmus"], r"afile.*not a folder")
case("build-out-is-file", lambda w, h: ["build", "--out", a_file(h)], r"afile: exists and is not a folder")
case("paper-out-under-file", lambda w, h: ["paper", "--quick", "--out", a_file(h) / "paper"], r"afile.*not a folder")
case("paper-out-is-file", lambda w, h: ["paper", "--quick", "--out", a_file(h)], r"afile: exists and is not a folder")
case("examples-into-file", lambda w, h: ["examples", a_file(h), "--no-build"], r"afile.*not a folder")
case("examples-twice", lambda w, h: ["examples", w, "--no-build"], r"exists .*--force")
case("export-ssp-under-file", lambda w, h: ["export-ssp", sys_path(w), a_file(h) / "x.ssp"], r"afile.*not a folder")
case("export-ssp-to-folder", lambda w, h: ["export-ssp", sys_path(w), h], r"folder")
case("export-ssp-bad-system", lambda w, h: ["export-ssp", h / "no.toml", h / "x.ssp"], r"no\.toml: system file not found")
case("import-ssp-missing", lambda w, h: ["import-ssp", h / "no.ssp", h / "x.toml"], r"no\.ssp")
case("import-ssp-not-zip", lambda w, h: ["import-ssp", a_file(h, "a.ssp"), h / "x.toml"], r"a\.ssp")
case("import-ssp-to-folder", lambda w, h: ["export-ssp", sys_path(w), h / "x.ssp"] if False else
     ["import-ssp", a_file(h, "b.ssp"), h], r"b\.ssp")

case("emulate-port-high", lambda w, h: ["emulate-hardware", "--port", "70000"], r"--port: 70000 is not a UDP port")
case("emulate-port-negative", lambda w, h: ["emulate-hardware", "--port", "-5"], r"--port: -5 is not a UDP port")
case("emulate-port-text", lambda w, h: ["emulate-hardware", "--port", "http"], r"--port: 'http' is not a port number")
case("emulate-params-missing", lambda w, h: ["emulate-hardware", "--port", "0", "--params-from", h / "no.toml"],
     r"no\.toml")
case("emulate-set-malformed", lambda w, h: ["emulate-hardware", "--port", "0", "--set", "m"], r"--set 'm'")
case("emulate-set-unknown", lambda w, h: ["emulate-hardware", "--port", "0", "--set", "mass=3", "--duration", "0.2"],
     r"mass")
case("emulate-set-out-of-range", lambda w, h: ["emulate-hardware", "--port", "0", "--set", "m=-3", "--duration", "0.2"],
     r"\bm\b")
case("emulate-host-bad", lambda w, h: ["emulate-hardware", "--port", "0", "--host", "256.1.1.1", "--duration", "0.2"],
     r"256\.1\.1\.1")

case("sweep-workers-negative", lambda w, h: ["sweep", w / "studies" / "disturbance_sweep.toml", "--workers", "-1"],
     r"--workers: -1: give 0")
case("sweep-missing", lambda w, h: ["sweep", h / "no.toml", "--workers", "0"], r"no\.toml: study file not found")


# ---------------------------------------------------------------------------------------
# Study files: mutations of the shipped study, made small (one system, 1 s runs, 2 values).

def small_study(world: Path) -> dict:
    doc = tomllib.loads((world / "studies" / "disturbance_sweep.toml").read_text())
    doc["study"].update(stop=0.5, metrics_from=0.1)
    doc["systems"] = {"IAFC": doc["systems"]["IAFC"]}
    doc["parameters"] = {"constant": dict(doc["parameters"]["constant"], linspace=[0.0, 6.0, 2])}
    return doc


def write_study(world: Path, id: str, doc: dict | None = None, data: bytes | None = None, here: Path | None = None):
    path = world / "studies" / f"case_{id}.toml"
    if doc is not None:
        if here is not None:
            doc["study"]["output"] = str(here / "study.csv")
        data = tomli_w.dumps(doc).encode()
    path.write_bytes(data)
    return path


def study_case(id, mutate, culprit, expect=2):
    def argv(world, here):
        doc = small_study(world)
        mutate(doc)
        return ["sweep", write_study(world, id, doc, here=here), "--workers", "0", "--quiet"]
    case(f"study-{id}", argv, culprit, expect=expect)


study_case("unknown-key", lambda d: d["study"].update(smaples=3), r"smaples")
study_case("no-systems", lambda d: d.pop("systems"), r"no \[systems\] table")
study_case("system-missing", lambda d: d["systems"].update(X="../systems/none.toml"), r"\[systems\] X: .*none\.toml")
study_case("param-unknown", lambda d: d["parameters"]["constant"].update(set="disturbance.konstant"), r"konstant")
study_case("param-out-of-range", lambda d: d["parameters"].update(
    substeps={"set": "plant.substeps", "values": [0, 1]}), r"plant\.substeps = 0 .*out of its range")
study_case("empty-range", lambda d: d["parameters"]["constant"].update(linspace=[0.0, 6.0, 0]), r"constant")
study_case("distribution-unknown", lambda d: d["parameters"].update(
    noise={"set": "plant.noise_accel_std", "distribution": "gamma"}), r"gamma")
study_case("metrics-unknown", lambda d: d["study"].update(metrics=["table1", "smoothness"]), r"smoothness")
study_case("metrics-from-late", lambda d: d["study"].update(metrics_from=5.0), r"metrics_from")
study_case("runs-fail", lambda d: d["parameters"].update(in_min={"set": "controller.IN_min", "values": [0.5]}),
           r"2 of 2 runs failed .*must exceed IN_min", expect=1)
case("study-latin1", lambda w, h: ["sweep", write_study(w, "latin1", data="# \u00e9\n".encode("latin-1")
                                                        + (w / "studies" / "disturbance_sweep.toml").read_bytes()),
                                   "--workers", "0"], r"case_latin1\.toml: the study file is not UTF-8")
case("study-folder", lambda w, h: ["sweep", w / "studies", "--workers", "0"], r"studies: is a folder, not a study file")


def _rerun_failed(world, here):
    doc = small_study(world)
    doc["parameters"] = {"in_min": {"set": "controller.IN_min", "values": [0.5]}}
    path = write_study(world, "rerun", doc, here=here)
    subprocess.run([sys.executable, "-m", "wmr_cosim.cli", "sweep", path, "--workers", "0", "--quiet"],
                   capture_output=True, timeout=120, cwd=here)
    return ["sweep", path, "--workers", "0"]


case("study-rerun-of-failed", _rerun_failed, r"1 of 1 runs failed", expect=1)


# ---------------------------------------------------------------------------------------
# SSP archives: the shipped system exported (world/shipped.ssp), its SystemStructure.ssd mutated.

def ssp_variant(world: Path, here: Path, edit=None, drop=()) -> Path:
    import zipfile

    out = here / "case.ssp"
    with zipfile.ZipFile(world / "shipped.ssp") as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            if item.filename in drop:
                continue
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd" and edit is not None:
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return out


def ssp_case(id, culprit, edit=None, drop=(), extra=()):
    case(f"ssp-{id}", lambda w, h: ["import-ssp", ssp_variant(w, h, edit, drop), h / "out" / "s.toml", *extra],
         culprit)


ssp_case("no-step", r"case\.ssp.*(step|--step)", edit=lambda s: re.sub(r"<ssd:Annotations>.*?</ssd:Annotations>", "",
                                                                       s, flags=re.S))
ssp_case("no-ssd", r"case\.ssp", drop=("SystemStructure.ssd",))
ssp_case("malformed-xml", r"case\.ssp", edit=lambda s: s[: len(s) // 2])
ssp_case("missing-fmu", r"case\.ssp.*Trajectory\.fmu", drop=("resources/Trajectory.fmu",))
ssp_case("package-component", r"case\.ssp.*x-ssp-package",
         edit=lambda s: s.replace('type="application/x-fmu-sharedlibrary"', 'type="application/x-ssp-package"', 1))
ssp_case("unknown-connector", r"case\.ssp.*x_rr",
         edit=lambda s: s.replace('startConnector="x_r"', 'startConnector="x_rr"', 1))
ssp_case("unknown-element", r"case\.ssp.*trajectori",
         edit=lambda s: s.replace('startElement="trajectory"', 'startElement="trajectori"', 1))
ssp_case("bad-step", r"case\.ssp: step -1\.0 s must be a positive number", extra=("--step", "-1"))
ssp_case("signal-dictionary", r"case\.ssp.*SignalDictionar",
         edit=lambda s: s.replace("<ssd:Connections>", "<ssd:SignalDictionaries><ssd:SignalDictionary name='d'/>"
                                  "</ssd:SignalDictionaries><ssd:Connections>", 1))
ssp_case("model-exchange", r"case\.ssp.*ModelExchange",
         edit=lambda s: s.replace('type="application/x-fmu-sharedlibrary"',
                                  'type="application/x-fmu-sharedlibrary" implementation="ModelExchange"', 1))


# ---------------------------------------------------------------------------------------
# Hardware in the loop: a link that goes silent (no robot at the port).

def _silent_link(world, here):
    import socket

    doc = copy.deepcopy(shipped(world, "iafc_circle_hil"))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:   # a port nobody answers on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    doc["instances"]["plant"]["parameters"].update(port=port, link_timeout=0.3)
    return ["run", write_system(world, "silent", doc), "--stop-time", "2", "--quiet", "--out", here / "r.csv"]


case("hil-silent-link", _silent_link, r"instance 'plant'", keeps=lambda w, h: h / "r.partial.csv")


# ---------------------------------------------------------------------------------------
# Failures in the middle of a run: the error names the block, the rows so far are on disk.

def _mid_run(id, sets, culprit, stop="0.3"):
    def argv(world, here):
        return ["run", sys_path(world), "--stop-time", stop, "--quiet", "--out", here / "r.csv",
                *[a for s in sets for a in ("--set", s)]]
    case(f"midrun-{id}", argv, culprit, keeps=lambda w, h: h / "r.partial.csv")


_mid_run("huge-disturbance", ["disturbance.constant_r=1e308"], r"instance 'plant': fmi2DoStep returned discard")
_mid_run("huge-harmonic", ["disturbance.harmonic_amplitude=1e308"], r"instance 'plant'")
case("midrun-interrupt", lambda w, h: ["run", sys_path(w), "--stop-time", "20", "--out", h / "r.csv", "--quiet",
                                       "--realtime", "1"],
     r"interrupted; results up to t = .* are in", expect=130, keeps=lambda w, h: h / "r.partial.csv", min_rows=10,
     interrupt_when=lambda w, h: _rows_written(h / "r.partial.csv") > 10)
case("setup-interrupt", lambda w, h: ["paper", "--out", h / "p"], r"interrupted", expect=130, interrupt_after=1.0)


@pytest.mark.parametrize("c", CASES, ids=[c.id for c in CASES])
def test_bad_input(c: Case, world, tmp_path):
    here = tmp_path / "cwd"
    tmp = tmp_path / "tmp"
    here.mkdir()
    tmp.mkdir()
    argv = [str(a) for a in c.argv(world, here)]
    env = {**os.environ, "TMPDIR": str(tmp), "COLUMNS": "200"}
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "wmr_cosim.cli", *argv], cwd=here, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if c.interrupt_after is not None:
        time.sleep(c.interrupt_after)
        proc.send_signal(signal.SIGINT)
    elif c.interrupt_when is not None:
        deadline = time.perf_counter() + TIME_LIMIT / 2
        while not c.interrupt_when(world, here) and proc.poll() is None and time.perf_counter() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=TIME_LIMIT)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"no answer within {TIME_LIMIT} s: {argv}\n{err[-2000:]}")
    elapsed = time.perf_counter() - t0
    where = f"wmr-cosim {' '.join(argv)}\nexit {proc.returncode}\nstderr:\n{err[-3000:]}"
    assert proc.returncode == c.expect, where
    assert "Traceback" not in err and "Traceback" not in out, where
    if c.expect != 0:
        lines = [ln for ln in err.splitlines() if "error:" in ln or "interrupted" in ln]
        assert len(lines) == 1, where
        assert re.search(c.culprit, lines[0]), f"{c.culprit!r} not in the error line\n{where}"
        assert "warning" not in err.lower() or "warning:" in err, where
    if c.keeps is not None:
        csv = c.keeps(world, here)
        rows = csv.read_text().splitlines()[1:]
        assert len(rows) >= c.min_rows, f"{csv}: {len(rows)} rows kept\n{where}"
    left = sorted(p.name for p in tmp.iterdir())
    assert left == [], f"left in TMPDIR: {left}\n{where}"
    assert elapsed < TIME_LIMIT


def test_the_catalogue_is_big_enough():
    assert len(CASES) >= 120
    assert len({c.id for c in CASES}) == len(CASES)


# ---------------------------------------------------------------------------------------
# FMU parameters and inputs through fmpy, generated from the built FMUs' model descriptions:
# every Real parameter with a min gets a value below it, every Real input NaN and inf. The FMU
# must refuse the step (fmi2Discard, never a crash or a silent NaN), logging the variable's name.

FMU_NAMES = ("WmrPlant", "Trajectory", "Disturbance", "IafcController", "AfcController", "FlController",
             "RacController", "DobController", "Rac", "InertiaEstimator", "Afc")


def fmu_cases(world: Path, name: str) -> list[dict]:
    from fmpy import read_model_description

    md = read_model_description(str(world / "build" / "fmus" / f"{name}.fmu"))
    cases = []
    for v in md.modelVariables:
        if v.type != "Real":
            continue
        if v.causality == "parameter" and v.min is not None:
            cases.append({"id": f"{name}.{v.name}<min", "kind": "parameter", "name": v.name,
                          "value": float(v.min) - 1.0 - abs(float(v.min))})
        if v.causality == "parameter":
            cases.append({"id": f"{name}.{v.name}=nan", "kind": "parameter", "name": v.name, "value": "nan"})
        if v.causality == "input":
            for bad in ("nan", "inf"):
                cases.append({"id": f"{name}.{v.name}={bad}", "kind": "input", "name": v.name, "value": bad})
    return cases


@pytest.mark.parametrize("name", FMU_NAMES)
def test_bad_fmu_values_through_fmpy(world, tmp_path, name):
    import json

    cases = fmu_cases(world, name)
    assert cases
    job = tmp_path / "cases.json"
    job.write_text(json.dumps(cases))
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    p = subprocess.run([sys.executable, str(Path(__file__).with_name("fmpy_cases.py")),
                        str(world / "build" / "fmus" / f"{name}.fmu"), str(job)], capture_output=True, text=True,
                       timeout=TIME_LIMIT * 4, env=env, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]   # no crash of the host
    results = [json.loads(line) for line in p.stdout.splitlines() if line.startswith("{")]
    assert [r["id"] for r in results] == [c["id"] for c in cases]
    for c, r in zip(cases, results):
        refused = r["error"] is not None or (r["status"] is not None and r["status"] >= 2)
        assert refused, f"{c['id']}: accepted (status {r['status']}, outputs finite {r['outputs_finite']})"
        assert any(c["name"] in m for m in r["logs"]) or c["name"] in (r["error"] or ""), \
            f"{c['id']}: the log does not name {c['name']}: {r['logs'][-3:]} {r['error']}"
