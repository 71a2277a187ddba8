"""examples/robot_c/robot.c (issue 31): it compiles with ``gcc -std=c99 -O2 -Wall -Werror``, passes
every row of ``wmr-cosim check-hardware`` in lockstep and real time, and the master runs
systems/iafc_circle_hil.toml against it in both modes. Its plant is a placeholder (the reduced
WMR dynamics with explicit Euler, where the emulator integrates with RK4), so the run is compared
with the all-FMU run within a tolerance, not bit for bit."""
from __future__ import annotations

import csv
import json
import os
import select
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from wmr_cosim.master.system import load_system
from tests.hil.conftest import ROOT, system_file
from tests.hil.test_check import LOCKSTEP_RULES, REALTIME_RULES, check

pytestmark = pytest.mark.slow
SOURCE = ROOT / "examples" / "robot_c" / "robot.c"


@pytest.fixture(scope="module")
def robot_binary(tmp_path_factory):
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not installed: the C robot example cannot be compiled (.ci/run installs it)")
    out = tmp_path_factory.mktemp("robot_c") / "robot"
    done = subprocess.run([gcc, "-std=c99", "-O2", "-Wall", "-Werror", "-o", str(out), str(SOURCE), "-lm"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"robot.c does not compile cleanly:\n{done.stderr}"
    return out


@pytest.fixture
def c_robot(robot_binary):
    """Factory of robot processes on 127.0.0.1:<free port>; returns the port."""
    procs = []

    def spawn(*args: str) -> int:
        proc = subprocess.Popen([str(robot_binary), "--port", "0", "--duration", "60", *args],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(proc)
        ready, _, _ = select.select([proc.stdout], [], [], 10.0)
        line = proc.stdout.readline() if ready else ""
        assert "listening on udp://127.0.0.1:" in line, f"the robot did not start: {line!r}"
        return int(line.split("udp://127.0.0.1:")[1].split()[0])

    yield spawn
    for proc in procs:
        proc.terminate()
        out, err = proc.communicate(timeout=10.0)
        assert proc.returncode == 0, err                  # SIGTERM: a clean stop with its counters
        assert "robot: stopped: received" in out


@pytest.mark.parametrize("mode, rules", [("lockstep", LOCKSTEP_RULES), ("realtime", REALTIME_RULES)])
def test_the_c_robot_passes_every_rule(capsys, c_robot, mode, rules):
    port = c_robot(*(["--lockstep"] if mode == "lockstep" else []), "--session-timeout", "0.5")
    status, rows, out = check(capsys, port, "--mode", mode)
    print(out)
    assert set(rows) == rules
    assert status == 0 and set(rows.values()) == {"PASS"}


def test_the_c_robot_passes_with_a_key(capsys, c_robot, tmp_path):
    key = tmp_path / "key"
    key.write_text("a key of more than sixteen bytes\n")
    port = c_robot("--lockstep", "--session-timeout", "0.5", "--key-file", str(key))
    status, rows, out = check(capsys, port, "--key-file", str(key))
    assert status == 0 and set(rows.values()) == {"PASS"} and "key: wrong tag" in rows, out


def _rows(path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        data = list(csv.reader(f))
    return {name.split(" [")[0]: np.array([float(r[i]) for r in data[1:]]) for i, name in enumerate(data[0])}


def _run(path, port: int, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "wmr_cosim.cli", "run", str(path), "--set", f"plant.port={port}",
                           "--stop-time", "2", *extra], cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_master_runs_against_the_c_robot(hil_fmus, tmp_path, c_robot, mode):
    stop = 2.0
    ref = load_system(system_file(tmp_path, hil_fmus, "iafc_circle.toml", out="fmu.csv", stop=stop)).run(progress=False)
    port = c_robot(*(["--lockstep"] if mode == "lockstep" else []))
    path = system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out=f"c_{mode}.csv")
    js = tmp_path / f"c_{mode}.json"
    t0 = time.perf_counter()
    done = _run(path, port, "--summary", str(js),
                *(["--set", "plant.mode=realtime", "--realtime"] if mode == "realtime" else []))
    wall = time.perf_counter() - t0
    assert done.returncode == 0, done.stderr
    res = _rows(tmp_path / f"c_{mode}.csv")
    assert len(res["time"]) == len(ref["time"]) == 2001 and res["time"][-1] == pytest.approx(stop, abs=1e-9)
    link = json.loads(js.read_text())["links"]["plant"]
    dist = np.hypot(res["plant.x"] - ref["plant.x"], res["plant.y"] - ref["plant.y"])
    travelled = float(np.hypot(np.diff(res["plant.x"]), np.diff(res["plant.y"])).sum())
    print(f"{mode}: the C robot travelled {travelled:.3f} m; distance from the all-FMU run max "
          f"{1e3 * dist.max():.3f} mm, final {1e3 * dist[-1]:.3f} mm; wall {wall:.2f} s; link {link['counters']}")
    assert travelled > 0.5                 # its plant moved, along the circle (0.99 m in 2 s) ...
    assert dist.max() > 0.0                # ... its own plant, not a copy of the emulator's
    if mode == "lockstep":
        # Euler instead of RK4: within 2 mm of the all-FMU run (0.23 mm measured); one reply per step
        assert dist.max() < 2e-3 and link["counters"]["replies"] == 2001 and link["counters"]["lost"] == 0
    else:
        # One to two samples more delay and stale steps that depend on the machine's load: max
        # 6-12 mm measured alone, 97 mm (final 23 mm) with two other test suites running.
        assert dist[-1] < 0.05 and dist.max() < 0.15
        assert link["counters"]["replies"] > 1000 and wall > stop    # streamed, paced to the wall clock
