"""Fixtures of the hardware-in-the-loop tests: loopback only (127.0.0.1), ephemeral ports,
every wait bounded. The emulator runs in a thread (lockstep: the FMU waits for each reply, so
sharing the interpreter costs nothing) or as a `wmr-cosim emulate-hardware` process (real time:
it must keep its own clock while the master runs)."""
from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wmr_cosim.hil.emulator import HardwareEmulator

ROOT = Path(__file__).resolve().parents[2]
HIL_FMUS = ["Trajectory", "Disturbance", "IafcController", "WmrPlant", "RemotePlant"]


@pytest.fixture(scope="session")
def hil_fmus(tmp_path_factory) -> Path:
    from wmr_cosim.fmus.build import build_all

    out = tmp_path_factory.mktemp("hil_fmus")
    build_all(out, HIL_FMUS)
    return out


def system_file(tmp_path: Path, fmus: Path, source: str, *, out: str = "out.csv", plant: dict | None = None,
                stop: float | None = None) -> Path:
    """A copy of systems/<source> with the FMUs from ``fmus``, its output in tmp_path, and the
    plant parameters updated with ``plant``."""
    import tomllib

    with open(ROOT / "systems" / source, "rb") as f:
        doc = tomllib.load(f)
    for inst in doc["instances"].values():
        inst["fmu"] = str(fmus / Path(inst["fmu"]).name)
    doc["system"]["output"] = str(tmp_path / out)
    if stop is not None:
        doc["system"]["stop"] = stop
    if plant:
        doc["instances"]["plant"].setdefault("parameters", {}).update(plant)
    path = tmp_path / source.replace(".toml", f"_{Path(out).stem}.toml")
    _write_toml(doc, path)
    return path


def _write_toml(doc: dict, path: Path) -> None:
    import tomli_w

    path.write_text(tomli_w.dumps(doc))


@pytest.fixture
def emulator():
    """Factory of in-thread emulators on 127.0.0.1:<free port>, all stopped after the test."""
    made = []

    def make(**kw) -> HardwareEmulator:
        emu = HardwareEmulator(host="127.0.0.1", port=0, **kw)
        made.append(emu)
        emu.start_thread()
        return emu

    yield make
    for emu in made:
        emu.stop()
        emu.join(5.0)
        emu.close()


def first_line_with(proc, marker: str, seconds: float) -> str | None:
    """The first line of ``proc``'s stdout containing ``marker`` within ``seconds``, else None."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], max(deadline - time.monotonic(), 0.0))
        if not ready:
            return None
        line = proc.stdout.readline()
        if not line:
            return None
        if marker in line:
            return line
    return None


@pytest.fixture
def emulator_process():
    """Factory of `wmr-cosim emulate-hardware --port 0 ...` processes; returns (process, port)."""
    procs = []

    def spawn(*args: str, duration: float = 60.0):
        cmd = [sys.executable, "-m", "wmr_cosim.cli", "emulate-hardware", "--port", "0",
               "--duration", str(duration), *args]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, "PYTHONPATH": str(ROOT)})
        procs.append(proc)
        line = first_line_with(proc, "udp://127.0.0.1:", 20.0)
        if line is not None:
            return proc, int(line.split("udp://127.0.0.1:")[1].split()[0].rstrip(";"))
        proc.kill()
        raise AssertionError(f"the emulator did not start: {proc.stderr.read()}")

    yield spawn
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5.0)
        proc.stdout.close()
        proc.stderr.close()
