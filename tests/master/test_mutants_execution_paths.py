"""The execution's paths that the fast master tests do not take (issue 30, mutation testing of
``master/execution.py``): each test pins one rule of :class:`~wmr_cosim.master.execution.Execution`
with explicit values, on the small test FMUs of ``tests/master/fmus_src``, in well under a second:

- a paced run (``realtime=``): its CSV rows are formatted by the writer process, an unpaced
  short run's in the run's own process; the pacing options given are those the run uses; a bad
  option fails before any file exists, and an unpaced run never reads the real-time options;
- the block of steps after which the rows are handed on: 512 steps unpaced, about 10 ms of
  simulated time (1 to 512 steps) paced, so the block work fits a step's slack;
- a CSV run that fails says where its rows are (the ``.partial.csv``);
- ``debug=True`` prints the FMUs' log messages, ``debug=False`` does not;
- a start time other than 0: the rows' times, and setupExperiment's start and stop time;
- an Integer output recorded from the row at t0 on;
- a failed instantiation names the system file;
- a huge finite output (1e200, whose square overflows) is no fault and prints no warning.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from wmr_cosim.master import execution as execution_mod
from wmr_cosim.master.errors import SimulationError, UserError
from wmr_cosim.master.execution import Execution
from wmr_cosim.master.results import CsvRecorder
from wmr_cosim.master.stats import RunStats
from wmr_cosim.master.system import load_system

#: d.x = x0 exp(-t) feeds the gain g (y = k u, n counts g's steps); h = 0.1 s, 10 steps
CHAIN = """
    connections = ["d.x -> g.u"]
    [system]
    stop = 1.0
    step = 0.1
    {extra}
    [instances.d]
    fmu = "{fmus}/MsTestDahlquist.fmu"
    parameters = {{ k = 1.0, x0 = 2.0, u = 0.0 }}
    {d_record}
    [instances.g]
    fmu = "{fmus}/MsTestGain.fmu"
    parameters = {{ k = {gain} }}
    {record}
