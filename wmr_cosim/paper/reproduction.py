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
from typing import Any, Callable, NamedTuple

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
    stable only for IN well below 2 lambda_min(M_bar) (0.659 kg m^2), and the bound shrinks as n grows.
    ``tick()`` after each run."""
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


# -- Convergence in the step, under both timings (issue 14) -----------------------------------

CONVERGENCE_STEPS = (2e-3, 1e-3, 5e-4, 2.5e-4)   # s
SAMPLINGS = ("sampled", "newest")


def convergence(stop: float, steps=CONVERGENCE_STEPS) -> dict:
    """Table 1's average % deviation of IAFC, AFC and F&L at each step ``h`` in ``steps``,
    with sampled-data timing (the default) and with the earlier "newest" timing (Gauss-Seidel's
    one-step preview of the reference and the disturbance); the in-process loop, which the test
    suite shows equal to the master under both timings. Returns {(sampling, ctrl, cond, h): avg %}."""
    from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate, table1_metrics
    from wmr_cosim.components.controllers import CONTROLLERS
    from wmr_cosim.components.disturbances import NoDisturbance, paper_disturbance
    from wmr_cosim.components.plant import WmrPlant
    from wmr_cosim.components.trajectories import TrajectoryParams

    traj = TrajectoryParams().build()
    out = {}
    for sampling in SAMPLINGS:
        for ctrl in SYSTEM_OF:
            for cond in ("without", "with"):
                for h in steps:
                    dist = paper_disturbance() if cond == "with" else NoDisturbance()
                    res = simulate(traj, CONTROLLERS[ctrl](), WmrPlant(plant_params_on_reference(traj)), dist,
                                   h=h, stop_time=stop, sampling=sampling)
                    out[(sampling, ctrl, cond, h)] = table1_metrics(res)["avg_pct"]
    return out


def agreeing_digits(a: float, b: float, most: int = 6) -> int:
    """How many significant digits of ``b`` the value ``a`` settles: the largest n <= most with
    |a - b| <= half a unit in the n-th significant digit of b (0 if not even the first)."""
    if a == b:
        return most
    e = math.floor(math.log10(abs(b))) if b else 0
    n = 0
    while n < most and abs(a - b) <= 0.5 * 10.0 ** (e - n):
        n += 1
    return n


def claims_at(values: dict, sampling: str, h: float) -> dict:
    """The paper's three claims on the averages of one timing and step."""
    v = {(c, k): values[(sampling, c, k, h)] for c in SYSTEM_OF for k in ("without", "with")}
    return {"F&L ratio": v[("F&L", "with")] / v[("F&L", "without")],
            "AFC ratio": v[("AFC", "with")] / v[("AFC", "without")],
            "IAFC ratio": v[("IAFC", "with")] / v[("IAFC", "without")],
            "IAFC - AFC with": v[("IAFC", "with")] - v[("AFC", "with")]}


