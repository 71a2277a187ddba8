"""The per-instance ``do_step`` (``base.fast_step``) by what it does, not by what it is (issue 30,
mutation testing of ``fmus/base.py``).

A built FMU's slave class has its ``do_step`` wrapped by fmus/thread_states.py (a wrapper whose
``__wrapped__`` is ``ComponentSlave.do_step``); the slaves here are built the same way, with a
wrapper that also writes down every call the class's path takes. So which calls the fast step
takes and which it hands to the class's path is seen in that list, and what it computes is
compared bit for bit with a slave that steps through the class's path only. No check compares
functions by identity: under mutmut ``ComponentSlave.do_step`` is a trampoline carrying a
``__wrapped__`` of its own, so an unwrapped slave class never gets a fast step there (which is
why tests/fmus/test_hot_path.py cannot join the ``fmus`` part), a wrapped one does.
Nothing is built; the slave classes are used directly.
"""
from __future__ import annotations

import _thread
import math
import random
import struct
import threading

import pytest
from pythonfmu.enums import Fmi2Status

from wmr_cosim.components.trajectories import REFERENCE_OUTPUTS, TrajectoryParams
from wmr_cosim.fmus.controller_fmu import Afc, IafcController
from wmr_cosim.fmus.disturbance_fmu import Disturbance
from wmr_cosim.fmus.plant_fmu import WmrPlant
from wmr_cosim.fmus.trajectory_fmu import Trajectory

H = 1e-3


def fmu_class(cls, marker=None):
    """``cls`` with its ``do_step`` wrapped as thread_states.install wraps it (``__wrapped__``
    the class's method; ``marker``: the thread-state marker, a thread's first call sets its
    ``kept``), the wrapper writing ``(t, h)`` of each call the class's path takes to ``calls``
    and the thread of each kept marker to ``kept_on``."""
    method = cls.do_step

    class Block(cls):
        calls: list = []
        kept_on: list = []

    def do_step(self, current_time, step_size):
        Block.calls.append((current_time, step_size))
        if marker is not None:
            try:
                marker.kept
            except AttributeError:
                Block.kept_on.append(threading.get_ident())
                marker.kept = True
        return method(self, current_time, step_size)

    do_step.__wrapped__ = method
    Block.do_step = do_step
    if marker is not None:
        Block._thread_states_marker = marker
    Block.__name__ = Block.__qualname__ = cls.__name__   # the state's model name
    Block.calls, Block.kept_on = [], []
    return Block


def make(cls, start_time=0.0, **params):
    s = cls(instance_name="unit")
    by_name = {v.name: v.value_reference for v in s.vars.values()}
    if params:
        s.set_real([by_name[n] for n in params], list(params.values()))
    s.setup_experiment(start_time)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


def class_path_only(s):
    """``s`` stepping through the class's path only (its fast step never installed)."""
    s._fast = False
    return s


def bits(values) -> list[bytes]:
    return [struct.pack("<d", v) for v in values]


def inputs_for(cls, rng):
    values = [rng.uniform(-2.0, 2.0) for _ in cls.input_names]
    if issubclass(cls, IafcController):
        values[REFERENCE_OUTPUTS.index("v_r")] = 0.2   # a reference the controller accepts
    return values


def step_alike(fast, slow, t, h, inputs):
    """Step both at (t, h) with ``inputs``; the same result, outputs, time and grid, bit for bit."""
    if inputs:
        fast.set_real(fast._in_vrs, list(inputs))
        slow.set_real(slow._in_vrs, list(inputs))
    ok = fast.do_step(t, h)
    assert ok is slow.do_step(t, h)
    assert bits(fast.get_real(fast._out_vrs)) == bits(slow.get_real(slow._out_vrs))
    assert bits([fast._time]) == bits([slow._time]) and fast._grid == slow._grid
    assert bits(fast._snap) == bits(slow._snap)
    return ok


