"""The blocks as FMI 3.0 co-simulation FMUs (``build --fmi-version 3``, pythonfmu3): valid, the
FMI 2.0 FMUs' description in FMI 3.0 types, the same values in fmpy and fmusim, and the same
quality (hidden state saved and serialised, refusals naming the variable, grid-snapped time,
the requirement check at instantiation, a clean exit of a native host)."""
from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pythonfmu3")

from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi3 import FMU3Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from wmr_cosim.fmus.build import REGISTRY, build_all  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
#: the blocks fmpy can run alone (RemotePlant needs hardware)
ALONE = [n for n in REGISTRY if n != "RemotePlant"]


@pytest.fixture(scope="session")
def built3(tmp_path_factory) -> dict:
    """All FMUs built once as FMI 3.0: {name: Path}."""
    out = tmp_path_factory.mktemp("fmus3")
    return {p.stem: p for p in build_all(out, fmi_version=3)}


class Run3:
    """One FMI 3.0 instance through fmpy's FMU3Slave, its log messages in ``logs``."""

    def __init__(self, path: Path, instance: str = "inst", start: float = 0.0, params=None,
                 initialize: bool = True):
        self.md = read_model_description(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.logs: list[tuple[int, str]] = []
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        self.fmu.instantiate(loggingOn=True, logMessage=self._log)
        if initialize:
            self.initialize(start, params or {})

    def _log(self, env, status, category, message):
        self.logs.append((status, message.decode()))

    def initialize(self, start: float, params: dict) -> None:
        self.fmu.enterInitializationMode(startTime=start)
        for name, value in params.items():
            v = self.vars[name]
            getattr(self.fmu, f"set{v.type}")([v.valueReference], [value])
        self.fmu.exitInitializationMode()

    def get(self, names):
        return self.fmu.getFloat64([self.vars[n].valueReference for n in names])

    def set(self, names, values):
        self.fmu.setFloat64([self.vars[n].valueReference for n in names], list(values))

    def outputs(self):
        return self.get([v.name for v in self.md.modelVariables if v.causality == "output"])

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def test_every_block_is_a_valid_fmi3_co_simulation_fmu(built3):
    assert sorted(built3) == sorted(REGISTRY)
    for name, path in built3.items():
        with warnings.catch_warnings():
            # fmpy's FMI 3.0 schema check imports a module that imports sre_parse (deprecated
            # since 3.11); with warnings as errors validate_fmu would report that as a problem
            warnings.simplefilter("ignore", DeprecationWarning)
            problems = validate_fmu(str(path))
        assert problems == [], name
        md = read_model_description(str(path))
        assert (md.fmiVersion, md.modelName, md.coSimulation.modelIdentifier) == ("3.0", name, name)
        assert md.generationTool.startswith("PythonFMU3 ")
        cs = md.coSimulation
        assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.canHandleVariableCommunicationStepSize
        assert path.parent.name != "fmus"


def _same(a, b) -> bool:
    """Two attribute texts mean the same value (31 and 31.0; strings and flags as they are)."""
    if a is None or b is None:
        return a is b
    try:
        return float(a) == float(b) or (math.isnan(float(a)) and math.isnan(float(b)))
    except ValueError:
        return a == b


def test_the_fmi3_description_is_the_fmi2_one_in_fmi3_types(built, built3):
    """One registration, two renderings: every variable with its value reference, causality,
    variability, description, unit, range and start value; FMI 3.0 types; the same units
    (base-unit exponents) and DefaultExperiment; no output feeds through."""
    from wmr_cosim.components import hil

    for name in REGISTRY:
        md2, md3 = (read_model_description(str(b[name] if name in b else b["paths"][name]))
                    for b in (built, built3))
        v2 = {v.name: v for v in md2.modelVariables}
        v3 = {v.name: v for v in md3.modelVariables}
        assert v3.pop("time").causality == "independent"
        assert list(v2) == list(v3), name
        for n, a in v2.items():
            b = v3[n]
            expected = {"Real": "Float64", "Integer": "Int64", "Boolean": "Boolean", "String": "String"}[a.type]
            if name == "RemotePlant" and n.startswith("hil_") and n[4:] in hil.COUNTERS:
                expected = "UInt64"
            assert b.type == expected, (name, n)
            for attr in ("valueReference", "causality", "variability", "description", "unit", "initial"):
                assert getattr(a, attr) == getattr(b, attr), (name, n, attr)
            for attr in ("min", "max"):
                assert _same(getattr(a, attr), getattr(b, attr)), (name, n, attr)
            # FMI 3.0 starts are exact (repr); pythonfmu 0.7.0 writes 16 significant digits
            start = b.start if b.type != "Float64" or b.start is None else f"{float(b.start):.16g}"
            assert _same(a.start, start), (name, n)
        units2 = {u.name: (u.baseUnit.kg, u.baseUnit.m, u.baseUnit.s, u.baseUnit.rad) for u in md2.unitDefinitions}
        units3 = {u.name: (u.baseUnit.kg, u.baseUnit.m, u.baseUnit.s, u.baseUnit.rad) for u in md3.unitDefinitions}
        assert {**units2, "s": (0, 0, 1, 0)} == units3, name  # "s": the independent time's
        e2, e3 = md2.defaultExperiment, md3.defaultExperiment
        assert (e3.startTime, e3.stopTime, e3.stepSize) == (e2.startTime, e2.stopTime, e2.stepSize) == ("0.0", "20.0", "0.001")
        assert md3.outputs and all(u.dependencies == [] for u in md3.outputs), name


def test_flags_are_boolean_and_parameters_have_their_ranges(built3):
    md = read_model_description(str(built3["RemotePlant"]))
    v = {x.name: x for x in md.modelVariables}
    assert v["allow_unauthenticated"].type == "Boolean"
    assert (v["port"].type, v["port"].min, v["port"].max) == ("Int64", "1", "65535")
    md = read_model_description(str(built3["WmrPlant"]))
    v = {x.name: x for x in md.modelVariables}
    assert (v["m"].type, v["m"].unit, float(v["m"].min), float(v["m"].start)) == ("Float64", "kg", 0.0, 31.0)


@pytest.mark.parametrize("name", ALONE)
def test_fmpy_simulate_gives_the_fmi2_values(built, built3, name):
    """fmpy's own loop (its start values, its DefaultExperiment step) over 50 steps: the FMI 3.0
    FMU's rows are the FMI 2.0 FMU's, exactly."""
    rows = [simulate_fmu(str(p), stop_time=0.05, output_interval=0.001) for p in
            (built["paths"][name], built3[name])]
    names = [n for n in rows[0].dtype.names]
    assert list(rows[1].dtype.names) == names and len(rows[0]) == len(rows[1]) >= 50
    for n in names:
        assert np.array_equal(rows[0][n], rows[1][n], equal_nan=True), (name, n)


def _plant_run(run: Run3, steps: int, t0: float = 0.0, h: float = 1e-3):
    out = []
    for k in range(steps):
        run.set(["tau_r", "tau_l"], [0.5 + 0.01 * k, 0.4])
        run.fmu.doStep(t0 + k * h, h)
        out.append(run.outputs())
    return out


def test_state_save_restore_and_serialise_keep_the_hidden_state(built3):
    """The plant's integrator, noise generator and delayed reading are hidden state: a restored
    (or deserialised) state repeats the same steps bit for bit."""
    params = {"noise_accel_std": 0.3, "noise_torque_std": 0.1, "noise_seed": 7, "accel_delay_steps": 2}
    run = Run3(built3["WmrPlant"], params=params)
    _plant_run(run, 20)
    state = run.fmu.getFMUState()
    blob = run.fmu.serializeFMUState(state)
    after = _plant_run(run, 30, t0=0.02)
    run.fmu.setFMUState(state)
    assert _plant_run(run, 30, t0=0.02) == after
    other = Run3(built3["WmrPlant"], instance="other", params=params)
    other.fmu.setFMUState(other.fmu.deserializeFMUState(blob))
    assert _plant_run(other, 30, t0=0.02) == after
    run.fmu.freeFMUState(state)
    assert not [m for s, m in run.logs + other.logs if s >= 2]
    run.close()
    other.close()


def test_a_controller_memory_is_in_the_state(built3):
    run = Run3(built3["IafcController"])
    inputs = [v.name for v in run.md.modelVariables if v.causality == "input"]

    def steps(k0, n):
        out = []
        for k in range(k0, k0 + n):
            run.set(inputs, [0.01 * ((i * 7 + k) % 5) for i in range(len(inputs))])
            run.fmu.doStep(k * 1e-3, 1e-3)
            out.append(run.outputs())
        return out

    steps(0, 10)
    state = run.fmu.getFMUState()
    after = steps(10, 10)
    run.fmu.setFMUState(run.fmu.deserializeFMUState(run.fmu.serializeFMUState(state)))
    assert steps(10, 10) == after
    run.close()


def test_a_parameter_out_of_range_is_refused_naming_it(built3):
    from fmpy.fmi1 import FMICallException

    run = Run3(built3["WmrPlant"], params={"m": -1.0})
    errors = [m for s, m in run.logs if s == 3]
    assert len(errors) == 1 and "WmrPlant FMU (instance 'inst')" in errors[0] and "m: must be > 0.0 kg" in errors[0]
    with pytest.raises(FMICallException) as e:
        run.fmu.doStep(0.0, 1e-3)
    assert e.value.status == 2  # fmi3Discard
    assert "cannot step: bad parameter" in run.logs[-1][1] and "m: must be > 0.0 kg" in run.logs[-1][1]
    assert all(math.isnan(v) for v in run.outputs())
    run.close()


def test_time_is_snapped_to_the_grid_and_the_start_time_is_the_first_step(built3):
    """pythonfmu3 drops fmi3EnterInitializationMode's start time: the first step's time is taken
    as the start. Communication points a few ulps off t0 + k h (as ecos and libcosim pass them)
    give the same outputs as the exact grid."""
    from wmr_cosim.components.trajectories import TrajectoryParams

    ref = TrajectoryParams().build()
    t0, h = 0.25, 1e-3
    exact, off = Run3(built3["Trajectory"], start=t0), Run3(built3["Trajectory"], "off", start=t0)
    for k in range(200):
        t = t0 + k * h
        exact.fmu.doStep(t, h)
        off.fmu.doStep(t * (1 + 3e-16) if k % 3 else t - 2e-18, h * (1 - 2e-16) if k % 2 else h)
        assert exact.outputs() == off.outputs() == list(ref(t + h)), k
    plant = Run3(built3["WmrPlant"], start=t0, params={"payload_mass": 5.0, "payload_time": 0.3})
    plant2 = Run3(built3["WmrPlant"], "zero", params={"payload_mass": 5.0, "payload_time": 0.05})
    # started at 0.25 s, the payload comes at 0.3 s: as a plant started at 0 with it at 0.05 s
    assert _plant_run(plant, 80, t0=t0) == _plant_run(plant2, 80)
    for r in (exact, off, plant, plant2):
        r.close()


def test_the_link_counters_are_uint64(built3):
    from wmr_cosim.components import hil

    run = Run3(built3["RemotePlant"], initialize=False)
    counters = [run.vars[f"hil_{n}"].valueReference for n in hil.COUNTERS]
    assert run.fmu.getUInt64(counters) == [0] * len(counters)
    assert run.fmu.getInt64([run.vars["hil_local_port"].valueReference]) == [0]
    # twice: pythonfmu3 left a Python error set after a UInt64 read of plain ints
    assert run.fmu.getUInt64(counters[:1]) == [0]
    assert run.fmu.getInt64(counters[:1]) == [0]
    assert "are not Int64 variables" in run.logs[-1][1] and f"hil_{hil.COUNTERS[0]}" in run.logs[-1][1]
    run.fmu.freeInstance()


MISSING = r"""
import sys
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave

path, module = sys.argv[1:3]
md = read_model_description(path)
fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="c")
logs = []
sys.modules[module] = None  # the module is now missing for everything imported from here on
for attempt in range(2):
    try:
        fmu.instantiate(loggingOn=True, logMessage=lambda e, s, c, m: logs.append((s, m.decode())))
        print("instantiated")
    except Exception as e:
        print("refused:", e)
print("logged:", [s for s, m in logs if "cannot instantiate" in m])
import os; sys.stdout.flush(); os._exit(0)
"""


@pytest.mark.parametrize("name", ["WmrPlant", "IafcController"])
def test_a_missing_module_fails_fmi3_instantiate_with_one_line(built3, name):
    p = subprocess.run([sys.executable, "-c", MISSING, str(built3[name]), "numpy"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    out = p.stdout.splitlines()
    assert out[0].startswith("refused:") and out[1].startswith("refused:")
    lines = p.stderr.splitlines()
    assert len(lines) == 2 and lines[0] == lines[1], p.stderr
    assert lines[0].startswith(f"{name} FMU") and "cannot instantiate: numpy (numpy>=1.26) is not" in lines[0]
    assert f"pythonfmu3 deploy -f {name}.fmu" in lines[0]
    assert out[2] == "logged: [4, 4]"   # to the host's logger too, as fmi3Fatal


def _fmusim() -> Path | None:
    exe = ROOT / "build" / "reference_fmus" / "fmusim"
    if not exe.is_file():
        import importlib.util

        spec = importlib.util.spec_from_file_location("reference_fmus", ROOT / "tools" / "reference_fmus.py")
        builder = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(builder)
        try:
            builder.build(exe.parent, fmusim=True)
        except Exception as e:  # noqa: BLE001 - no sources or no compiler: skip with the reason
            pytest.skip(f"needs fmusim (tools/reference_fmus.py): {e}")
    return exe


@pytest.mark.slow  # may build fmusim first (about 1 min)
@pytest.mark.parametrize("name", ["Trajectory", "WmrPlant"])
def test_fmusim_runs_an_fmi3_fmu_to_fmpys_values_and_exits_cleanly(built3, tmp_path, name):
    from wmr_cosim.hosts.env import host_env

    out = tmp_path / "fmusim.csv"
    p = subprocess.run([str(_fmusim()), "--interface-type", "cs", "--stop-time", "0.2", "--output-interval",
                        "0.001", "--output-file", str(out), str(built3[name])],
                       capture_output=True, text=True, timeout=120, env=host_env(dict(os.environ)))
    assert p.returncode == 0 and "free()" not in p.stderr and "Fatal" not in p.stderr, p.stderr[-500:]
    sim = np.genfromtxt(out, delimiter=",", names=True)
    ref = simulate_fmu(str(built3[name]), stop_time=0.2, output_interval=0.001)
    assert len(sim) == len(ref) == 201
    for n in ref.dtype.names:  # fmusim prints 16 significant digits
        assert np.allclose(sim[n], ref[n], rtol=1e-14, atol=1e-15), n


def test_do_step_writes_terminate_simulation(built3):
    """pythonfmu3 writes terminateSimulation only from a result object: ours says false, also to
    a host that did not preset it (eventHandlingNeeded and earlyReturn pythonfmu3 never writes:
    docs/interop.md)."""
    from ctypes import byref

    from fmpy.fmi3 import fmi3Boolean, fmi3Float64

    run = Run3(built3["Trajectory"])
    for k, ok in enumerate((True, False)):
        terminate, last = fmi3Boolean(True), fmi3Float64(-1.0)
        flags = [byref(fmi3Boolean(False)), byref(terminate), byref(fmi3Boolean(False)), byref(last)]
        t = k * 1e-3 if ok else math.nan
        status = run.fmu.dll.fmi3DoStep(run.fmu.component, t, 1e-3, True, *flags)
        assert (status, terminate.value) == ((0, False) if ok else (2, False)), k
        assert last.value == (1e-3 if ok else -1.0) or not ok
    assert "current communication point must be finite" in run.logs[-1][1]
    run.close()


def test_the_cli_builds_fmi3_into_its_own_folder(tmp_path):
    """`wmr-cosim build --fmi-version 3` from a folder: build/fmus3/, never build/fmus/."""
    p = subprocess.run([sys.executable, "-m", "wmr_cosim.cli", "build", "--fmi-version", "3"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert sorted(f.stem for f in (tmp_path / "build" / "fmus3").glob("*.fmu")) == sorted(REGISTRY)
    assert not (tmp_path / "build" / "fmus").exists()
    assert p.stdout.split() == [str(Path("build") / "fmus3" / f"{n}.fmu") for n in REGISTRY]
    p = subprocess.run([sys.executable, "-m", "wmr_cosim.cli", "build", "--fmi-version", "4"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "invalid choice" in p.stderr


def test_the_fmi3_build_is_reproducible_and_differs_from_fmi2(tmp_path):
    import zipfile

    (a,), (b,) = (build_all(tmp_path / d, ["Trajectory"], fmi_version=3) for d in ("a", "b"))
    assert a.read_bytes() == b.read_bytes()
    (c,) = build_all(tmp_path / "c", ["Trajectory"])
    token = read_model_description(str(a)).guid
    assert token != read_model_description(str(c)).guid
    assert "generationDateAndTime" not in zipfile.ZipFile(a).read("modelDescription.xml").decode()
