"""Controller FMUs and a closed loop of FMUs through fmpy, against the in-process components."""
from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate
from wmr_cosim.components.controllers import CONTROL_OUTPUTS, CONTROLLERS
from wmr_cosim.components.disturbances import paper_disturbance, paper_disturbance_params
from wmr_cosim.components.plant import PLANT_OUTPUTS, WmrPlant
from wmr_cosim.components.trajectories import REFERENCE_OUTPUTS, TrajectoryParams

H = 1e-3
CONTROLLER_FMUS = {"IAFC": "IafcController", "AFC": "AfcController", "F&L": "FlController",
                   "RAC": "RacController", "DOB": "DobController"}
SPLIT = ("Rac", "InertiaEstimator", "Afc")


@pytest.mark.parametrize("name", list(CONTROLLER_FMUS.values()) + list(SPLIT))
def test_fmpy_validate_finds_no_problems(built, name):
    assert validate_fmu(str(built["paths"][name])) == []


@pytest.mark.parametrize("name", list(CONTROLLER_FMUS.values()))
def test_controller_interface_is_exchangeable(unpacked, name):
    md = unpacked[name][1]
    ins = [v.name for v in md.modelVariables if v.causality == "input"]
    outs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert ins == list(REFERENCE_OUTPUTS + PLANT_OUTPUTS)
    assert outs == list(CONTROL_OUTPUTS)


def fmu_loop(run, controller_names, n, disturbance=True, controller_params=None):
    """trajectory -> controller block(s) -> plant <- disturbance over FMUs, Gauss-Seidel in the
    order of wmr_cosim.components.closed_loop.simulate; returns the plant outputs after each step."""
    traj_p = TrajectoryParams()
    plant_p = plant_params_on_reference(traj_p.build())
    traj = run("Trajectory", instance="trajectory")
    dist = run("Disturbance", instance="disturbance",
               params=paper_disturbance_params().as_dict() if disturbance else {})
    ctrls = [run(c, instance=c.lower(), params=(controller_params or {}).get(c, {})) for c in controller_names]
    plant = run("WmrPlant", instance="plant", params={k: getattr(plant_p, k) for k in ("x0", "y0", "phi0")})
    rows = []
    for _ in range(n):
        traj.step(H)
        dist.step(H)
        values = dict(zip(REFERENCE_OUTPUTS, traj.get(REFERENCE_OUTPUTS)))
        values.update(zip(PLANT_OUTPUTS, plant.get(PLANT_OUTPUTS)))
        for c in ctrls:
            ins = [v.name for v in c.md.modelVariables if v.causality == "input"]
            c.set(**{k: values[k] for k in ins})
            c.step(H)
            outs = [v.name for v in c.md.modelVariables if v.causality == "output"]
            values.update(zip(outs, c.get(outs)))
        td = dist.get(["tau_d_r", "tau_d_l"])
        plant.set(tau_r=values["tau_r"], tau_l=values["tau_l"], tau_d_r=td[0], tau_d_l=td[1])
        plant.step(H)
        rows.append(plant.get(PLANT_OUTPUTS) + [values["tau_r"], values["tau_l"], values["IN_r"]])
    return np.array(rows)


def component_loop(name, n, disturbance=True):
    traj = TrajectoryParams().build()
    r = simulate(traj, CONTROLLERS[name](), WmrPlant(plant_params_on_reference(traj)),
                 paper_disturbance() if disturbance else None, h=H, stop_time=n * H, sampling="newest")
    cols = [getattr(r, c)[1:] for c in PLANT_OUTPUTS + ("tau_r", "tau_l", "IN_r")]
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("name", list(CONTROLLER_FMUS))
def test_fmu_closed_loop_equals_in_process_loop(run, name):
    n = 1500
    got = fmu_loop(run, [CONTROLLER_FMUS[name]], n)
    want = component_loop(name, n)
    assert np.max(np.abs(got - want)) <= 1e-9


def test_fig2_split_blocks_equal_iafc_controller(run):
    n = 1500
    split = fmu_loop(run, list(SPLIT), n)
    whole = fmu_loop(run, ["IafcController"], n)
    assert np.max(np.abs(split - whole)) <= 1e-12


