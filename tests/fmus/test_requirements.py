"""Each FMU's resources/requirements.txt lists exactly what it imports at run time, and a missing
module stops the FMU at instantiation (fmi2Instantiate returns NULL) with one line saying which,
in which Python, and the fix, instead of NaN outputs later."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from wmr_cosim.fmus import base
from wmr_cosim.fmus.base import (REQUIREMENTS, ComponentSlave, MissingRequirementError, check_requirements,
                                 missing_modules)
from wmr_cosim.fmus.build import REGISTRY, fmu_requires, requirements_txt

from .fmpy_only_check import CASES, INSTANTIATE_ONLY

CHECK = Path(__file__).with_name("fmpy_only_check.py")
PYPROJECT = Path(__file__).resolve().parents[2] / "pyproject.toml"
FUZZY = ("IafcController", "InertiaEstimator")
#: The non-default cases that make a fuzzy FMU compute its table (other IN_min / IN_max)
TABLE_CASES = {name: [label for label, p in CASES[name].items() if {"IN_min", "IN_max"} & set(p)] for name in FUZZY}


def requirement_lines(text: str) -> list[str]:
    return [line.split(" #")[0].strip() for line in text.splitlines()
            if line.strip() and not line.startswith("#")]


@pytest.mark.parametrize("name", list(REGISTRY))
def test_requirements_txt_is_what_the_fmu_imports(built, unpacked, tmp_path, name):
    """Measured: the FMU's slave loaded as pythonfmu does, in a fresh process, then driven with the
    default and with the non-default parameters of CASES. What it imports from outside the standard
    library is in its requirements, and each of its requirements is imported by some case."""
    with zipfile.ZipFile(built["paths"][name]) as z:
        text = z.read("resources/requirements.txt").decode()
    assert text == requirements_txt(name)
    assert requirement_lines(text) == [REQUIREMENTS[m] for m in fmu_requires(name)]

    steps = -1 if name in INSTANTIATE_ONLY else 3
    cases = [{"label": "default", "params": {}, "steps": steps}] + [
        {"label": label, "params": params, "steps": steps} for label, params in CASES[name].items()]
    job, out = tmp_path / "job.json", tmp_path / "out.json"
    job.write_text(json.dumps({"class": name, "cases": cases}))
    subprocess.run([sys.executable, str(CHECK), "--measure", str(unpacked[name][0]), str(job), str(out)],
                   check=True, timeout=300, capture_output=True)
    measured = json.loads(out.read_text())
    by_case = {c["label"]: c["imported"] for c in measured["cases"]}
    print(f"{name}: loading imports {measured['load']}, then {by_case}")
    assert all(c["ok"] for c in measured["cases"])
    imported = set(measured["load"]).union(*by_case.values())
    assert imported == set(fmu_requires(name))
    assert set(measured["load"]) == {"numpy"}  # nothing else at start
    if name in FUZZY:
        # the shipped table of the default parameters, or a table computed for other bounds:
        # numpy only either way (scikit-fuzzy is the tests' reference, never the FMU's)
        assert by_case["default"] == [] and TABLE_CASES[name]
        assert all(by_case[label] == [] for label in TABLE_CASES[name])


def test_requirement_bounds_are_the_tested_ones():
    """The lower bounds of base.REQUIREMENTS are pyproject.toml's for every package it pins."""
    pins = {}
    for dep in tomllib.loads(PYPROJECT.read_text())["project"]["dependencies"]:
        pins[re.split(r"[<>=!~;\[ ]", dep, maxsplit=1)[0].lower()] = dep.replace(" ", "")
    for module, spec in REQUIREMENTS.items():
        dist = re.split(r"[<>=!~;\[ ]", spec, maxsplit=1)[0].lower()
        if dist in pins:
            assert spec == pins[dist], f"{module}: {spec} here, {pins[dist]} in pyproject.toml"
    assert set(REQUIREMENTS) >= {m for n in REGISTRY for m in fmu_requires(n)}


def test_missing_modules_finds_without_importing():
    before = set(sys.modules)
    assert missing_modules(["numpy", "no_such_module_wmr", "json"]) == ["no_such_module_wmr"]
    assert "no_such_module_wmr" not in base._FOUND and "numpy" in base._FOUND
    assert set(sys.modules) - before == set()


def test_check_requirements_raises_with_the_one_line_message(capsys):
    with pytest.raises(MissingRequirementError) as info:
        check_requirements("Foo", "inst", ("numpy", "no_such_module_wmr"))
    message = str(info.value)
    assert capsys.readouterr().err == message + "\n"
    assert "\n" not in message
    for part in ("Foo FMU (instance 'inst'): cannot instantiate", "no_such_module_wmr", sys.executable,
                 sys.prefix, sys.version.split()[0], "-m pip install", "pythonfmu deploy -f Foo.fmu"):
        assert part in message