def convergence_lines(values: dict, stop: float, reported_h: float = 1e-3) -> list[str]:
    """The report's section on the step and the timing (markdown lines), over the steps of
    ``values`` (from :func:`convergence`)."""
    steps = sorted({key[3] for key in values}, reverse=True)
    fine, head = steps[-1], steps
    cols = " | ".join(f"h = {h * 1e3:g} ms" for h in head)
    lines = ["## Convergence in the step, and the co-simulation timing", "",
             f"Table 1's average % at {len(steps)} communication steps, in-process loop (equal to the master to 1e-9 "
             f"under both timings, tested), {stop:g} s. **sampled** (the default): every block's inputs over "
             "[t_k, t_k+1] are the outputs at t_k, except the controller's command u_k, computed from y(t_k) and "
             "r(t_k) and applied over the same interval (`controller => plant`). **newest** (the earlier default, "
             "`sampling = \"newest\"`): Gauss-Seidel in the order trajectory, disturbance, controller, plant gives "
             "the controller r(t_k+1) and the plant d(t_k+1), a one-step preview. \"digits\": significant digits "
             f"of the h = {fine * 1e3:g} ms value that the h = {reported_h * 1e3:g} ms value (the reported Table 1) "
             "settles.", ""]
    for sampling in SAMPLINGS:
        lines += [f"### {sampling}", "", f"| controller | condition | {cols} | digits at {reported_h * 1e3:g} ms |",
                  "|---|---|" + "---|" * len(head) + "---|"]
        for ctrl in SYSTEM_OF:
            for cond in ("without", "with"):
                row = [values[(sampling, ctrl, cond, h)] for h in head]
                d = agreeing_digits(values[(sampling, ctrl, cond, reported_h)], values[(sampling, ctrl, cond, fine)])
                lines.append(f"| {ctrl} | {cond} | " + " | ".join(f"{v:.4g}" for v in row) + f" | {d} |")
        lines += ["", "| h | F&L with / without (paper: 48x, claim >= 10x) | AFC with / without (claim <= 2x) | "
                  "IAFC with / without | IAFC - AFC with [% points] (paper: -0.47) |", "|---|---|---|---|---|"]
        for h in head:
            c = claims_at(values, sampling, h)
            lines.append(f"| {h * 1e3:g} ms | {c['F&L ratio']:.3g}x | {c['AFC ratio']:.3f}x | {c['IAFC ratio']:.3f}x | "
                         f"{c['IAFC - AFC with']:+.1e} |")
        lines.append("")
    s_fl = [values[("sampled", "F&L", "without", h)] for h in head]
    gap = max(abs(claims_at(values, s, h)["IAFC - AFC with"]) for s in SAMPLINGS for h in head)
    n_fl = [values[("newest", "F&L", "without", h)] for h in head]
    lines += [
        "What this shows:",
        "",
        f"- With sampled timing every figure settles as h shrinks; the reported h = {reported_h * 1e3:g} ms agrees "
        f"with h = {fine * 1e3:g} ms to the digits listed (at least 2 where the table says so). The undisturbed "
        "AFC/IAFC error is the controllers' own (RAC's lag of the moving reference), not the schedule's.",
        f"- With newest timing the undisturbed F&L error is proportional to h ({n_fl[0]:.3g} % at 2 ms, "
        f"{n_fl[-1]:.3g} % at 0.25 ms): it is the preview itself (the reference one step ahead, v h = 0.5 mm at "
        "1 ms), a discretisation effect; so is the F&L degradation ratio built on it. With sampled timing the "
        f"computed-torque F&L on the exact nominal model tracks to {s_fl[-1]:.2g} % without disturbance, and its "
        "degradation ratio only says that the disturbance is the whole error.",
        "- The undisturbed AFC/IAFC figures under newest timing move non-monotonically with h (preview and lag "
        "partly cancel): only their first digit means anything.",
        "- Under both timings and at every step: F&L degrades far more than 10x, AFC and IAFC stay within 2x; "
        f"IAFC and AFC agree to {gap:.1g} % points or better, so the paper's IAFC advantage does not appear.",
        ""]
    return lines


# -- Which reading of the paper gives its magnitudes (issue 14) -------------------------------

ASSUMPTIONS = [  # (label, trajectory changes, RAC changes (IAFC, AFC), start offset [m] along x, sampling)
    ("ours: constraint heading, alpha on feedback, on the reference, sampled", {}, {}, 0.0, "sampled"),
    ("tangent reference heading", {"heading_mode": "tangent"}, {}, 0.0, "sampled"),
    ("eq. (13) printed literally (alpha on the reference acceleration too)", {}, {"alpha_on_feedforward": True}, 0.0, "sampled"),
    ("tangent heading + eq. (13) literal", {"heading_mode": "tangent"}, {"alpha_on_feedforward": True}, 0.0, "sampled"),
    ("start 0.1 m off the circle (outward)", {}, {}, 0.1, "sampled"),
    ("newest timing (one-step preview of r and d)", {}, {}, 0.0, "newest"),
]


