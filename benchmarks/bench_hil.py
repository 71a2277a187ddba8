"""Benchmark of hardware in the loop and real-time pacing: deadlines kept, round trips, stale replies.

Every run is `wmr-cosim run ... --summary FILE.json` in a fresh process (what a user runs), the
emulator a `wmr-cosim emulate-hardware ... --summary` process on loopback; the numbers are read
from the two summaries. Cases (``--cases``, default all):

- ``breakdown``: where a lockstep round trip goes, in this process: packing and parsing a
  message, the plant step the emulator does, a sendto, a recvfrom, and the round trip of a bare
  Python UDP echo process 1 ms apart with the echo blocking (woken by the kernel) or polling;
- ``lockstep``: RemotePlant against the lockstep emulator, unpaced: round trip per step
  (command sent -> emulator steps the plant -> measurement back), from the link's histogram;
- ``lockstep-rt``: the same paced at 1 kHz: round trip and the master's overruns;
- ``fmu-rt``: the all-FMU system (WmrPlant) paced at 1 kHz: overruns and lateness percentiles;
- ``realtime-rt``: RemotePlant in real-time mode against the emulator's own 1 kHz clock, paced
  at 1 kHz: overruns, stale steps, round trip of the acknowledged commands;
- ``ros2-lockstep``, ``ros2-lockstep-rt``, ``ros2-realtime-rt``: the three RemotePlant cases with
  ``transport = "ros2"`` against ``emulate-hardware --transport ros2`` (rclpy over Fast DDS, shared
  memory and UDP on loopback, wmr-cosim's profile), a ROS domain and namespace of this run's own;
  the same figures, read from the run's summary and the ROS 2 emulator's (its lockstep turnaround,
  and the age of a command when the robot takes it: in real time no command is acknowledged, so
  the round trip is "n/a");
- ``floor``: what the machine itself allows, in a fresh process with the master's real-time
  settings (SCHED_FIFO, timer slack, frozen collector) and no work at all: (1) the pacer's wait
  (sleep to 250 us before each 1 kHz release, then spin) with an empty step, its overruns counted
  as the master counts them; (2) a bare spin on the clock for as long, counting the times the
  thread lost the CPU for more than 50 us. The steal time (/proc/stat) and the thread's
  run-queue wait over each part say where the time went. Overruns of ``fmu-rt`` near the floor's
  are the machine's, not the master's.

Targets (issue 17, on a quiet 2-core machine): fmu-rt at most 5 overruns (lateness > 50 us) per
10,000 steps; realtime-rt at most 20 overruns and at most 1 % stale steps per 10,000 steps;
lockstep round trip p99 under 400 us. Each line carries the load average when the run ended: on a
shared machine the figures are noisy; ``--repeat`` runs each case several times and prints medians.

``--plain`` runs the master and the emulator the way they paced before issue 17 (sleep only, normal
scheduling, the garbage collector untouched: ``WMR_COSIM_RT_SPIN=0 WMR_COSIM_RT_PRIORITY=0
WMR_COSIM_RT_GC=0``, emulator ``--priority 0 --spin 0``), with the same figures, for a before/after
in one session. Prints numbers, asserts nothing.

Usage: .venv/bin/python benchmarks/bench_hil.py [--steps N] [--repeat N] [--cases a,b] [--plain]
       [--loss PCT] [--master-cpu N] [--emulator-cpu N] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import os
import select
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FMUS = ["Trajectory", "Disturbance", "IafcController", "WmrPlant", "RemotePlant"]
CASES = ("breakdown", "floor", "lockstep", "lockstep-rt", "fmu-rt", "realtime-rt", "ros2-lockstep",
         "ros2-lockstep-rt", "ros2-realtime-rt")
#: this run's ROS domain (the benchmark's robots also get namespaces of their own)
ROS_DOMAIN = 1 + os.getpid() % 100
PLAIN_ENV = {"WMR_COSIM_RT_SPIN": "0", "WMR_COSIM_RT_PRIORITY": "0", "WMR_COSIM_RT_GC": "0"}
CLI = [sys.executable, "-m", "wmr_cosim.cli"]


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load {one:.2f}/{five:.2f}"


def write_system(tmp: Path, fmus: Path, source: str, steps: int, plant: dict | None, tag: str) -> Path:
    import tomli_w

    with open(ROOT / "systems" / source, "rb") as f:
        doc = tomllib.load(f)
    for inst in doc["instances"].values():
        inst["fmu"] = str(fmus / Path(inst["fmu"]).name)
    doc["system"]["output"] = str(tmp / f"{tag}.csv")
    doc["system"]["stop"] = steps * doc["system"]["step"]
    if plant:
        doc["instances"]["plant"]["parameters"].update(plant)
    path = tmp / f"{tag}.toml"
    path.write_text(tomli_w.dumps(doc))
    return path


class Emulator:
    def __init__(self, tmp: Path, tag: str, args, *extra: str):
        self.summary = tmp / f"{tag}.emulator.json"
        cmd = CLI + ["emulate-hardware", "--port", "0", "--duration", "900",
                     "--params-from", str(ROOT / "systems" / "iafc_circle.toml"), "--summary", str(self.summary),
                     *extra]
        if args.plain:
            cmd += ["--priority", "0", "--spin", "0"]
        if args.emulator_cpu is not None:
            cmd += ["--cpu", str(args.emulator_cpu)]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True)
        self.lines = []
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            ready, _, _ = select.select([self.proc.stdout], [], [], 1.0)
            if not ready:
                continue
            line = self.proc.stdout.readline()
            self.lines.append(line.strip())
            if "udp://127.0.0.1:" in line:
                self.port = int(line.split("udp://127.0.0.1:")[1].split()[0])
                self.lines.append(self.proc.stdout.readline().strip())   # its timing settings
                return
            if not line:
                break
        self.proc.kill()
        raise SystemExit(f"emulator did not start: {self.lines}")

    def stop(self) -> dict:
        self.proc.terminate()    # SIGTERM: it writes its summary and exits
        out, _ = self.proc.communicate(timeout=20)
        self.lines += out.strip().splitlines()
        return json.loads(self.summary.read_text())


class Ros2Robot:
    """`emulate-hardware --transport ros2` in a process of its own, in this run's domain."""

    def __init__(self, tmp: Path, tag: str, lockstep: bool):
        self.namespace = f"/bench_{os.getpid()}_{tag.replace('-', '_')}"
        self.summary = tmp / f"{tag}-ros2-emulator.json"
        cmd = CLI + ["emulate-hardware", "--transport", "ros2", "--duration", "900", "--ros-domain-id",
                     str(ROS_DOMAIN), "--ros-namespace", self.namespace, "--summary", str(self.summary),
                     "--params-from", str(ROOT / "systems" / "iafc_circle.toml")] + (["--lockstep"] if lockstep else [])
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if "ROS 2 robot emulator at" not in line:
            self.proc.kill()
            raise SystemExit(f"the ROS 2 emulator did not start: {line!r}")
        self.lines = [line.strip()]

    def plant(self, mode: str) -> dict:
        return {"transport": "ros2", "ros_domain_id": ROS_DOMAIN, "ros_namespace": self.namespace, "mode": mode}

    def stop(self) -> dict | None:
        self.proc.terminate()
        out, _ = self.proc.communicate(timeout=20)
        self.lines += out.strip().splitlines()
        return json.loads(self.summary.read_text()) if self.summary.exists() else None


