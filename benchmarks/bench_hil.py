"""Benchmark of hardware in the loop: round trip per step and real-time overruns.

The paper's IAFC loop (systems/iafc_circle_hil.toml) with RemotePlant against
`wmr-cosim emulate-hardware` in a separate process on loopback:

1. lockstep, unpaced: round trip per step (command out -> emulator steps -> measurement back);
2. real time at 1 kHz (``System.run(realtime=1.0)``), 10,000 steps: round trip of the
   acknowledged commands (includes waiting for the emulator's next 1 ms tick), master
   overruns per 10,000 steps and worst lateness, stale steps; and the same pacing with the
   all-FMU system (WmrPlant) as the baseline of the master's own pacing.

Prints numbers, asserts nothing. Usage: .venv/bin/python benchmarks/bench_hil.py [--steps N] [--loss PCT]
"""
from __future__ import annotations

import argparse
import select
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


from wmr_cosim.components import hil  # noqa: E402
from wmr_cosim.components.plant import PLANT_OUTPUTS  # noqa: E402
from tests.hil.conftest import HIL_FMUS, _write_toml  # noqa: E402


def emulator(*args):
    proc = subprocess.Popen([sys.executable, "-m", "wmr_cosim.master.cli", "emulate-hardware", "--port", "0",
                             "--duration", "600", "--params-from", str(ROOT / "systems" / "iafc_circle.toml"),
                             *args], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 30.0)
    line = proc.stdout.readline() if ready else ""
    if "udp://127.0.0.1:" not in line:
        proc.kill()
        raise SystemExit(f"emulator did not start: {line!r}")
    return proc, int(line.split("udp://127.0.0.1:")[1].split(" ")[0])


def system(tmp: Path, fmus: Path, source: str, steps: int, plant: dict | None = None) -> Path:
    with open(ROOT / "systems" / source, "rb") as f:
        doc = tomllib.load(f)
    for inst in doc["instances"].values():
        inst["fmu"] = str(fmus / Path(inst["fmu"]).name)
    doc["system"]["output"] = str(tmp / (Path(source).stem + ".csv"))
    doc["system"]["stop"] = steps * doc["system"]["step"]
    if plant is not None:
        doc["instances"]["plant"]["parameters"].update(plant)
        doc["instances"]["plant"]["record"] = list(PLANT_OUTPUTS) + [f"hil_{c}" for c in hil.COUNTERS] + ["hil_rtt"]
    path = tmp / f"bench_{Path(source).stem}.toml"
    _write_toml(doc, path)
    return path


def stop(proc):
    proc.terminate()
    proc.wait(10)
    proc.stdout.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--loss", type=float, default=0.0, help="emulator packet loss in percent (real-time run)")
    args = ap.parse_args()
    from wmr_cosim.fmus.build import build_all
    from wmr_cosim.master.system import load_system

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        fmus = tmp / "fmus"
        build_all(fmus, HIL_FMUS)
        n = args.steps

        proc, port = emulator("--lockstep")
        try:
            s = load_system(system(tmp, fmus, "iafc_circle_hil.toml", n, {"port": port}))
            res = s.run(progress=False)
        finally:
            stop(proc)
        rtt = res["plant.hil_rtt"][1:]
        print(f"lockstep, unpaced, {n} steps: {s.stats.loop_time:.2f} s wall ({s.stats.realtime_ratio:.1f}x real time); "
              f"round trip mean {1e6 * rtt.mean():.0f} us, median {1e6 * np.median(rtt):.0f} us, "
              f"p99 {1e6 * np.percentile(rtt, 99):.0f} us, max {1e6 * rtt.max():.0f} us; "
              f"plant FMU {1e6 * s.stats.fmu_time_by_instance['plant'] / n:.0f} us/step")

        base = load_system(system(tmp, fmus, "iafc_circle.toml", n))
        base.run(progress=False, realtime=1.0)
        st = base.stats
        print(f"baseline all-FMU, real time 1 kHz, {n} steps: {st.overruns * 10000 / n:.0f} overruns per "
              f"10,000 steps, worst lateness {1e3 * st.worst_lateness:.2f} ms")

        extra = ("--loss", str(args.loss)) if args.loss else ()
        proc, port = emulator(*extra)
        try:
            s = load_system(system(tmp, fmus, "iafc_circle_hil.toml", n, {"port": port, "mode": "realtime"}))
            res = s.run(progress=False, realtime=1.0)
        finally:
            stop(proc)
        st = s.stats
        rtt = res["plant.hil_rtt"][res["plant.hil_rtt"] > 0]
        last = res[-1]
        counts = ", ".join(f"{c} {int(last['plant.hil_' + c])}" for c in hil.COUNTERS)
        err = np.hypot(res["controller.e_x"], res["controller.e_y"])[res["time"] >= 1.0]
        print(f"RemotePlant, real time 1 kHz{f', {args.loss:g} % loss' if args.loss else ''}, {n} steps: "
              f"{st.overruns * 10000 / n:.0f} overruns per 10,000 steps, worst lateness "
              f"{1e3 * st.worst_lateness:.2f} ms; round trip mean {1e6 * rtt.mean():.0f} us, median "
              f"{1e6 * np.median(rtt):.0f} us, p99 {1e6 * np.percentile(rtt, 99):.0f} us, max "
              f"{1e6 * rtt.max():.0f} us; plant FMU {1e6 * st.fmu_time_by_instance['plant'] / n:.0f} us/step; "
              f"position error after 1 s mean {1e3 * err.mean():.2f} mm; counts: {counts}")


if __name__ == "__main__":
    main()
