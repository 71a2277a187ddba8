"""Benchmark of the Model Exchange path: our master against fmpy.simulate_fmu and fmusim on the
same Reference FMU (built by tools/reference_fmus.py into build/reference_fmus/).

For each model (VanDerPol, BouncingBall, Dahlquist; FMI 2.0 and 3.0) on its DefaultExperiment,
the wall time per output step (= our macro step) of:

- ``master``: ``load_system`` and ``System.run(out=False)`` of a one-instance system, interface =
  "ModelExchange", CVode (relative tolerance 1e-5), set-up included (``loop``: the stepping loop
  alone, ``RunStats.loop_time``);
- ``fmpy``: ``fmpy.simulate_fmu(fmi_type="ModelExchange")``, CVode, same output interval;
- ``fmusim``: ``fmusim --interface-type me --solver cvode`` as a process (start-up included,
  which dominates short runs; ``fmusim-1``: the same for a stop time of 0, subtracted).

Runs are interleaved (master, fmpy, fmusim, ...) ``--repeat`` times (default 5); medians
printed. Asserts nothing.

Usage: .venv/bin/python benchmarks/bench_model_exchange.py [--repeat N] [--stop-factor F]
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MODELS = ("VanDerPol", "BouncingBall", "Dahlquist")


def _master(fmu: Path, e, tmp: Path) -> float:
    """One run through our master (system file, set-up, run); returns its loop time [s]."""
    import warnings

    from wmr_cosim.master import SystemWarning, load_system

    path = tmp / "me.toml"
    path.write_text(f'[system]\nstart = {e.start!r}\nstop = {e.stop!r}\nstep = {e.step!r}\n'
                    f'[instances.m]\nfmu = "{fmu}"\ninterface = "ModelExchange"\n')
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SystemWarning)
        system = load_system(path)
    system.run(out=False, progress=False)
    return system.stats.loop_time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--stop-factor", type=float, default=1.0,
                    help="multiply each DefaultExperiment's stop time (more steps per run)")
    args = ap.parse_args()

    import fmpy

    from tests.peers.peers import Experiment, experiment, grid
    from tools.reference_fmus import build

    out = build()
    exe = out / "fmusim"
    with tempfile.TemporaryDirectory(prefix="bench_me_") as tmp:
        tmp = Path(tmp)
        for version in (2, 3):
            for model in MODELS:
                fmu = out / f"fmi{version}" / f"{model}.fmu"
                d = experiment(fmu)
                e = Experiment(d.start, d.start + (d.stop - d.start) * args.stop_factor, d.step)
                n = len(grid(e)) - 1
                cmd = [str(exe), "--interface-type", "me", "--solver", "cvode", "--output-interval",
                       repr(e.step), "--output-file", str(tmp / "o.csv")]
                times: dict[str, list[float]] = {"master": [], "loop": [], "fmpy": [], "fmusim": [],
                                                 "fmusim-0": []}
                for _ in range(args.repeat):
                    t = time.perf_counter()
                    times["loop"].append(_master(fmu, e, tmp))
                    times["master"].append(time.perf_counter() - t)
                    t = time.perf_counter()
                    fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", start_time=e.start,
                                      stop_time=e.stop, output_interval=e.step)
                    times["fmpy"].append(time.perf_counter() - t)
                    t = time.perf_counter()
                    subprocess.run(cmd + ["--stop-time", repr(e.stop), str(fmu)], check=True,
                                   capture_output=True)
                    times["fmusim"].append(time.perf_counter() - t)
                    t = time.perf_counter()
                    subprocess.run(cmd + ["--stop-time", repr(e.start), str(fmu)], check=True,
                                   capture_output=True)
                    times["fmusim-0"].append(time.perf_counter() - t)
                med = {k: statistics.median(v) for k, v in times.items()}
                sim = max(med["fmusim"] - med["fmusim-0"], 0.0)
                print(f"FMI {version}.0 {model:12s} {n:6d} steps of {e.step:g} s: "
                      f"master {1e6 * med['master'] / n:7.1f} us/step (loop {1e6 * med['loop'] / n:.1f}), "
                      f"fmpy {1e6 * med['fmpy'] / n:7.1f}, "
                      f"fmusim {1e6 * med['fmusim'] / n:7.1f} ({1e6 * sim / n:.1f} without its "
                      f"{1e3 * med['fmusim-0']:.0f} ms start-up); master/fmpy "
                      f"{med['master'] / med['fmpy']:.2f}")


if __name__ == "__main__":
    main()
