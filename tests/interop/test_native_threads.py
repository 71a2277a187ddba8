"""Native host threads keep their Python thread state between FMI calls (fmus/thread_states.py;
docs/interop.md, "What a native host pays per call").

* the module alone, on every CPython found here (``thread_states_harness.py`` with native threads
  from ``c_host/calls.c``): a Python thread is left alone; a native thread keeps one thread state
  for all its calls; the states of ended threads are deleted when a new thread comes (3.12+: by a
  thread of ours); their number stays bounded under thread churn; the limit holds; a forked child
  forgets the parent's; the process still leaves through Py_Finalize with status 0; switched
  off, every call gets a new thread state (pythonfmu's own behaviour);
* the C host (``c_host/host.c``) on WmrPlant and IafcController built from this repository, in
  each of its modes (single with free and re-instantiate, one thread per instance, a thread
  pool, a new thread per call), switched on and off: fmpy's values (bit for bit), exit status 0,
  and the Python thread states of the process within the bound below;
* fmpy (a Python host): nothing kept, from the main thread and from a threading.Thread.

The bound (``host.c -c`` walks PyInterpreterState_ThreadHead): 1 (pythonfmu's interpreter
thread) + the host threads alive that made FMI calls + those that ended since a new thread last
made its first call (their states go at that moment; a thread whose exit the kernel has not
finished when it is looked for goes at the next one).
"""
from __future__ import annotations

import glob
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.interop import c_host
from tests.interop.fmpy_reference import run_jacobi

ROOT = Path(__file__).resolve().parents[2]
HARNESS = Path(__file__).with_name("thread_states_harness.py")
MODULE = ROOT / "fmus" / "thread_states.py"
IN_CI = os.environ.get("CI", "").lower() == "true"
SWITCH = "WMR_COSIM_FMU_THREAD_STATES"
STEP = 1e-3

INPUTS = {
    "WmrPlant": {"tau_r": 0.5, "tau_l": 0.3, "tau_d_r": 0.05},
    "IafcController": {"x_r": 1.0, "y_r": 0.2, "phi_r": 1.5, "v_r": 0.5, "omega_r": 0.5, "x": 0.98,
                       "y": 0.01, "phi": 1.54, "v": 0.45, "dtheta_r": 4.0, "dtheta_l": 3.5},
}


def _need_gcc():
    if c_host.gcc() is None:
        if IN_CI:
            pytest.fail("CI=true and gcc is missing: the native host tests must run", pytrace=False)
        pytest.skip("gcc is not installed: cannot build the native threads")


@pytest.fixture(scope="module")
def calls_so(tmp_path_factory) -> Path:
    _need_gcc()
    out = tmp_path_factory.mktemp("calls") / "calls.so"
    subprocess.run([c_host.gcc(), "-O1", "-Wall", "-Werror", "-shared", "-fPIC", "-pthread", "-o", str(out),
                    str(Path(c_host.__file__).with_name("calls.c"))], check=True, timeout=120)
    return out


def _pythons() -> list[str]:
    """This interpreter, and other CPython 3.11+ installed beside it (pyenv) or on PATH."""
    found = {sys.executable: sys.version_info[:2]}
    candidates = [shutil.which(f"python3.{m}") for m in range(11, 16)]
    candidates += glob.glob(str(Path(sys.base_prefix).parent / "3.1*" / "bin" / "python3.1*"))
    for exe in filter(None, candidates):
        if not os.path.basename(exe)[len("python3."):].isdigit():
            continue
        try:
            p = subprocess.run([exe, "-c", "import sys; print(*sys.version_info[:2])"], capture_output=True,
                               text=True, timeout=60)
        except OSError:
            continue
        if p.returncode == 0:
            version = tuple(map(int, p.stdout.split()))
            if version >= (3, 11) and version not in found.values():
                found[exe] = version
    return list(found)


