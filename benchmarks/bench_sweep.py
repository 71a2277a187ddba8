"""Benchmark of ``wmr-cosim sweep``: runs per second with 1 and 2 Dask workers, and the
per-run cost compared with a single ``wmr-cosim run``.

A grid study of the three paper controllers over constant-disturbance amplitudes
(default 3 x 8 = 24 runs of 2 s at h = 1 ms) runs on a LocalCluster of 1 and of 2 worker
processes.  Printed per worker count: total wall time (cluster start included), the
steady rate (runs per second between the first and the last finished run, which leaves
out cluster start-up and the workers' first FMU loads), and the scaling efficiency
rate(2) / (2 rate(1)).  The single-run reference: a ``wmr-cosim run`` subprocess of the
same system, and a fresh in-process ``System.run`` (instantiate, run, free).  The per-run
overhead of the sweep is its time per run with one worker minus the stepping loop of
one run.  With ``--scheduler tcp://HOST:PORT`` the same study also runs on that cluster
(e.g. ``dask worker`` processes from a venv holding only the wheel; README, "Running on a cluster"), its
total including the check of the workers and shipping the system files and FMUs to them.
Asserts nothing.

Usage: .venv/bin/python benchmarks/bench_sweep.py [--stop-time T] [--amplitudes N]
           [--scheduler tcp://HOST:PORT]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


SYSTEMS = {"IAFC": "iafc_circle", "AFC": "afc_circle", "F&L": "fl_circle"}
FMUS = ["Trajectory", "WmrPlant", "Disturbance", "IafcController", "AfcController", "FlController"]

STUDY = """
[study]
stop = {stop}
metrics_from = {metrics_from}
output = "{out}"
[systems]
{systems}
[parameters.constant]
set = ["disturbance.constant_r", "disturbance.constant_l"]
linspace = [0.0, 12.0, {n}]
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--stop-time", type=float, default=2.0)
    ap.add_argument("--amplitudes", type=int, default=8)
    ap.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                    help="also run the study on this existing Dask cluster")
    args = ap.parse_args()

    from wmr_cosim import master
    from wmr_cosim.fmus.build import build_all
    from wmr_cosim.sweep import load_study, run_study

    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        tmp = Path(tmp)
        build_all(tmp / "fmus", names=FMUS)
        for name in SYSTEMS.values():
            text = (ROOT / "systems" / f"{name}.toml").read_text()
            (tmp / f"{name}.toml").write_text(
                text.replace("../build/fmus/", (tmp / "fmus").as_posix() + "/"))
        systems = "\n".join(f'"{k}" = "{(tmp / v).as_posix()}.toml"' for k, v in SYSTEMS.items())

        # -- single runs ---------------------------------------------------------------
        sys_path = tmp / "iafc_circle.toml"
        t = time.perf_counter()
        subprocess.run([str(Path(sys.executable).parent / "wmr-cosim"), "run", str(sys_path),
                        "--stop-time", str(args.stop_time), "--quiet", "--out",
                        str(tmp / "single.csv")], check=True)
        cli = time.perf_counter() - t
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", master.SystemWarning)
            system = master.load_system(sys_path)
        t = time.perf_counter()
        system.run(stop_time=args.stop_time, out=False, progress=False)  # cold: extract, import
        cold = time.perf_counter() - t
        t = time.perf_counter()
        system.run(stop_time=args.stop_time, out=False, progress=False)
        fresh = time.perf_counter() - t
        loop = system.stats.loop_time
        setup = system.stats.setup_time

        # -- the sweep with 1 and 2 workers --------------------------------------------
        rates, per_run, totals, loops, setups, n_runs = {}, {}, {}, {}, {}, 0
        for workers in (1, 2) + (("cluster",) if args.scheduler else ()):
            out = tmp / f"sweep_{workers}.parquet"
            study = load_study(_write(tmp / f"study_{workers}.toml", STUDY.format(
                stop=args.stop_time, metrics_from=min(5.0, args.stop_time / 2),
                out=out.as_posix(), systems=systems, n=args.amplitudes)))
            n_runs = len(study.runs)
            stamps = []
            where = ({"scheduler": args.scheduler} if workers == "cluster" else {"workers": workers})
            t = time.perf_counter()
            res = run_study(study, figure=False, progress=False, **where,
                            on_result=lambda row, n, client: stamps.append(time.perf_counter()))
            totals[workers] = time.perf_counter() - t
            assert res.executed == n_runs and res.failed == 0
            rates[workers] = (len(stamps) - 1) / (stamps[-1] - stamps[0])
            per_run[workers] = sum(r["wall_time"] for r in res.rows) / n_runs
            steady = res.rows[len(res.rows) // 3:]   # past the workers' first FMU loads
            loops[workers] = sum(r["loop_time"] for r in res.rows) / n_runs
            setups[workers] = sum(r["setup_time"] for r in steady) / len(steady)

    print(f"sweep: {n_runs} runs of {args.stop_time:g} s at h = 1 ms (3 controllers x "
          f"{args.amplitudes} constant-disturbance amplitudes), LocalCluster on this machine")
    for w in (1, 2):
        print(f"  {w} worker{'s' if w > 1 else ' '}   total {totals[w]:6.2f} s (cluster start "
              f"included), steady rate {rates[w]:6.2f} runs/s, worker time per run "
              f"{1e3 * per_run[w]:6.1f} ms")
    if args.scheduler:
        print(f"  {args.scheduler}: total {totals['cluster']:6.2f} s (workers checked, files "
              f"shipped), steady rate {rates['cluster']:6.2f} runs/s, worker time per run "
              f"{1e3 * per_run['cluster']:6.1f} ms")
    print(f"  scaling efficiency rate(2) / (2 rate(1)) = {rates[2] / (2 * rates[1]):.2f}")
    print(f"  1 worker: mean stepping loop {1e3 * loops[1]:.1f} ms, set-up of a reused run "
          f"{1e3 * setups[1]:.1f} ms; time per run - loop = {1e3 * (1 / rates[1] - loops[1]):.1f} ms "
          f"(reset, metrics, Dask, table write)")
    print(f"single run of the same system:")
    print(f"  `wmr-cosim run` subprocess        {cli:6.3f} s (interpreter start, FMU load, CSV)")
    print(f"  first in-process System.run       {cold:6.3f} s (unpack and load the FMUs)")
    print(f"  later in-process System.run       {fresh:6.3f} s (set-up {setup:.3f} s, loop {loop:.3f} s)")
    print(f"  overhead per run: sweep (1 worker) {1e3 * (1 / rates[1] - loops[1]):.1f} ms, "
          f"`wmr-cosim run` {1e3 * (cli - loop):.0f} ms, in-process fresh run "
          f"{1e3 * (fresh - loop):.1f} ms (beyond the stepping loop)")


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


if __name__ == "__main__":
    main()