def test_fig2_split_with_fixed_in_equals_afc_controller(run):
    n = 800
    split = fmu_loop(run, list(SPLIT), n, controller_params={"InertiaEstimator": {"source": "fixed"}})
    whole = fmu_loop(run, ["AfcController"], n)
    assert np.max(np.abs(split - whole)) <= 1e-12


@pytest.mark.parametrize("name", ["IafcController", "DobController", "Afc"])
def test_controller_state_restore_reproduces(run, name):
    c = run(name)
    ins = [v.name for v in c.md.modelVariables if v.causality == "input"]
    outs = [v.name for v in c.md.modelVariables if v.causality == "output"]

    def drive(k):
        c.set(**{n: 0.3 * math.sin(0.01 * k * (i + 1)) + (1.0 if n == "IN_r" or n == "IN_l" else 0.0)
                 for i, n in enumerate(ins)})
        c.step(H)
        return c.get(outs)

    for k in range(50):
        drive(k)
    state = c.fmu.serializeFMUstate(c.fmu.getFMUstate())
    clock = c.clock()
    first = [drive(k) for k in range(50, 100)]
    c.fmu.setFMUstate(c.fmu.deSerializeFMUstate(state))
    c.set_clock(clock)
    again = [drive(k) for k in range(50, 100)]
    assert first == again


def test_controller_bad_parameter_names_it(run):
    c = run("AfcController", params={"IN_fixed": -1.0})
    assert any("IN_fixed" in m for _, m in c.logs)


@pytest.mark.parametrize("name", list(CONTROLLER_FMUS))
def test_controller_fmu_equals_component_open_loop(run, name):
    """The same input sequence into the FMU and into the component: outputs equal to 1e-12."""
    from wmr_cosim.components.plant import PlantOutputs
    from wmr_cosim.components.trajectories import Reference

    fmu = run(CONTROLLER_FMUS[name], instance="c")
    comp = CONTROLLERS[name]()
    traj = TrajectoryParams().build()
    for k in range(300):
        ref = traj((k + 1) * H)
        meas = PlantOutputs(*(0.9 * v + 0.01 * math.sin(0.1 * k + i) for i, v in
                              enumerate(list(ref[:8]) + [0.1 * k, 0.1 * k, 3.0, 1.0, 0.5, -0.5, 2.0, 1.5])))
        fmu.set(**dict(zip(REFERENCE_OUTPUTS, ref)), **dict(zip(PLANT_OUTPUTS, meas)))
        fmu.step(H)
        want = comp.step(Reference(*ref), meas, H)
        got = fmu.get(CONTROL_OUTPUTS)
        assert np.max(np.abs(np.array(got) - np.array(want))) <= 1e-12


START_WITHOUT_SKFUZZY = r"""
import sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
t0 = time.perf_counter()
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName="c")
s.instantiate()
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
vr = {v.name: v.valueReference for v in md.modelVariables}
s.doStep(0.0, 1e-3)
print("skfuzzy" in sys.modules, time.perf_counter() - t0, *s.getReal([vr["IN_r"], vr["IN_l"]]))
s.terminate()
s.freeInstance()
# A process that hosted pythonfmu FMUs can abort in interpreter shutdown (README,
# hazards): leave at once, the result is printed.
import os
sys.stdout.flush()
os._exit(0)
"""


@pytest.mark.parametrize("name", ["IafcController", "InertiaEstimator"])
def test_fuzzy_fmus_start_from_the_shipped_table(built, name):
    # The default parameters' table is computed at build time; starting the FMU needs neither
    # scikit-fuzzy nor the 0.15 s computation, and the IN it outputs is the computed one.
    import subprocess
    import sys

    from wmr_cosim.components.fuzzy import FuzzyInertia

    out = subprocess.run([sys.executable, "-c", START_WITHOUT_SKFUZZY, str(built["paths"][name])],
                         capture_output=True, text=True, timeout=120, check=True).stdout.split()
    assert out[0] == "False", "the FMU imported scikit-fuzzy: its shipped table was not used"
    assert [float(v) for v in out[2:]] == list(FuzzyInertia().from_input(0.0))