def assumptions(stop: float) -> list[dict]:
    """Table 1's averages (IAFC, AFC, F&L; without and with disturbance) under other readings of
    the paper, one change at a time (and one pair), in-process loop at h = 1 ms."""
    from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate, table1_metrics
    from wmr_cosim.components.controllers import (AfcController, AfcParams, FlController, IafcController,
                                                  IafcParams)
    from wmr_cosim.components.disturbances import NoDisturbance, paper_disturbance
    from wmr_cosim.components.plant import WmrPlant
    from wmr_cosim.components.trajectories import TrajectoryParams

    rows = []
    for label, traj_changes, rac_changes, offset, sampling in ASSUMPTIONS:
        traj = TrajectoryParams(**traj_changes).build()
        row = {"assumption": label}
        makers = {"IAFC": lambda: IafcController(IafcParams(**rac_changes)),
                  "AFC": lambda: AfcController(AfcParams(**rac_changes)), "F&L": FlController}
        for ctrl, make in makers.items():
            for cond in ("without", "with"):
                params = plant_params_on_reference(traj)
                params = params.replace(x0=params.x0 + offset)
                dist = paper_disturbance() if cond == "with" else NoDisturbance()
                try:
                    res = simulate(traj, make(), WmrPlant(params), dist, h=1e-3, stop_time=stop, sampling=sampling)
                    v = table1_metrics(res)["avg_pct"] if np.all(np.isfinite(res.x)) else math.inf
                except (ValueError, OverflowError):
                    v = math.inf
                row[(ctrl, cond)] = v
        rows.append(row)
    return rows


def _fmt_sig(v: float) -> str:
    return "diverged" if not math.isfinite(v) else (f"{v:.3f}" if abs(v) >= 0.01 else f"{v:.2g}")


def assumptions_lines(rows: list[dict]) -> list[str]:
    """The report's table of readings of the paper (markdown lines)."""
    keys = [(c, k) for c in SYSTEM_OF for k in ("without", "with")]
    paper = " | ".join(f"{PAPER_TABLE1[key][3]:.2f}" for key in keys)
    lines = ["## Which reading of the paper gives its magnitudes? (average %, h = 1 ms, in-process loop)", "",
             "The paper's undisturbed errors are about 0.3 %; ours are 0.04 % (AFC, IAFC). One change at a time "
             "from our defaults (docs/reproduction.md, model decisions), measured:", "",
             "| assumption | " + " | ".join(f"{c} {k}" for c, k in keys) + " |", "|---" * (len(keys) + 1) + "|",
             f"| **the paper's Table 1** | {paper} |"]
    for row in rows:
        lines.append(f"| {row['assumption']} | " + " | ".join(_fmt_sig(row[key]) for key in keys) + " |")
    target = PAPER_TABLE1[("AFC", "without")][3]
    near = min(rows, key=lambda r: abs(math.log(max(r[("AFC", "without")], 1e-12) / target)))
    fl = [r for r in rows if math.isfinite(r[("F&L", "without")]) and r[("F&L", "without")] > 0]
    fl_near = min(fl, key=lambda r: abs(math.log(r[("F&L", "without")] / PAPER_TABLE1[("F&L", "without")][3])))
    lines += ["", f"Nearest the paper's undisturbed AFC/IAFC ({target:.2f} %): {near['assumption']} "
              f"({near[('AFC', 'without')]:.3g} %); nearest its undisturbed F&L "
              f"({PAPER_TABLE1[('F&L', 'without')][3]:.2f} %): {fl_near['assumption']} ({fl_near[('F&L', 'without')]:.3g} %). "
              "No single reading gives all of the paper's magnitudes; its undisturbed errors are of the size a "
              "tangent reference heading or the literal eq. (13) produces, not of the size our consistent model "
              "leaves, and none of them changes the disturbed AFC/IAFC figures, which stay equal to the "
              "undisturbed ones.", "",
              "Not measured: the printed M(q) of eq. (8) (its reference point P_o mixed with the P_c of "
              "A(q), S(q)) has no switch in the plant; docs/model.md, departure 2, says why it is not the robot's "
              "model.", ""]
    return lines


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
    from . import browser
    from .figures import n_figure_jobs

    if progress is None:
        progress = sys.stderr.isatty()
    chromium = browser.find_chromium() if screenshot is not False else None
    if screenshot and chromium is None:
        raise RuntimeError("no Chromium found for the report screenshot (install Debian's chromium)")
    n_runs = 6 + 2 * len(ABLATION_CASES) + len(DELAYS) * (1 + len(FIXED_IN)) + len(BEYOND) * 5
    bar = _Progress(1 + n_runs + 2 + n_figure_jobs(True, True) + 1 + (chromium is not None), progress)
    t_all = time.perf_counter()
    try:
        out.mkdir(parents=True, exist_ok=True)
        timings = {}
        fmus = _build_fmus(out, bar, timings)
        stop = 8.0 if quick else 20.0
        metrics, results, run_times = run_table1(out, stop, fmus, tick=bar.part, done=bar.step)
        timings.update(run_times)
        studies = _in_process_studies(stop, quick, bar, timings)
        files, runs = _write_tables_figures_report(out, stop, metrics, results, studies, bar, timings, t_all)
        if chromium is not None:
            files += _screenshot(out, chromium, screenshot, progress, bar, timings)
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