def _harness(python: str, calls_so: Path, *args: str, env: dict | None = None) -> tuple[dict, subprocess.CompletedProcess]:
    p = subprocess.run([python, str(HARNESS), str(MODULE), str(calls_so), *args], capture_output=True,
                       text=True, timeout=300, env=env)
    assert p.returncode == 0, f"{python}: exit status {p.returncode}\n{p.stderr[-3000:]}"
    assert p.stderr == "", p.stderr[-3000:]
    return json.loads(p.stdout), p


@pytest.mark.parametrize("python", _pythons(), ids=lambda exe: Path(exe).name)
@pytest.mark.parametrize("delete", ["default", "own-thread"])
def test_thread_states_module_alone(calls_so, python, delete):
    if delete == "own-thread" and python != sys.executable:
        pytest.skip("the deleting thread is the default from 3.12 on")
    env = {k: v for k, v in os.environ.items() if k != SWITCH}
    args = ["--fork"] + (["--delete-in-own-thread"] if delete == "own-thread" else [])
    out, _ = _harness(python, calls_so, *args, env=env)
    base = out["base"]
    assert out["enabled"] and out["offset"] is not None, out
    # a Python thread calling through C (fmpy's way): its own state, nothing kept
    py = out["python_thread"]
    assert (py["calls"], py["states_per_thread"], py["kept_now"], py["kept"], py["thread_states"]) == \
        (20, [1], 0, 0, base)
    # native threads: one thread state for all 50 calls of each; kept after the threads ended
    nat = out["native"]
    assert (nat["states_per_thread"], nat["kept_now"], nat["kept"], nat["thread_states"], nat["kept_stays"]) == \
        ([1, 1, 1], 3, 3, base + 3, True)
    # the next native threads delete the ended threads' states
    again = out["native_again"]
    assert (again["states_per_thread"], again["counts"]["deleted"], again["thread_states"]) == \
        ([1, 1, 1], 3, base + 3)
    # 150 short-lived threads, two at a time: one state each; never more than the states of the
    # last two and of two whose exit the kernel had not finished when the next ones looked
    churn = out["churn"]
    assert (churn["calls"], churn["threads"], churn["kept_now"]) == (450, 150, 150)
    assert churn["states_per_thread"] == [1] * 150
    assert churn["kept"] <= 4 and churn["thread_states"] <= base + 4, churn
    assert churn["counts"]["kept"] - churn["counts"]["deleted"] == churn["kept"]
    # the same with 4 threads at a time (300 times) and some Python work in every call: threads
    # that are kept while another one sweeps (and lists /proc without the GIL) keep their state
    busy = out["churn_busy"]
    assert (busy["calls"], busy["threads"], busy["kept_stays"]) == (12000, 1200, True)
    assert busy["states_per_thread"] == [1] * 1200 and busy["thread_states"] <= base + 8, busy
    # at most `limit` states kept: a refused thread is served as pythonfmu serves it (a state a
    # call) and asks again at its next call; a kept state stays its thread's for the rest
    lim = out["limit"]
    assert lim["threads"] == 4 and lim["kept"] <= 2 and lim["kept_now"] >= 1 and lim["kept_stays"], lim
    assert max(lim["states_per_thread"]) <= 4
    assert lim["counts"]["refused"] - busy["counts"]["refused"] >= 2  # 4 alive at once, 2 places
    assert out["python_thread_again"]["kept_now"] == 0
    # a forked child forgets (never deletes) the parent's states and keeps its own threads' states
    child = out["child"]
    assert out["child_status"] == 0 and child is not None
    assert child["counts"]["forgotten"] == lim["kept"] and child["states_per_thread"] == [1, 1]


def test_thread_states_module_switched_off(calls_so):
    out, _ = _harness(sys.executable, calls_so, env={**os.environ, SWITCH: "off"})
    assert out["offset"] is None and not out["enabled"]
    assert out["native"]["states_per_thread"] == [50, 50, 50]  # a new thread state every call
    assert out["native"]["thread_states"] == out["base"] and out["churn"]["counts"]["kept"] == 0


