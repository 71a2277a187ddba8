"""A pythonfmu FMU run in libcosimpy and ecospy equals fmpy's run (tolerance 1e-9)."""
from __future__ import annotations

import numpy as np
import pytest

from wmr_cosim.hosts.drivers import HostError, HostUnavailable, require_host, run_fmu
from tests.interop.fmpy_reference import run_jacobi

TOL = 1e-9
STEP, STOP = 1e-3, 0.5
PARAMS = {"k": 3.0, "x0": 0.7}
INPUTS = {"u": 1.25}


def assert_same(result: dict, reference: dict, keys: list[str]) -> float:
    """Assert equal sample counts and values within TOL; return the max abs difference."""
    worst = 0.0
    assert len(result["time"]) == len(reference["time"])
    np.testing.assert_allclose(result["time"], reference["time"], rtol=0, atol=TOL)
    for key in keys:
        assert key in result, f"{key} not recorded (have {sorted(result)})"
        diff = np.max(np.abs(np.asarray(result[key], float) - np.asarray(reference[key], float)))
        worst = max(worst, float(diff))
        np.testing.assert_allclose(result[key], reference[key], rtol=0, atol=TOL, err_msg=key)
    return worst


@pytest.fixture(scope="module")
def counter_reference(interop_fmus):
    n = round(STOP / STEP)
    return run_jacobi({"c": {"fmu": interop_fmus["counter"], "parameters": {**PARAMS, **INPUTS}}}, [],
                      start=0.0, step=STEP, n=n)


# Only isolated runs: a native host loading pythonfmu slaves into the pytest process itself
# aborts that process at random when it exits ("corrupted double-linked list", pythonfmu 0.7.0
# teardown), which would fail a suite whose tests all passed. run_fmu(isolated=False) stays
# available; docs/interop.md says why the subprocess is the default.
@pytest.mark.parametrize("isolated", [True], ids=["subprocess"])
def test_single_fmu_equals_fmpy(host, interop_fmus, counter_reference, isolated):
    res = run_fmu(host, interop_fmus["counter"], step=STEP, stop=STOP, parameters=PARAMS,
                  inputs=INPUTS, instance="c", isolated=isolated)
    worst = assert_same(res, counter_reference, ["c.x", "c.t", "c.n"])
    print(f"{host} isolated={isolated}: max |host - fmpy| = {worst:.3e}")
    # the run moved: the state left x0 towards u/k
    assert res["c.x"][0] == pytest.approx(0.7)
    assert abs(res["c.x"][-1] - 0.7) > 1e-2
    assert list(res["c.n"]) == list(range(len(res["time"])))


def test_outputs_selection(host, interop_fmus):
    res = run_fmu(host, interop_fmus["counter"], step=0.01, stop=0.05, instance="c", outputs=["c.x"])
    assert sorted(res) == ["c.x", "time"]
    assert len(res["time"]) == 6


def test_ecos_proxyfmu_native_process_equals_fmpy(ecospy_host, interop_fmus, counter_reference):
    """ecos' proxyfmu hosts the FMU in a native process: works only with host_env()."""
    res = run_fmu("ecospy", interop_fmus["counter"], step=STEP, stop=STOP, parameters=PARAMS,
                  inputs=INPUTS, instance="c", proxy=True)
    worst = assert_same(res, counter_reference, ["c.x", "c.t", "c.n"])
    print(f"ecospy proxyfmu: max |host - fmpy| = {worst:.3e}")


def test_bad_requests(interop_fmus):
    with pytest.raises(ValueError, match="unknown FMI host"):
        require_host("nohost")
    with pytest.raises(ValueError, match="no variable 'nope'"):
        run_fmu("ecospy", interop_fmus["counter"], step=0.1, stop=1.0, parameters={"nope": 1.0})
    with pytest.raises(ValueError, match="causality 'output'"):
        run_fmu("ecospy", interop_fmus["counter"], step=0.1, stop=1.0, parameters={"x": 1.0})
    with pytest.raises(ValueError, match="whole number of steps"):
        run_fmu("ecospy", interop_fmus["counter"], step=0.3, stop=1.0)
    with pytest.raises(ValueError, match="proxy"):
        run_fmu("libcosimpy", interop_fmus["counter"], step=0.1, stop=1.0, proxy=True)


def test_missing_host_is_reported(monkeypatch):
    import wmr_cosim.hosts.drivers as eh
    monkeypatch.setattr(eh, "host_version", lambda host: None)
    with pytest.raises(HostUnavailable, match="pip install ecospy") as info:
        eh.require_host("ecospy")
    assert info.value.host == "ecospy" and "libtbb12" in info.value.reason


def test_failing_fmu_is_a_host_error(host, tmp_path):
    bad = tmp_path / "Broken.fmu"
    import zipfile
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("modelDescription.xml",
                   '<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" modelName="Broken" '
                   'guid="{00000000-0000-0000-0000-000000000000}"><CoSimulation modelIdentifier="Broken"/>'
                   '<ModelVariables><ScalarVariable name="y" valueReference="0" causality="output">'
                   '<Real/></ScalarVariable></ModelVariables><ModelStructure><Outputs>'
                   '<Unknown index="1"/></Outputs></ModelStructure></fmiModelDescription>')
    with pytest.raises(HostError, match="Broken.fmu"):
        run_fmu(host, bad, step=0.1, stop=1.0, timeout=120)