def _build_fmus(out: Path, bar: _Progress, timings: dict[str, float]) -> Path:
    """Build the FMUs into ``out/fmus``, which it returns."""
    from wmr_cosim.fmus.build import build_all

    t0 = time.perf_counter()
    bar.part("building the FMUs")
    fmus = out / "fmus"
    build_all(fmus)
    bar.step()
    timings["build FMUs"] = time.perf_counter() - t0
    return fmus


class _Studies(NamedTuple):
    """The in-process parts of the report, as their functions return them."""
    ablation: list[dict]
    delays: list[dict]
    beyond: tuple[list[str], list[dict]]
    convergence: dict
    assumptions: list[dict]


def _in_process_studies(stop: float, quick: bool, bar: _Progress, timings: dict[str, float]) -> _Studies:
    """The ablation, the latency study, beyond the paper, the convergence in the step and the
    readings of the paper; each part's seconds in ``timings``."""
    def timed(label: str, key: str, work: Callable[[], Any]):
        """One in-process part: shown on the bar while it runs, its seconds in ``timings``."""
        t0 = time.perf_counter()
        bar.part(label)
        result = work()
        timings[key] = time.perf_counter() - t0
        return result

    rows = timed("ablation: IAFC against AFC (in-process)", "ablation (in-process)",
                 lambda: ablation(stop, tick=bar.step))
    delay_rows = timed("IN against sensor latency (in-process)", "IN against sensor delay (in-process)",
                       lambda: in_against_delay(stop, tick=bar.step))
    beyond = timed("beyond the paper (in-process)", "beyond the paper (in-process)",
                   lambda: beyond_paper(stop, tick=bar.step))
    steps = CONVERGENCE_STEPS[:3] if quick else CONVERGENCE_STEPS
    conv = timed("convergence in the step, both timings (in-process)",
                 "convergence in h, both timings (in-process)", lambda: convergence(stop, steps))
    bar.step()
    assumption_rows = timed("readings of the paper (in-process)", "readings of the paper (in-process)",
                            lambda: assumptions(stop))
    bar.step()
    return _Studies(rows, delay_rows, beyond, conv, assumption_rows)


def _write_tables_figures_report(out: Path, stop: float, metrics: dict, results: dict, studies: _Studies,
                                 bar: _Progress, timings: dict[str, float],
                                 t_all: float) -> tuple[list[Path], list[Path]]:
    """table1.csv, the figures and the report (its total time counted from ``t_all``); returns
    (the files written, the run CSVs)."""
    from .figures import all_figures

    t0 = time.perf_counter()
    files = [write_table1(out, metrics)]

    def figure_part(name):
        bar.part(f"figure: {name}")

    files += all_figures(out, results, studies.delays, studies.beyond, progress=figure_part, done=bar.step)
    timings["figures"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    bar.part("report")
    runs = run_csvs(out)
    extra = convergence_lines(studies.convergence, stop) + [""] + assumptions_lines(studies.assumptions)
    files += list(write_report(out, metrics, studies.ablation, stop, studies.beyond, studies.delays,
                               results=results, runs=runs, total_time=time.perf_counter() - t_all,
                               extra_sections=extra))
    bar.step()
    timings["report"] = time.perf_counter() - t0
    return files, runs


def _screenshot(out: Path, chromium, screenshot: bool | None, progress: bool, bar: _Progress,
                timings: dict[str, float]) -> list[Path]:
    """report_screenshot.png in headless Chromium (a list of it; empty when it failed and was
    not asked for)."""
    from . import browser

    files = []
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
    return files
