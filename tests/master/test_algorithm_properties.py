"""The master's algorithms against the stepping rules written out here, for any chain of blocks,
decimations, stop time, algorithm and sampling: which value each input gets (held at t_k or the
newest), which instance steps at k (k % decimation == 0), the step size (shortened to end at the
stop time), when the outputs become visible (from t_{k+1}, held until the next step). The blocks
are MsTestDahlquist (x' = k (u - x), solved exactly with u held), so each row is known exactly.

And a failing FMU is named the same way under both algorithms."""
from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wmr_cosim.master.errors import SimulationError
from wmr_cosim.master.results import partial_path, read_results
from wmr_cosim.master.system import load_system

H = 0.05


def expected_rows(blocks, n_steps: int, algorithm: str, sampling: str) -> np.ndarray:
    """Rows (time, x of each block) by the rules in the module docstring. ``blocks``: (k, x0, u0,
    decimation) per block; block i > 0 is fed by block i - 1 (its u), block 0 by its own u0."""
    x = [b[1] for b in blocks]
    rows = [[0.0, *x]]
    for k in range(n_steps):
        held = list(x)
        for i, (gain, _, u0, dec) in enumerate(blocks):
            if k % dec:
                continue
            if i == 0:
                u = u0
            elif sampling == "sampled" or algorithm == "jacobi":
                u = held[i - 1]
            else:   # gauss-seidel, newest: the producer stepped before it in this macro step
                u = x[i - 1]
            hn = (n_steps - k) * H if k + dec > n_steps else dec * H
            x[i] = u + (x[i] - u) * math.exp(-gain * hn)
        rows.append([(k + 1) * H, *x])
    return np.array(rows)


def _chain(blocks, n_steps: int, algorithm: str, sampling: str) -> str:
    names = [f"b{i}" for i in range(len(blocks))]
    conns = ", ".join(f'"{a}.x -> {b}.u"' for a, b in zip(names, names[1:]))
    text = f"""
        connections = [{conns}]
        [system]
        stop = {n_steps * H!r}
        step = {H!r}
        algorithm = "{algorithm}"
        sampling = "{sampling}"
    """
    for name, (gain, x0, u0, dec) in zip(names, blocks):
        params = f"k = {gain!r}, x0 = {x0!r}" + (f", u = {u0!r}" if name == "b0" else "")
        text += f"""
        [instances.{name}]
        fmu = "{{fmus}}/MsTestDahlquist.fmu"
        decimation = {dec}
        record = ["x"]
        parameters = {{ {params} }}
        """
    return textwrap.dedent(text)


block = st.tuples(st.sampled_from([0.5, 1.0, 3.0, 7.0]), st.sampled_from([-1.0, 0.0, 0.5, 2.0]),
                  st.sampled_from([-2.0, 1.0, 4.0]), st.integers(1, 4))


@settings(max_examples=40, deadline=None)
@given(blocks=st.lists(block, min_size=1, max_size=3), n_steps=st.integers(1, 13),
       algorithm=st.sampled_from(["gauss-seidel", "jacobi"]), sampling=st.sampled_from(["sampled", "newest"]))
def test_every_row_follows_the_stepping_rules(fmu_dir, tmp_path_factory, blocks, n_steps, algorithm, sampling):
    path = tmp_path_factory.mktemp("chain") / "chain.toml"
    path.write_text(_chain(blocks, n_steps, algorithm, sampling).replace("{fmus}", fmu_dir.as_posix()))
    system = load_system(path)
    res = system.run(out=False, progress=False)
    want = expected_rows(blocks, n_steps, algorithm, sampling)
    got = np.column_stack([res["time"]] + [res[f"b{i}.x"] for i in range(len(blocks))])
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-14)
    st_ = system.stats
    assert st_.steps == st_.n_steps == n_steps and st_.t_end == pytest.approx(n_steps * H, abs=1e-12)
    assert set(st_.fmu_time_by_instance) == {f"b{i}" for i in range(len(blocks))}
    assert all(v >= 0.0 for v in st_.fmu_time_by_instance.values())


def test_jacobi_times_every_instance_on_every_call(make_system):
    # Jacobi times each call (no sampling): every instance has time inside its FMU calls,
    # the decimated one too, and their sum is the run's.
    p = make_system(_chain([(1.0, 1.0, 0.0, 1), (2.0, 0.0, 0.0, 3)], 40, "jacobi", "sampled"))
    s = load_system(p)
    s.run(out=False, progress=False)
    by = s.stats.fmu_time_by_instance
    assert by["b0"] > 0.0 and by["b1"] > 0.0
    assert s.stats.fmu_time == pytest.approx(by["b0"] + by["b1"], rel=1e-12)


