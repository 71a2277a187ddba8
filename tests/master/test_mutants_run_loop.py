"""The execution's loop and what a failed run says (issue 30, mutation testing), beside
test_mutants_execution's termination paths:

- the loop's figures under a counting clock (every reading advances it by 1): set-up, finish,
  block work and loop time are exact counts, also of a run ended by a failure;
- the rows over several blocks of 512 steps (the CSV equals the results; a NaN on either side
  of a block's end is found at its row);
- Ctrl-C: the first stops between two steps, the second at once, a NaN before it is the
  better report; off the main thread SIGINT is left alone;
- a session keeps the instances of a completed run only;
- what a failure's message quotes (the FMU's last message; none before the instance is set
  up; a NaN produced in the failing step instead of the failure).
"""
from __future__ import annotations

import numpy as np
import pytest

from wmr_cosim.master import instance as instance_mod
from wmr_cosim.master.adapters import StopRun
from wmr_cosim.master.errors import SimulationError
from wmr_cosim.master.system import load_system

from .test_mutants_algorithms import _arm_at_first_step, _break, counting_clock  # noqa: F401 (a fixture)
from .test_mutants_execution import _chain


# -- the loop's figures, blocks and Ctrl-C -------------------------------------------------

def _long_chain(make_system, n_steps: int, out: str | None = None):
    from .test_mutants_algorithms import _two_blocks

    text = _two_blocks("gauss-seidel", n_steps, 3)
    if out:
        text = text.replace("[system]", f'[system]\noutput = "{out}"')
    return load_system(make_system(text))


