"""The built FMUs through fmpy: validation, equality with the components run in-process, state
save/restore (in memory and serialised), reset, several instances, errors, idempotent build."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from wmr_cosim.components.disturbances import DisturbanceParams
from wmr_cosim.components.plant import PLANT_OUTPUTS, WmrParams, WmrPlant
from wmr_cosim.components.trajectories import REFERENCE_OUTPUTS, TrajectoryParams
from wmr_cosim.fmus.build import build_all

H = 1e-3
# A plant configuration that exercises every hidden state: noise (RNG), payload switch, friction.
PLANT_PARAMS = dict(noise_accel_std=0.05, noise_torque_std=0.02, noise_seed=7, payload_mass=5.0,
                    payload_inertia=0.4, payload_time=0.05, friction_viscous=0.01, friction_coulomb=0.2,
                    substeps=2, phi0=0.3)


def torques(k: int) -> tuple[float, float, float, float]:
    """A deterministic, varied torque sequence (N m): motor r, l and disturbance r, l."""
    return (1.5 * math.sin(0.37 * k) + 0.4, 1.2 * math.cos(0.23 * k) - 0.1,
            0.3 * math.sin(0.11 * k), 0.2 * (k % 7 == 0))


def plant_fmu_run(run, n: int, start_time: float = 0.0, instance: str = "plant"):
    r = run("WmrPlant", instance=instance, start_time=start_time, params=PLANT_PARAMS)
    out = [r.get(PLANT_OUTPUTS)]
    for k in range(n):
        r.set(**dict(zip(("tau_r", "tau_l", "tau_d_r", "tau_d_l"), torques(k))))
        r.step(H)
        out.append(r.get(PLANT_OUTPUTS))
    return np.array(out)


def plant_reference(n: int, start_time: float = 0.0):
    p = WmrPlant(WmrParams(**PLANT_PARAMS))
    s = p.get_state()
    s["t"] = start_time
    p.set_state(s)
    out = [p.outputs()]
    for k in range(n):
        p.step(start_time + k * H, H, *torques(k))
        out.append(p.outputs())
    return np.array(out)


def test_build_time_and_all_fmus_present(built, fmu_names):
    assert sorted(built["paths"]) == sorted(fmu_names)
    assert all(p.is_file() for p in built["paths"].values())
    # the time is printed, not asserted (a timed assertion failed at load 8 in a forced-load
    # suite run, issue 30); benchmarks/bench_master.py prints a build's time too
    print(f"build_all of {len(fmu_names)} FMUs: {built['seconds']:.2f} s")


def test_second_build_is_a_no_op(built):
    before = {p: p.stat().st_mtime_ns for p in built["dir"].iterdir()}
    t0 = time.perf_counter()
    paths = build_all(built["dir"])
    elapsed = time.perf_counter() - t0
    assert {p.stem for p in paths} == set(built["paths"])
    assert {p: p.stat().st_mtime_ns for p in built["dir"].iterdir()} == before
    print(f"no-op build_all: {elapsed * 1e3:.1f} ms")   # printed, not asserted (see above)


def test_a_changed_fmu_file_is_rebuilt(tmp_path):
    (fmu,) = build_all(tmp_path, ["Disturbance"])
    fmu.write_bytes(b"damaged")
    build_all(tmp_path, ["Disturbance"])
    assert fmu.read_bytes()[:2] == b"PK" and not validate_fmu(str(fmu))


@pytest.mark.parametrize("name", ["WmrPlant", "Trajectory", "Disturbance"])
def test_fmpy_validate_finds_no_problems(built, name):
    assert validate_fmu(str(built["paths"][name])) == []


@pytest.mark.parametrize("name", ["WmrPlant", "Trajectory", "Disturbance"])
def test_model_description(unpacked, name):
    _, md = unpacked[name]
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert not cs.canBeInstantiatedOnlyOncePerProcess
    params = [v for v in md.modelVariables if v.causality == "parameter"]
    assert params and all(v.variability == "fixed" and v.description for v in params)
    units = {u.name for u in md.unitDefinitions}
    assert all(v.unit in units for v in md.modelVariables if v.unit)
    assert all(v.initial == "exact" and v.start is not None
               for v in md.modelVariables if v.causality == "output")


def test_plant_parameters_are_every_wmrparams_field_with_units(unpacked):
    _, md = unpacked["WmrPlant"]
    by_name = {v.name: v for v in md.modelVariables}
    for s in WmrParams.specs():
        v = by_name[s.name]
        assert v.causality == "parameter"
        assert v.type == {float: "Real", int: "Integer", bool: "Boolean", str: "String"}[s.kind]
        assert (v.unit or "") == (s.unit if s.kind is float else "")
        assert float(v.start) == pytest.approx(s.default, rel=1e-15)
        assert v.description.startswith(s.description)


def test_plant_fmu_equals_component(run):
    n = 120  # crosses payload_time = 0.05 s
    got = plant_fmu_run(run, n)
    want = plant_reference(n)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert np.ptp(got[:, PLANT_OUTPUTS.index("ddtheta_r")]) > 0.0


def test_plant_fmu_equals_component_from_a_nonzero_start_time(run):
    got = plant_fmu_run(run, 60, start_time=0.02)
    np.testing.assert_allclose(got, plant_reference(60, start_time=0.02), rtol=0, atol=1e-12)


def test_trajectory_fmu_equals_component(run):
    params = dict(shape="figure8", radius=1.5, rate=0.3, phase=0.2)
    traj = TrajectoryParams(**params).build()
    r = run("Trajectory", start_time=0.5, params=params)
    got, want = [r.get(REFERENCE_OUTPUTS)], [traj(0.5)]
    for k in range(50):
        r.step(H)
        got.append(r.get(REFERENCE_OUTPUTS))
        want.append(traj(0.5 + (k + 1) * H))
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1e-12)


def test_trajectory_waypoints_string_parameter(run):
    params = dict(shape="waypoints", waypoints="0,0; 2,1; 3,3", speed=0.4)
    traj = TrajectoryParams(**params).build()
    r = run("Trajectory", params=params)
    r.step(0.25)
    np.testing.assert_allclose(r.get(REFERENCE_OUTPUTS), traj(0.25), rtol=0, atol=1e-12)


def test_disturbance_fmu_equals_component(run):
    params = dict(constant_r=6.0, constant_l=6.0, harmonic_amplitude=3.0, harmonic_offset=3.0,
                  bump_amplitude=10.0, bump_rate=20.0, bump_width=0.02, bump_seed=3, start_time=0.01)
    dist = DisturbanceParams(**params).build()
    r = run("Disturbance", params=params)
    got, want = [r.get(("tau_d_r", "tau_d_l"))], [dist(0.0)]
    for k in range(200):
        r.step(H)
        got.append(r.get(("tau_d_r", "tau_d_l")))
        want.append(dist((k + 1) * H))
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1e-12)
    assert np.ptp(np.array(got)[:, 0]) > 5.0  # bumps and the constant really act


def _drive_plant(r, k0: int, n: int):
    out = []
    for k in range(k0, k0 + n):
        r.set(**dict(zip(("tau_r", "tau_l", "tau_d_r", "tau_d_l"), torques(k))))
        r.step(H)
        out.append(r.get(PLANT_OUTPUTS))
    return np.array(out)


@pytest.mark.parametrize("serialize", [False, True], ids=["get-set", "serialized"])
def test_plant_state_restore_reproduces_the_run(run, serialize):
    r = run("WmrPlant", params=PLANT_PARAMS)
    _drive_plant(r, 0, 30)
    t1 = r.clock()
    state = r.fmu.getFMUstate()
    if serialize:
        data = r.fmu.serializeFMUstate(state)
        r.fmu.freeFMUstate(state)
        state = r.fmu.deSerializeFMUstate(data)
    first = _drive_plant(r, 30, 40)  # crosses the payload switch; noise on
    r.fmu.setFMUstate(state)
    r.set_clock(t1)
    again = _drive_plant(r, 30, 40)
    r.fmu.freeFMUstate(state)
    np.testing.assert_array_equal(first, again)


def test_serialized_state_restores_into_a_fresh_instance(run):
    a = run("WmrPlant", instance="a", params=PLANT_PARAMS)
    _drive_plant(a, 0, 30)
    a_clock = a.clock()
    state = a.fmu.getFMUstate()
    data = a.fmu.serializeFMUstate(state)
    a.fmu.freeFMUstate(state)
    want = _drive_plant(a, 30, 40)
    b = run("WmrPlant", instance="b")  # default parameters: the state brings its own
    s = b.fmu.deSerializeFMUstate(data)
    b.fmu.setFMUstate(s)
    b.fmu.freeFMUstate(s)
    b.set_clock(a_clock)
    np.testing.assert_array_equal(_drive_plant(b, 30, 40), want)


@pytest.mark.parametrize("name", ["Trajectory", "Disturbance"])
def test_time_blocks_state_restore(run, name):
    params = {"Trajectory": dict(shape="circle"), "Disturbance": dict(harmonic_amplitude=2.0)}[name]
    r = run(name, params=params)
    outs = [v.name for v in r.md.modelVariables if v.causality == "output"]
    for _ in range(10):
        r.step(H)
    state = r.fmu.getFMUstate()
    data = r.fmu.serializeFMUstate(state)
    at_t1 = r.get(outs)
    for _ in range(10):
        r.step(H)
    r.fmu.setFMUstate(state)
    assert r.get(outs) == at_t1
    s2 = r.fmu.deSerializeFMUstate(data)
    r.fmu.setFMUstate(s2)
    assert r.get(outs) == at_t1
    r.fmu.freeFMUstate(state)
    r.fmu.freeFMUstate(s2)


def test_reset_restarts_from_the_defaults(run):
    r = run("WmrPlant", params=PLANT_PARAMS)
    first = _drive_plant(r, 0, 20)
    r.fmu.reset()
    r.set_clock((0, 0.0))
    r.initialize(PLANT_PARAMS)
    np.testing.assert_array_equal(_drive_plant(r, 0, 20), first)
    r.fmu.reset()
    r.set_clock((0, 0.0))
    r.initialize({})
    default = WmrParams()
    assert r.get(("x", "y", "phi")) == [default.x0, default.y0, default.phi0]


def test_two_instances_of_one_fmu_are_independent(run):
    a = run("WmrPlant", instance="a", params=PLANT_PARAMS)
    b = run("WmrPlant", instance="b", params=dict(PLANT_PARAMS, noise_seed=8))
    out_a, out_b = [], []
    for k in range(40):
        for r, out in ((a, out_a), (b, out_b)):
            r.set(**dict(zip(("tau_r", "tau_l", "tau_d_r", "tau_d_l"), torques(k))))
            r.step(H)
            out.append(r.get(PLANT_OUTPUTS))
    np.testing.assert_allclose(np.array(out_a), plant_reference(40)[1:], rtol=0, atol=1e-12)
    assert not np.array_equal(out_a, out_b)  # different noise seeds


def test_all_fmus_in_one_process(run):
    """Trajectory and Disturbance feed the plant (open loop) next to a second plant instance."""
    dist_params = dict(constant_r=1.0, harmonic_amplitude=0.5)
    traj = run("Trajectory")
    dist = run("Disturbance", params=dist_params)
    plant = run("WmrPlant", instance="p1")
    other = run("WmrPlant", instance="p2", params=dict(m=40.0))
    ref_plant, ref_dist = WmrPlant(WmrParams()), DisturbanceParams(**dist_params).build()
    ref_traj = TrajectoryParams().build()
    for k in range(50):
        t = k * H
        td = dist.get(("tau_d_r", "tau_d_l"))
        np.testing.assert_allclose(td, ref_dist(t), rtol=0, atol=1e-12)
        v_r = traj.get(("v_r",))[0]
        assert v_r == pytest.approx(ref_traj(t).v_r, rel=0, abs=1e-12)
        tau = (0.5 * v_r, 0.4 * v_r)
        plant.set(tau_r=tau[0], tau_l=tau[1], tau_d_r=td[0], tau_d_l=td[1])
        other.set(tau_r=1.0, tau_l=1.0)
        for r in (traj, dist, plant, other):
            r.step(H)
        ref_plant.step(t, H, *tau, *td)
        np.testing.assert_allclose(plant.get(PLANT_OUTPUTS), ref_plant.outputs(), rtol=0, atol=1e-12)
    assert other.get(("v",))[0] != plant.get(("v",))[0]


def test_nan_input_is_an_error_naming_the_input(run):
    r = run("WmrPlant")
    r.set(tau_l=float("nan"))
    with pytest.raises(FMICallException):
        r.step(H)
    assert any("tau_l" in msg and "finite" in msg for _, msg in r.logs), r.logs
    # The instance survives: a good input steps again.
    r.set(tau_l=0.0)
    r.step(H)


@pytest.mark.parametrize("h", [0.0, -1e-3, float("nan")])
def test_bad_step_size_is_an_error_naming_it(run, h):
    r = run("Trajectory")
    with pytest.raises(FMICallException):
        r.fmu.doStep(0.0, h)
    assert any("step_size" in msg for _, msg in r.logs), r.logs


@pytest.mark.parametrize("name,param,value", [("WmrPlant", "m_c", -1.0), ("WmrPlant", "substeps", 0),
                                              ("Trajectory", "shape", "square"),
                                              ("Disturbance", "bump_width", 0.0)])
def test_bad_parameter_is_an_error_naming_it(run, name, param, value):
    bystander = run("WmrPlant", instance="bystander")
    r = run(name, instance="bad", params={param: value})
    # pythonfmu cannot fail fmi2ExitInitializationMode without corrupting the interpreter, so
    # the error is logged there and the first step fails.
    assert any(param in msg and status == 3 for status, msg in r.logs), r.logs
    with pytest.raises(FMICallException):
        r.step(H)
    assert any(param in msg and "cannot step" in msg for _, msg in r.logs), r.logs
    outputs = [v.name for v in r.md.modelVariables if v.causality == "output"]
    assert all(math.isnan(v) for v in r.get(outputs))
    bystander.step(H)  # other instances are unaffected


def test_fixed_parameter_cannot_change_after_initialisation(run):
    r = run("WmrPlant")
    r.set(r=0.5)
    assert any("parameter r is fixed" in msg for _, msg in r.logs), r.logs
    assert r.fmu.getReal([r.vars["r"].valueReference]) == [WmrParams().r]


def test_reset_recovers_from_a_bad_parameter(run):
    r = run("WmrPlant", params=dict(substeps=0))
    with pytest.raises(FMICallException):
        r.step(H)
    r.fmu.reset()
    r.set_clock((0, 0.0))
    r.initialize({})
    r.step(H)
    assert r.get(("x",)) == [WmrParams().x0]


def test_garbage_state_bytes_fail_softly(run):
    r = run("WmrPlant")
    state = r.fmu.deSerializeFMUstate(b"\x00garbage")
    r.fmu.setFMUstate(state)
    r.fmu.freeFMUstate(state)
    with pytest.raises(FMICallException):
        r.step(H)
    assert any("cannot restore the FMU state" in msg for _, msg in r.logs), r.logs


def test_many_instances_in_sequence(unpacked):
    """Regression: pythonfmu 0.7.0 releases a reference to the slave script's globals at every
    instantiation; without the compensation in the generated script this crashes after a few."""
    from tests.fmus.conftest import FmuRun
    for i in range(40):
        for name in ("WmrPlant", "Trajectory", "Disturbance"):
            r = FmuRun(unpacked, name, instance=f"{name}{i}")
            r.step(H)
            r.close()
    import gc
    gc.collect()


IMPORT_AND_LIST = r"""
import sys
from pathlib import Path
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, unzip = sys.argv[1], sys.argv[2]
md = read_model_description(path)
extract(path, unzipdir=unzip)
before = {p: p.stat().st_mtime_ns for p in Path(unzip).rglob("*.pyc")}
s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName="c")
s.instantiate()
s.freeInstance()
after = {p: p.stat().st_mtime_ns for p in Path(unzip).rglob("*.pyc")}
print(len(before), int(after == before))
# A process that hosted pythonfmu FMUs can abort in interpreter shutdown (README,
# hazards): leave at once, the result is printed.
import os
sys.stdout.flush()
os._exit(0)
"""


def test_fmu_ships_bytecode_that_the_import_uses(built, tmp_path):
    # Every .py under resources/ has a checked-hash .pyc for this interpreter; importing the
    # FMU's code then compiles nothing (a compiled or stale module would write a new .pyc).
    import importlib.util
    import subprocess
    import sys
    import zipfile

    path = built["paths"]["IafcController"]
    names = set(zipfile.ZipFile(path).namelist())
    sources = [n for n in names if n.startswith("resources/") and n.endswith(".py")]
    assert len(sources) > 10
    for src in sources:
        assert importlib.util.cache_from_source(src) in names, src
    out = subprocess.run([sys.executable, "-c", IMPORT_AND_LIST, str(path), str(tmp_path / "u")],
                         capture_output=True, text=True, timeout=120, check=True).stdout.split()
    assert out == [str(len(sources)), "1"]
