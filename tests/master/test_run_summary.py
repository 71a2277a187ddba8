"""The machine-readable run summary (`wmr-cosim run --summary FILE.json`, RunStats.to_dict) and
the figures of a paced run (lateness percentiles, overruns, scheduling, collector)."""
from __future__ import annotations

import gc
import json
import os
import time

import pytest

from wmr_cosim.cli import main
from wmr_cosim.master.errors import UserError
from wmr_cosim.master.observers import pacing
from wmr_cosim.master.stats import SUMMARY_FORMAT, SUMMARY_VERSION, RunStats
from wmr_cosim.master.system import load_system

FIGURES = {"p50", "p99", "p99.9", "max", "mean", "n"}


def _summary(path):
    return json.loads(path.read_text())


def test_summary_of_an_unpaced_run(mass_spring, tmp_path, capsys):
    p = mass_spring(stop=1.0, step=0.01)
    out, js = tmp_path / "r.csv", tmp_path / "s" / "run.json"
    assert main(["run", str(p), "--out", str(out), "--summary", str(js)]) == 0
    assert f"summary: {js}" in capsys.readouterr().err
    s = _summary(js)
    assert s["format"] == SUMMARY_FORMAT and s["version"] == SUMMARY_VERSION
    assert s["ended"] == "completed" and s["error"] is None
    assert s["system"] == str(p) and s["results"] == str(out)
    assert s["steps"] == s["steps_requested"] == 100 and s["step"] == 0.01 and s["t_end"] == pytest.approx(1.0)
    assert set(s["times"]) == {"setup", "loop", "finish", "fmu", "overhead", "block_work", "pacing_wait", "gc"}
    assert s["times"]["pacing_wait"] == 0.0 and s["times"]["loop"] > 0
    assert s["wall_time"] == pytest.approx(s["times"]["setup"] + s["times"]["loop"] + s["times"]["finish"])
    assert s["realtime_ratio"] > 0 and s["realtime_factor"] is None
    assert s["overhead_per_step"] >= 0 and 0 <= s["overhead_fraction"] <= 1
    assert set(s["fmu_time_by_instance"]) == {"mass", "spring"}
    assert s["pacing"] is None and s["links"] == {}


def test_summary_of_a_paced_run(mass_spring, tmp_path, capsys):
    p = mass_spring(stop=0.5, step=0.005)
    js = tmp_path / "paced.json"
    enabled = gc.isenabled()
    assert main(["run", str(p), "--out", str(tmp_path / "p.csv"), "--realtime", "4", "--summary", str(js)]) == 0
    err = capsys.readouterr().err
    s = _summary(js)
    pc = s["pacing"]
    assert s["ended"] == "completed" and s["realtime_factor"] == 4.0
    assert pc["period"] == pytest.approx(0.005 / 4) and pc["releases"] == s["steps"] == 100
    assert pc["overrun_threshold"] == pacing.OVERRUN_THRESHOLD
    assert pc["overruns_per_10000"] == pytest.approx(1e4 * pc["overruns"] / 100)
    for key in ("lateness", "busy", "sleep_overshoot"):
        f = pc[key]
        assert set(f) == FIGURES
        assert 0 <= f["p50"] <= f["p99"] <= f["p99.9"] <= f["max"]
    assert pc["lateness"]["n"] == pc["busy"]["n"] == 100
    assert s["times"]["pacing_wait"] == pc["wait"] > 0
    sched = pc["scheduling"]
    assert sched["policy"] in ("SCHED_FIFO", "normal") and isinstance(sched["notes"], list)
    assert pc["gc"]["frozen"] is True and pc["gc"]["collections"] >= 1
    # Everything the pacer changed is undone.
    assert gc.isenabled() == enabled and gc.get_freeze_count() == 0
    if hasattr(os, "sched_getscheduler"):
        assert os.sched_getscheduler(0) == os.SCHED_OTHER
    # The human summary gives the same figures.
    assert "real-time pacing x4" in err and "lateness p50" in err and "per 10,000 steps" in err


def test_summary_when_the_run_fails(make_system, tmp_path, capsys):
    p = make_system('[system]\nstop = 2.0\nstep = 0.1\n[instances.f]\nfmu = "{fmus}/MsTestFaulty.fmu"\n'
                    'parameters = { mode = 1, t_fail = 1.0 }\n')
    js = tmp_path / "failed.json"
    assert main(["run", str(p), "--out", str(tmp_path / "f.csv"), "--summary", str(js)]) == 2
    capsys.readouterr()
    s = _summary(js)
    assert s["ended"] == "error" and "output is nan at t = 1 s" in s["error"]
    assert s["steps"] == 9 and s["steps_requested"] == 20


def test_summary_of_an_interrupted_run_says_so():
    st = RunStats(steps=5, n_steps=10, step=0.1, stopped_by="interrupt")
    assert st.to_dict()["ended"] == "interrupted"
    assert RunStats(steps=5, n_steps=10).to_dict()["ended"] == "incomplete"
    assert RunStats(steps=10, n_steps=10).to_dict(error="boom")["ended"] == "error"
    # strict JSON: no NaN or inf
    d = RunStats().to_dict()
    assert d["realtime_ratio"] is None and d["overhead_per_step"] is None
    json.dumps(d, allow_nan=False)