FAULTY = """
    connections = ["f.y -> g.u"]
    [system]
    stop = 2.0
    step = 0.1
    algorithm = "{algorithm}"
    [instances.f]
    fmu = "{fmus}/MsTestFaulty.fmu"
    parameters = {{ mode = {mode}, t_fail = 1.0 }}
    [instances.g]
    fmu = "{fmus}/MsTestGain.fmu"
"""


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("mode, fragment", [
    (3, r"instance 'f': fmi2DoStep returned discard in the step from t = 0\.9 s"),
    (4, r"instance 'f': fmi2DoStep returned fatal in the step from t = 0\.9 s .*deliberate failure"),
    (5, r"instance 'f': fmi2GetReal failed in the master with TypeError"),
])
def test_a_failing_fmu_is_named_under_both_algorithms(make_system, tmp_path, algorithm, mode, fragment):
    p = make_system(FAULTY.format(algorithm=algorithm, mode=mode, fmus="{fmus}"))
    out = tmp_path / "r.csv"
    with pytest.raises(SimulationError, match=fragment + r".*results up to t = 0\.9 s") as info:
        load_system(p).run(out=out)
    assert info.value.instance == "f"
    r = read_results(partial_path(out))
    np.testing.assert_allclose(r["f.y"], np.arange(10) * 0.1, atol=1e-15)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("mode", [1, 3, 4, 5])
def test_a_failed_run_says_so_in_its_figures(make_system, algorithm, mode):
    # The run summary's "ended" (wmr-cosim run --summary) comes from stats.stopped_by.
    s = load_system(make_system(FAULTY.format(algorithm=algorithm, mode=mode, fmus="{fmus}")))
    with pytest.raises(SimulationError):
        s.run(out=False, progress=False)
    assert s.stats.stopped_by == "error" and s.stats.ended() == "error"
    assert s.stats.to_dict()["ended"] == "error" and s.stats.steps == 9
    # and the same system runs to the end afterwards, with fresh instances
    r = s.run(values={"f.mode": 0}, out=False, progress=False)
    assert s.stats.stopped_by is None and s.stats.ended() == "completed"
    assert r["f.y"][-1] == pytest.approx(2.0, abs=1e-12)


@pytest.mark.parametrize("mode, fatal", [(3, False), (4, True)])
def test_an_fmu_that_returned_fatal_is_freed_without_further_calls(make_system, monkeypatch, mode, fatal):
    # FMI 2.0: after fmi2Fatal no call but freeing the library is allowed (no fmi2Terminate,
    # no fmi2FreeInstance); after discard the instance is terminated and freed as usual.
    from wmr_cosim.master import instance

    freed = {}
    original = instance.InstanceAdapter.free

    def free(self):
        freed[self.name] = self.fatal
        original(self)

    monkeypatch.setattr(instance.InstanceAdapter, "free", free)
    s = load_system(make_system(FAULTY.format(algorithm="gauss-seidel", mode=mode, fmus="{fmus}")))
    with pytest.raises(SimulationError):
        s.run(out=False, progress=False)
    assert freed == {"f": fatal, "g": False}


REVERSED_CHAIN = """
    connections = ["a.x -> g1.u", "g1.y -> g2.u"]
    [system]
    stop = 0.3
    step = 0.1
    algorithm = "{algorithm}"
    sampling = "{sampling}"
    [instances.g2]
    fmu = "{fmus}/MsTestGain.fmu"
    parameters = {{ k = 3.0 }}
    [instances.g1]
    fmu = "{fmus}/MsTestGain.fmu"
    parameters = {{ k = 5.0 }}
    [instances.a]
    fmu = "{fmus}/MsTestDahlquist.fmu"
    parameters = {{ k = 1.0, x0 = 2.0, u = 0.0 }}
"""


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("sampling", ["sampled", "newest"])
def test_the_row_at_t0_is_consistent_whatever_order_the_file_declares(make_system, algorithm, sampling):
    # Two direct-feedthrough gains after a Dahlquist block, declared consumer first: the initial
    # exchange runs in execution order (a, g1, g2) under every algorithm, so the row at t0 is
    # g1.y = 5 a.x and g2.y = 3 g1.y, not a mix with the start value of a.x (g2.y = 15 under
    # Jacobi, which steps in file order with sampling = "newest"; issue 30).
    p = make_system(REVERSED_CHAIN.format(algorithm=algorithm, sampling=sampling, fmus="{fmus}"))
    r = load_system(p).run(out=False, progress=False)
    assert (r["a.x"][0], r["g1.y"][0], r["g2.y"][0]) == (2.0, 10.0, 30.0)
