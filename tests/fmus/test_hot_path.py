"""The slaves' per-call short cuts give what the general paths give, bit for bit (issue 29).

- ``do_step``'s time snap: the next grid point kept from the last step is only a short cut;
  every time and step a host may pass lands where the general rule (round to the nearest
  point of the grid of the first step, within GRID_SNAP) puts it, signed zeros included;
- the controllers step through ``step_prechecked`` (do_step has checked the inputs) and the
  plant hands over ``output_list()``: the same floats as the checked ``step`` and ``outputs()``;
- ``get_real``/``set_real`` for any subset and order of value references, after partial sets.
"""
from __future__ import annotations

import math
import struct

from hypothesis import given, settings, strategies as st

from wmr_cosim.components.controllers import IafcController as IafcComponent, IafcParams
from wmr_cosim.components.plant import PLANT_OUTPUTS, PlantOutputs, WmrParams, WmrPlant as PlantComponent
from wmr_cosim.components.trajectories import REFERENCE_OUTPUTS, Reference, TrajectoryParams
from wmr_cosim.fmus.base import GRID_SNAP, grid_step
from wmr_cosim.fmus.controller_fmu import IafcController
from wmr_cosim.fmus.plant_fmu import WmrPlant
from wmr_cosim.fmus.trajectory_fmu import Trajectory


def make(cls, start_time=0.0):
    s = cls(instance_name="unit")
    s.setup_experiment(start_time)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def general_snap(grid, t: float, h: float):
    """The rule as first written (before the short cut): (grid, snapped time, step)."""
    if grid is None or abs(h - grid[1]) > GRID_SNAP * grid[1]:
        grid = (t, grid_step(h))
    origin, step = grid
    on_grid = origin + round((t - origin) / step) * step
    if abs(on_grid - t) <= GRID_SNAP * step:
        t = on_grid
    return grid, t, step


# A host's call: the next grid point (as our master and fmpy pass it), a few ulps or a real
# offset off it, a point further on, or the time back to an earlier point (a restored state).
calls = st.lists(st.tuples(st.sampled_from(["next", "ulps", "off", "skip", "back"]),
                           st.integers(-4, 4), st.sampled_from([1e-3, 1e-3 * (1 + 1e-12), 2e-3, 0.004, 1 / 3])),
                 min_size=1, max_size=40)


@settings(max_examples=150, deadline=None)
@given(t0=st.sampled_from([0.0, -0.0, 0.25, 1e-3, 12.345, 1e4]), calls=calls)
def test_the_time_snap_equals_the_general_rule(t0, calls):
    s = make(Trajectory, start_time=t0)
    grid, t = None, t0
    for kind, ulps, h in calls:
        step = grid[1] if grid is not None else h
        if kind == "ulps":
            t = t + ulps * math.ulp(t if t else 1e-3)
        elif kind == "off":
            t = t + ulps * 3e-6
        elif kind == "skip":
            t = t + abs(ulps) * step
        elif kind == "back":
            t = max(t0, t - abs(ulps) * step)
        grid, snapped, step = general_snap(grid, t, h)
        assert s.do_step(t, h)
        assert s._grid == grid
        assert bits(s._time) == bits(snapped + step)
        t = snapped + step          # where the host most likely calls next


def test_the_time_snap_after_a_restored_state():
    s = make(Trajectory)
    for k in range(5):
        assert s.do_step(k * 1e-3, 1e-3)
    state = s._get_fmu_state()
    for k in range(5, 9):
        assert s.do_step(k * 1e-3, 1e-3)
    s._set_fmu_state(state)
    assert s.do_step(5e-3 + 1e-18, 1e-3) and s._time == 5e-3 + 1e-3
    traj = TrajectoryParams().build()
    assert s.get_real(s._out_vrs) == list(traj(5e-3 + 1e-3))


def test_the_plant_outputs_list_is_its_outputs():
    p = PlantComponent(WmrParams(noise_accel_std=0.01, noise_torque_std=0.02, accel_delay_steps=2))
    for k in range(50):
        p.step(k * 1e-3, 1e-3, 0.3, -0.1, 0.05, 0.0)
        out = p.output_list()
        assert type(out) is list and out == list(p.outputs()) and len(out) == len(PLANT_OUTPUTS)
        assert [bits(v) for v in out] == [bits(v) for v in p.outputs()]


def test_the_controller_slave_equals_the_checked_component_step():
    slave, comp = make(IafcController), IafcComponent(IafcParams())
    plant, traj = PlantComponent(WmrParams(x0=1.0, phi0=1.5)), TrajectoryParams().build()
    for k in range(300):
        t = k * 1e-3
        ref, meas = traj(t), plant.outputs()
        slave.set_real(slave._in_vrs, [float(v) for v in (*ref, *meas)])
        assert slave.do_step(t, 1e-3)
        want = list(comp.step(Reference(*ref), PlantOutputs(*meas), 1e-3))
        got = slave.get_real(slave._out_vrs)
        assert [bits(v) for v in got] == [bits(v) for v in want]
        plant.step(t, 1e-3, got[0], got[1])


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_real_access_for_any_subset_and_order(data):
    s = make(IafcController)
    by_name = {v.name: v.value_reference for v in s.vars.values()}
    names = list(REFERENCE_OUTPUTS) + list(PLANT_OUTPUTS)
    held = dict.fromkeys(names, 0.0)
    for _ in range(data.draw(st.integers(1, 4))):
        subset = data.draw(st.lists(st.sampled_from(names), min_size=1, max_size=len(names), unique=True))
        vals = [data.draw(st.floats(-10, 10)) for _ in subset]
        s.set_real([by_name[n] for n in subset], vals)
        held.update(zip(subset, vals))
        order = data.draw(st.permutations(names))
        assert s.get_real([by_name[n] for n in order]) == [held[n] for n in order]
    assert s.do_step(0.0, 1e-3)
    out = s.get_real(s._out_vrs)
    order = data.draw(st.permutations(range(len(out))))
    assert s.get_real([s._out_vrs[i] for i in order]) == [out[i] for i in order]
    mixed = data.draw(st.lists(st.sampled_from(names + ["tau_r", "IN_r", "e_phi"]), min_size=1, max_size=8))
    want = [held[n] if n in held else out[IafcController.output_names.index(n)] for n in mixed]
    assert s.get_real([by_name[n] for n in mixed]) == want


def test_a_plant_partial_set_changes_only_what_it_names():
    s = make(WmrPlant)
    s.set_real(s._in_vrs, [0.1, 0.2, 0.3, 0.4])
    s.set_real([s._in_vrs[2]], [0.0])
    assert s.get_real(s._in_vrs) == [0.1, 0.2, 0.0, 0.4]
    assert s.do_step(0.0, 1e-3)
    ref = PlantComponent(WmrParams())
    ref.step(0.0, 1e-3, 0.1, 0.2, 0.0, 0.4)
    assert s.get_real(s._out_vrs) == list(ref.outputs())
