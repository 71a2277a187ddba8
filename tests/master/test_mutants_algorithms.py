"""The algorithms' bookkeeping, which the rows alone do not show (issue 30, mutation testing):

- the time inside FMU calls: which calls are timed (every call under Jacobi; under
  Gauss-Seidel one in ``TIMING_STRIDE`` per instance on long runs) and to which instance each
  interval is booked. The clock is replaced by a counter that advances by exactly 1 per
  reading, so every timed interval measures 1 and the figures are exact integers: no wall
  clock, nothing timed;
- a transfer call that returns a status worse than warning, or raises, stops the run naming
  the instance and the call (fmi2SetReal, fmi2DoStep, fmi2GetReal) under both algorithms; a
  warning does not stop it;
- the order the instances step in (the run summary lists them in that order);
- Jacobi tests its outputs for NaN/inf itself, and only calls the per-instance check when a
  value is not finite.
"""
from __future__ import annotations

import itertools
import textwrap
import time

import numpy as np
import pytest

from wmr_cosim.master import instance as instance_mod
from wmr_cosim.master.errors import SimulationError
from wmr_cosim.master.observers import finiteness, timing
from wmr_cosim.master.system import load_system

H = 0.01


def _two_blocks(algorithm: str, n_steps: int, dec2: int) -> str:
    return textwrap.dedent(f"""
        connections = ["b0.x -> b1.u"]
        [system]
        stop = {n_steps * H!r}
        step = {H!r}
        algorithm = "{algorithm}"
        [instances.b0]
        fmu = "{{fmus}}/MsTestDahlquist.fmu"
        parameters = {{ k = 1.0, x0 = 1.0, u = 0.0 }}
        [instances.b1]
        fmu = "{{fmus}}/MsTestDahlquist.fmu"
        decimation = {dec2}
        parameters = {{ k = 2.0, x0 = 0.0 }}
    """)


@pytest.fixture
def counting_clock(monkeypatch):
    """time.perf_counter replaced by a counter (1, 2, 3, ...); the algorithms and the execution
    bind it when the run starts. Returns the FmuTimer's (spent, calls) as the run ended."""
    ticks = itertools.count(1)
    monkeypatch.setattr(time, "perf_counter", lambda: float(next(ticks)))
    seen = {}
    original = timing.FmuTimer.finished

    def finished(self):
        seen["spent"], seen["calls"] = list(self.spent), list(self.calls)
        original(self)

    monkeypatch.setattr(timing.FmuTimer, "finished", finished)
    return seen


