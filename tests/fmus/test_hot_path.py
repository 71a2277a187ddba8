"""The slaves' per-call short cuts give what the general paths give, bit for bit (issue 29).

- ``do_step``'s time snap: the next grid point kept from the last step is only a short cut;
  every time and step a host may pass lands where the general rule (round to the nearest
  point of the grid of the first step, within GRID_SNAP) puts it, signed zeros included;
- the controllers step through ``step_prechecked`` (do_step has checked the inputs) and the
  plant hands over ``output_list()``: the same floats as the checked ``step`` and ``outputs()``;
- ``get_real``/``set_real`` for any subset and order of value references, after partial sets;
- the per-instance ``do_step`` (``base.fast_step``) gives what the class's path gives, hands any
  other call to it, is dropped when the grid, component or failed state changes, logs a failing
  step alike, and leaves each thread's first call to the thread-state wrapper.
"""
from __future__ import annotations

import math
import struct

from hypothesis import given, settings, strategies as st

from wmr_cosim.components.controllers import IafcController as IafcComponent, IafcParams
from wmr_cosim.components.plant import PLANT_OUTPUTS, PlantOutputs, WmrParams, WmrPlant as PlantComponent
from wmr_cosim.components.trajectories import REFERENCE_OUTPUTS, Reference, TrajectoryParams
from wmr_cosim.fmus.base import GRID_SNAP, grid_step
from wmr_cosim.fmus.controller_fmu import Afc, IafcController
from wmr_cosim.fmus.disturbance_fmu import Disturbance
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


# -- the per-instance do_step (base.fast_step) against the class's path ------------------------

def general_only(s):
    """``s`` stepping through the class's do_step only (the per-instance step never installed)."""
    s._fast = False
    return s


def step_both(fast, slow, t: float, h: float, inputs) -> None:
    if inputs is not None:
        fast.set_real(fast._in_vrs, list(inputs))
        slow.set_real(slow._in_vrs, list(inputs))
    assert fast.do_step(t, h) is True and slow.do_step(t, h) is True
    assert [bits(v) for v in fast.get_real(fast._out_vrs)] == [bits(v) for v in slow.get_real(slow._out_vrs)]
    assert bits(fast._time) == bits(slow._time) and fast._grid == slow._grid
    assert [bits(v) for v in fast._snap] == [bits(v) for v in slow._snap]


@settings(max_examples=25, deadline=None)
@given(cls=st.sampled_from([Trajectory, Disturbance, WmrPlant, IafcController, Afc]),
       offsets=st.lists(st.sampled_from([0.0, 0.0, 0.0, 1e-18, -3e-6, 2e-3]), min_size=5, max_size=30),
       seed=st.integers(0, 2**32 - 1))
def test_the_fast_step_equals_the_class_path(cls, offsets, seed):
    """The usual call (the grid point after the last step) takes the per-instance step, any other
    the class's path: outputs, time and grid bit for bit the same as the class's path alone."""
    import random

    rng = random.Random(seed)
    fast, slow = make(cls), general_only(make(cls))
    n_in = len(cls.input_names)
    t, h = 0.0, 1e-3
    for off in offsets:
        inputs = [rng.uniform(-2.0, 2.0) for _ in range(n_in)] if n_in else None
        if cls is IafcController and inputs is not None:
            inputs[REFERENCE_OUTPUTS.index("v_r")] = 0.2   # a reference the controller accepts
        step_both(fast, slow, t + off, h, inputs)
        t = fast._time
    assert fast.__dict__.get("do_step") is fast._fast and fast._fast
    assert "do_step" not in slow.__dict__


def test_the_fast_step_is_dropped_when_the_state_changes():
    s = make(WmrPlant)
    s.set_real(s._in_vrs, [0.1, 0.2, 0.0, 0.0])
    assert s.do_step(0.0, 1e-3) and "do_step" in s.__dict__
    state = s._get_fmu_state()
    assert s.do_step(1e-3, 1e-3)
    s._set_fmu_state(state)                      # a restored state: a new grid, the class's path
    assert "do_step" not in s.__dict__ and s._fast is None
    assert s.do_step(1e-3, 1e-3) and "do_step" in s.__dict__
    s._fail("test")                              # failed: every step refused by the class's path
    assert "do_step" not in s.__dict__
    assert s.do_step(2e-3, 1e-3) is False
    assert "do_step" not in s.__dict__


def test_the_fast_step_logs_a_failing_step_as_the_class_path_does():
    class Failing(Trajectory):
        fail_at = 3

        def step_outputs(self, t, h, inputs):
            if round(t / h) == self.fail_at:
                raise ValueError("boom")
            return super().step_outputs(t, h, inputs)

        def fast_outputs(self):
            return self.step_outputs

    fast, slow = make(Failing), general_only(make(Failing))
    for s in (fast, slow):
        s.log_queue.clear()
        assert [s.do_step(k * 1e-3, 1e-3) for k in range(5)] == [True, True, True, False, True]
    assert "do_step" in fast.__dict__
    assert [m.msg for m in fast.log_queue] == [m.msg for m in slow.log_queue]
    assert len(fast.log_queue) == 1 and "step from t = 0.003 s failed: ValueError: boom" in fast.log_queue[0].msg


def test_the_fast_step_leaves_a_new_thread_to_the_thread_state_wrapper():
    """fmus/thread_states.py: the first call on each thread goes through the wrapper that keeps a
    native thread's state, also once the per-instance step is installed."""
    import _thread
    import threading

    from wmr_cosim.fmus import thread_states

    class Kept(Trajectory):
        pass

    marker, kept_on = _thread._local(), []

    def keep(m):
        kept_on.append(threading.get_ident())
        m.kept = True

    Kept.do_step = thread_states._wrap(Kept, "do_step", marker, keep=keep)
    Kept._thread_states_marker = marker
    s = make(Kept)
    results = [s.do_step(0.0, 1e-3), s.do_step(1e-3, 1e-3)]
    assert "do_step" in s.__dict__ and kept_on == [threading.get_ident()]
    other = threading.Thread(target=lambda: results.append(s.do_step(2e-3, 1e-3)))
    other.start()
    other.join()
    results.append(s.do_step(3e-3, 1e-3))
    assert results == [True] * 4 and len(kept_on) == 2 and kept_on[1] != kept_on[0]
    assert bits(s._time) == bits(4e-3)


def test_an_fmi3_block_keeps_its_own_do_step():
    from wmr_cosim.fmus.fmi3_base import fmi3_class

    cls = fmi3_class(Trajectory)
    s = cls(instance_name="unit")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    for k in range(3):
        s.do_step(k * 1e-3, 1e-3)
    assert "do_step" not in s.__dict__ and s._fast is False
