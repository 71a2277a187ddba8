"""The slave classes tested directly, without building an FMU (the pythonfmu Python side only)."""
from __future__ import annotations

import math
from xml.etree.ElementTree import tostring

import numpy as np
import pytest
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability

from wmr_cosim.components.disturbances import DisturbanceParams
from wmr_cosim.components.plant import PLANT_INPUTS, PLANT_OUTPUTS, WmrParams, WmrPlant as PlantComponent
from wmr_cosim.components.trajectories import REFERENCE_OUTPUTS, TrajectoryParams
from wmr_cosim.fmus.base import ComponentSlave, base_unit_exponents, state_from_bytes, state_to_bytes
from wmr_cosim.fmus.build import REGISTRY
from wmr_cosim.fmus.disturbance_fmu import Disturbance
from wmr_cosim.fmus.plant_fmu import WmrPlant
from wmr_cosim.fmus.trajectory_fmu import Trajectory

SLAVES = {"WmrPlant": (WmrPlant, WmrParams), "Trajectory": (Trajectory, TrajectoryParams),
          "Disturbance": (Disturbance, DisturbanceParams)}


def make(cls, start_time=0.0, **params):
    s = cls(instance_name="unit")
    s.setup_experiment(start_time)
    s.enter_initialization_mode()
    by_name = {v.name: v for v in s.vars.values()}
    for k, v in params.items():
        by_name[k].setter(v)
    s.exit_initialization_mode()
    return s


def values(s, names):
    by_name = {v.name: v.value_reference for v in s.vars.values()}
    return s.get_real([by_name[n] for n in names])


def set_inputs(s, **kw):
    by_name = {v.name: v.value_reference for v in s.vars.values()}
    s.set_real([by_name[k] for k in kw], list(kw.values()))


def errors(s):
    return [m.msg for m in s.log_queue if m.status == Fmi2Status.error]


def test_registry_names_the_slave_classes():
    import importlib
    for name, module in REGISTRY.items():
        cls = getattr(importlib.import_module(f"wmr_cosim.fmus.{module}"), name)
        assert issubclass(cls, ComponentSlave)


@pytest.mark.parametrize("name", list(SLAVES))
def test_parameters_registered_from_the_specs(name):
    cls, params_cls = SLAVES[name]
    s = cls(instance_name="unit")
    params = [v for v in s.vars.values() if v.causality == Fmi2Causality.parameter]
    assert [v.name for v in params] == [p.name for p in params_cls.specs()]
    for v, spec in zip(params, params_cls.specs()):
        assert v.variability == Fmi2Variability.fixed
        assert v.getter() == spec.default
        assert v.description.startswith(spec.description)
        if spec.kind is float:
            assert v.unit == spec.unit


def test_inputs_and_outputs_with_units():
    s = WmrPlant(instance_name="unit")
    ins = [v for v in s.vars.values() if v.causality == Fmi2Causality.input]
    outs = [v for v in s.vars.values() if v.causality == Fmi2Causality.output]
    assert tuple(v.name for v in ins) == PLANT_INPUTS and all(v.unit == "N.m" for v in ins)
    assert tuple(v.name for v in outs) == PLANT_OUTPUTS and all(v.unit for v in outs)


@pytest.mark.parametrize("name", list(SLAVES))
def test_model_description_has_unit_definitions_and_output_starts(name):
    xml = SLAVES[name][0](instance_name="unit").to_xml()
    children = [c.tag for c in xml]
    assert children.index("UnitDefinitions") == children.index("CoSimulation") + 1
    defined = {u.get("name") for u in xml.find("UnitDefinitions")}
    for sv in xml.find("ModelVariables"):
        real = sv.find("Real")
        if real is not None and real.get("unit"):
            assert real.get("unit") in defined
        if sv.get("causality") == "output":
            assert sv.get("initial") == "exact" and sv[0].get("start") is not None
    assert b"description=" in tostring(xml)


@pytest.mark.parametrize("unit,exps", [("N.m", {"kg": 1, "m": 2, "s": -2}), ("kg.m2", {"kg": 1, "m": 2}),
                                       ("rad/s2", {"rad": 1, "s": -2}), ("1/s", {"s": -1}), ("1", {}),
                                       ("N.m.s/rad", {"kg": 1, "m": 2, "s": -1, "rad": -1})])
def test_unit_exponents(unit, exps):
    assert base_unit_exponents(unit) == exps


def test_unknown_unit_symbol_is_rejected():
    with pytest.raises(ValueError, match="furlong"):
        base_unit_exponents("furlong/s")


