"""Our FMI 3.0 FMUs (``build --fmi-version 3``, pythonfmu3) in a minimal native FMI 3.0 host
(``c_host/host3.c``: dlopen, fmi3InstantiateCoSimulation ... fmi3FreeInstance, return from main),
as ``test_exits.py`` checks the FMI 2.0 ones in ``host.c``: the values equal fmpy's, every run
exits 0, and a probe reads each library's static ``std::shared_ptr<PyState>`` after the static
destructors: empty, i.e. the slave script's exit fix ran for pythonfmu3's library too and its
destructor function releases nothing a second time (docs/interop.md, "FMI 3.0 FMUs"). With
several FMUs and several instances of each in one process, freed and instantiated again. The
control (strict xfail): an FMU built by pythonfmu3's own builder, without our exit fix, still has
its shared_ptr set; and valgrind (slow) sees that FMU's second release, and none for ours.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pythonfmu3")

from tests.interop import c_host  # noqa: E402
from tests.interop.c_host import host3  # noqa: E402

IN_CI = os.environ.get("CI", "").lower() == "true"
NAMES = ("Trajectory", "WmrPlant", "IafcController")
STEP = 1e-3
N_STEPS = 20
HOST_RUNS = 3  # per FMU; the FMI 2.0 fault was deterministic here (docs/interop.md)
#: constant inputs, so that the plant and the controller have something to do (N m; m, rad, m/s)
INPUTS = {
    "Trajectory": {},
    "WmrPlant": {"tau_r": 0.4, "tau_l": 0.25, "tau_d_r": 0.01, "tau_d_l": -0.02},
    "IafcController": {"x_r": 1.0, "y_r": 0.02, "phi_r": 1.56, "dx_r": -0.01, "dy_r": 0.5,
                       "dphi_r": 0.5, "v_r": 0.5, "omega_r": 0.5, "x": 0.99, "y": 0.0,
                       "phi": 1.5, "v": 0.45, "omega": 0.48, "dtheta_r": 5.0, "dtheta_l": 4.5},
}


@pytest.fixture(scope="module")
def host3_exe(tmp_path_factory):
    if c_host.gcc() is None:
        if IN_CI:
            pytest.fail("CI=true and gcc is missing: the native FMI 3.0 host test must run", pytrace=False)
        pytest.skip("gcc is not installed: cannot build the native FMI 3.0 host")
    return host3.compile_host3(tmp_path_factory.mktemp("c_host3"))


@pytest.fixture(scope="module")
def fmus3(tmp_path_factory) -> dict[str, host3.Fmu3]:
    """Trajectory, WmrPlant and IafcController as FMI 3.0, built in a subprocess (the builder
    imports the slave scripts: see conftest.py) and unpacked: {name: Fmu3}."""
    out = tmp_path_factory.mktemp("fmus3")
    proc = subprocess.run([sys.executable, "-m", "wmr_cosim.fmus.build", "--out", str(out),
                           "--fmi-version", "3", *NAMES], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"build failed:\n{proc.stdout}\n{proc.stderr}"
    return {n: host3.Fmu3(c_host.unpack(out / f"{n}.fmu", out / n)) for n in NAMES}


@pytest.fixture(scope="module")
def reference(fmus3) -> dict[str, dict[str, float]]:
    """fmpy's values after N_STEPS, per FMU."""
    return {n: host3.fmpy_values(f, INPUTS[n], step=STEP, n_steps=N_STEPS) for n, f in fmus3.items()}


def _assert_equal(values: dict[str, float], ref: dict[str, float], what: str) -> None:
    assert set(values) == set(ref), what
    for var, value in values.items():
        assert value == pytest.approx(ref[var], abs=1e-12, rel=1e-12), f"{what}: {var}"


@pytest.mark.parametrize("name", NAMES)
def test_fmi3_host_gives_fmpys_values_and_exits_cleanly(host3_exe, fmus3, reference, name):
    fmu = fmus3[name]
    outcomes = []
    for _ in range(HOST_RUNS):
        p = host3.run_host3(host3_exe, [fmu], [INPUTS[name]], step=STEP, n_steps=N_STEPS)
        outcomes.append((p.returncode, host3.PROBE_EMPTY.format(0) in p.stderr))
        assert "freed" in p.stdout, p.stderr[-2000:]
        values = host3.parse_host3(p.stdout, [fmu])
        assert list(values) == [(0, 0, 0)]
        _assert_equal(values[0, 0, 0], reference[name], name)
    assert len(reference[name]) >= 3 and any(abs(v) > 1e-6 for v in reference[name].values())
    assert outcomes == [(0, True)] * HOST_RUNS, (
        f"(exit status, shared_ptr empty at exit) per run: {outcomes}; last stderr:\n{p.stderr[-2000:]}")