def run(tmp: Path, system: Path, tag: str, args, realtime: bool) -> dict:
    summary = tmp / f"{tag}.json"
    cmd = CLI + ["run", str(system), "--quiet", "--summary", str(summary)]
    if realtime:
        cmd.append("--realtime")
    env = dict(os.environ)
    if args.plain:
        env.update(PLAIN_ENV)
    if args.master_cpu is not None:
        env["WMR_COSIM_RT_CPU"] = str(args.master_cpu)
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    done = json.loads(summary.read_text()) if summary.exists() else None
    if p.returncode != 0:
        if p.returncode == -6 and done is not None and done["ended"] == "completed":
            # pythonfmu 0.7.0's library destructor (finalizePythonInterpreter) reads freed memory
            # at process exit and glibc may abort there, after the run and its summary are complete
            # (docs/hil.md, "Known crash at exit"); the figures stand.
            print(f"  (note: {tag} aborted at exit after completing: {p.stderr.strip()[-60:]})", flush=True)
            return done
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr.strip()}")
    return done


def us(x) -> str:
    return "-" if x is None else f"{1e6 * x:.0f}"


def figs(f: dict) -> str:
    return f"p50 {us(f['p50'])}, p99 {us(f['p99'])}, p99.9 {us(f['p99.9'])}, max {us(f['max'])} us"