def _gs_timed(n_steps: int, dec: int, mask: int) -> int:
    """Gauss-Seidel's timed calls of an instance: its j-th call (k = j dec) when j & mask == mask."""
    return sum(1 for k in range(0, n_steps, dec) if (k // dec) & mask == mask)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("n_steps", [40, 600])   # 600 >= 64 * TIMING_STRIDE: Gauss-Seidel samples
def test_the_time_inside_fmu_calls_is_booked_per_instance(make_system, counting_clock, algorithm, n_steps):
    s = load_system(make_system(_two_blocks(algorithm, n_steps, 3)))
    s.run(out=False, progress=False)
    calls = [-(-n_steps // 1), -(-n_steps // 3)]   # each instance's doStep calls
    if algorithm == "jacobi":
        # every call timed: set, step and get, one clock interval each
        timed = calls
        spent = [3.0 * c for c in calls]
        stride = 1
    else:
        mask = timing.TIMING_STRIDE - 1 if n_steps >= 64 * timing.TIMING_STRIDE else 0
        timed = [_gs_timed(n_steps, 1, mask), _gs_timed(n_steps, 3, mask)]
        spent = [float(t) for t in timed]   # one interval around set, step and get
        stride = 1 if mask == 0 else timing.TIMING_STRIDE
    assert counting_clock["calls"] == timed
    assert counting_clock["spent"] == spent
    st = s.stats
    assert st.steps == n_steps and st.fmu_time_stride == stride
    want = {n: sp * c / t for n, sp, c, t in zip(("b0", "b1"), spent, calls, timed)}
    assert st.fmu_time_by_instance == pytest.approx(want, rel=1e-12)
    assert st.fmu_time == pytest.approx(sum(want.values()), rel=1e-12)


# -- a failing transfer call ------------------------------------------------------------

CHAIN = """
    connections = ["d.x -> g.u"]
    [system]
    stop = 1.0
    step = 0.1
    algorithm = "{algorithm}"
    [instances.d]
    fmu = "{fmus}/MsTestDahlquist.fmu"
    parameters = {{ k = 1.0, x0 = 2.0, u = 0.0 }}
    [instances.g]
    fmu = "{fmus}/MsTestGain.fmu"
    parameters = {{ k = 3.0 }}
"""
#: which of the adapter's calls to wrap: the setters, the getters or fmi2DoStep
CALLS = {"fmi2SetReal": "setters", "fmi2DoStep": "do_step", "fmi2GetReal": "getters"}


def _break(monkeypatch, name: str, which: str, after: list[int], outcome):
    """Make instance ``name``'s ``which`` call return ``outcome`` (a status) or raise it (an
    exception) once ``after[0]`` more calls have passed (counted from the first macro step)."""
    original_bind = instance_mod.InstanceAdapter.bind
    original_do_step = instance_mod.InstanceAdapter.do_step_function

    def wrap(fn):
        def call(*args):
            status = fn(*args)
            if after[0] is None:
                return status
            after[0] -= 1
            if after[0] >= 0:
                return status
            if isinstance(outcome, Exception):
                raise outcome
            return outcome
        return call

    def bind(self, inst, inputs, layout):
        original_bind(self, inst, inputs, layout)
        if self.name == name and which == "setters":
            self.setters[:] = [(i, b, s, wrap(fn), a) for i, b, s, fn, a in self.setters]
        if self.name == name and which == "getters":
            fn, a = self.getters[0]   # the first (one call per macro step)
            self.getters[0] = (wrap(fn), a)

    def do_step_function(self):
        fn = original_do_step(self)
        return wrap(fn) if self.name == name and which == "do_step" else fn

    monkeypatch.setattr(instance_mod.InstanceAdapter, "bind", bind)
    monkeypatch.setattr(instance_mod.InstanceAdapter, "do_step_function", do_step_function)


def _arm_at_first_step(monkeypatch, after: list[int], n: int):
    """Count calls only from the first macro step on (the initial exchange calls the setters
    and getters too): ``after`` is [None] until the algorithm's step function is made."""
    from wmr_cosim.master.execution import Execution

    original = Execution._loop

    def _loop(self, step):
        after[0] = n
        return original(self, step)

    monkeypatch.setattr(Execution, "_loop", _loop)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("call", list(CALLS))
@pytest.mark.parametrize("status, word", [(2, "discard"), (3, "error")])
def test_a_transfer_call_that_fails_stops_the_run_naming_it(make_system, monkeypatch, algorithm, call,
                                                            status, word):
    after = [None]
    _break(monkeypatch, "g", CALLS[call], after, status)
    _arm_at_first_step(monkeypatch, after, 4)   # the 5th call: the step from t = 0.4 s
    s = load_system(make_system(CHAIN.format(algorithm=algorithm, fmus="{fmus}")))
    where = "in the step from t = 0.4 s" if call == "fmi2DoStep" else "at t = 0.4 s"
    with pytest.raises(SimulationError, match=rf"instance 'g': {call} returned {word} {where}") as info:
        s.run(out=False, progress=False)
    assert info.value.instance == "g" and info.value.time == pytest.approx(0.4, abs=1e-12)
    assert s.stats.stopped_by == "error" and s.stats.steps == 4


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("call", list(CALLS))
def test_a_transfer_call_that_raises_stops_the_run_naming_it(make_system, monkeypatch, algorithm, call):
    after = [None]
    _break(monkeypatch, "g", CALLS[call], after, ValueError("broken on purpose"))
    _arm_at_first_step(monkeypatch, after, 2)
    s = load_system(make_system(CHAIN.format(algorithm=algorithm, fmus="{fmus}")))
    with pytest.raises(SimulationError, match=rf"instance 'g': {call} failed in the master with "
                                              r"ValueError: broken on purpose at t = 0\.2 s"):
        s.run(out=False, progress=False)
    assert s.stats.stopped_by == "error" and s.stats.steps == 2


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("call", list(CALLS))
def test_a_warning_does_not_stop_the_run(make_system, monkeypatch, algorithm, call):
    after = [None]
    _break(monkeypatch, "g", CALLS[call], after, 1)   # fmi2Warning from the 3rd call on
    _arm_at_first_step(monkeypatch, after, 2)
    s = load_system(make_system(CHAIN.format(algorithm=algorithm, fmus="{fmus}")))
    r = s.run(out=False, progress=False)
    assert s.stats.stopped_by is None and s.stats.steps == 10
    t = np.arange(11) * 0.1
    np.testing.assert_allclose(r["time"], t, atol=1e-12)
    np.testing.assert_allclose(r["d.x"], 2.0 * np.exp(-t), rtol=1e-12)


# -- the stepping order -------------------------------------------------------------------

ORDERED = """
    connections = ["a.x -> g1.u", "g1.y -> g2.u"]
    [system]
    stop = 0.3
    step = 0.1
    algorithm = "{algorithm}"
    sampling = "{sampling}"
    order = ["g1", "g2", "a"]
    [instances.g2]
    fmu = "{fmus}/MsTestGain.fmu"
    [instances.g1]
    fmu = "{fmus}/MsTestGain.fmu"
    [instances.a]
    fmu = "{fmus}/MsTestDahlquist.fmu"
    parameters = {{ u = 1.0 }}
"""


@pytest.mark.parametrize("algorithm, sampling, stepping", [
    # the file's order g2, g1, a; the execution order (given) g1, g2, a; alphabetical a, g1, g2
    ("gauss-seidel", "sampled", ["g1", "g2", "a"]),
    ("gauss-seidel", "newest", ["g1", "g2", "a"]),
    # Jacobi, sampled: by stage (g2 takes g1.y within the step: stage 1), then execution order
    ("jacobi", "sampled", ["g1", "a", "g2"]),
    # Jacobi, newest: one stage, the file's order
    ("jacobi", "newest", ["g2", "g1", "a"]),
])
def test_the_instances_step_in_the_algorithms_order(make_system, algorithm, sampling, stepping):
    s = load_system(make_system(ORDERED.format(algorithm=algorithm, sampling=sampling, fmus="{fmus}")))
    from wmr_cosim.master.algorithms import ALGORITHMS

    assert ALGORITHMS[algorithm]().order(s) == stepping
    s.run(out=False, progress=False)
    assert list(s.stats.fmu_time_by_instance) == stepping   # the run summary's order


def test_jacobi_checks_an_instance_only_when_its_outputs_are_not_finite(make_system, monkeypatch):
    checked = []
    original = finiteness.FinitenessWatch.check_instance

    def check_instance(self, adapter, when, vals=None):
        checked.append((adapter.name, round(when, 9)))
        return original(self, adapter, when, vals)

    monkeypatch.setattr(finiteness.FinitenessWatch, "check_instance", check_instance)
    s = load_system(make_system(CHAIN.format(algorithm="jacobi", fmus="{fmus}")))
    s.run(out=False, progress=False)
    # only the exchange after initialization checks (each instance once, at t0)
    assert checked == [("d", 0.0), ("g", 0.0)]


INTEGER_AND_REAL = """
    connections = ["c1.n -> c2.m", "c1.y -> d.u"]
    [system]
    stop = 0.5
    step = 0.1
    algorithm = "{algorithm}"
    [instances.c1]
    fmu = "{fmus}/MsTestCounter.fmu"
    parameters = {{ m = 5 }}
    [instances.c2]
    fmu = "{fmus}/MsTestCounter.fmu"
    [instances.d]
    fmu = "{fmus}/MsTestDahlquist.fmu"
    parameters = {{ k = 1.0, x0 = 0.0 }}
"""


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_integer_and_real_connections_both_take_the_values_held_at_tk(make_system, algorithm):
    # Two kinds held at t_k (an Integer and a Real connection): each macro step copies both.
    s = load_system(make_system(INTEGER_AND_REAL.format(algorithm=algorithm, fmus="{fmus}")))
    r = s.run(out=False, progress=False)
    k = np.arange(6)
    n1 = np.where(k == 0, 0, 5 + k)                       # c1.n = m + steps
    np.testing.assert_array_equal(r["c1.n"], n1)
    # c2 steps from t_k with m = c1.n(t_k): n = c1.n(t_{k-1}) + k
    np.testing.assert_array_equal(r["c2.n"], np.where(k == 0, 0, n1[np.maximum(k - 1, 0)] + k))
    y1 = np.where(k == 0, 0.0, 10.0)                      # c1.y = 2 m from the first step on
    np.testing.assert_array_equal(r["c1.y"], y1)
    # d.u = c1.y(t_k): 0 in the first step, 10 after; x follows the exact lag
    x = [0.0]
    for j in range(5):
        x.append(y1[j] + (x[-1] - y1[j]) * np.exp(-0.1))
    np.testing.assert_allclose(r["d.x"], x, rtol=1e-13, atol=1e-15)


SCATTERED = """
    connections = ["d1.x -> s.b", "d2.x -> s.a"]
    [system]
    stop = 0.5
    step = 0.1
    algorithm = "{algorithm}"
    sampling = "{sampling}"
    [instances.d1]
    fmu = "{fmus}/MsTestDahlquist.fmu"
    parameters = {{ k = 1.0, x0 = 1.0, u = 0.0 }}
    [instances.g]
    fmu = "{fmus}/MsTestGain.fmu"
    parameters = {{ u = 1.0 }}
    [instances.d2]
    fmu = "{fmus}/MsTestDahlquist.fmu"
    parameters = {{ k = 2.0, x0 = 3.0, u = 0.0 }}
    [instances.s]
    fmu = "{fmus}/MsTestSum.fmu"
"""


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("sampling", ["sampled", "newest"])
def test_inputs_from_scattered_positions_are_gathered(make_system, algorithm, sampling):
    # s's inputs come from d1.x and d2.x, apart in the global array (g.y between them) and in
    # the other order of s's value references: one fmi2SetReal of a gathered buffer.
    s = load_system(make_system(SCATTERED.format(algorithm=algorithm, sampling=sampling, fmus="{fmus}")))
    r = s.run(out=False, progress=False)
    t = np.arange(6) * 0.1
    x1, x2 = np.exp(-t), 3.0 * np.exp(-2.0 * t)
    np.testing.assert_allclose(r["d1.x"], x1, rtol=1e-13)
    # s steps from t_k with a = d2.x(t_k), b = d1.x(t_k) (both step before it or are held)
    want = np.concatenate([[0.0], x2[:-1] + 10.0 * x1[:-1]])
    if algorithm == "gauss-seidel" and sampling == "newest":   # the producers stepped already
        want = np.concatenate([[0.0], x2[1:] + 10.0 * x1[1:]])
    np.testing.assert_allclose(r["s.y"], want, rtol=1e-13)
