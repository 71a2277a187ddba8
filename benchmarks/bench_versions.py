"""Benchmark: the master's closed loop of ``bench_master.py`` for several source trees, interleaved.

A before/after comparison on a shared machine is only fair when both run in the same minutes:
each ``--tree NAME=DIR`` (a checkout or ``git archive`` of the repository: DIR/wmr_cosim) gets its
own FMUs built from its sources, then every round runs one fresh process per tree, in turn, of
``bench_master.py --child`` with that tree first on ``PYTHONPATH``; the load average is read
before each run. Modes (``--mode``, each run once per round and tree): ``csv`` (every output to
the CSV, the default of ``wmr-cosim run``), ``memory`` (no CSV: the rows stay in memory, as a
study's runs do), ``one`` (one recorded column, ``plant.x``), ``interval`` (every output, one row
in ten to the CSV: ``--output-interval 0.01``).

Prints per tree and mode the medians of the stepping loop's CPU time per step (the number that
depends least on the neighbours; ``Execution._loop`` timed with ``time.process_time``), of the
CPU time of the whole ``System.run()``, of the CSV writer process's CPU, of the wall time and
its real-time factor, with the loads seen. Asserts nothing.

Usage: .venv/bin/python benchmarks/bench_versions.py --tree before=DIR --tree after=DIR
           [--rounds N] [--stop-time T] [--mode csv --mode memory ...]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

CHILD = r"""
import json, resource, sys, time, warnings
from pathlib import Path
from wmr_cosim import master
path, mode = Path(sys.argv[1]), sys.argv[2]
with warnings.catch_warnings():
    warnings.simplefilter("ignore", master.SystemWarning)
    system = master.load_system(path)
kw = {"out": False} if mode == "memory" else {}
if mode == "one":
    from wmr_cosim.cli.run import with_output_variables
    system = with_output_variables(system, "plant.x")
if mode == "interval":
    kw["output_interval"] = 0.01
from wmr_cosim.master import execution
loop_cpu, run_loop = [0.0], execution.Execution._loop
def timed_loop(self, step):   # the stepping loop's CPU time alone (no set-up, no finish)
    c = time.process_time()
    try:
        return run_loop(self, step)
    finally:
        loop_cpu[0] = time.process_time() - c
execution.Execution._loop = timed_loop
t, cpu = time.perf_counter(), time.process_time()
r = system.run(progress=False, **kw)
total, cpu = time.perf_counter() - t, time.process_time() - cpu
w = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"total": total, "cpu": cpu, "loop_cpu": loop_cpu[0], "writer_cpu": w.ru_utime + w.ru_stime,
                  "loop": system.stats.loop_time, "steps": system.stats.steps,
                  "record_us": 1e6 * system.stats.record_time / system.stats.steps,
                  "final": float(r["plant.x"][-1])}))
"""


def build(tree: Path, folder: Path, controller: str) -> Path:
    """The FMUs of bench_master's system, built from ``tree``'s sources into ``folder``."""
    code = ("import sys; from wmr_cosim.fmus.build import build_all; "
            f"build_all(sys.argv[1], names=['Trajectory', 'WmrPlant', 'Disturbance', '{controller}'])")
    subprocess.run([sys.executable, "-c", code, str(folder)], check=True, env=env_for(tree),
                   stdout=subprocess.DEVNULL)
    return folder


def env_for(tree: Path) -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree), os.environ.get("PYTHONPATH", "")])}


def system_text(fmus: Path, stop: float, controller: str) -> str:
    sys.path.insert(0, str(HERE))
    import bench_master
    from wmr_cosim.components.closed_loop import plant_params_on_reference
    from wmr_cosim.components.disturbances import paper_disturbance_params
    from wmr_cosim.components.trajectories import TrajectoryParams

    plant_p = plant_params_on_reference(TrajectoryParams().build())
    return bench_master.SYSTEM.format(
        stop=stop, fmus=fmus.as_posix(), controller=controller,
        plant_params=bench_master.toml_table({k: getattr(plant_p, k) for k in ("x0", "y0", "phi0")}),
        dist_params=bench_master.toml_table(paper_disturbance_params().as_dict()))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tree", action="append", required=True, metavar="NAME=DIR")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--controller", default="IafcController")
    ap.add_argument("--mode", action="append", choices=("csv", "memory", "one", "interval"))
    args = ap.parse_args()
    trees = {n: Path(d).resolve() for n, d in (t.split("=", 1) for t in args.tree)}
    modes = args.mode or ["csv"]
    runs: dict = {(n, m): [] for n in trees for m in modes}
    with tempfile.TemporaryDirectory(prefix="bench_versions_") as tmp:
        tmp = Path(tmp)
        systems = {}
        for name, tree in trees.items():
            fmus = build(tree, tmp / name, args.controller)
            systems[name] = tmp / f"{name}.toml"
            systems[name].write_text(system_text(fmus, args.stop_time, args.controller))
        for _ in range(args.rounds):
            for mode in modes:
                for name, tree in trees.items():
                    load = os.getloadavg()[0]
                    out = subprocess.run([sys.executable, "-c", CHILD, str(systems[name]), mode], check=True,
                                         capture_output=True, text=True, env=env_for(tree), cwd=tmp).stdout
                    runs[(name, mode)].append({**json.loads(out.strip().splitlines()[-1]), "load": load})
    steps = round(args.stop_time / 1e-3)
    print(f"{args.controller} closed loop, {args.stop_time:g} s at 1 ms ({steps} steps); {args.rounds} "
          f"rounds, trees interleaved, each run a fresh process; medians")
    for (name, mode), rs in runs.items():
        med = {k: statistics.median(r[k] for r in rs)
               for k in ("total", "cpu", "loop_cpu", "writer_cpu", "loop", "record_us")}
        loads = [r["load"] for r in rs]
        print(f"  {name:10s} {mode:8s} loop CPU {1e6 * med['loop_cpu'] / steps:6.1f} us/step "
              f"({args.stop_time / med['loop_cpu']:5.1f} x real time; runs "
              + " ".join(f"{1e6 * r['loop_cpu'] / steps:.1f}" for r in rs)
              + f"), run() CPU {med['cpu']:.3f} s, writer CPU {med['writer_cpu']:.3f} s, wall {med['total']:.3f} s "
              f"({args.stop_time / med['total']:.1f} x), loop {med['loop']:.3f} s, block hand-off "
              f"{med['record_us']:.2f} us/step; load {min(loads):.1f}-{max(loads):.1f}")
    finals = {r["final"] for rs in runs.values() for r in rs}
    print(f"  final plant.x the same in every run: {len(finals) == 1}")


if __name__ == "__main__":
    main()
