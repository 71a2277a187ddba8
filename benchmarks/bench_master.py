"""Benchmark of the co-simulation master: the paper's closed loop at h = 1 ms for 20 s.

Prints the wall time, the real-time factor, the master's own overhead per macro step
(loop time minus the time inside FMU calls) and the ratio to the in-process component
loop (components.closed_loop.simulate).  Targets on the project's 2-core machine: at
least 20x faster than real time, overhead at most 20 % of the total.  Asserts nothing.

Usage: .venv/bin/python benchmarks/bench_master.py [--stop-time T] [--controller NAME]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SYSTEM = """
connections = [
    "trajectory -> controller",
    "plant -> controller",
    "controller -> plant",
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
    from master.system import _toml_key, _toml_value

    return "\n".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in d.items())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--controller", default="IafcController")
    args = ap.parse_args()

    from components.closed_loop import plant_params_on_reference, simulate
    from components.controllers import CONTROLLERS
    from components.disturbances import paper_disturbance, paper_disturbance_params
    from components.plant import WmrPlant
    from components.trajectories import TrajectoryParams
    from fmus.build import build_all
    import master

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
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", master.SystemWarning)
            system = master.load_system(path)
        t = time.perf_counter()
        r = system.run(progress=False)
        total = time.perf_counter() - t
        st = system.stats

        name = {"IafcController": "IAFC", "AfcController": "AFC", "FlController": "F&L",
                "RacController": "RAC", "DobController": "DOB"}.get(args.controller)
        t = time.perf_counter()
        ref = simulate(traj, CONTROLLERS[name](), WmrPlant(plant_p), paper_disturbance(),
                       h=1e-3, stop_time=args.stop_time)
        in_process = time.perf_counter() - t
        dev = max(abs(r["plant." + c][-1] - ref[c][-1]) for c in ("x", "y", "phi"))

    n = st.steps
    print(f"closed loop {args.controller}, h = 1 ms, {args.stop_time:g} s simulated, {n} macro steps, "
          f"{len(r.dtype.names) - 1} recorded columns")
    print(f"  run() wall time          {total:8.3f} s (set-up {st.setup_time:.3f} s, loop "
          f"{st.loop_time:.3f} s, finish {st.finish_time:.3f} s)")
    print(f"  faster than real time    {args.stop_time / total:8.1f} x (loop only "
          f"{st.realtime_ratio:.1f} x)")
    print(f"  inside FMU calls         {st.fmu_time:8.3f} s = {1e6 * st.fmu_time / n:.1f} us/step ("
          + ", ".join(f"{k} {1e6 * v / n:.1f}" for k, v in st.fmu_time_by_instance.items()) + ")")
    print(f"  master overhead          {st.overhead_per_step_us:8.2f} us/step = "
          f"{100 * st.overhead / st.loop_time:.1f} % of the loop (CSV hand-off "
          f"{1e6 * st.record_time / n:.2f} us/step)")
    print(f"  in-process component loop {in_process:7.3f} s; master / in-process = {total / in_process:.2f}")
    print(f"  final pose vs in-process loop: max |difference| = {dev:.2e}")


if __name__ == "__main__":
    main()