ECHO = r"""
import socket, sys, time, select
mode = sys.argv[1]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0)); s.setblocking(False)
print(s.getsockname()[1], flush=True)
while True:
    if mode == "block":
        select.select([s], [], [], 1.0)
    try:
        data, addr = s.recvfrom(2048)
    except BlockingIOError:
        continue
    if data == b"x":
        break
    s.sendto(data * 2, addr)
"""


def micro(fn, n=20000) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def breakdown(args) -> dict:
    """Costs of the pieces of a lockstep round trip, measured here (not from a summary)."""
    import socket

    import numpy as np

    from wmr_cosim.components import hil
    from wmr_cosim.components.plant import WmrPlant

    plant = WmrPlant()
    out = plant.outputs()
    key = bytes(range(32))
    cmd = hil.pack_command(9, 5, 0.1, 1e-3, (0.1, 0.2, 0.3, 0.4), lockstep=True)
    meas = hil.pack_measurement(9, 5, 4, 0.1, out)
    cmd_k = hil.pack_command(9, 5, 0.1, 1e-3, (0.1, 0.2, 0.3, 0.4), lockstep=True, key=key)
    meas_k = hil.pack_measurement(9, 5, 4, 0.1, out, key=key)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    addr = sink.getsockname()

    def empty_recv():
        try:
            sock.recvfrom(2048)
        except BlockingIOError:
            pass

    costs = {"pack a COMMAND": micro(lambda: hil.pack_command(9, 5, 0.1, 1e-3, (0.1, 0.2, 0.3, 0.4), lockstep=True)),
             "parse a COMMAND": micro(lambda: hil.unpack(cmd)),
             "plant step (RK4)": micro(lambda: plant.step(plant.t, 1e-3, 0.1, 0.1)),
             "plant outputs": micro(plant.outputs),
             "pack a MEASUREMENT": micro(lambda: hil.pack_measurement(9, 5, 4, 0.1, out)),
             "parse a MEASUREMENT": micro(lambda: hil.unpack(meas)),
             # the optional shared key (HMAC-SHA256 truncated to 16 bytes): its cost per datagram
             "pack a COMMAND with a key": micro(lambda: hil.pack_command(9, 5, 0.1, 1e-3, (0.1, 0.2, 0.3, 0.4),
                                                                         lockstep=True, key=key)),
             "parse a COMMAND with a key": micro(lambda: hil.unpack(cmd_k, key)),
             "pack a MEASUREMENT with a key": micro(lambda: hil.pack_measurement(9, 5, 4, 0.1, out, key=key)),
             "parse a MEASUREMENT with a key": micro(lambda: hil.unpack(meas_k, key)),
             "sendto (160 bytes)": micro(lambda: sock.sendto(meas, addr), 5000),
             "recvfrom, nothing queued": micro(empty_recv)}
    sock.close()
    sink.close()
    echo = {}
    for mode in ("block", "poll"):
        p = subprocess.Popen([sys.executable, "-c", ECHO, mode], stdout=subprocess.PIPE, text=True)
        port = int(p.stdout.readline())
        c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        c.bind(("127.0.0.1", 0))
        c.setblocking(False)
        rtt = []
        for k in range(2000):
            t = time.perf_counter()
            c.sendto(cmd, ("127.0.0.1", port))
            while True:
                try:
                    c.recvfrom(2048)
                    break
                except BlockingIOError:
                    pass
            rtt.append(time.perf_counter() - t)
            end = t + 1e-3
            while time.perf_counter() < end:
                pass
        c.sendto(b"x", ("127.0.0.1", port))
        p.wait(10)
        p.stdout.close()
        c.close()
        r = np.array(rtt[100:])
        echo[mode] = {"p50": float(np.median(r)), "p99": float(np.percentile(r, 99))}
    print("breakdown of a lockstep round trip (this process, normal scheduling):", flush=True)
    for k, v in costs.items():
        print(f"  {k:28s} {1e6 * v:6.1f} us", flush=True)
    for mode, f in echo.items():
        what = "echo woken by the kernel (blocking)" if mode == "block" else "echo polling (awake)"
        print(f"  bare UDP round trip, {what}, 1 ms apart: p50 {us(f['p50'])} us, p99 {us(f['p99'])} us  "
              f"[{load()}]", flush=True)
    return {"case": "breakdown", "costs": costs, "echo": echo, "load": load()}