def test_the_loops_figures_under_a_counting_clock(make_system, counting_clock):
    # Every clock reading advances it by 1: set-up, finish and each block's work are one
    # interval each; the loop is every reading from its start to its end.
    from wmr_cosim.master.observers.timing import TIMING_STRIDE

    n = 1100   # two full blocks of 512 steps and a partial one
    s = _long_chain(make_system, n)
    s.run(out=False, progress=False)
    st = s.stats
    timed = sum(counting_clock["calls"])   # Gauss-Seidel: two readings per timed call
    assert counting_clock["calls"] == [n // TIMING_STRIDE, -(-n // 3) // TIMING_STRIDE]
    assert (st.setup_time, st.finish_time, st.record_time) == (1.0, 1.0, 2.0)
    # the readings after wall0's: two per timed call, two per block, the end
    assert st.loop_time == 2 * timed + 2 * 2 + 1
    assert (st.steps, st.n_steps, st.step, st.t_end) == (n, n, 0.01, pytest.approx(n * 0.01, abs=1e-9))


def test_a_failed_runs_loop_time_is_measured_to_the_failure(make_system, monkeypatch, counting_clock):
    after = [None]
    _break(monkeypatch, "g", "do_step", after, 3)
    _arm_at_first_step(monkeypatch, after, 4)
    s = _chain(make_system, "gauss-seidel")
    with pytest.raises(SimulationError):
        s.run(out=False, progress=False)
    # the readings after wall0's: 4 steps of 2 timed calls (2 each), d at k = 4 (2), the start
    # of g's failed call (1), and the one in _finish that measures a loop ended by a failure
    assert s.stats.loop_time == 4 * 2 * 2 + 2 + 1 + 1
    assert s.stats.setup_time == 1.0 and s.stats.steps == 4


def test_set_up_figures_after_a_failure_in_set_up(make_system, monkeypatch):
    _break(monkeypatch, "g", "getters", [0], 3)
    s = _chain(make_system, "jacobi")
    with pytest.raises(SimulationError):
        s.run(out=False, progress=False)
    st = s.stats
    assert (st.steps, st.n_steps, st.step, st.t_end, st.loop_time) == (0, 10, 0.1, 0.0, 0.0)


def test_the_csv_over_several_blocks_equals_the_results(make_system, tmp_path):
    from wmr_cosim.master.results import read_results

    n = 1100
    s = _long_chain(make_system, n, out="r.csv")
    r = s.run(progress=False)
    got = read_results(s.stats.results_path)
    assert len(got) == n + 1 == len(r)
    for name in ("time", "b0.x", "b1.x"):
        np.testing.assert_allclose(got[name], r[name], rtol=1e-15, atol=0)
    np.testing.assert_allclose(r["b0.x"], np.exp(-r["time"]), rtol=1e-12)


NAN_AT = """
    [system]
    stop = {stop}
    step = 0.001
    [instances.f]
    fmu = "{fmus}/MsTestFaulty.fmu"
    parameters = {{ mode = 1, t_fail = {t_fail} }}
"""


@pytest.mark.parametrize("bad_row", [512, 513, 514, 1024, 1025, 1100])
def test_a_nan_right_after_a_block_is_found(make_system, bad_row):
    # The rows are checked for NaN a block (512 steps) at a time: the first bad row is found
    # whichever side of a block's end it falls on, and the last partial block is checked too.
    s = load_system(make_system(NAN_AT.format(stop=1.1, t_fail=bad_row * 0.001, fmus="{fmus}")))
    with pytest.raises(SimulationError, match=rf"instance 'f'.* nan at t = {bad_row * 0.001:g} s"):
        s.run(out=False, progress=False)
    assert s.stats.steps == bad_row - 1 and s.stats.stopped_by == "error"


def _interrupt_at(monkeypatch, name: str, call: int, times: int):
    """Instance ``name``'s doStep number ``call`` (from 1) raises SIGINT ``times`` times first."""
    import signal

    original = instance_mod.InstanceAdapter.do_step_function
    count = [0]

    def do_step_function(self):
        fn = original(self)
        if self.name != name:
            return fn

        def do_step(*args):
            count[0] += 1
            if count[0] == call:
                for _ in range(times):
                    signal.raise_signal(signal.SIGINT)
            return fn(*args)
        return do_step

    monkeypatch.setattr(instance_mod.InstanceAdapter, "do_step_function", do_step_function)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_first_ctrl_c_stops_between_two_steps(make_system, monkeypatch, algorithm):
    import signal

    before = signal.getsignal(signal.SIGINT)
    _interrupt_at(monkeypatch, "g", 5, 1)
    s = _chain(make_system, algorithm)
    with pytest.raises(KeyboardInterrupt):
        s.run(out=False, progress=False)
    # the step in progress (k = 4) completed and was recorded
    assert s.stats.stopped_by == "interrupt" and s.stats.steps == 5
    assert signal.getsignal(signal.SIGINT) is before


def test_a_second_ctrl_c_interrupts_at_once(make_system, monkeypatch):
    import signal

    before = signal.getsignal(signal.SIGINT)
    _interrupt_at(monkeypatch, "g", 5, 2)
    s = _chain(make_system, "gauss-seidel")
    with pytest.raises(KeyboardInterrupt):
        s.run(out=False, progress=False)
    assert s.stats.stopped_by == "interrupt" and s.stats.steps == 4
    assert signal.getsignal(signal.SIGINT) is before


def test_a_nan_before_the_interrupt_is_the_report(make_system, monkeypatch):
    text = NAN_AT.format(stop=0.05, t_fail=0.01, fmus="{fmus}").replace("step = 0.001", "step = 0.001\n    algorithm = \"gauss-seidel\"")
    _interrupt_at(monkeypatch, "f", 30, 1)
    s = load_system(make_system(text))
    with pytest.raises(SimulationError, match=r"instance 'f'.* nan at t = 0\.01 s"):
        s.run(out=False, progress=False)
    assert s.stats.stopped_by == "error" and s.stats.steps == 9


def test_a_run_outside_the_main_thread_leaves_sigint_alone(make_system, monkeypatch):
    import signal
    import threading

    before = signal.getsignal(signal.SIGINT)
    seen = []
    original = signal.signal

    def spy(sig, handler):
        seen.append(sig)
        return original(sig, handler)

    monkeypatch.setattr(signal, "signal", spy)
    s = _chain(make_system, "gauss-seidel")
    out = {}
    th = threading.Thread(target=lambda: out.setdefault("r", s.run(out=False, progress=False)))
    th.start()
    th.join(120)
    assert len(out["r"]) == 11 and s.stats.stopped_by is None
    assert seen == [] and signal.getsignal(signal.SIGINT) is before
    s.run(out=False, progress=False)   # in the main thread: caught, then given back
    assert seen == [signal.SIGINT, signal.SIGINT] and signal.getsignal(signal.SIGINT) is before


def test_a_session_keeps_the_instances_of_a_completed_run_only(make_system, monkeypatch):
    from wmr_cosim.master.session import Session

    s = _chain(make_system, "gauss-seidel")
    with Session() as session:
        s.run(out=False, progress=False, session=session)
        assert sorted(k[0] for k, v in session._pool.items() if v) == ["d", "g"]
        after = [None]
        _break(monkeypatch, "g", "do_step", after, 3)
        _arm_at_first_step(monkeypatch, after, 4)
        with pytest.raises(SimulationError):
            s.run(out=False, progress=False, session=session)
        assert not any(session._pool.values())


# -- what a failure's message quotes ---------------------------------------------------------

def test_a_nan_produced_in_the_failing_step_is_the_report(make_system, monkeypatch):
    # f's output turns NaN in the step from 0.4 s, and g fails in the same macro step: the
    # NaN (not yet in a recorded row) explains the failure and is what the message says.
    after = [None]
    _break(monkeypatch, "g", "do_step", after, 3)
    _arm_at_first_step(monkeypatch, after, 4)
    p = make_system("""
        connections = ["f.y -> g.u"]
        [system]
        stop = 1.0
        step = 0.1
        [instances.f]
        fmu = "{fmus}/MsTestFaulty.fmu"
        parameters = { mode = 1, t_fail = 0.5 }
        [instances.g]
        fmu = "{fmus}/MsTestGain.fmu"
    """)
    s = load_system(p)
    with pytest.raises(SimulationError, match=r"instance 'f'.* nan at t = 0\.5 s") as info:
        s.run(out=False, progress=False)
    assert info.value.instance == "f" and s.stats.stopped_by == "error"


def _last_words(monkeypatch, text: str):
    monkeypatch.setattr(instance_mod.InstanceAdapter, "last_log", lambda self: text if self.name == "g" else "")


@pytest.mark.parametrize("outcome, what", [
    (3, r"fmi2DoStep returned error in the step from t = 0\.2 s"),
    (ValueError("broken"), r"fmi2DoStep failed in the master with ValueError: broken at t = 0\.2 s: .*"),
    (StopRun("stopped at t = 0.2 s"), r"stopped at t = 0\.2 s"),
])
def test_a_failure_quotes_the_fmus_last_message(make_system, monkeypatch, outcome, what):
    _last_words(monkeypatch, "the FMU's last words")
    after = [None]
    _break(monkeypatch, "g", "do_step", after, outcome)
    _arm_at_first_step(monkeypatch, after, 2)
    with pytest.raises(SimulationError, match=rf"instance 'g': {what} \(the FMU's last words\); "):
        _chain(make_system, "gauss-seidel").run(out=False, progress=False)


def test_a_failure_before_the_instance_is_set_up_quotes_nothing(make_system, monkeypatch):
    # setupExperiment fails: the instance has no adapter in the run yet, so no FMU log to quote
    from fmpy.fmi1 import FMICallException

    _last_words(monkeypatch, "must not be quoted")

    def setup(self, inst, current, t_start, t_stop):
        current[1] = "fmi2SetupExperiment"
        if self.name == "g":
            raise FMICallException("fmi2SetupExperiment", 3)
        self.initialized = True

    monkeypatch.setattr(instance_mod.InstanceAdapter, "setup", setup)
    with pytest.raises(SimulationError, match=r"instance 'g': fmi2SetupExperiment returned error at "
                                              r"t = 0 s; the run stopped") as info:
        _chain(make_system, "gauss-seidel").run(out=False, progress=False)
    assert info.value.instance == "g"


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_run_without_ctrl_c_is_not_interrupted(make_system, algorithm):
    # (a KeyboardInterrupt out of a test stops the whole pytest session instead of failing it)
    s = _chain(make_system, algorithm)
    try:
        r = s.run(out=False, progress=False)
    except KeyboardInterrupt:
        pytest.fail("the run was interrupted without a Ctrl-C")
    assert len(r) == 11 and s.stats.stopped_by is None
