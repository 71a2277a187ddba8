"""Clean process exits with pythonfmu FMUs (docs/interop.md, "Aborts at exit").

pythonfmu 0.7.0's library releases its static ``std::shared_ptr<PyState>`` twice at exit (the
static destructor, then its ``__attribute__((destructor))``), which may abort a process after
its work is done. Checked here:

* a minimal native host (``c_host/host.c``: dlopen, instantiate, steps, getReal, free, return
  from main) on WmrPlant and IafcController: the values equal fmpy's, every run exits 0, and
  a probe reads the shared_ptr after the static destructors: empty, thanks to the exit handler
  our slave script registers (``fmus/build.py``);
* the same host on a pythonfmu FMU without that handler (the interop test FMU): the shared_ptr
  is still set, i.e. the upstream fault is there (strict xfail: it tells when pythonfmu is fixed);
* ``wmr-cosim`` leaves through ``os._exit`` with its status (0, 2, 130) and all of its output,
  also through pipes; ``run`` many times in a row exits 0 every time (slow).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tests.interop import c_host
from tests.interop.fmpy_reference import run_jacobi

ROOT = Path(__file__).resolve().parents[2]
IN_CI = os.environ.get("CI", "").lower() == "true"
N_STEPS = 20
STEP = 1e-3
HOST_RUNS = 10  # per FMU; the abort is intermittent in general (deterministic here, see docs)
CLI_RUNS = 50   # tests/interop/exit_repeat.py cli runs 200

UPSTREAM = ("pythonfmu 0.7.0: pythonfmu/pythonfmu-export/src/pythonfmu/PySlaveInstance.cpp resets the "
            "static std::shared_ptr<PyState> pyState in onLibraryUnload() (__attribute__((destructor))) "
            "after its static destructor already released it; fix upstream: reset it from an exit "
            "handler registered when pyState is created, or drop onLibraryUnload() on Linux "
            "(docs/interop.md has the patch)")


# As a user's shell would run them: stdout block-buffered on a pipe (this suite may run with
# PYTHONUNBUFFERED=1, under which nothing would be left in a buffer to lose).
BUFFERED = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}


def _wmr_cosim() -> list[str]:
    exe = Path(sys.executable).with_name("wmr-cosim")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "wmr_cosim.cli"]


@pytest.fixture(scope="module")
def host_exe(tmp_path_factory) -> Path:
    if c_host.gcc() is None:
        if IN_CI:
            pytest.fail("CI=true and gcc is missing: the native host test must run", pytrace=False)
        pytest.skip("gcc is not installed: cannot build the native FMI host")
    return c_host.compile_host(tmp_path_factory.mktemp("c_host"))


@pytest.fixture(scope="module")
def loop_fmus(tmp_path_factory) -> Path:
    """The four FMUs of systems/iafc_circle.toml, built in a subprocess (see conftest.py)."""
    out = tmp_path_factory.mktemp("exit_fmus")
    proc = subprocess.run([sys.executable, "-m", "wmr_cosim.fmus.build", "--out", str(out),
                           "WmrPlant", "IafcController", "Trajectory", "Disturbance"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"build failed:\n{proc.stdout}\n{proc.stderr}"
    return out


# ------------------------------------------------------------------------------- native host

@pytest.mark.parametrize("name", ["WmrPlant", "IafcController"])
def test_native_host_gives_fmpys_values_and_exits_cleanly(host_exe, loop_fmus, tmp_path, name):
    fmu = loop_fmus / f"{name}.fmu"
    unpacked = c_host.unpack(fmu, tmp_path / name)
    ref = run_jacobi({"m": {"fmu": fmu}}, [], start=0.0, step=STEP, n=N_STEPS)
    outcomes = []
    for _ in range(HOST_RUNS):
        p = c_host.run_host(host_exe, unpacked, step=STEP, n_steps=N_STEPS, probe=True)
        outcomes.append((p.returncode, c_host.PROBE_EMPTY in p.stderr))
        assert "freed" in p.stdout, p.stderr[-2000:]
    values = c_host.parse_values(p.stdout, unpacked)
    assert len(values) >= 4
    for var, value in values.items():
        assert value == pytest.approx(float(ref[f"m.{var}"][N_STEPS]), abs=1e-12, rel=1e-12), var
    assert outcomes == [(0, True)] * HOST_RUNS, (
        f"(exit status, shared_ptr empty at exit) per run: {outcomes}; last stderr:\n{p.stderr[-2000:]}")


@pytest.mark.xfail(strict=True, reason=UPSTREAM)
def test_pythonfmu_fmu_without_our_exit_handler_releases_pystate_once_only(host_exe, interop_fmus, tmp_path):
    unpacked = c_host.unpack(interop_fmus["gain"], tmp_path / "gain")
    library = unpacked / "binaries" / "linux64" / "InteropGain.so"
    probe = c_host.pystate_offset(library) is not None  # gone in a reworked pythonfmu: status only
    p = c_host.run_host(host_exe, unpacked, step=STEP, n_steps=N_STEPS, probe=probe)
    assert "freed" in p.stdout, p.stderr[-2000:]
    if probe:
        assert c_host.PROBE_EMPTY in p.stderr, p.stderr[-2000:]
    assert p.returncode == 0, p.stderr[-2000:]


# ------------------------------------------------------------------------------- wmr-cosim

def test_cli_exit_status_and_output_through_pipes(loop_fmus, tmp_path):
    system = ROOT / "systems" / "iafc_circle.toml"
    ok = subprocess.run(_wmr_cosim() + ["validate", str(system), "--fmus", str(loop_fmus)],
                        capture_output=True, text=True, timeout=120, env=BUFFERED)
    assert (ok.returncode, ok.stderr) == (0, "")
    assert ok.stdout.startswith(f"{system}: OK, 4 instances")
    bad = subprocess.run(_wmr_cosim() + ["validate", str(tmp_path / "none.toml")],
                         capture_output=True, text=True, timeout=120, env=BUFFERED)
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.startswith("wmr-cosim: error: ") and "none.toml" in bad.stderr
    usage = subprocess.run(_wmr_cosim() + ["no-such-command"], capture_output=True, text=True, timeout=120)
    assert usage.returncode == 2 and "invalid choice" in usage.stderr
    out = tmp_path / "run.csv"
    run = subprocess.run(_wmr_cosim() + ["run", str(system), "--stop-time", "0.05", "--fmus",
                                         str(loop_fmus), "--out", str(out)],
                         capture_output=True, text=True, timeout=300, env=BUFFERED)
    assert run.returncode == 0, run.stderr
    assert run.stderr.rstrip().endswith(f"results: {out}")
    assert out.read_text().rstrip().rsplit("\n", 1)[-1].startswith("0.05,")


def test_cli_interrupted_exits_130_with_its_message(loop_fmus, tmp_path):
    out = tmp_path / "run.csv"
    # paced to the wall clock (20 s), so that the signal comes while it steps
    p = subprocess.Popen(_wmr_cosim() + ["run", str(ROOT / "systems" / "iafc_circle.toml"), "--quiet",
                                         "--realtime", "--fmus", str(loop_fmus), "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = out.with_name("run.partial.csv")   # a run's rows, until it finishes
    deadline = time.monotonic() + 120
    # in the loop once rows arrive (a condition, not a delay a busy machine outlasts)
    while time.monotonic() < deadline and p.poll() is None and (
            not partial.is_file() or partial.read_bytes().count(b"\n") < 3):
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 130, stderr
    assert "wmr-cosim: interrupted; results up to t = " in stderr and str(partial) in stderr
    assert not out.exists()   # an interrupted run leaves no CSV that looks finished


@pytest.mark.slow
def test_cli_run_exits_0_every_time(loop_fmus):
    from tests.interop.exit_repeat import run_cli

    seen = run_cli(CLI_RUNS, loop_fmus)
    assert dict(seen) == {"exit 0": CLI_RUNS}


# ------------------------------------------------------------------------------- master/exit.py

_PROGRAM = textwrap.dedent("""
    import atexit, sys, threading, time
    from wmr_cosim.master.exit import run_then_exit

    def slow():
        time.sleep(0.2)
        print("thread done", flush=True)

    atexit.register(lambda: print("atexit ran", file=sys.stderr))
    threading.Thread(target=slow).start()

    def main():
        sys.stdout.write("x" * 300_000 + "\\n")   # more than a pipe holds, still buffered
        what = sys.argv[1]
        if what == "raise":
            raise RuntimeError("boom")
        if what == "exit":
            sys.exit(7)
        if what == "message":
            sys.exit("bad input")
        return int(what)

    run_then_exit(main)