def test_fmi3_host_with_three_fmus_and_instances_in_one_process(host3_exe, fmus3, reference):
    """Three FMUs, three instances of each, the whole life cycle twice (free, instantiate again):
    every instance has fmpy's values, and the process exits 0 with all three libraries' shared_ptr
    empty after the static destructors."""
    fmus = [fmus3[n] for n in NAMES]
    p = host3.run_host3(host3_exe, fmus, [INPUTS[n] for n in NAMES], step=STEP, n_steps=N_STEPS,
                        instances=3, rounds=2)
    assert "freed" in p.stdout, p.stderr[-2000:]
    values = host3.parse_host3(p.stdout, fmus)
    assert sorted(values) == [(r, k, j) for r in range(2) for k in range(3) for j in range(3)]
    for (r, k, j), got in values.items():
        _assert_equal(got, reference[NAMES[k]], f"round {r}, {NAMES[k]} instance {j}")
    assert p.returncode == 0, p.stderr[-2000:]
    for k in range(3):
        assert host3.PROBE_EMPTY.format(k) in p.stderr, p.stderr[-2000:]


UPSTREAM = ("pythonfmu3 0.3.4: its export library (the same PySlaveInstance.cpp as pythonfmu 0.7.0) resets "
            "the static std::shared_ptr<PyState> pyState in finalizePythonInterpreter() "
            "(__attribute__((destructor))) after its static destructor already released it; our slave "
            "scripts' exit fix empties it first (docs/interop.md, 'Aborts at exit')")


@pytest.mark.xfail(strict=True, reason=UPSTREAM)
def test_pythonfmu3_fmu_without_our_exit_fix_releases_pystate_once_only(host3_exe, tmp_path):
    """The control: an FMU built by pythonfmu3's own builder (fmus_src/interop_tiny3.py) runs to
    its values and exits 0, but its library's shared_ptr is still set when the destructor function
    releases it again (silent here; valgrind shows the invalid read: docs/interop.md)."""
    src = Path(__file__).parent / "fmus_src" / "interop_tiny3.py"
    proc = subprocess.run([sys.executable, "-m", "pythonfmu3", "build", "-f", str(src), "-d", str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr}"
    fmu = host3.Fmu3(c_host.unpack(tmp_path / "InteropTiny3.fmu", tmp_path / "tiny"))
    p = host3.run_host3(host3_exe, [fmu], [{}], step=STEP, n_steps=5)
    assert (p.returncode, "freed" in p.stdout) == (0, True), p.stderr[-2000:]
    assert host3.parse_host3(p.stdout, [fmu]) == {(0, 0, 0): {"n": 5.0}}
    assert host3.PROBE_EMPTY.format(0) in p.stderr, p.stderr[-2000:]


@pytest.mark.slow  # valgrind: about 15 s per run
@pytest.mark.parametrize("ours", [True, False], ids=["WmrPlant", "pythonfmu3-built"])
def test_valgrind_sees_the_second_release_only_without_our_exit_fix(host3_exe, fmus3, tmp_path, ours):
    """What the probe stands for, seen directly: valgrind finds the freed control block read again
    in the library's destructor function (finalizePythonInterpreter) for the FMU without our exit
    fix, and no invalid access there for ours (docs/interop.md, reproduction 7 with host3)."""
    import shutil

    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("needs valgrind")
    if ours:
        fmu = fmus3["WmrPlant"]
    else:
        src = Path(__file__).parent / "fmus_src" / "interop_tiny3.py"
        subprocess.run([sys.executable, "-m", "pythonfmu3", "build", "-f", str(src), "-d", str(tmp_path)],
                       capture_output=True, check=True, timeout=300)
        fmu = host3.Fmu3(c_host.unpack(tmp_path / "InteropTiny3.fmu", tmp_path / "tiny"))
    p = host3.run_host3(host3_exe, [fmu], [{}], step=STEP, n_steps=5, probe=False, wrapper=(valgrind,),
                        extra_env={"PYTHONMALLOC": "malloc"}, timeout=900)
    assert p.returncode == 0 and "freed" in p.stdout, p.stderr[-3000:]
    # a valgrind report: "Invalid read ...", the stack of the access ("at"/"by" lines), then
    # "Address ..." and the stacks of the block's allocation and release: the access's stack only
    stacks = [r.split("Address", 1)[0] for r in p.stderr.split("Invalid ")[1:]]
    in_fini = [s for s in stacks if "finalizePythonInterpreter" in s]
    assert bool(in_fini) is not ours, p.stderr[-3000:]
