"""The stepping engine against analytic solutions and the exact co-simulation recurrences."""
from __future__ import annotations

import _thread
import threading

import numpy as np
import pytest

from wmr_cosim.master import SimulationError, UserError, load_system, read_results
from wmr_cosim.master.results import partial_path

M, C, X0 = 2.0, 8.0, 0.5      # kg, N/m, m
W = np.sqrt(C / M)            # rad/s


def mass_spring_recurrence(n, h, *, jacobi=False):
    """What the master must compute: the mass steps exactly under the force the spring
    gave it, -c x_k (Gauss-Seidel, either order) or -c x_{k-1} (Jacobi)."""
    x, v = np.empty(n + 1), np.empty(n + 1)
    x[0], v[0] = X0, 0.0
    for k in range(n):
        f = -C * (x[k - 1] if (jacobi and k > 0) else x[k])
        x[k + 1] = x[k] + v[k] * h + 0.5 * f / M * h * h
        v[k + 1] = v[k] + f / M * h
    return x, v


def test_time_axis_has_no_drift(mass_spring):
    s = load_system(mass_spring(stop=10.0, step=0.001))
    r = s.run()
    k = np.arange(10001)
    assert np.array_equal(r["time"], 0.0 + k * 0.001)
    assert r["time"][-1] == 10.0


@pytest.mark.parametrize("mass_first", [True, False])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_mass_spring_sampled_equals_recurrence_and_analytic(mass_spring, mass_first, algorithm):
    """Sampled-data timing (the default): the spring's force depends on x at the same instant
    (ModelStructure), so it is passed within the macro step and the spring steps first
    whatever the declaration order; both algorithms give the same result."""
    h, T = 0.01, 2.0
    s = load_system(mass_spring(stop=T, step=h, mass_first=mass_first, algorithm=algorithm))
    assert s.sampling == "sampled"
    assert s.execution_order() == ["spring", "mass"]
    assert s.stages() == {"spring": 0, "mass": 1}
    r = s.run()
    x, v = mass_spring_recurrence(200, h)
    np.testing.assert_allclose(r["mass.x"], x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["mass.v"], v, rtol=0, atol=1e-12)
    # The force recorded after step k is the one the mass integrated with: -c x_k.
    np.testing.assert_allclose(r["spring.F"], -C * np.concatenate([[x[0]], x[:-1]]), rtol=0, atol=1e-12)
    # Against the analytic solution: the ZOH force is a first-order error,
    # bounded by X0 * W^2 * h * T (energy drift of a ZOH force) with margin.
    err = np.max(np.abs(r["mass.x"] - X0 * np.cos(W * r["time"])))
    assert err < X0 * W**2 * h * T
    assert err > 1e-4  # and it is really there: the co-simulation is not exact


@pytest.mark.parametrize("mass_first", [True, False])
def test_mass_spring_gauss_seidel_newest_equals_recurrence(mass_spring, mass_first):
    """sampling = "newest", the earlier schedule: the declaration order decides."""
    h, T = 0.01, 2.0
    s = load_system(mass_spring(stop=T, step=h, mass_first=mass_first, sampling="newest"))
    assert s.execution_order() == (["mass", "spring"] if mass_first else ["spring", "mass"])
    r = s.run()
    x, v = mass_spring_recurrence(200, h)
    np.testing.assert_allclose(r["mass.x"], x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["mass.v"], v, rtol=0, atol=1e-12)
    # The recorded force shows the order: after the mass it is -c x_{k+1}, before it -c x_k.
    expected_f = -C * x if mass_first else -C * np.concatenate([[x[0]], x[:-1]])
    np.testing.assert_allclose(r["spring.F"], expected_f, rtol=0, atol=1e-12)


def test_mass_spring_first_order_convergence(mass_spring):
    errs = []
    for h in (0.01, 0.005):
        r = load_system(mass_spring(stop=2.0, step=h)).run()
        errs.append(np.max(np.abs(r["mass.x"] - X0 * np.cos(W * r["time"]))))
    assert 1.8 < errs[0] / errs[1] < 2.2


