"""The paper reproduction: ``wmr-cosim paper`` writes Table 1, Figures 5-8 and a report.

The six runs of Table 1 (IAFC, AFC, F&L; without and with disturbance) go through the master
and the FMUs, from the shipped ``systems/*_circle.toml`` files (FMUs built on the way); their
CSVs are kept in ``runs/`` for ``wmr-cosim plot``. The ablation, which asks when the fuzzy IN
matters against a fixed IN, runs many more cases and uses the in-process loop of
``wmr_cosim.components.closed_loop``: the test suite shows it equals the master's run of the
same system to 1e-9. Figures: :mod:`.figures`; the report: :mod:`.report`.
"""
from __future__ import annotations

import csv
import math
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from .report import PAPER_TABLE1, example_run, write_report  # noqa: F401 (PAPER_TABLE1: the package's API)

SYSTEM_OF = {"IAFC": "iafc_circle", "AFC": "afc_circle", "F&L": "fl_circle"}
NO_DISTURBANCE = {f"disturbance.{k}": 0.0 for k in ("constant_r", "constant_l", "harmonic_amplitude", "harmonic_offset")}


def _metrics(res) -> dict[str, float]:
    from wmr_cosim.components.metrics import table1_row

    return table1_row(res["time"], res["plant.x"], res["plant.y"], res["plant.phi"],
                      res["trajectory.x_r"], res["trajectory.y_r"], res["trajectory.phi_r"])


def run_table1(out: Path, stop: float, fmus: Path, tick: Callable[[str], None] | None = None,
               done: Callable[[], None] | None = None) -> tuple[dict, dict, dict]:
    """The six Table 1 runs through the master: the shipped systems/*_circle.toml over the FMUs
    in ``fmus`` (which must be built), each run's CSV in ``out/runs`` (:func:`run_csvs`);
    returns (metrics, results, timings). Progress: ``tick(label)`` before each run, ``done()``
    after it."""
    from wmr_cosim.master import load_system
    from wmr_cosim.master.examples import shipped_system

    metrics, results, timings = {}, {}, {}
    for ctrl, sysname in SYSTEM_OF.items():
        for cond in ("without", "with"):
            values = {} if cond == "with" else dict(NO_DISTURBANCE)
            system = load_system(shipped_system(sysname), values=values, fmu_dirs=[fmus])
            csv_path = run_csv(out, sysname, cond)
            if tick is not None:
                tick(f"Table 1: {ctrl} {cond} disturbance")
            t0 = time.perf_counter()
            res = system.run(stop_time=stop, out=csv_path, progress=False)
            timings[f"run {ctrl} {cond}"] = time.perf_counter() - t0
            metrics[(ctrl, cond)] = _metrics(res)
            results[(ctrl, cond)] = res
            if done is not None:
                done()
    return metrics, results, timings


def run_csv(out: Path, sysname: str, cond: str) -> Path:
    """Where the Table 1 run of ``sysname`` (without / with disturbance) keeps its CSV."""
    return out / "runs" / f"{sysname}_{cond}.csv"


def run_csvs(out: Path) -> list[Path]:
    """The six Table 1 run CSVs, sorted by name."""
    return sorted(run_csv(out, s, c) for s in SYSTEM_OF.values() for c in ("without", "with"))


def write_table1(out: Path, metrics: dict) -> Path:
    path = out / "table1.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["controller", "condition", "x_pct", "y_pct", "phi_pct", "avg_pct"])
        for (ctrl, cond), m in metrics.items():
            w.writerow([ctrl, cond] + [f"{m[k]:.6g}" for k in ("x_pct", "y_pct", "phi_pct", "avg_pct")])
    return path