""")


@pytest.mark.parametrize("what, status", [("0", 0), ("2", 2), ("130", 130), ("exit", 7),
                                          ("message", 1), ("raise", 1)])
def test_run_then_exit_keeps_status_output_and_exit_work(what, status):
    p = subprocess.run([sys.executable, "-c", _PROGRAM, what], capture_output=True, text=True,
                       timeout=60, env=BUFFERED)
    assert p.returncode == status, p.stderr
    assert p.stdout.startswith("x" * 300_000 + "\n")
    assert "thread done" in p.stdout        # non-daemon threads joined first
    assert p.stderr.rstrip().endswith("atexit ran")
    if what == "raise":
        assert "RuntimeError: boom" in p.stderr
    if what == "message":
        assert "bad input" in p.stderr


def test_exit_process_reports_a_closed_stdout_as_120():
    code = "from wmr_cosim.master.exit import exit_process\nprint('x' * 100)\nexit_process(0)"
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         env=BUFFERED)
    p.stdout.close()  # the reader went away (as `| head -0`)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 120, err


# ------------------------------------------------------------------------------- the upstream patch

@pytest.mark.parametrize("fixed", [False, True])
def test_proposed_pythonfmu_patch_on_the_pattern_alone(tmp_path, fixed):
    """c_host/pattern.cpp: pythonfmu's static shared_ptr + destructor function, no Python;
    valgrind sees the second release without the patch of docs/interop.md, none with it."""
    import shutil

    gxx, valgrind = shutil.which("g++"), shutil.which("valgrind")
    if gxx is None or valgrind is None:
        pytest.skip("needs g++ and valgrind")
    exe = tmp_path / "pattern"
    subprocess.run([gxx, "-O1", *(["-DFIX"] if fixed else []), "-o", str(exe),
                    str(Path(c_host.__file__).with_name("pattern.cpp"))], check=True, timeout=120)
    p = subprocess.run([valgrind, "-q", "--error-exitcode=9", str(exe)], capture_output=True,
                       text=True, timeout=300)
    assert "instantiated; returning from main" in p.stdout
    if fixed:
        assert (p.returncode, p.stderr) == (0, "")
    else:
        assert p.returncode == 9 and "Invalid read" in p.stderr and "finalizePythonInterpreter" in p.stderr