FLOOR = r"""
import json, sys, time
from wmr_cosim.master.observers.pacing import (OVERRUN_THRESHOLD, GcPause, PacingOptions, RealtimeThread,
                                               delays_since, os_delays)
n, plain = int(sys.argv[1]), sys.argv[2] == "plain"
opts = PacingOptions(spin=0.0, priority=0, gc=False) if plain else PacingOptions()
gcp = GcPause().start() if opts.gc else None
rt = RealtimeThread(opts.priority, opts.cpu).apply()
perf, sleep, period, spin = time.perf_counter, time.sleep, 1e-3, opts.spin
out = {"scheduling": rt.text()}
# (1) the pacer's wait with an empty step
d0 = os_delays()
late, woke_late = [], 0
wall0 = perf()
for k in range(n):
    target = wall0 + (k + 1) * period
    now = woke = perf()
    if now < target - spin:
        sleep(target - spin - now)
        woke = perf()
    while True:
        now = perf()
        if now >= target:
            break
    late.append(now - target)
    woke_late += now - target > OVERRUN_THRESHOLD and woke - target > OVERRUN_THRESHOLD
out["paced"] = {"overruns": sum(x > OVERRUN_THRESHOLD for x in late), "woke_late": woke_late, "max": max(late),
                "os_delays": delays_since(d0)}
# (2) a bare spin for as long, in 0.5 s bursts 50 ms apart (a SCHED_FIFO thread that spins for
# over 0.95 s is throttled by the kernel for 50 ms, sched_rt_runtime_us): every gap between two
# clock readings over the threshold
d0 = os_delays()
gaps = []
left = n * period
while left > 0:
    burst = min(0.5, left)
    left -= burst
    last = perf()
    end = last + burst
    while last < end:
        now = perf()
        if now - last > OVERRUN_THRESHOLD:
            gaps.append(now - last)
        last = now
    sleep(0.05)
out["spin"] = {"gaps": len(gaps), "max": max(gaps, default=0.0), "lost": sum(gaps), "os_delays": delays_since(d0)}
rt.restore()
if gcp is not None:
    gcp.stop()
print(json.dumps(out))
"""