def test_pacing_options_from_the_environment():
    o = pacing.PacingOptions.from_env({"WMR_COSIM_RT_PRIORITY": "0", "WMR_COSIM_RT_CPU": "1",
                                       "WMR_COSIM_RT_SPIN": "0.0005", "WMR_COSIM_RT_GC": "off"})
    assert (o.priority, o.cpu, o.spin, o.gc) == (0, 1, 0.0005, False)
    assert pacing.PacingOptions.from_env({}) == pacing.PacingOptions()
    for var, bad in (("WMR_COSIM_RT_PRIORITY", "high"), ("WMR_COSIM_RT_PRIORITY", "200"),
                     ("WMR_COSIM_RT_SPIN", "-1"), ("WMR_COSIM_RT_GC", "maybe")):
        with pytest.raises(UserError, match="WMR_COSIM_RT_"):
            pacing.PacingOptions.from_env({var: bad})
    with pytest.raises(UserError, match="unknown option"):
        pacing.PacingOptions.resolve({"speed": 1})


def test_a_refused_priority_is_said_in_the_summary(mass_spring, monkeypatch):
    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse, raising=False)
    s = load_system(mass_spring(stop=0.2, step=0.01))
    s.run(realtime=4.0, progress=False, pacing={"priority": 20, "cpu": 10_000, "spin": 0.0})
    sched = s.stats.pacing["scheduling"]
    assert sched["policy"] == "normal" and sched["cpu"] is None
    assert any("real-time priority 20 refused (Operation not permitted)" in n and "CAP_SYS_NICE" in n
               for n in sched["notes"])
    assert any(n.startswith("cannot pin to CPU 10000") for n in sched["notes"])
    lines = s.stats.summary()
    assert any("normal scheduling" in line for line in lines)
    assert any(line.startswith("  real-time: real-time priority 20 refused") for line in lines)
    assert s.stats.pacing["spin"] == 0.0


def test_a_bad_pacing_option_fails_before_the_run(mass_spring, tmp_path):
    s = load_system(mass_spring(stop=0.2, step=0.01))
    with pytest.raises(UserError, match="pacing priority must be 0-99"):
        s.run(realtime=1.0, out=tmp_path / "never.csv", pacing={"priority": 100})
    assert not (tmp_path / "never.csv").exists()


def test_pacing_does_not_change_the_results(mass_spring, tmp_path):
    p = mass_spring(stop=0.3, step=0.01)
    a = load_system(p).run(out=tmp_path / "a.csv", progress=False)
    b = load_system(p).run(out=tmp_path / "b.csv", progress=False, realtime=8.0)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert a.tobytes() == b.tobytes()


def test_latency_histogram_percentiles():
    import numpy as np

    from wmr_cosim.components.hil import LatencyHistogram

    rng = np.random.default_rng(3)
    values = np.concatenate([rng.exponential(30e-6, 5000), rng.uniform(1e-3, 0.05, 50), [0.25, 0.0]])
    h = LatencyHistogram()
    for v in values:
        h.add(float(v))
    assert h.n == len(values) and h.max == values.max() and h.mean == pytest.approx(values.mean())
    for q in (50, 90, 99, 99.9, 100):
        exact = np.percentile(values, q, method="inverted_cdf")
        width = 1e-6 if exact < 1e-3 else 1e-5 if exact < 1e-2 else 1e-4 if exact < 0.1 else 0.0
        assert exact <= h.percentile(q) <= exact + width + 1e-12, q
    assert LatencyHistogram().figures() == {"p50": 0.0, "p99": 0.0, "p99.9": 0.0, "max": 0.0, "mean": 0.0, "n": 0}


def test_overruns_are_put_down_to_their_cause(mass_spring, tmp_path, capsys, monkeypatch):
    # Every sleep made to wake 1 ms late: the overruns are the OS's late wake-ups, not the work.
    p = mass_spring(stop=0.2, step=0.005)
    real_sleep = time.sleep
    monkeypatch.setattr(pacing.time, "sleep", lambda s: real_sleep(s + 1e-3))
    js = tmp_path / "late_wake.json"
    assert main(["run", str(p), "--out", str(tmp_path / "a.csv"), "--realtime", "2", "--summary", str(js)]) == 0
    pc = _summary(js)["pacing"]
    c = pc["overrun_causes"]
    assert pc["overruns"] >= 35 and c["late_wake_up"] >= pc["overruns"] - 2 and c["work"] <= 2
    assert sum(c.values()) == pc["overruns"]
    assert "woken late by the OS" in capsys.readouterr().err
    monkeypatch.setattr(pacing.time, "sleep", real_sleep)
    # A period (5 us) far shorter than a step: every release is missed by the step's own work.
    js = tmp_path / "work.json"
    assert main(["run", str(p), "--out", str(tmp_path / "b.csv"), "--realtime", "1000", "--summary", str(js)]) == 0
    pc = _summary(js)["pacing"]
    c = pc["overrun_causes"]
    assert pc["overruns"] >= 35 and c["work"] == pc["finished_late"] >= pc["overruns"] - 2
    assert sum(c.values()) == pc["overruns"]