ABLATION_CASES = [  # (label, controller changes, plant changes)
    ("ideal sensors (the paper's assumption)", {}, {}),
    ("τ<sub>d</sub><sup>&#42;</sup> filter 20 ms", {"afc_filter_tc": 0.02}, {}),
    ("τ<sub>d</sub><sup>&#42;</sup> filter 100 ms", {"afc_filter_tc": 0.1}, {}),
    ("accel. noise 2 rad/s², torque noise 0.2 N·m", {}, {"noise_accel_std": 2.0, "noise_torque_std": 0.2}),
    ("accel. noise 10 rad/s² + filter 20 ms", {"afc_filter_tc": 0.02}, {"noise_accel_std": 10.0}),
    ("payload 20 kg, 5 kg·m² from t = 8 s", {}, {"payload_mass": 20.0, "payload_inertia": 5.0, "payload_time": 8.0}),
    ("IN scaled ×2 (IAFC band 0.24–0.72, AFC 0.48 kg·m²)", {"scale_in": 2.0}, {}),
    ("accel. reading 1 step (1 ms) late", {}, {"accel_delay_steps": 1}),
    ("accel. reading 2 steps (2 ms) late", {}, {"accel_delay_steps": 2}),
]


def ablation(stop: float, tick: Callable[[], None] | None = None) -> list[dict]:
    """IAFC against AFC (fixed IN) under non-ideal conditions, with the paper's disturbance;
    ``tick()`` after each run."""
    from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate, table1_metrics
    from wmr_cosim.components.controllers import AfcController, AfcParams, IafcController, IafcParams
    from wmr_cosim.components.disturbances import paper_disturbance
    from wmr_cosim.components.plant import WmrPlant
    from wmr_cosim.components.trajectories import TrajectoryParams

    traj = TrajectoryParams().build()
    rows = []
    for label, ctrl_changes, plant_changes in ABLATION_CASES:
        row = {"condition": label}
        for name in ("IAFC", "AFC"):
            changes = dict(ctrl_changes)
            scale = changes.pop("scale_in", 1.0)
            if name == "IAFC":
                p = IafcParams(**changes, IN_min=0.12 * scale, IN_max=0.36 * scale)
                ctrl = IafcController(p)
            else:
                ctrl = AfcController(AfcParams(**changes, IN_fixed=0.24 * scale))
            plant = WmrPlant(plant_params_on_reference(traj, plant_params_default(**plant_changes)))
            row[name] = _avg_or_inf(traj, ctrl, plant, paper_disturbance(), stop)
            if tick is not None:
                tick()
        rows.append(row)
    return rows


def _avg_or_inf(traj, ctrl, plant, disturbance, stop) -> float:
    """Average % deviation of one in-process run; inf when the loop diverges."""
    from wmr_cosim.components.closed_loop import simulate, table1_metrics

    try:
        res = simulate(traj, ctrl, plant, disturbance, h=1e-3, stop_time=stop)
    except (ValueError, OverflowError):  # the state left the finite numbers
        return math.inf
    return table1_metrics(res)["avg_pct"] if np.all(np.isfinite(res.x)) else math.inf


DELAYS = (0, 1, 2, 3, 5)
FIXED_IN = (0.06, 0.12, 0.18, 0.24)


def in_against_delay(stop: float, tick: Callable[[], None] | None = None) -> list[dict]:
    """Where the choice of IN matters: the AFC loop under acceleration-sensor latency.

    With the reading n samples late, the loop tau_k = IN a_k + tau_k-1 - IN ddtheta_k-1-n is
    stable only for IN well below 2 J, and the bound shrinks as n grows. ``tick()`` after each
    run."""
    from wmr_cosim.components.closed_loop import plant_params_on_reference
    from wmr_cosim.components.controllers import AfcController, AfcParams, IafcController
    from wmr_cosim.components.disturbances import paper_disturbance
    from wmr_cosim.components.plant import WmrPlant
    from wmr_cosim.components.trajectories import TrajectoryParams

    traj = TrajectoryParams().build()
    rows = []
    for n in DELAYS:
        def plant():
            return WmrPlant(plant_params_on_reference(traj, plant_params_default(accel_delay_steps=n)))
        row = {"delay": n, "IAFC": _avg_or_inf(traj, IafcController(), plant(), paper_disturbance(), stop)}
        if tick is not None:
            tick()
        for IN in FIXED_IN:
            row[f"AFC {IN:g}"] = _avg_or_inf(traj, AfcController(AfcParams(IN_fixed=IN)), plant(),
                                            paper_disturbance(), stop)
            if tick is not None:
                tick()
        rows.append(row)
    return rows