@pytest.mark.parametrize("cls", [Trajectory, Disturbance, WmrPlant, IafcController, Afc])
def test_the_usual_call_takes_the_fast_step_every_other_the_class_path(cls):
    """The grid point after the last step with the grid's step takes the fast step; a time off
    that point (skipped ahead, a few ulps off, a real offset), another step size and the first
    call take the class's path; every result bit for bit the class path's."""
    Block = fmu_class(cls)
    fast, slow = make(Block), class_path_only(make(cls))
    rng = random.Random(7)
    want = []
    o, st = 10 * H, 2 * H          # the grid a new step size starts (from 10 ms)
    o2 = o + 2 * st                # and the one the old step size starts again
    # (time, step, taken by the class's path): the first call; the next grid points; a point
    # skipped ahead; 1 ulp off a point (snapped onto it); 3 us off (not snapped: the next
    # call at the grid point after it is the usual one again); two changes of the step
    plan = [(0.0, H, True), (H, H, False), (2 * H, H, False), (4 * H, H, True), (5 * H, H, False),
            (6 * H + 1e-18, H, True), (7 * H, H, False), (8 * H - 3e-6, H, True), (9 * H, H, False),
            (o, st, True), (o + st, st, False), (o2, H, True), (o2 + H, H, False), (o2 + 2 * H, H, False)]
    for t, h, general in plan:
        if general:
            want.append((t, h))
        assert step_alike(fast, slow, t, h, inputs_for(cls, rng)) is True
        assert Block.calls == want
    assert fast._fast and "do_step" in fast.__dict__
    assert fast.do_step.__name__ == fast.do_step.__qualname__ == "do_step"
    assert bits([fast._time]) == bits([o2 + 2 * H + H]) and fast._grid == (o2, H)


def test_a_non_finite_input_on_the_grid_is_refused_by_the_class_path():
    Block = fmu_class(WmrPlant)
    s = make(Block)
    s.set_real(s._in_vrs, [0.1, 0.2, 0.0, 0.0])
    assert s.do_step(0.0, H) and s.do_step(H, H)
    assert Block.calls == [(0.0, H)]
    s.log_queue.clear()
    s.set_real(s._in_vrs, [0.1, math.nan, 0.0, 0.0])
    assert s.do_step(2 * H, H) is False
    assert Block.calls == [(0.0, H), (2 * H, H)]
    assert [m.status for m in s.log_queue] == [Fmi2Status.error]
    assert s.log_queue[0].msg == "WmrPlant FMU (instance 'unit'): input tau_l must be finite, got nan N.m"
    s.set_real(s._in_vrs, [0.1, 0.2, 0.0, 0.0])
    assert s.do_step(2 * H, H) is True and Block.calls == [(0.0, H), (2 * H, H)]


def test_a_time_that_is_not_finite_is_refused_on_a_grid_that_overflows():
    """The grid point after 1e308 s with a step of 1e308 s is inf: a call there is refused."""
    Block = fmu_class(Disturbance)
    s = make(Block, start_time=1e308)
    assert s.do_step(1e308, 1e308) is True and s._time == math.inf and s._fast
    s.log_queue.clear()
    assert s.do_step(math.inf, 1e308) is False
    assert Block.calls == [(1e308, 1e308), (math.inf, 1e308)]
    assert s.log_queue[0].msg.endswith(": current communication point must be finite, got inf s")


def test_a_failing_fast_step_is_logged_as_the_class_path_logs_it():
    class Failing(Trajectory):
        def step_outputs(self, t, h, inputs):
            if round(t / h) == 3:
                raise ValueError("boom")
            return super().step_outputs(t, h, inputs)

        def fast_outputs(self):
            return self.step_outputs

    Block = fmu_class(Failing)
    fast, slow = make(Block), class_path_only(make(Failing))
    fast.log_queue.clear()
    slow.log_queue.clear()
    assert [step_alike(fast, slow, k * H, H, None) for k in range(6)] == [True, True, True, False, True, True]
    assert Block.calls == [(0.0, H)]
    for s in (fast, slow):
        assert [(m.status, m.msg) for m in s.log_queue] == [
            (Fmi2Status.error, "Failing FMU (instance 'unit'): step from t = 0.003 s failed: ValueError: boom")]


def test_a_new_threads_first_call_goes_to_the_thread_state_wrapper():
    marker = _thread._local()
    Block = fmu_class(Trajectory, marker)
    s = make(Block)
    results = [s.do_step(0.0, H), s.do_step(H, H)]
    other = threading.Thread(target=lambda: results.extend([s.do_step(2 * H, H), s.do_step(3 * H, H)]))
    other.start()
    other.join()
    results.append(s.do_step(4 * H, H))
    assert results == [True] * 5
    assert Block.calls == [(0.0, H), (2 * H, H)]
    assert len(Block.kept_on) == 2 and Block.kept_on[0] == threading.get_ident() != Block.kept_on[1]
    assert bits([s._time]) == bits([5 * H])
    assert bits(s.get_real(s._out_vrs)) == bits(TrajectoryParams().build()(5 * H))


