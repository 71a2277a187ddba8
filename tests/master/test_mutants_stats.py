"""The run summary's text and JSON for given figures, word for word (issue 30, mutation testing):
the pacing lines (scheduling, collector, lateness, overrun causes, OS delays, notes), the
hardware-link lines, how calls were timed, the JSON's plain types (non-finite floats become
null, numpy scalars numbers), and what ``ended`` says. test_run_summary_figures checks that
the first two lines' numbers add up for any figures; these check the rest of the text."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from wmr_cosim.master.stats import SUMMARY_FORMAT, SUMMARY_VERSION, RunStats, _plain, _us


def _figs(p50, p99, p999, mx):
    return {"p50": p50, "p99": p99, "p99.9": p999, "max": mx}


def _pacing(**over):
    p = {"period": 1e-3, "spin": 50e-6, "overrun_threshold": 50e-6,
         "scheduling": {"policy": "SCHED_FIFO", "priority": 80, "cpu": 1, "notes": ["note one", "note two"]},
         "gc": {"frozen": True, "collections": 3, "max_pause": 2.5e-3},
         "worst_at": 1.25, "lateness": _figs(4e-6, 20e-6, 60e-6, 1.5e-3), "overruns": 7,
         "overruns_per_10000": 3.5, "overrun_causes": {"work": 1, "late_wake_up": 5, "while_spinning": 1},
         "busy": _figs(10e-6, 30e-6, 40e-6, 900e-6), "sleep_overshoot": _figs(1e-6, 2e-6, 3e-6, 4e-6),
         "os_delays": {"run_queue": 2e-3, "steal": 5e-6}}
    p.update(over)
    return p


def _stats(**over) -> RunStats:
    kw = dict(steps=1000, n_steps=1000, step=0.001, t_end=1.0, setup_time=0.5, loop_time=2.0,
              fmu_time=0.5, fmu_time_by_instance={"a": 0.25, "b": 0.25}, record_time=0.01,
              finish_time=0.25)
    kw.update(over)
    return RunStats(**kw)


def test_the_summary_of_an_unpaced_run_word_for_word():
    assert _stats().summary() == [
        "1000 steps of 0.001 s to t = 1 s in 2.000 s wall (0.5x real time), set-up 0.500 s, finish 0.250 s",
        "inside FMUs 0.500 s (every call timed; a 0.250, b 0.250); master overhead 1500.0 us/step "
        "(75 % of the loop), block work (rows to the CSV writer, NaN check, progress) 10.0 us/step",
    ]
    s = _stats(fmu_time_stride=8, pacing_wait=1.0, steps=0, terminated="instance 'a': asked at t = 0 s")
    lines = s.summary()
    assert "(sampled, 1 call in 8; a 0.250, b 0.250)" in lines[1]
    assert "master overhead nan us/step (50 % of the time not spent waiting)" in lines[1]
    assert lines[1].endswith("block work (rows to the CSV writer, NaN check, progress) 10000.0 us/step")
    assert lines[2] == "ended early: instance 'a': asked at t = 0 s" and len(lines) == 3
    assert "(0 % of the loop)" in _stats(loop_time=0.0, fmu_time=0.0).summary()[1]
    assert "(sampled, 1 call in 2; a 0.250" in _stats(fmu_time_stride=2).summary()[1]


def test_the_pacing_lines_word_for_word():
    lines = _stats(realtime_factor=2.0, pacing=_pacing()).summary()[2:]
    assert lines == [
        "real-time pacing x2 (period 1 ms, spin 50 us; SCHED_FIFO priority 80, CPU 1, "
        "collector frozen (3 collections in the slack, longest 2.5 ms))",
        "  lateness p50 4 us, p99 20 us, p99.9 60 us, max 1.5 ms at t = 1.25 s; 7 overruns (> 50 us) "
        "= 3.5 per 10,000 steps (1 the step's own work, 5 woken late by the OS, 1 lost the CPU while spinning)",
        "  busy per step p50 10 us, p99 30 us, p99.9 40 us, max 900 us; sleeps woke late by "
        "p50 1 us, p99 2 us, p99.9 3 us, max 4 us; lost to the OS: waiting for a CPU 2 ms, "
        "hypervisor steal (all CPUs) 5 us",
        "  real-time: note one",
        "  real-time: note two",
    ]


def test_the_pacing_lines_without_the_optional_parts():
    p = _pacing(scheduling={"policy": "SCHED_OTHER", "priority": None, "cpu": None, "notes": []},
                gc={"frozen": False}, worst_at=None, overrun_causes=None, os_delays={}, overruns=0)
    lines = _stats(realtime_factor=0.5, pacing=p).summary()[2:]
    assert lines[0] == "real-time pacing x0.5 (period 1 ms, spin 50 us; normal scheduling, collector not frozen)"
    assert lines[1] == "  lateness p50 4 us, p99 20 us, p99.9 60 us, max 1.5 ms; 0 overruns (> 50 us) = 3.5 per 10,000 steps"
    assert lines[2].endswith("max 4 us") and len(lines) == 3
    # causes given but no overrun: no parenthesis
    p = _pacing(overruns=0)
    assert _stats(realtime_factor=1.0, pacing=p).summary()[3].endswith("= 3.5 per 10,000 steps")
    # paced, but the loop never started: one line from the stats' own figures
    s = _stats(realtime_factor=1.0, overruns=2, worst_lateness=0.0125)
    assert s.summary()[2:] == ["real-time pacing x1: 2 overruns, worst lateness 12.500 ms"]


def test_the_link_lines_word_for_word():
    links = {
        "plant": {"endpoint": "127.0.0.1:5000", "mode": "udp", "stale_fraction": 0.0125,
                  "counters": {"sent": 800, "received": 790, "stale": 10}, "rtt": _figs(30e-6, 80e-6, 120e-6, 2e-3)},
        "bare": {"counters": {"stale": 3}, "stale_fraction": None, "rtt": {"p50": 1e-5, "max": 0}},
        "half": {"mode": "ros2", "counters": {}, "rtt": {"p50": None, "max": 1e-3}},
        "none": {"endpoint": "e"},   # neither counters nor round trips yet
    }
    assert _stats(links=links).summary()[2:] == [
        "link plant (127.0.0.1:5000, udp): sent 800, received 790, stale 10 (1.25 % of steps); "
        "round trip p50 30 us, p99 80 us, p99.9 120 us, max 2 ms",
        "link bare: stale 3",
        "link half (ros2): ",
        "link none (e): ",
    ]


@pytest.mark.parametrize("seconds, text", [(None, "-"), (0.0, "0 us"), (999.4e-6, "999 us"),
                                           (1e-3, "1 ms"), (0.12345, "123 ms"), (2.0, "2e+03 ms"),
                                           (999.9996e-6, "1000 us")])   # just below the ms: still us
def test_microseconds_and_milliseconds(seconds, text):
    assert _us(seconds) == text


def test_plain_json_types():
    assert _plain({1: (np.float64(1.5), np.int32(3), float("nan"), float("-inf"), True, None, "s"),
                   "p": Path("x/y")}) == {"1": [1.5, 3, None, None, True, None, "s"], "p": "x/y"}
    assert isinstance(_plain(np.int64(4)), int) and isinstance(_plain(np.float32(0.5)), float)


@pytest.mark.parametrize("stopped_by, error, steps, ended", [
    (None, None, 1000, "completed"), (None, None, 999, "incomplete"), (None, "boom", 1000, "error"),
    ("error", None, 1000, "error"), ("interrupt", "boom", 10, "interrupted"),
    ("terminated", "boom", 10, "terminated"),
])
def test_what_ended_says(stopped_by, error, steps, ended):
    s = _stats(stopped_by=stopped_by, steps=steps)
    assert s.ended(error) == ended and s.to_dict(error=error)["ended"] == ended


def test_the_json_summary_keys_and_values(tmp_path):
    s = _stats(results_path=tmp_path / "r.csv", pacing_wait=0.5, gc_time=0.125, realtime_factor=1.0,
               pacing={"period": 1e-3, "max": float("inf")}, links={"l": {"counters": {"sent": 1}}})
    d = s.to_dict(system="sys.toml", error="bad")
    assert d == {
        "format": SUMMARY_FORMAT, "version": SUMMARY_VERSION, "system": "sys.toml",
        "results": str(tmp_path / "r.csv"), "ended": "error", "error": "bad",
        "steps": 1000, "steps_requested": 1000, "step": 0.001, "t_end": 1.0, "wall_time": 2.75,
        "times": {"setup": 0.5, "loop": 2.0, "finish": 0.25, "fmu": 0.5, "overhead": 1.0,
                  "block_work": 0.01, "pacing_wait": 0.5, "gc": 0.125},
        "realtime_ratio": 0.5, "realtime_factor": 1.0, "overhead_per_step": 1e-3,
        "overhead_fraction": pytest.approx(1.0 / 1.5, rel=1e-12),
        "fmu_time_by_instance": {"a": 0.25, "b": 0.25}, "fmu_time_stride": 1,
        "pacing": {"period": 1e-3, "max": None}, "links": {"l": {"counters": {"sent": 1}}},
    }
    assert (SUMMARY_FORMAT, SUMMARY_VERSION) == ("wmr-cosim-run-summary", 1)
    d = _stats(loop_time=0.5, fmu_time=1.0, steps=0).to_dict()
    assert d["system"] is None and d["results"] is None and d["error"] is None
    assert d["times"]["overhead"] == 0.0 and d["overhead_per_step"] is None
    assert d["realtime_ratio"] == 0.0
    d = _stats(loop_time=0.0, fmu_time=0.0).to_dict()
    assert d["realtime_ratio"] is None and d["overhead_fraction"] is None   # inf -> null
    assert math.isinf(_stats(loop_time=0.0).realtime_ratio)
    assert _stats(loop_time=1.0, pacing_wait=2.0).busy_time == 0.0
    out = s.write_json(tmp_path / "deep" / "er" / "summary.json", system="sys.toml")   # folders made
    assert out == tmp_path / "deep" / "er" / "summary.json"
    text = out.read_text()
    assert text.endswith("}\n") and text.startswith('{\n  "format"')
    assert json.loads(text) == s.to_dict(system="sys.toml")