def test_plant_slave_equals_component():
    p = dict(noise_accel_std=0.1, noise_seed=3, payload_mass=2.0, payload_time=0.01, friction_coulomb=0.1)
    s = make(WmrPlant, **p)
    ref = PlantComponent(WmrParams(**p))
    assert values(s, PLANT_OUTPUTS) == list(ref.outputs())
    for k in range(30):
        u = (math.sin(k), math.cos(k), 0.1, -0.1)
        set_inputs(s, **dict(zip(PLANT_INPUTS, u)))
        assert s.do_step(k * 1e-3, 1e-3)
        ref.step(k * 1e-3, 1e-3, *u)
        assert values(s, PLANT_OUTPUTS) == list(ref.outputs())


def test_outputs_at_start_time_and_after_steps():
    traj = TrajectoryParams().build()
    s = make(Trajectory, start_time=2.0)
    assert values(s, REFERENCE_OUTPUTS) == list(traj(2.0))
    assert s.do_step(2.0, 0.5)
    assert values(s, REFERENCE_OUTPUTS) == list(traj(2.5))
    d = make(Disturbance, start_time=1.0, harmonic_amplitude=3.0, harmonic_offset=1.0)
    model = DisturbanceParams(harmonic_amplitude=3.0, harmonic_offset=1.0).build()
    assert values(d, ("tau_d_r", "tau_d_l")) == list(model(1.0))
    assert d.do_step(1.0, 0.25)
    assert values(d, ("tau_d_r", "tau_d_l")) == list(model(1.25))


def test_state_covers_the_hidden_state_and_survives_bytes():
    s = make(WmrPlant, noise_accel_std=0.2, noise_torque_std=0.1, noise_seed=11)
    for k in range(5):
        set_inputs(s, tau_r=1.0, tau_l=0.5)
        s.do_step(k * 1e-3, 1e-3)
    state = s._get_fmu_state()
    data = WmrPlant._fmu_state_to_bytes(state)
    run1 = []
    for k in range(5, 15):
        s.do_step(k * 1e-3, 1e-3)
        run1.append(values(s, PLANT_OUTPUTS))
    for restored in (state, WmrPlant._fmu_state_from_bytes(data)):
        s._set_fmu_state(restored)
        run2 = []
        for k in range(5, 15):
            s.do_step(k * 1e-3, 1e-3)
            run2.append(values(s, PLANT_OUTPUTS))
        assert run2 == run1  # includes the noise: the RNG state is in the FMU state
    assert not errors(s)


def test_state_is_a_snapshot():
    s = make(WmrPlant)
    state = s._get_fmu_state()
    frozen = state_to_bytes(state)
    set_inputs(s, tau_r=2.0)
    s.do_step(0.0, 0.01)
    assert state_to_bytes(state) == frozen


def test_state_codec_keeps_types():
    obj = {"format": "wmrfmu-state-1", "t": (1.0, 2), "a": np.arange(3.0), "n": float("nan"),
           "big": 2 ** 100, "nested": [{"x": (0.1,)}]}
    back = state_from_bytes(state_to_bytes(obj))
    assert back["t"] == (1.0, 2) and back["big"] == 2 ** 100 and back["nested"] == [{"x": (0.1,)}]
    assert isinstance(back["a"], np.ndarray) and back["a"].tolist() == [0.0, 1.0, 2.0]
    assert math.isnan(back["n"])


def test_garbage_state_bytes_fail_softly():
    s = make(WmrPlant)
    s._set_fmu_state(WmrPlant._fmu_state_from_bytes(b"not json"))
    assert any("cannot restore the FMU state" in m for m in errors(s))
    assert not s.do_step(0.0, 1e-3)


def test_state_of_another_model_is_refused():
    s = make(WmrPlant)
    s._set_fmu_state(make(Trajectory)._get_fmu_state())
    assert any("not a state of this FMU" in m for m in errors(s))


def test_nan_input_refused_with_the_name():
    s = make(WmrPlant)
    set_inputs(s, tau_d_r=float("nan"))
    assert s.do_step(0.0, 1e-3) is False
    assert any("tau_d_r" in m for m in errors(s))


@pytest.mark.parametrize("h", [0.0, -0.1, float("inf")])
def test_bad_step_size_refused(h):
    s = make(Disturbance)
    assert s.do_step(0.0, h) is False
    assert any("step_size" in m for m in errors(s))


def test_bad_parameter_names_it_and_fails_the_steps():
    s = make(WmrPlant, m=10.0)  # m < m_c
    assert any("WmrParams.m" in m and "bad parameter" in m for m in errors(s))
    assert all(math.isnan(v) for v in values(s, PLANT_OUTPUTS))
    assert s.do_step(0.0, 1e-3) is False


def test_step_before_initialisation_is_refused():
    s = WmrPlant(instance_name="unit")
    assert s.do_step(0.0, 1e-3) is False
    assert any("before initialisation" in m for m in errors(s))


def test_wrong_value_reference_does_not_raise():
    s = make(WmrPlant)
    assert math.isnan(s.get_real([10_000])[0])
    s.set_real([10_000], [1.0])
    assert len(errors(s)) == 2