def test_jacobi_newest_adds_a_step_of_delay(mass_spring):
    h = 0.01
    r = load_system(mass_spring(step=h, algorithm="jacobi", sampling="newest")).run()
    x, v = mass_spring_recurrence(200, h, jacobi=True)
    np.testing.assert_allclose(r["mass.x"], x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["spring.F"], -C * np.concatenate([[x[0]], x[:-1]]), atol=1e-12)
    gs, _ = mass_spring_recurrence(200, h)
    assert np.max(np.abs(x - gs)) > 1e-3


CHAIN = """
    connections = ["d1.x {arrow} d2.u"]
    [system]
    stop = 1.0
    step = 0.1
    {sampling}
    {order}
    [instances.d2]
    fmu = "{fmus}/MsTestDahlquist.fmu"
    parameters = {{ k = 3.0, x0 = 0.0 }}
    [instances.d1]
    fmu = "{fmus}/MsTestDahlquist.fmu"
    parameters = {{ k = 2.0, x0 = 1.0, u = 0.0 }}
"""


def _chain_d2(x1, h, n, newest_value):
    a = np.exp(-3.0 * h)
    x2 = np.zeros(n + 1)
    for k in range(n):
        u = x1[k + 1] if newest_value else x1[k]
        x2[k + 1] = u + (x2[k] - u) * a
    return x2


@pytest.mark.parametrize("sampling, arrow, order, newest_value", [
    ("", "->", "", False),                              # sampled: d2 holds x1(t_k), either order
    ("", "->", 'order = ["d2", "d1"]', False),
    ("", "=>", "", True),                               # '=>': d1's value computed in this step
    ('sampling = "newest"', "->", "", True),            # newest, d1 first: a preview of x1(t_k+1)
    ('sampling = "newest"', "->", 'order = ["d2", "d1"]', False),
    ('sampling = "newest"', "=>", 'order = ["d2", "d1"]', False),   # '=>' makes no difference
])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_timing_of_a_chain(make_system, sampling, arrow, order, newest_value, algorithm):
    if algorithm == "jacobi" and "newest" in sampling:
        newest_value = False      # Jacobi, newest: every input is the output after the previous step
    text = CHAIN.format(arrow=arrow, sampling=sampling, order=order, fmus="{fmus}")
    text = text.replace("step = 0.1\n", f'step = 0.1\n    algorithm = "{algorithm}"\n')
    s = load_system(make_system(text))
    r = s.run()
    h, n = 0.1, 10
    t = np.arange(n + 1) * h
    x1 = np.exp(-2.0 * t)  # exact: the Dahlquist FMU integrates exactly
    np.testing.assert_allclose(r["d1.x"], x1, rtol=1e-13, atol=0)
    np.testing.assert_allclose(r["d2.x"], _chain_d2(x1, h, n, newest_value), rtol=0, atol=1e-14)


def test_same_step_connections_order_and_cycles(make_system):
    """A '=>' producer steps first in the derived order; an explicit order against it, and a
    cycle of '=>' connections, are refused with a message."""
    s = load_system(make_system(CHAIN.format(arrow="=>", sampling="", order="", fmus="{fmus}")))
    assert s.execution_order() == ["d1", "d2"]
    assert [str(c) for c in s.connections] == ["d1.x => d2.u"]
    with pytest.raises(UserError, match=r"order steps 'd2' before 'd1' but connection d1.x => d2.u"):
        load_system(make_system(CHAIN.format(arrow="=>", sampling="", order='order = ["d2", "d1"]',
                                             fmus="{fmus}")))
    cyc = CHAIN.format(arrow="=>", sampling="", order="", fmus="{fmus}").replace(
        '"d1.x => d2.u"', '"d1.x => d2.u", {from = "d2.x", to = "d1.u", same_step = true}').replace(
        "k = 2.0, x0 = 1.0, u = 0.0", "k = 2.0, x0 = 1.0")
    with pytest.raises(UserError, match=r"within the macro step .* form a cycle d\d => d\d => d\d"):
        load_system(make_system(cyc))
    with pytest.raises(UserError, match="sampling = 'later' is unknown"):
        load_system(make_system(CHAIN.format(arrow="->", sampling='sampling = "later"', order="",
                                             fmus="{fmus}")))