# ------------------------------------------------------------------------------- the C host

@pytest.fixture(scope="module")
def host_exe(tmp_path_factory) -> Path:
    _need_gcc()
    return c_host.compile_host(tmp_path_factory.mktemp("c_host"))


@pytest.fixture(scope="module")
def two_fmus(tmp_path_factory) -> dict[str, Path]:
    """WmrPlant and IafcController built from this repository, in a subprocess (see conftest.py)."""
    out = tmp_path_factory.mktemp("native_fmus")
    proc = subprocess.run([sys.executable, "-m", "wmr_cosim.fmus.build", "--out", str(out), "WmrPlant",
                           "IafcController"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"build failed:\n{proc.stdout}\n{proc.stderr}"
    return {n: out / f"{n}.fmu" for n in ("WmrPlant", "IafcController")}


@pytest.fixture(scope="module")
def references(two_fmus) -> dict:
    refs = {}
    for name, fmu in two_fmus.items():
        for n in (0, 30):
            ref = run_jacobi({"m": {"fmu": fmu, "parameters": INPUTS[name]}}, [], start=0.0, step=STEP, n=n)
            refs[name, n] = {k[2:]: float(v[n]) for k, v in ref.items() if k != "time"}
    return refs


#: (mode, threads, instances, rounds, steps): every mode frees and re-instantiates (rounds >= 2)
MODES = [
    ("single", 1, 1, 3, 30),
    ("threads", 3, 3, 2, 30),
    ("pool", 3, 4, 2, 30),
    ("churn", 3, 3, 2, 30),
    ("pool", 2, 2, 2, 0),  # instantiate, initialise, free: no step at all
]


def _bound(mode: str, threads: int, instances: int) -> int:
    """The most Python thread states the process may hold after a round (see the module doc)."""
    if mode == "single":
        return 2
    if mode == "pool":
        return 1 + threads
    return 1 + 2 * (threads if mode == "threads" else instances)


@pytest.mark.parametrize("switch", ["on", "off"])
@pytest.mark.parametrize("mode, threads, instances, rounds, steps", MODES,
                         ids=[f"{m[0]}-j{m[1]}-n{m[2]}-r{m[3]}-s{m[4]}" for m in MODES])
@pytest.mark.parametrize("name", ["WmrPlant", "IafcController"])
def test_c_host_modes_give_fmpys_values(host_exe, two_fmus, references, tmp_path, name, mode, threads,
                                        instances, rounds, steps, switch):
    from wmr_cosim.hosts.env import host_env

    unpacked = c_host.unpack(two_fmus[name], tmp_path / name)
    env = host_env({**os.environ, SWITCH: switch})
    p = c_host.run_host(host_exe, unpacked, step=STEP, n_steps=steps, mode=mode, threads=threads,
                        instances=instances, rounds=rounds, inputs=INPUTS[name], count=True, env=env,
                        timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "freed; still loaded after dlclose: yes" in p.stdout
    ref = references[name, steps]
    if mode == "single":
        got = [c_host.parse_values(p.stdout, unpacked)]  # the last round's values
    else:
        by = c_host.parse_instances(p.stdout, unpacked)
        n_inst = threads if mode == "threads" else instances
        assert sorted(by) == [(r, i) for r in range(rounds) for i in range(n_inst)]
        got = list(by.values())
    for values in got:
        assert len(values) >= 10
        assert values == {k: ref[k] for k in values}  # bit for bit
    states = c_host.parse_thread_states(p.stdout)
    assert len(states) == rounds + (mode == "pool")
    if switch == "off":
        assert states == [1] * len(states)  # pythonfmu's interpreter thread only
    else:
        assert 2 <= max(states) <= _bound(mode, threads, instances), states


def test_c_host_many_threads_stay_bounded(host_exe, two_fmus, tmp_path):
    """A new thread for every call of 3 instances over 200 steps: more than 600 threads have
    ended, the process never holds more than the bound."""
    unpacked = c_host.unpack(two_fmus["WmrPlant"], tmp_path / "plant")
    p = c_host.run_host(host_exe, unpacked, step=STEP, n_steps=200, mode="churn", instances=3, rounds=3,
                        inputs=INPUTS["WmrPlant"], count=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    states = c_host.parse_thread_states(p.stdout)
    assert len(states) == 3 and max(states) <= _bound("churn", 2, 3), states


# ------------------------------------------------------------------------------- fmpy

_FMPY = textwrap.dedent("""
    import json, sys, threading
    import pythonfmu  # noqa: F401  (see conftest.py)
    from tests.interop.fmpy_reference import run_jacobi
    fmu, inputs = sys.argv[1], json.loads(sys.argv[2])
    out = {}
    def run(key):
        ref = run_jacobi({"m": {"fmu": fmu, "parameters": inputs}}, [], start=0.0, step=1e-3, n=30)
        out[key] = float(ref["m.x"][-1])
    run("main")
    t = threading.Thread(target=run, args=("thread",))
    t.start(); t.join()
    reg = sys.modules["_wmrfmu_thread_states_1"]
    print(json.dumps({"x": out, "offset": reg.offset, "kept": len(reg.kept), "counts": reg.counts}))
""")


def test_fmpy_threads_keep_nothing(two_fmus):
    p = subprocess.run([sys.executable, "-c", _FMPY, str(two_fmus["WmrPlant"]), json.dumps(INPUTS["WmrPlant"])],
                       capture_output=True, text=True, timeout=300, cwd=ROOT,
                       env={k: v for k, v in os.environ.items() if k != SWITCH})
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout.splitlines()[-1])
    assert out["offset"] is not None  # keeping is active in this process ...
    assert out["kept"] == 0 and out["counts"]["kept"] == 0  # ... and nothing needed it
    assert out["x"]["main"] == out["x"]["thread"]


# ------------------------------------------------------------------------------- the pythonfmu patch

@pytest.mark.parametrize("keep", [False, True], ids=["pythonfmu-0.7.0", "proposed"])
def test_proposed_pythonfmu_patch_without_an_fmu(tmp_path, keep):
    """c_host/gilstate_patch.cpp: pythonfmu's py_safe_run on native threads, as it is and with the
    thread_local keeper docs/interop.md proposes: both leave no thread state behind when the
    threads end, a thread ending after Py_Finalize is harmless, and the process exits 0."""
    import sysconfig

    from wmr_cosim.hosts.env import HostEnvError, host_env, libpython_path

    gxx = shutil.which("g++")
    include = sysconfig.get_paths()["include"]
    if gxx is None or not (Path(include) / "Python.h").is_file():
        pytest.skip("needs g++ and the Python headers")
    try:
        libpython = libpython_path()
    except HostEnvError as e:
        pytest.skip(str(e))
    exe = tmp_path / "gilstate"
    subprocess.run([gxx, "-O1", "-pthread", "-Wall", "-Werror", *(["-DKEEP"] if keep else []), "-o", str(exe),
                    str(Path(c_host.__file__).with_name("gilstate_patch.cpp")), f"-I{include}", str(libpython),
                    f"-Wl,-rpath,{libpython.parent}"], check=True, timeout=300)
    p = subprocess.run([str(exe), "3", "2000"], capture_output=True, text=True, timeout=300, env=host_env())
    assert p.returncode == 0, p.stderr[-3000:]
    batches = [line for line in p.stdout.splitlines() if line.startswith("batch ")]
    assert len(batches) == 2 and all(line.endswith("thread states after: 1") for line in batches), p.stdout
    assert "finalized; the late thread ended after Py_Finalize" in p.stdout