def test_real_access_in_any_order_and_subset():
    # Our master reads all outputs and writes all inputs in declaration order (the fast
    # path); other hosts may use any order, subsets, or mix inputs and outputs.
    s = make(WmrPlant)
    set_inputs(s, tau_l=0.2, tau_r=0.1)               # a reordered subset
    set_inputs(s, tau_d_r=0.05)
    assert values(s, ["tau_d_l", "tau_r", "tau_d_r", "tau_l"]) == [0.0, 0.1, 0.05, 0.2]
    set_inputs(s, **dict(zip(PLANT_INPUTS, (0.3, 0.4, 0.0, 0.01))))  # all, in order
    assert values(s, list(PLANT_INPUTS)) == [0.3, 0.4, 0.0, 0.01]
    assert s.do_step(0.0, 1e-3)
    ref = PlantComponent(WmrParams())
    ref.step(0.0, 1e-3, 0.3, 0.4, 0.0, 0.01)
    expected = dict(zip(PLANT_OUTPUTS, ref.outputs()))
    assert values(s, list(PLANT_OUTPUTS)) == [expected[n] for n in PLANT_OUTPUTS]
    mixed = ["phi", "tau_l", "x", "dtheta_r"]
    assert values(s, mixed) == [expected["phi"], 0.4, expected["x"], expected["dtheta_r"]]
    assert values(s, mixed) == values(s, mixed)        # the cached reader gives the same
    # A parameter read with outputs goes through pythonfmu's checked path.
    assert values(s, ["x", "r"]) == [expected["x"], WmrParams().r]
    assert errors(s) == []


def test_setting_a_parameter_after_initialisation_is_refused_and_logged():
    s = make(WmrPlant)
    by_name = {v.name: v.value_reference for v in s.vars.values()}
    s.set_real([by_name["tau_r"], by_name["r"]], [0.5, 1.0])
    assert values(s, ["tau_r", "r"]) == [0.5, WmrParams().r]
    assert any("parameter r is fixed" in m for m in errors(s))


def _drive(cls, times, steps, **params):
    s = make(cls, start_time=times[0], **params)
    out = []
    for t, h in zip(times, steps):
        assert s.do_step(t, h)
        out.append(values(s, REFERENCE_OUTPUTS if cls is Trajectory else ("tau_d_r", "tau_d_l")))
    return s, out


@pytest.mark.parametrize("cls", [Trajectory, Disturbance])
def test_results_do_not_depend_on_how_the_host_keeps_time(cls):
    # Our master passes t0 + k h; ecos adds h to its time (t += h); libcosim counts nanoseconds
    # and passes (t + dt) - t as the step. The last two are a few ulps off the grid, which moved
    # the reference and the harmonic disturbance by 1e-12 and the closed loop's torques by 1e-9.
    n, h, t0 = 3000, 1e-3, 0.25
    grid = [t0 + k * h for k in range(n)]
    acc = [t0]
    for _ in range(n - 1):
        acc.append(acc[-1] + h)
    ns = [round(t0 * 1e9) + k * 1_000_000 for k in range(n + 1)]
    libcosim_t = [v / 1e9 for v in ns[:-1]]
    libcosim_h = [ns[k + 1] / 1e9 - ns[k] / 1e9 for k in range(n)]
    assert acc != grid and libcosim_h != [h] * n          # the hosts really are off the grid
    params = {"harmonic_amplitude": 3.0, "harmonic_frequency": 0.5, "harmonic_offset": 3.0} if cls is Disturbance else {}
    _, want = _drive(cls, grid, [h] * n, **params)
    for times, steps in ((acc, [h] * n), (libcosim_t, libcosim_h)):
        _, got = _drive(cls, times, steps, **params)
        assert got == want                                 # bit for bit


def test_a_time_off_the_grid_or_a_new_step_size_is_kept():
    traj = TrajectoryParams().build()
    s = make(Trajectory)
    assert s.do_step(0.0, 0.01) and s.do_step(0.01, 0.01)
    # 3e-6 s off the grid: more than rounding, so it is a time the host means
    assert s.do_step(0.02 + 3e-8, 0.01)
    assert values(s, REFERENCE_OUTPUTS) == list(traj(0.02 + 3e-8 + 0.01))
    # a new step size starts a new grid at that time (a variable-step host)
    assert s.do_step(0.03 + 3e-8, 0.004)
    assert values(s, REFERENCE_OUTPUTS) == list(traj(0.03 + 3e-8 + 0.004))
    assert s._grid == (0.03 + 3e-8, 0.004)


def test_the_time_grid_is_part_of_the_fmu_state():
    s = make(Trajectory)
    for k in range(3):
        s.do_step(k * 1e-3, 1e-3)
    state = WmrPlant._fmu_state_from_bytes(Trajectory._fmu_state_to_bytes(s._get_fmu_state()))
    fresh = make(Trajectory)
    fresh._set_fmu_state(state)
    assert fresh._grid == s._grid == (0.0, 1e-3)