def test_decimation_steps_every_n_and_ends_at_stop(make_system):
    p = make_system("""
        [system]
        stop = 1.0
        step = 0.1
        [instances.d]
        fmu = "{fmus}/MsTestDahlquist.fmu"
        decimation = 4
        parameters = { k = 1.5, x0 = 2.0, u = 0.0 }
    """)
    r = load_system(p).run()
    # Steps at k = 0, 4, 8 (the last one shortened to 2 h to end at the stop time); the
    # outputs of the step from t_k are visible from t_{k+1} on and hold until the next.
    held = np.array([0, 4, 4, 4, 4, 8, 8, 8, 8, 10, 10]) * 0.1
    np.testing.assert_allclose(r["d.x"], 2.0 * np.exp(-1.5 * held), rtol=1e-13)


def test_parameters_from_run_and_times(mass_spring):
    s = load_system(mass_spring())
    r = s.run(values={"mass.m": "4.0"}, stop_time=0.5, step=0.05)
    assert len(r) == 11 and r["time"][-1] == pytest.approx(0.5, abs=1e-15)
    # heavier mass: slower; x(0.05) = X0 - 0.5 * c X0 / m h^2
    assert r["mass.x"][1] == pytest.approx(X0 - 0.5 * C * X0 / 4.0 * 0.05**2, abs=1e-15)
    assert s.instances["mass"].parameters["m"] == 2.0, "run(values=...) does not change the system"
    with pytest.raises(UserError, match="not a whole number of steps"):
        s.run(stop_time=0.55, step=0.1)


FAULTY = """
    [system]
    stop = 2.0
    step = 0.1
    [instances.f]
    fmu = "{fmus}/MsTestFaulty.fmu"
    parameters = {{ mode = {mode}, t_fail = 1.0 }}
"""


@pytest.mark.parametrize("mode, fragment", [
    (1, r"instance 'f', variable 'y': output is nan at t = 1 s"),
    (2, r"instance 'f', variable 'y': output is inf at t = 1 s"),
    (3, r"instance 'f': fmi2DoStep returned discard in the step from t = 0\.9 s"),
    (4, r"instance 'f': fmi2DoStep returned fatal in the step from t = 0\.9 s .*deliberate failure"),
])
def test_failing_fmu_stops_with_results_on_disk(make_system, tmp_path, mode, fragment):
    p = make_system(FAULTY.format(mode=mode, fmus="{fmus}"))
    out = tmp_path / "partial.csv"
    with pytest.raises(SimulationError, match=fragment) as info:
        load_system(p).run(out=out)
    e = info.value
    assert str(p) in str(e) and "results up to t = 0.9 s are in" in str(e)
    assert e.instance == "f" and e.results_path == partial_path(out)
    assert not out.exists()   # a failed run never writes the CSV itself, only NAME.partial.csv
    r = read_results(partial_path(out))
    np.testing.assert_allclose(r["time"], np.arange(10) * 0.1, atol=1e-15)
    np.testing.assert_allclose(r["f.y"], np.arange(10) * 0.1, atol=1e-15)


def test_system_runs_again_after_a_failure(make_system):
    s = load_system(make_system(FAULTY.format(mode=4, fmus="{fmus}")))
    with pytest.raises(SimulationError):
        s.run()
    r = s.run(values={"f.mode": 0})
    assert r["f.y"][-1] == pytest.approx(2.0, abs=1e-12)


@pytest.mark.slow
def test_ctrl_c_keeps_results(mass_spring, tmp_path):
    s = load_system(mass_spring(stop=200.0, step=0.001))
    out = tmp_path / "interrupted.csv"
    timer = threading.Timer(0.5, _thread.interrupt_main)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            s.run(out=out)
    finally:
        timer.cancel()
    st = s.stats
    assert st.stopped_by == "interrupt" and 0 < st.steps < 200_000
    r = read_results(partial_path(out))
    assert len(r) == st.steps + 1
    x, _ = mass_spring_recurrence(st.steps, 0.001)
    np.testing.assert_allclose(r["mass.x"], x, atol=1e-12)


def test_realtime_pacing(mass_spring):
    s = load_system(mass_spring(stop=0.3, step=0.01))
    import time

    t = time.perf_counter()
    s.run(realtime=2.0)
    wall = time.perf_counter() - t
    st = s.stats
    assert st.realtime_factor == 2.0
    assert wall >= 0.15 - 0.01          # 0.3 s simulated at twice real time
    assert st.loop_time < 0.15 + 0.1
    assert st.overruns >= 0 and st.worst_lateness >= 0.0
    assert any("real-time pacing x2" in line for line in st.summary())
    with pytest.raises(UserError, match="realtime factor"):
        s.run(realtime=0.0)