def test_without_a_marker_every_thread_takes_the_fast_step():
    Block = fmu_class(Trajectory)
    s = make(Block)
    results = [s.do_step(0.0, H)]
    other = threading.Thread(target=lambda: results.append(s.do_step(H, H)))
    other.start()
    other.join()
    assert results == [True, True] and Block.calls == [(0.0, H)] and bits([s._time]) == bits([2 * H])


def test_a_state_from_before_the_first_step_restarts_on_the_class_path():
    Block = fmu_class(WmrPlant)
    fast, slow = make(Block), class_path_only(make(WmrPlant))
    state, slow_state = fast._get_fmu_state(), slow._get_fmu_state()
    rng = random.Random(3)
    for rerun in range(2):
        for k in range(4):
            step_alike(fast, slow, k * H, H, inputs_for(WmrPlant, rng))
        fast._set_fmu_state(state)
        slow._set_fmu_state(slow_state)
        assert "do_step" not in fast.__dict__ and fast._fast is None
    assert Block.calls == [(0.0, H), (0.0, H)]
    step_alike(fast, slow, 0.0, H, inputs_for(WmrPlant, rng))
    step_alike(fast, slow, H, H, inputs_for(WmrPlant, rng))
    assert Block.calls == [(0.0, H), (0.0, H), (0.0, H)] and fast._fast


def test_a_restored_state_of_other_parameters_steps_with_them():
    """A state of an instance with another radius rebuilds the component: the fast step after
    it computes with the new one."""
    Block = fmu_class(Trajectory)
    s, other = make(Block), make(Block, radius=2.5)
    for k in range(3):
        assert s.do_step(k * H, H) and other.do_step(k * H, H)
    s._set_fmu_state(other._get_fmu_state())
    for k in range(3, 6):
        assert s.do_step(k * H, H) and other.do_step(k * H, H)
        assert bits(s.get_real(s._out_vrs)) == bits(other.get_real(other._out_vrs))
    assert Block.calls == [(0.0, H), (0.0, H), (3 * H, H)]
    assert bits(s.get_real(s._out_vrs)) == bits(TrajectoryParams(radius=2.5).build()(6 * H))


def test_a_failed_slave_drops_its_fast_step_and_refuses():
    Block = fmu_class(Trajectory)
    s = make(Block)
    assert s.do_step(0.0, H) and "do_step" in s.__dict__
    s._fail("test")
    assert "do_step" not in s.__dict__ and s._fast is None
    s.log_queue.clear()
    assert s.do_step(H, H) is False and Block.calls == [(0.0, H), (H, H)]
    assert s.log_queue[0].msg == "Trajectory FMU (instance 'unit'): cannot step: test"


def test_a_class_with_its_own_do_step_keeps_it():
    class Own(Trajectory):
        seen: list = []

        def do_step(self, current_time, step_size):
            Own.seen.append(current_time)
            return super().do_step(current_time, step_size)

    s = make(Own)
    assert [s.do_step(k * H, H) for k in range(3)] == [True] * 3
    assert Own.seen == [0.0, H, 2 * H] and "do_step" not in s.__dict__ and s._fast is False


def test_an_instance_step_in_front_is_not_replaced():
    """A block's own instance-level step (as the controllers' first step is) stays in front
    while it is there: every call goes through it and the class's path."""
    class Front(Trajectory):
        def exit_initialization_mode(self):
            super().exit_initialization_mode()
            self.front = []
            self.do_step = self._front_step

        def _front_step(self, current_time, step_size):
            self.front.append(current_time)
            return type(self).do_step(self, current_time, step_size)

    Block = fmu_class(Front)
    s = make(Block)
    assert [s.do_step(k * H, H) for k in range(3)] == [True] * 3
    assert s.front == [0.0, H, 2 * H] and Block.calls == [(0.0, H), (H, H), (2 * H, H)]
    assert s._fast is None