def test_a_slave_requiring_a_missing_module_cannot_be_instantiated(capsys):
    class Needy(ComponentSlave):
        requires = ("numpy", "no_such_module_wmr")

    with pytest.raises(MissingRequirementError, match="no_such_module_wmr"):
        Needy(instance_name="n")
    assert "Needy FMU (instance 'n')" in capsys.readouterr().err


MISSING = r"""
import sys
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

def load(path, instance):
    md = read_model_description(path)
    return FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                     instanceName=instance)

logs = []
cb = fmi2CallbackFunctions()
cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: logs.append((status, msg.decode())))
cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
path, module, other = sys.argv[1:4]
fmu, fine = load(path, "c"), load(other, "t")
saved = sys.modules.get(module)
sys.modules[module] = None  # the module is now missing for everything imported from here on
for attempt in range(2):
    try:
        fmu.instantiate(callbacks=cb, loggingOn=True)
        print("instantiated")
    except Exception as e:
        print("refused:", e)
print("logged:", [(s, m) for s, m in logs if "cannot instantiate" in m])
# The host is fine: another FMU (that needs only numpy) still works in this process.
if saved is None:
    sys.modules.pop(module)
else:
    sys.modules[module] = saved
fine.instantiate(callbacks=cb, loggingOn=True)
fine.setupExperiment(startTime=0.0); fine.enterInitializationMode(); fine.exitInitializationMode()
fine.doStep(0.0, 1e-3)
print("other FMU stepped")
fine.terminate(); fine.freeInstance()
import os; sys.stdout.flush(); os._exit(0)
"""


@pytest.mark.parametrize("name, module", [("IafcController", "numpy"), ("InertiaEstimator", "numpy"),
                                          ("WmrPlant", "numpy")])
def test_a_missing_module_fails_fmi2instantiate_with_its_message(built, name, module):
    p = subprocess.run([sys.executable, "-c", MISSING, str(built["paths"][name]), module,
                        str(built["paths"]["Trajectory"])], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    out = p.stdout.splitlines()
    assert out[:2] == ["refused: Failed to instantiate model"] * 2
    lines = p.stderr.splitlines()
    assert len(lines) == 2 and lines[0] == lines[1], p.stderr  # one line per attempt, nothing else
    line = lines[0]
    assert line.startswith(f"{name} FMU") and f"cannot instantiate: {module} ({REQUIREMENTS[module]}) is not" in line
    assert sys.executable in line and f"pythonfmu deploy -f {name}.fmu" in line
    # the host's logger (logging on) gets it too, as pythonfmu's fmi2Fatal message
    assert out[2].startswith("logged: [(4, ") and line.split(": ", 1)[1][:60] in out[2]
    assert out[3] == "other FMU stepped"


SIMULATE = r"""
import sys
import fmpy.cli
sys.modules["skfuzzy"] = None
sys.argv = ["fmpy", "simulate", *sys.argv[1:]]
sys.exit(fmpy.cli.main())
"""


def test_fmpy_simulate_with_another_in_band_needs_no_scikit_fuzzy(built, tmp_path):
    """The issue's case: `fmpy simulate IafcController.fmu --start-values IN_max 0.5` in a Python
    without scikit-fuzzy exited 0 with rows of NaN. Now the table of any band is computed with
    numpy alone: finite rows, and IN where the new band puts it."""
    import numpy as np

    csv = tmp_path / "out.csv"
    p = subprocess.run([sys.executable, "-c", SIMULATE, str(built["paths"]["IafcController"]), "--start-values",
                        "IN_max", "0.5", "--stop-time", "0.01", "--output-file", str(csv)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    rows = np.genfromtxt(csv, delimiter=",", names=True)
    assert len(rows) >= 10 and all(np.isfinite(rows[c]).all() for c in rows.dtype.names)
    # zero heading error: the middle of the band [0.12, 0.5]
    assert rows["IN_r"][-1] == pytest.approx(0.31, abs=1e-3)


def test_in_a_native_host_the_fix_names_the_python_of_the_prefix(monkeypatch):
    """Python embedded in a C/C++ host has the host program as sys.executable."""
    monkeypatch.setattr(sys, "executable", "/opt/ecos/bin/ecos")
    message = base.missing_requirements_message("Foo", "i", ["skfuzzy"], ("numpy", "skfuzzy"))  # any module
    assert "Foo FMU (instance 'i'): cannot instantiate: skfuzzy (scikit-fuzzy>=0.5.0) is not installed" in message
    assert "/opt/ecos/bin/ecos (Python" in message
    assert f'Fix: <the python of {sys.prefix}> -m pip install "scikit-fuzzy>=0.5.0"' in message