def test_stats_account_for_fmu_time(mass_spring):
    s = load_system(mass_spring(stop=2.0, step=0.001))
    s.run()
    st = s.stats
    assert st.steps == 2000 and set(st.fmu_time_by_instance) == {"mass", "spring"}
    # FMU time is sampled (one call in TIMING_STRIDE, scaled to all calls): on a loaded machine
    # it can exceed the loop time, so only the accounting is checked, not the clock.
    assert all(v > 0 for v in st.fmu_time_by_instance.values())
    assert st.fmu_time == pytest.approx(sum(st.fmu_time_by_instance.values()), rel=1e-12)
    assert st.overhead == max(st.loop_time - st.fmu_time, 0.0) and st.loop_time > 0


def test_sampled_fmu_time_covers_decimated_instances(make_system):
    # The time inside FMU calls is sampled on one call in TIMING_STRIDE per instance and
    # scaled to its calls: an instance stepping every 8th base step is sampled too.
    from wmr_cosim.master.engine import TIMING_STRIDE

    p = make_system("""
        connections = ["fast.x -> slow.u"]
        [system]
        stop = 4.0
        step = 0.001
        [instances.fast]
        fmu = "{fmus}/MsTestDahlquist.fmu"
        parameters = { k = 1.0, x0 = 1.0, u = 0.0 }
        [instances.slow]
        fmu = "{fmus}/MsTestDahlquist.fmu"
        decimation = 8
        parameters = { k = 2.0, x0 = 0.0 }
    """)
    s = load_system(p)
    s.run()
    st = s.stats
    assert TIMING_STRIDE == 8 and st.steps == 4000
    fast, slow = st.fmu_time_by_instance["fast"], st.fmu_time_by_instance["slow"]
    # Both sampled (a decimated instance is timed on one of its own calls in TIMING_STRIDE,
    # not one base step in TIMING_STRIDE, which could miss it forever); the clock is not checked.
    assert fast > 0 and slow > 0
    assert st.fmu_time == pytest.approx(fast + slow, rel=1e-12)


FAULTY_FEEDING = """
    connections = ["f.y -> d.u"]
    [system]
    stop = 2.0
    step = 0.1
    algorithm = "{algorithm}"
    [instances.f]
    fmu = "{fmus}/MsTestFaulty.fmu"
    parameters = {{ mode = 1, t_fail = 1.0 }}
    record = {record}
    [instances.d]
    fmu = "{fmus}/MsTestGain.fmu"
    parameters = {{ k = 2.0 }}
"""


@pytest.mark.parametrize("algorithm, record", [
    ("gauss-seidel", "[]"),          # f.y not recorded: the per-step test over the outputs
    ("gauss-seidel", '["y"]'),       # everything recorded: the test over recorded rows
    ("jacobi", '["y"]'),             # Jacobi: per instance after its getReal
])
def test_nan_output_is_named_whether_or_not_it_is_recorded(make_system, tmp_path, algorithm, record):
    p = make_system(FAULTY_FEEDING.format(algorithm=algorithm, record=record, fmus="{fmus}"))
    out = tmp_path / "partial.csv"
    with pytest.raises(SimulationError, match=r"instance 'f', variable 'y': output is nan at t = 1 s"
                                              r".*results up to t = 0\.9 s"):
        load_system(p).run(out=out)
    r = read_results(partial_path(out))
    np.testing.assert_allclose(r["time"], np.arange(10) * 0.1, atol=1e-15)
    assert np.isfinite(r["d.y"]).all()


def test_fmu_breaking_pythonfmus_contract_is_named(make_system, tmp_path):
    # An FMU's get_real that returns a tuple makes pythonfmu return with a Python error
    # set; called with the GIL held (PyDLL), ctypes raises it in the master, which names the
    # instance and keeps the results.
    p = make_system(FAULTY.format(mode=5, fmus="{fmus}"))
    out = tmp_path / "partial.csv"
    with pytest.raises(SimulationError, match=r"instance 'f': fmi2GetReal failed in the master "
                                              r"with TypeError.*results up to t = 0\.9 s") as info:
        load_system(p).run(out=out)
    assert info.value.instance == "f"
    assert len(read_results(partial_path(out))) == 10