def floor(args) -> dict:
    """The machine's floor: the pacer's wait with nothing to do, and a bare spin (FLOOR)."""
    env = dict(os.environ)
    if args.master_cpu is not None:
        env["WMR_COSIM_RT_CPU"] = str(args.master_cpu)
    p = subprocess.run([sys.executable, "-c", FLOOR, str(args.steps), "plain" if args.plain else "rt"],
                       cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    f = json.loads(p.stdout)
    per = 1e4 / args.steps

    def os_text(d):
        d = d or {}
        return ", ".join(f"{k.replace('_', ' ')} {1e3 * v:.1f} ms" for k, v in d.items())

    pc, sp = f["paced"], f["spin"]
    print(f"floor        {args.steps} releases, no work ({f['scheduling']}): {per * pc['overruns']:.0f} overruns "
          f"per 10,000 ({per * pc['woke_late']:.0f} woken late), worst {us(pc['max'])} us ({os_text(pc['os_delays'])}); bare spin as long: lost the CPU "
          f"> 50 us {per * sp['gaps']:.0f} times per 10 s, {1e3 * sp['lost']:.1f} ms in all, longest {us(sp['max'])} us "
          f"({os_text(sp['os_delays'])})  [{load()}]", flush=True)
    return {"case": "floor", "overruns": per * pc["overruns"], "woke_late": per * pc["woke_late"],
            "spin_gaps": per * sp["gaps"], "floor": f,
            "load": load()}


def one_case(case: str, tmp: Path, fmus: Path, args, i: int) -> dict:
    if case == "breakdown":
        return breakdown(args)
    if case == "floor":
        return floor(args)
    n = args.steps
    tag = f"{case}-{i}"
    res: dict = {"case": case}
    emu = None
    try:
        if case == "fmu-rt":
            s = run(tmp, write_system(tmp, fmus, "iafc_circle.toml", n, None, tag), tag, args, True)
        elif case.startswith("ros2-"):
            mode = "realtime" if case == "ros2-realtime-rt" else "lockstep"
            emu = Ros2Robot(tmp, tag, mode == "lockstep")
            path = write_system(tmp, fmus, "iafc_circle_hil.toml", n, emu.plant(mode), tag)
            s = run(tmp, path, tag, args, case != "ros2-lockstep")
        else:
            mode = "realtime" if case == "realtime-rt" else "lockstep"
            extra = ("--lockstep",) if mode == "lockstep" else ()
            if args.loss and mode == "realtime":
                extra += ("--loss", str(args.loss))
            emu = Emulator(tmp, tag, args, *extra)
            path = write_system(tmp, fmus, "iafc_circle_hil.toml", n, {"port": emu.port, "mode": mode}, tag)
            s = run(tmp, path, tag, args, case != "lockstep")
    finally:
        e = emu.stop() if emu is not None else None
    if isinstance(emu, Ros2Robot):
        res["emulator_line"] = emu.lines[-1]
    res["load"] = load()
    res["summary"] = s
    res["emulator"] = e
    p, links = s["pacing"], s["links"]
    line = f"{case:12s} {n} steps: {s['realtime_ratio']:.2f}x real time"
    if p is not None:
        res["overruns"] = p["overruns_per_10000"]
        sched = p["scheduling"]
        res["finished_late"] = 1e4 * p["finished_late"] / p["releases"]
        causes = p["overrun_causes"]
        res["woke_late"] = 1e4 * causes["late_wake_up"] / p["releases"]
        line += (f"; {p['overruns_per_10000']:.0f} overruns per 10,000 steps ({res['finished_late']:.0f} the step's "
                 f"work, {res['woke_late']:.0f} woken late, {1e4 * causes['while_spinning'] / p['releases']:.0f} "
                 f"while spinning); lateness {figs(p['lateness'])}; sleeps woke late by {figs(p['sleep_overshoot'])}; "
                 f"{sched['policy']}" + (f" ({'; '.join(sched['notes'])})" if sched["notes"] else ""))
    if links:
        link = links["plant"]
        c, rtt = link["counters"], link["rtt"]
        res["stale_pct"] = 100 * link["stale_fraction"]
        if rtt["max"] > 0.0:
            res["rtt_p99"] = rtt["p99"]
            res["rtt_p50"] = rtt["p50"]
        # ROS 2 in real time acknowledges no command: no round trip (the emulator's command age says
        # how long the commands took to reach it)
        rtt_text = figs(rtt) if rtt["max"] > 0.0 else "n/a (no command acknowledged)"
        line += (f"; round trip {rtt_text}; stale {c['stale']} ({100 * link['stale_fraction']:.2f} %), "
                 f"lost {c['lost']}, retries {c['retries']}")
    if e is not None and e.get("transport") == "ros2":
        line += f"; emulator turnaround {figs(e['turnaround'])}" if e["mode"] == "lockstep" else ""
        line += f"; command age at the robot {figs(e['command_age'])}"
        res["command_age_p99"] = e["command_age"]["p99"]
    elif e is not None:
        f = e["turnaround"] if e["mode"] == "lockstep" else e["tick_lateness"]
        what = "turnaround" if e["mode"] == "lockstep" else "tick lateness"
        line += (f"; emulator {what} {figs(f)}, caught spinning {e['counters']['caught_spinning']} of "
                 f"{e['counters']['received']}")
    print(f"{line}  [{res['load']}]", flush=True)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    ap.add_argument("--plain", action="store_true", help="pace as before issue 17 (sleep only, normal "
                    "scheduling, collector untouched), master and emulator")
    ap.add_argument("--loss", type=float, default=0.0, help="emulator packet loss in percent (realtime-rt)")
    ap.add_argument("--master-cpu", type=int, default=None)
    ap.add_argument("--emulator-cpu", type=int, default=None)
    ap.add_argument("--json", type=Path, default=None, help="also write every run's figures here")
    args = ap.parse_args()
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    for c in cases:
        if c not in CASES:
            raise SystemExit(f"unknown case {c!r} (known: {', '.join(CASES)})")
    from wmr_cosim.fmus.build import build_all

    print(f"bench_hil: {args.steps} steps per run, {args.repeat} run(s) per case"
          f"{', plain pacing (as before issue 17)' if args.plain else ''}; {os.cpu_count()} CPUs; {load()}", flush=True)
    results = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        fmus = tmp / "fmus"
        build_all(fmus, FMUS)
        for i in range(args.repeat):
            for case in cases:
                results.append(one_case(case, tmp, fmus, args, i))
    if args.repeat > 1:
        print("medians:")
    targets = {"fmu-rt": [("overruns", 5, "overruns per 10,000")],
               "realtime-rt": [("overruns", 20, "overruns per 10,000"), ("stale_pct", 1.0, "% stale")],
               "lockstep": [("rtt_p99", 400e-6, "round trip p99 [s]")],
               # issue 26's targets for ROS 2 (quiet machine)
               "ros2-lockstep": [("rtt_p99", 1e-3, "round trip p99 [s]")],
               "ros2-realtime-rt": [("overruns", 20, "overruns per 10,000"), ("stale_pct", 1.0, "% stale")]}
    for case in cases:
        if case == "breakdown":
            continue
        runs = [r for r in results if r["case"] == case]
        parts = []
        for key in ("overruns", "spin_gaps", "finished_late", "woke_late", "stale_pct", "rtt_p50", "rtt_p99"):
            vals = [r[key] for r in runs if key in r]
            if vals:
                m = statistics.median(vals)
                parts.append(f"{key} {1e6 * m:.0f} us" if key.startswith("rtt") else f"{key} {m:.2f}")
        verdict = []
        for key, limit, what in targets.get(case, []):
            vals = [r[key] for r in runs if key in r]
            if vals:
                m = statistics.median(vals)
                verdict.append(f"{what} {'met' if m <= limit else 'NOT met'} (target {limit:g})")
        print(f"  {case:12s} {', '.join(parts)}" + (f"; {'; '.join(verdict)}" if verdict else ""), flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
