"""The run summary's figures add up, for any figures (RunStats.to_dict and the printed lines):
wall = set-up + loop + finish, overhead = loop - inside FMUs - pacing waits, real-time ratio =
simulated / loop wall time, per-step figures per step; and, on real runs, the three parts inside
the wall time measured around the run."""
from __future__ import annotations

import re
import time

import pytest
from hypothesis import given, settings, strategies as st

from wmr_cosim.master.stats import RunStats
from wmr_cosim.master.system import load_system

seconds = st.floats(0.0, 50.0, allow_nan=False, allow_infinity=False)


@st.composite
def run_stats(draw) -> RunStats:
    steps = draw(st.integers(0, 10 ** 6))
    loop = draw(st.floats(1e-4, 100.0))
    wait = draw(st.floats(0.0, 1.0)) * loop
    fmu = draw(st.floats(0.0, 1.0)) * (loop - wait)
    by_instance = draw(st.lists(st.floats(0.01, 1.0), min_size=1, max_size=4))
    total = sum(by_instance)
    return RunStats(steps=steps, n_steps=steps + draw(st.integers(0, 3)),
                    step=draw(st.sampled_from([1e-4, 1e-3, 0.01, 0.25])),
                    t_end=draw(seconds), setup_time=draw(seconds), loop_time=loop,
                    fmu_time=fmu, finish_time=draw(seconds), record_time=draw(st.floats(0.0, 1.0)) * loop,
                    pacing_wait=wait,
                    fmu_time_by_instance={f"i{k}": fmu * w / total for k, w in enumerate(by_instance)})


@settings(max_examples=200, deadline=None)
@given(s=run_stats())
def test_the_summary_figures_add_up(s):
    d = s.to_dict()
    t = d["times"]
    assert d["wall_time"] == pytest.approx(t["setup"] + t["loop"] + t["finish"], rel=1e-12)
    assert (t["setup"], t["loop"], t["finish"], t["fmu"], t["pacing_wait"]) == (
        s.setup_time, s.loop_time, s.finish_time, s.fmu_time, s.pacing_wait)
    assert t["overhead"] == pytest.approx(s.loop_time - s.fmu_time - s.pacing_wait, abs=1e-9 * s.loop_time)
    assert 0.0 <= t["overhead"] <= t["loop"] and t["fmu"] <= t["loop"]
    assert d["realtime_ratio"] == pytest.approx(s.steps * s.step / s.loop_time, rel=1e-12)
    assert t["block_work"] == s.record_time
    if s.steps:
        assert d["overhead_per_step"] == pytest.approx(t["overhead"] / s.steps, rel=1e-12)
    else:
        assert d["overhead_per_step"] is None
    busy = s.loop_time - s.pacing_wait
    if busy > 0:
        assert d["overhead_fraction"] == pytest.approx(t["overhead"] / busy, rel=1e-9, abs=1e-12)
    assert sum(d["fmu_time_by_instance"].values()) == pytest.approx(t["fmu"], rel=1e-9, abs=1e-12)
    assert d["steps"] == s.steps and d["steps_requested"] == s.n_steps
    assert d["ended"] == ("completed" if s.steps == s.n_steps else "incomplete")


def _number(pattern: str, text: str) -> float:
    m = re.search(pattern, text)
    assert m, (pattern, text)
    return float(m.group(1))


@settings(max_examples=200, deadline=None)
@given(s=run_stats())
def test_the_printed_summary_says_the_same_figures(s):
    first, second = s.summary()[:2]
    assert first.startswith(f"{s.steps} steps of {s.step:g} s to t = {s.t_end:g} s in ")
    assert _number(r"in ([0-9.]+) s wall", first) == pytest.approx(s.loop_time, abs=6e-4)
    ratio = _number(r"\(([0-9.e+inf]+)x real time\)", first)
    assert ratio == pytest.approx(s.steps * s.step / s.loop_time, abs=0.051)
    assert _number(r"set-up ([0-9.]+) s", first) == pytest.approx(s.setup_time, abs=6e-4)
    assert _number(r"finish ([0-9.]+) s", first) == pytest.approx(s.finish_time, abs=6e-4)
    assert _number(r"inside FMUs ([0-9.]+) s", second) == pytest.approx(s.fmu_time, abs=6e-4)
    for name, v in s.fmu_time_by_instance.items():
        assert _number(rf"\b{name} ([0-9.]+)", second) == pytest.approx(v, abs=6e-4)
    if s.steps:
        per_step = _number(r"overhead ([0-9.]+) us/step", second)
        assert per_step == pytest.approx(1e6 * s.overhead / s.steps, abs=0.051)
        block = _number(r"block work .* ([0-9.]+) us/step", second)
        assert block == pytest.approx(1e6 * s.record_time / s.steps, abs=0.051)
    busy = s.loop_time - s.pacing_wait
    share = _number(r"\(([0-9]+) % of the", second)
    assert share == pytest.approx(100 * s.overhead / busy if busy else 0, abs=0.51)
    assert ("time not spent waiting" in second) == (s.pacing_wait > 0)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_real_runs_figures_add_up(mass_spring, algorithm):
    system = load_system(mass_spring(stop=2.0, step=0.001, algorithm=algorithm))
    t0 = time.perf_counter()
    system.run(out=False, progress=False)
    wall = time.perf_counter() - t0
    s = system.stats
    d = s.to_dict()
    assert s.steps == s.n_steps == 2000 and s.t_end == pytest.approx(2.0, abs=1e-12)
    assert min(s.setup_time, s.loop_time, s.finish_time) > 0.0
    assert d["wall_time"] <= wall
    # Inside FMUs is sampled (one call in TIMING_STRIDE timed, scaled to all): an estimate. On a
    # loaded machine a timed call that lost the CPU inflates it past the loop it is part of
    # (seen: 0.145 s inside FMUs in a 0.129 s loop at load 8), so only its sign is asserted here;
    # the overhead derived from it never goes negative.
    assert s.fmu_time > 0.0 and 0.0 <= s.overhead <= s.loop_time
    assert sum(s.fmu_time_by_instance.values()) == pytest.approx(s.fmu_time, rel=1e-9)
    assert set(s.fmu_time_by_instance) == {"mass", "spring"}
    assert d["realtime_ratio"] == pytest.approx(2.0 / s.loop_time, rel=1e-9)