BEYOND = [  # (label, plant changes, disturbance changes (None: no disturbance), trajectory changes)
    ("no disturbance", {}, None, {}),
    ("paper disturbance", {}, {}, {}),
    ("+ payload 20 kg, 5 kg·m² at 8 s", {"payload_mass": 20.0, "payload_inertia": 5.0, "payload_time": 8.0}, {}, {}),
    ("+ friction 0.05 N·m·s/rad, 0.5 N·m", {"friction_viscous": 0.05, "friction_coulomb": 0.5}, {}, {}),
    ("+ terrain bumps 15 N·m, 0.1 s, 0.5/s", {}, {"bump_amplitude": 15.0}, {}),
    ("+ sensor noise 2 rad/s², 0.2 N·m", {"noise_accel_std": 2.0, "noise_torque_std": 0.2}, {}, {}),
    ("figure-eight + paper disturbance", {}, {}, {"shape": "figure8"}),
]


def beyond_paper(stop: float, tick: Callable[[], None] | None = None) -> tuple[list[str], list[dict]]:
    """Every controller under the loading and operating conditions the paper's conclusion asks
    for (and without disturbance); ``tick()`` after each run."""
    from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate, table1_metrics
    from wmr_cosim.components.controllers import CONTROLLERS
    from wmr_cosim.components.disturbances import DisturbanceParams, paper_disturbance_params
    from wmr_cosim.components.plant import WmrPlant
    from wmr_cosim.components.trajectories import TrajectoryParams

    rows = []
    for label, plant_changes, dist_changes, traj_changes in BEYOND:
        traj = TrajectoryParams(**traj_changes).build()
        dist = (DisturbanceParams() if dist_changes is None else paper_disturbance_params(**dist_changes)).build()
        row = {"condition": label}
        for name, cls in CONTROLLERS.items():
            plant = WmrPlant(plant_params_on_reference(traj, plant_params_default(**plant_changes)))
            res = simulate(traj, cls(), plant, dist, h=1e-3, stop_time=stop)
            row[name] = table1_metrics(res)["avg_pct"] if np.isfinite(res.x[-1]) else math.inf
            if tick is not None:
                tick()
        rows.append(row)
    return list(CONTROLLERS), rows


def plant_params_default(**changes):
    from wmr_cosim.components.plant import WmrParams

    return WmrParams(**changes)




def write_timings(out: Path, timings: dict[str, float]) -> Path:
    """``timings.csv``: seconds per part of the report (kept out of the report's text)."""
    path = out / "timings.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["part", "seconds"])
        for part, sec in timings.items():
            w.writerow([part, f"{sec:.3f}"])
    return path


class _Progress:
    """What ``wmr-cosim paper`` is doing, on stderr (tqdm): the part and how many of its runs
    and figures are done. Silent when disabled."""

    def __init__(self, total: int, enabled: bool):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, file=sys.stderr, unit="step", desc="paper", dynamic_ncols=True,
                            bar_format="{desc}: {n_fmt}/{total_fmt} runs and figures |{bar}| {elapsed}<{remaining}")

    def part(self, text: str) -> None:
        if self.bar is not None:
            self.bar.set_description_str(text)

    def step(self, n: int = 1) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def write(self, line: str) -> None:
        if self.bar is not None:
            self.bar.write(line, file=sys.stderr)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def main_paper(out: Path, quick: bool = False, progress: bool | None = None) -> list[Path]:
    """Write the report folder; returns the files written (the run CSVs included)."""
    return run_paper(out, quick, progress=progress)[0]