"""
#: pacing that changes nothing in the process: no real-time priority, the collector left alone
QUIET = {"priority": 0, "gc": False, "spin": 0.0}


def _chain(make_system, extra: str = "", gain: float = 3.0, record: str = "", d_record: str = ""):
    return load_system(make_system(CHAIN.format(extra=extra, gain=gain, record=record, d_record=d_record,
                                                fmus="{fmus}")))


def _recorders(monkeypatch) -> list[bool]:
    """The ``background`` of every CsvRecorder the execution makes, in order."""
    seen: list[bool] = []

    class Spy(CsvRecorder):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            seen.append(self.background)

    monkeypatch.setattr(execution_mod, "CsvRecorder", Spy)
    return seen


# -- paced runs ---------------------------------------------------------------------------

def test_a_paced_runs_rows_are_formatted_by_the_writer_process(make_system, tmp_path, monkeypatch):
    seen = _recorders(monkeypatch)
    s = _chain(make_system)
    r = s.run(out=tmp_path / "paced.csv", realtime=100.0, pacing=QUIET, progress=False)
    # 11 rows of 3 columns: far below the size from which an unpaced run uses the writer
    assert seen == [True]
    assert len(r) == 11 and s.stats.steps == 10
    assert (tmp_path / "paced.csv").read_text().count("\n") == 12   # the header and 11 rows


def test_an_unpaced_short_run_formats_its_rows_itself(make_system, tmp_path, monkeypatch):
    seen = _recorders(monkeypatch)
    _chain(make_system).run(out=tmp_path / "plain.csv", progress=False)
    assert seen == [False]


def test_a_paced_run_uses_the_pacing_options_it_was_given(make_system, monkeypatch):
    for var in ("WMR_COSIM_RT_PRIORITY", "WMR_COSIM_RT_CPU", "WMR_COSIM_RT_SPIN", "WMR_COSIM_RT_GC"):
        monkeypatch.delenv(var, raising=False)
    s = _chain(make_system)
    s.run(out=False, realtime=100.0, pacing=QUIET, progress=False)
    # the defaults would be a spin of 2.5e-4 s, priority 10 and a frozen collector
    assert s.stats.pacing["spin"] == 0.0
    assert s.stats.pacing["scheduling"]["priority"] in (0, None)
    assert s.stats.pacing["gc"] is None or not s.stats.pacing["gc"].get("frozen", False)


def test_a_bad_pacing_option_fails_before_any_file_exists(make_system, tmp_path):
    s = _chain(make_system)
    out = tmp_path / "results"
    with pytest.raises(UserError, match=r"^pacing: unknown option\(s\) bogus \(known: spin, priority, cpu, gc\)$"):
        s.run(out=out / "r.csv", realtime=1.0, pacing={"bogus": 1}, progress=False)
    assert not out.exists(), "neither the CSV nor its .partial.csv (nor their folder) is made"


def test_an_unpaced_run_does_not_read_the_real_time_options(make_system, monkeypatch):
    # WMR_COSIM_RT_* configure paced runs only: a value a paced run would refuse is no error here
    monkeypatch.setenv("WMR_COSIM_RT_PRIORITY", "high")
    s = _chain(make_system)
    r = s.run(out=False, progress=False)
    assert len(r) == 11 and s.stats.stopped_by is None
    with pytest.raises(UserError, match=r"^\$WMR_COSIM_RT_PRIORITY='high': not a valid value"):
        s.run(out=False, realtime=100.0, progress=False)


@pytest.mark.parametrize("step, realtime, block", [
    (0.1, None, 512),      # unpaced: 512 steps whatever the step
    (1e-5, None, 512),
    (0.001, 1.0, 10),      # paced: 10 ms of simulated time ...
    (0.0005, 2.0, 20),
    (1e-5, 1.0, 512),      # ... at most 512 steps
    (0.1, 1.0, 1),         # ... at least one
])
def test_the_block_of_steps_after_which_rows_are_handed_on(make_system, step, realtime, block):
    system = _chain(make_system).with_times(step=step)
    ex = Execution(system, RunStats(realtime_factor=realtime), None, realtime, False, False, None,
                   pacing=QUIET)
    assert ex.block_steps == block


# -- what a run says and records ------------------------------------------------------------

def test_a_csv_run_that_fails_says_its_rows_are_in_the_partial_csv(make_system, tmp_path):
    s = load_system(make_system("""
        [system]
        stop = 1.0
        step = 0.1
        [instances.f]
        fmu = "{fmus}/MsTestFaulty.fmu"
        parameters = { mode = 3, t_fail = 0.5 }
    """))
    with pytest.raises(SimulationError, match=r"instance 'f': fmi2DoStep returned discard in the step from t = 0\.4 s"):
        s.run(out=tmp_path / "r.csv", progress=False)
    partial = tmp_path / "r.partial.csv"
    assert s.stats.results_path == partial and s.stats.to_dict()["results"] == str(partial)
    assert partial.read_text().count("\n") == 1 + 5   # the header, t = 0 .. 0.4 s
    assert not (tmp_path / "r.csv").exists()


@pytest.mark.parametrize("debug", [True, False])
def test_debug_prints_the_fmus_log_messages(make_system, capsys, debug):
    s = load_system(make_system("""
        [system]
        stop = 1.0
        step = 0.1
        [instances.f]
        fmu = "{fmus}/MsTestFaulty.fmu"
        parameters = { mode = 4, t_fail = 0.3 }
    """))
    with pytest.raises(SimulationError, match="deliberate failure in MsTestFaulty"):
        s.run(out=False, progress=False, debug=debug)
    err = capsys.readouterr().err
    # pythonfmu reports the exception as a fatal error through the logger
    lines = [line for line in err.splitlines() if line.startswith("[FATAL] f: ")]
    if debug:
        assert len(lines) == 1 and "RuntimeError('deliberate failure in MsTestFaulty')" in lines[0]
    else:
        assert lines == [] and "deliberate" not in err


def test_a_start_time_moves_every_row_and_the_experiment(make_system, monkeypatch):
    from fmpy.fmi2 import FMU2Slave

    calls = []
    original = FMU2Slave.setupExperiment

    def setup(self, *args, **kwargs):
        calls.append((self.instanceName, kwargs.get("startTime"), kwargs.get("stopTime")))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(FMU2Slave, "setupExperiment", setup)
    s = _chain(make_system)
    r = s.run(out=False, progress=False, start_time=0.5, stop_time=1.5)
    t = 0.5 + 0.1 * np.arange(11)
    np.testing.assert_allclose(r["time"], t, rtol=0, atol=1e-12)
    # d.x = 2 exp(-(t - t0)): the Dahlquist block starts from x0 at the start time
    np.testing.assert_allclose(r["d.x"], 2.0 * np.exp(-(t - 0.5)), rtol=1e-12)
    assert sorted(calls) == [("d", 0.5, pytest.approx(1.5, abs=1e-12)),
                             ("g", 0.5, pytest.approx(1.5, abs=1e-12))]


def test_an_integer_output_is_recorded_from_the_row_at_t0(make_system):
    s = _chain(make_system, record='record = ["n", "y"]')
    r = s.run(out=False, progress=False)
    # n counts g's steps: 0 at t0, k after k steps
    assert r["g.n"].tolist() == list(range(11))
    np.testing.assert_allclose(r["g.y"][0], 3.0 * 2.0, rtol=1e-12)


def test_a_failed_instantiation_names_the_system_file(make_system, monkeypatch):
    from fmpy.fmi2 import FMU2Slave

    def refuse(self, *args, **kwargs):
        raise RuntimeError("no licence")

    monkeypatch.setattr(FMU2Slave, "instantiate", refuse)
    s = _chain(make_system)
    with pytest.raises(SimulationError) as info:
        s.run(out=False, progress=False)
    assert str(info.value).startswith(f"{s.path}: instance 'd': MsTestDahlquist.fmu failed to "
                                      f"instantiate (no licence)")


def test_a_huge_finite_output_is_no_fault_and_prints_no_warning(make_system):
    # g.y = 1e200 d.x: its square overflows in the per-step finiteness test (d.x, exchanged, is
    # not recorded, so the rows alone are not checked), which must neither fail the run nor warn
    s = _chain(make_system, gain=1e200, record='record = ["y"]', d_record="record = []")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = s.run(out=False, progress=False)
    assert s.stats.stopped_by is None and s.stats.steps == 10 and r.dtype.names == ("time", "g.y")
    t = 0.1 * np.arange(11)
    # g takes d.x held at t_k (d.x does not feed through): 1e200 times d.x of the row before
    np.testing.assert_allclose(r["g.y"][1:], 1e200 * 2.0 * np.exp(-t[:-1]), rtol=1e-12)


def test_a_session_keeps_no_instance_of_a_run_whose_set_up_failed(make_system, monkeypatch):
    # g fails to instantiate after d was set up: the run never started, so d is freed, not kept
    from fmpy.fmi2 import FMU2Slave

    from wmr_cosim.master.session import Session

    original = FMU2Slave.instantiate

    def instantiate(self, *args, **kwargs):
        if self.instanceName == "g":
            raise RuntimeError("no licence")
        return original(self, *args, **kwargs)

    s = _chain(make_system)
    with Session() as session:
        monkeypatch.setattr(FMU2Slave, "instantiate", instantiate)
        with pytest.raises(SimulationError, match=r"instance 'g': MsTestGain\.fmu failed to instantiate"):
            s.run(out=False, progress=False, session=session)
        assert s.stats.stopped_by is None and s.stats.steps == 0
        assert not any(session._pool.values())
        monkeypatch.setattr(FMU2Slave, "instantiate", original)
        r = s.run(out=False, progress=False, session=session)   # the session still works
        assert len(r) == 11
        assert sorted(k[0] for k, v in session._pool.items() if v) == ["d", "g"]
