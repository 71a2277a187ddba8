"""Benchmark of the co-simulation master: the paper's closed loop at h = 1 ms for 20 s.

Prints the wall time of ``System.run()`` (set-up, stepping loop and finish: what a user
waits for), its CPU time (``time.process_time``: on a shared machine the number that depends
least on the neighbours) and the CSV writer process's, the real-time factor, the master's own overhead per macro step (loop time minus
the time inside FMU calls, which the engine samples on one call in eight) and the ratio to the
in-process component loop (wmr_cosim.components.closed_loop.simulate). Each of ``--repeat`` runs (default
5) is a fresh process, a user's cold start; the median is the number to quote, as this VM's
timings vary by 10-30 % from run to run. Targets on the project's 2-core machine: at least 20x
faster than real time, overhead at most 20 % of the total. Asserts nothing.

Usage: .venv/bin/python benchmarks/bench_master.py [--stop-time T] [--controller NAME] [--repeat N]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


SYSTEM = """
connections = [
    "trajectory -> controller",
    "plant -> controller",
    "controller => plant",
    "disturbance -> plant",
]
[system]
name = "bench_closed_loop"
stop = {stop}
step = 0.001
output = "bench.csv"
[instances.trajectory]
fmu = "{fmus}/Trajectory.fmu"
[instances.controller]
fmu = "{fmus}/{controller}.fmu"
[instances.plant]
fmu = "{fmus}/WmrPlant.fmu"
[instances.plant.parameters]
{plant_params}
[instances.disturbance]
fmu = "{fmus}/Disturbance.fmu"
[instances.disturbance.parameters]
{dist_params}
"""


def toml_table(d: dict) -> str:
    import tomli_w

    return tomli_w.dumps(d)


def run_child(path: Path) -> None:
    """One run of the system in this (fresh) process; prints its numbers as JSON."""
    import json

    from wmr_cosim import master

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", master.SystemWarning)
        system = master.load_system(path)
    import resource

    t, cpu = time.perf_counter(), time.process_time()
    r = system.run(progress=False)
    total, cpu = time.perf_counter() - t, time.process_time() - cpu
    # the CSV writer process (results.py), waited for when the run closes its CSV
    writer = resource.getrusage(resource.RUSAGE_CHILDREN)
    writer_cpu = writer.ru_utime + writer.ru_stime
    st = system.stats
    print(json.dumps({
        "total": total, "cpu": cpu, "writer_cpu": writer_cpu, "setup": st.setup_time, "loop": st.loop_time, "finish": st.finish_time,
        "steps": st.steps, "fmu": st.fmu_time, "fmu_by": st.fmu_time_by_instance,
        "overhead_us": st.overhead_per_step_us, "overhead_frac": st.overhead / st.loop_time,
        "record_us": 1e6 * st.record_time / st.steps, "columns": len(r.dtype.names) - 1,
        "final": {c: float(r["plant." + c][-1]) for c in ("x", "y", "phi")}}))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--controller", default="IafcController")
    ap.add_argument("--repeat", type=int, default=5,
                    help="runs, each in a fresh process (a user's cold start); the median is reported")
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        run_child(args.child)
        return

    import json
    import statistics
    import subprocess

    from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate
    from wmr_cosim.components.controllers import CONTROLLERS
    from wmr_cosim.components.disturbances import paper_disturbance, paper_disturbance_params
    from wmr_cosim.components.plant import WmrPlant
    from wmr_cosim.components.trajectories import TrajectoryParams
    from wmr_cosim.fmus.build import build_all

    with tempfile.TemporaryDirectory(prefix="bench_master_") as tmp:
        tmp = Path(tmp)
        t = time.perf_counter()
        built = build_all(tmp / "built", names=["Trajectory", "WmrPlant", "Disturbance", args.controller])
        print(f"built {len(built)} FMUs in {time.perf_counter() - t:.1f} s")
        fmus = tmp / "built"
        traj = TrajectoryParams().build()
        plant_p = plant_params_on_reference(traj)
        text = SYSTEM.format(stop=args.stop_time, fmus=fmus.as_posix(), controller=args.controller,
                             plant_params=toml_table({k: getattr(plant_p, k) for k in ("x0", "y0", "phi0")}),
                             dist_params=toml_table(paper_disturbance_params().as_dict()))
        path = tmp / "bench.toml"
        path.write_text(text)
        runs = []
        for _ in range(max(1, args.repeat)):
            out = subprocess.run([sys.executable, __file__, "--child", str(path)], capture_output=True,
                                 text=True, check=True, cwd=tmp).stdout
            runs.append(json.loads(out.strip().splitlines()[-1]))

    name = {"IafcController": "IAFC", "AfcController": "AFC", "FlController": "F&L",
            "RacController": "RAC", "DobController": "DOB"}.get(args.controller)
    t = time.perf_counter()
    ref = simulate(traj, CONTROLLERS[name](), WmrPlant(plant_p), paper_disturbance(),
                   h=1e-3, stop_time=args.stop_time)
    in_process = time.perf_counter() - t
    dev = max(abs(r["final"][c] - ref[c][-1]) for r in runs for c in ("x", "y", "phi"))

    med = {k: statistics.median(r[k] for r in runs) for k in
           ("total", "cpu", "writer_cpu", "setup", "loop", "finish", "fmu", "overhead_us", "overhead_frac",
            "record_us")}
    n = runs[0]["steps"]
    T = args.stop_time
    print(f"closed loop {args.controller}, h = 1 ms, {T:g} s simulated, {n} macro steps, "
          f"{runs[0]['columns']} recorded columns; {len(runs)} runs, each in a fresh process")
    print("  run() wall time per run    " + " ".join(f"{r['total']:.3f}" for r in runs) + " s")
    print(f"  run() wall time, median  {med['total']:8.3f} s (set-up {med['setup']:.3f} s, loop "
          f"{med['loop']:.3f} s, finish {med['finish']:.3f} s)")
    print(f"  CPU time of run()        {med['cpu']:8.3f} s median = {1e6 * med['cpu'] / n:.1f} us/step "
          f"({T / med['cpu']:.1f} x real time; the CSV writer process {med['writer_cpu']:.3f} s more)")
    print(f"  faster than real time    {T / med['total']:8.1f} x median (worst run {T / max(r['total'] for r in runs):.1f} x, "
          f"best {T / min(r['total'] for r in runs):.1f} x; loop only {T / med['loop']:.1f} x)")
    by = {k: statistics.median(r["fmu_by"][k] for r in runs) for k in runs[0]["fmu_by"]}
    print(f"  inside FMU calls         {med['fmu']:8.3f} s = {1e6 * med['fmu'] / n:.1f} us/step ("
          + ", ".join(f"{k} {1e6 * v / n:.1f}" for k, v in by.items()) + "; sampled, 1 call in 8)")
    print(f"  master overhead          {med['overhead_us']:8.2f} us/step = "
          f"{100 * med['overhead_frac']:.1f} % of the loop (CSV hand-off {med['record_us']:.2f} us/step)")
    print(f"  in-process component loop {in_process:7.3f} s; master / in-process = {med['total'] / in_process:.2f}")
    print(f"  final pose vs in-process loop: max |difference| over the runs = {dev:.2e}")


if __name__ == "__main__":
    main()