def run_paper(out: Path, quick: bool = False, progress: bool | None = None,
              screenshot: bool | None = None) -> tuple[list[Path], dict[str, float]]:
    """Write the report folder (the FMUs it runs are built into ``out/fmus``); returns (files
    written, seconds per part).

    ``progress``: show which part runs and how many runs are done on stderr (default: when
    stderr is a terminal). ``screenshot``: render report.html in headless Chromium into
    report_screenshot.png (default: when a Chromium is installed)."""
    from wmr_cosim.fmus.build import build_all

    from . import browser
    from .figures import all_figures, n_figure_jobs

    if progress is None:
        progress = sys.stderr.isatty()
    chromium = browser.find_chromium() if screenshot is not False else None
    if screenshot and chromium is None:
        raise RuntimeError("no Chromium found for the report screenshot (install Debian's chromium)")
    n_runs = 6 + 2 * len(ABLATION_CASES) + len(DELAYS) * (1 + len(FIXED_IN)) + len(BEYOND) * 5
    bar = _Progress(1 + n_runs + n_figure_jobs(True, True) + 1 + (chromium is not None), progress)
    t_all = time.perf_counter()
    try:
        out.mkdir(parents=True, exist_ok=True)
        timings = {}
        t0 = time.perf_counter()
        bar.part("building the FMUs")
        fmus = out / "fmus"
        build_all(fmus)
        bar.step()
        timings["build FMUs"] = time.perf_counter() - t0
        stop = 8.0 if quick else 20.0
        metrics, results, run_times = run_table1(out, stop, fmus, tick=bar.part, done=bar.step)
        timings.update(run_times)
        t0 = time.perf_counter()
        bar.part("ablation: IAFC against AFC (in-process)")
        rows = ablation(stop, tick=bar.step)
        timings["ablation (in-process)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        bar.part("IN against sensor latency (in-process)")
        delay_rows = in_against_delay(stop, tick=bar.step)
        timings["IN against sensor delay (in-process)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        bar.part("beyond the paper (in-process)")
        beyond = beyond_paper(stop, tick=bar.step)
        timings["beyond the paper (in-process)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        files = [write_table1(out, metrics)]

        def figure_part(name):
            bar.part(f"figure: {name}")

        files += all_figures(out, results, delay_rows, beyond, progress=figure_part, done=bar.step)
        timings["figures"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        bar.part("report")
        runs = run_csvs(out)
        files += list(write_report(out, metrics, rows, stop, beyond, delay_rows, results=results,
                                   runs=runs, total_time=time.perf_counter() - t_all))
        bar.step()
        timings["report"] = time.perf_counter() - t0
        if chromium is not None:
            t0 = time.perf_counter()
            bar.part("report screenshot (headless Chromium)")
            try:
                files.append(browser.screenshot(out / "report.html", out / "report_screenshot.png", chromium))
            except RuntimeError as e:   # the report stands without its screenshot
                if screenshot:
                    raise
                bar.write(f"wmr-cosim paper: warning: no report screenshot: {e}")
                if not progress:
                    print(f"wmr-cosim paper: warning: no report screenshot: {e}", file=sys.stderr)
            bar.step()
            timings["report screenshot"] = time.perf_counter() - t0
        timings["total"] = time.perf_counter() - t_all
        files.append(write_timings(out, timings))
        size = sum(p.stat().st_size for p in runs)
        bar.close()
        if progress:
            print(f"wmr-cosim paper: {out} in {timings['total']:.0f} s; the {len(runs)} run CSVs "
                  f"({size / 1e6:.0f} MB) are in {out / 'runs'} (wmr-cosim plot {example_run(runs)})",
                  file=sys.stderr)
    finally:
        bar.close()
    return files + runs, timings
