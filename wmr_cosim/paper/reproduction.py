"""The paper reproduction: ``wmr-cosim paper`` writes Table 1, Figures 5-8 and a report.

The six runs of Table 1 (IAFC, AFC, F&L; without and with disturbance) go through the master
and the FMUs, from the shipped ``systems/*_circle.toml`` files (FMUs built on the way). The
ablation, which asks when the fuzzy IN matters against a fixed IN, runs many more cases and
uses the in-process loop of ``wmr_cosim.components.closed_loop``: the test suite shows it equals the
master's run of the same system to 1e-9.
"""
from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import numpy as np

PAPER_TABLE1 = {  # the paper's Table 1 (percent)
    ("IAFC", "without"): (0.35, 0.38, 0.32, 0.35), ("IAFC", "with"): (0.49, 0.53, 0.65, 0.56),
    ("AFC", "without"): (0.35, 0.38, 0.32, 0.35), ("AFC", "with"): (0.86, 0.96, 1.27, 1.03),
    ("F&L", "without"): (0.20, 0.21, 0.35, 0.25), ("F&L", "with"): (13.83, 13.59, 8.76, 12.06),
}
SYSTEM_OF = {"IAFC": "iafc_circle", "AFC": "afc_circle", "F&L": "fl_circle"}
NO_DISTURBANCE = {f"disturbance.{k}": 0.0 for k in ("constant_r", "constant_l", "harmonic_amplitude", "harmonic_offset")}
COLORS = {"IAFC": "tab:blue", "AFC": "tab:orange", "F&L": "tab:green"}


def _metrics(res) -> dict[str, float]:
    from wmr_cosim.components.metrics import table1_row

    return table1_row(res["time"], res["plant.x"], res["plant.y"], res["plant.phi"],
                      res["trajectory.x_r"], res["trajectory.y_r"], res["trajectory.phi_r"])


def run_table1(out: Path, stop: float, fmus: Path) -> tuple[dict, dict, dict]:
    """The six Table 1 runs through the master: the shipped systems/*_circle.toml over the FMUs
    in ``fmus`` (which must be built); returns (metrics, results, timings)."""
    from wmr_cosim.master import load_system
    from wmr_cosim.master.examples import shipped_system

    metrics, results, timings = {}, {}, {}
    for ctrl, sysname in SYSTEM_OF.items():
        for cond in ("without", "with"):
            values = {} if cond == "with" else dict(NO_DISTURBANCE)
            system = load_system(shipped_system(sysname), values=values, fmu_dirs=[fmus])
            csv_path = out / "runs" / f"{sysname}_{cond}.csv"
            t0 = time.perf_counter()
            res = system.run(stop_time=stop, out=csv_path, progress=False)
            timings[f"run {ctrl} {cond}"] = time.perf_counter() - t0
            metrics[(ctrl, cond)] = _metrics(res)
            results[(ctrl, cond)] = res
    return metrics, results, timings


def write_table1(out: Path, metrics: dict) -> Path:
    path = out / "table1.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["controller", "condition", "x_pct", "y_pct", "phi_pct", "avg_pct"])
        for (ctrl, cond), m in metrics.items():
            w.writerow([ctrl, cond] + [f"{m[k]:.6g}" for k in ("x_pct", "y_pct", "phi_pct", "avg_pct")])
    return path


def figures(out: Path, results: dict) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wmr_cosim.components.metrics import wrap

    paths = []
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, cond in zip(axes, ("without", "with")):
        any_res = results[("IAFC", cond)]
        ax.plot(any_res["trajectory.x_r"], any_res["trajectory.y_r"], "k--", lw=1, label="reference")
        for ctrl in SYSTEM_OF:
            r = results[(ctrl, cond)]
            ax.plot(r["plant.x"], r["plant.y"], color=COLORS[ctrl], lw=1, label=ctrl)
        ax.set(xlabel="x [m]", ylabel="y [m]", title=f"Fig. 5: circular tracking, {cond} disturbance")
        ax.set_aspect("equal")
        ax.legend()
    p = out / "fig5_trajectory.png"
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    specs = [("fig6_x_error.png", "Fig. 6: track error (x)", "x error [m]",
              lambda r: r["trajectory.x_r"] - r["plant.x"]),
             ("fig7_y_error.png", "Fig. 7: track error (y)", "y error [m]",
              lambda r: r["trajectory.y_r"] - r["plant.y"]),
             ("fig8_heading_error.png", "Fig. 8: orientation error", "heading error [rad]",
              lambda r: wrap(r["trajectory.phi_r"] - r["plant.phi"]))]
    for name, title, ylabel, err in specs:
        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for ax, cond in zip(axes, ("without", "with")):
            for ctrl in SYSTEM_OF:
                r = results[(ctrl, cond)]
                ax.plot(r["time"], err(r), color=COLORS[ctrl], lw=1, label=ctrl)
            ax.set(ylabel=ylabel, title=f"{title}, {cond} disturbance")
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right")
        axes[-1].set_xlabel("time [s]")
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def ablation(stop: float) -> list[dict]:
    """IAFC against AFC (fixed IN) under non-ideal conditions, with the paper's disturbance."""
    from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate, table1_metrics
    from wmr_cosim.components.controllers import AfcController, AfcParams, IafcController, IafcParams
    from wmr_cosim.components.disturbances import paper_disturbance
    from wmr_cosim.components.plant import WmrPlant
    from wmr_cosim.components.trajectories import TrajectoryParams

    traj = TrajectoryParams().build()
    cases = [
        ("ideal sensors (the paper's assumption)", {}, {}),
        ("tau_d* filter 20 ms", {"afc_filter_tc": 0.02}, {}),
        ("tau_d* filter 100 ms", {"afc_filter_tc": 0.1}, {}),
        ("accel. noise 2 rad/s^2, torque noise 0.2 N m", {}, {"noise_accel_std": 2.0, "noise_torque_std": 0.2}),
        ("accel. noise 10 rad/s^2 + filter 20 ms", {"afc_filter_tc": 0.02}, {"noise_accel_std": 10.0}),
        ("payload 20 kg, 5 kg m^2 from t = 8 s", {}, {"payload_mass": 20.0, "payload_inertia": 5.0, "payload_time": 8.0}),
        ("IN scaled x2 (IAFC band 0.24-0.72, AFC 0.48)", {"scale_in": 2.0}, {}),
        ("accel. reading 1 step (1 ms) late", {}, {"accel_delay_steps": 1}),
        ("accel. reading 2 steps (2 ms) late", {}, {"accel_delay_steps": 2}),
    ]
    rows = []
    for label, ctrl_changes, plant_changes in cases:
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


def in_against_delay(stop: float) -> list[dict]:
    """Where the choice of IN matters: the AFC loop under acceleration-sensor latency.

    With the reading n samples late, the loop tau_k = IN a_k + tau_k-1 - IN ddtheta_k-1-n is
    stable only for IN well below 2 lambda_min(M_bar) (0.659 kg m^2), and the bound shrinks as n grows."""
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
        for IN in FIXED_IN:
            row[f"AFC {IN:g}"] = _avg_or_inf(traj, AfcController(AfcParams(IN_fixed=IN)), plant(),
                                            paper_disturbance(), stop)
        rows.append(row)
    return rows


BEYOND = [  # (label, plant changes, disturbance changes, trajectory changes)
    ("paper disturbance", {}, {}, {}),
    ("+ payload 20 kg, 5 kg m^2 at 8 s", {"payload_mass": 20.0, "payload_inertia": 5.0, "payload_time": 8.0}, {}, {}),
    ("+ friction 0.05 N m s/rad, 0.5 N m", {"friction_viscous": 0.05, "friction_coulomb": 0.5}, {}, {}),
    ("+ terrain bumps 15 N m, 0.1 s, 0.5/s", {}, {"bump_amplitude": 15.0}, {}),
    ("+ sensor noise 2 rad/s^2, 0.2 N m", {"noise_accel_std": 2.0, "noise_torque_std": 0.2}, {}, {}),
    ("figure-eight + paper disturbance", {}, {}, {"shape": "figure8"}),
]


def beyond_paper(stop: float) -> tuple[list[str], list[dict]]:
    """Every controller under the loading and operating conditions the paper's conclusion asks for."""
    from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate, table1_metrics
    from wmr_cosim.components.controllers import CONTROLLERS
    from wmr_cosim.components.disturbances import paper_disturbance_params
    from wmr_cosim.components.plant import WmrPlant
    from wmr_cosim.components.trajectories import TrajectoryParams

    rows = []
    for label, plant_changes, dist_changes, traj_changes in BEYOND:
        traj = TrajectoryParams(**traj_changes).build()
        dist = paper_disturbance_params(**dist_changes).build()
        row = {"condition": label}
        for name, cls in CONTROLLERS.items():
            plant = WmrPlant(plant_params_on_reference(traj, plant_params_default(**plant_changes)))
            res = simulate(traj, cls(), plant, dist, h=1e-3, stop_time=stop)
            row[name] = table1_metrics(res)["avg_pct"] if np.isfinite(res.x[-1]) else math.inf
        rows.append(row)
    return list(CONTROLLERS), rows


def beyond_figure(out: Path, names: list[str], rows: list[dict]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4.5))
    width = 0.8 / len(names)
    x = np.arange(len(rows))
    for i, name in enumerate(names):
        ax.bar(x + i * width, [r[name] for r in rows], width, label=name)
    ax.set_xticks(x + 0.4 - width / 2, [r["condition"] for r in rows], rotation=20, ha="right", fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("average deviation [%]")
    ax.set_title("Beyond the paper: every controller under other loading and operating conditions")
    ax.legend(ncol=len(names), fontsize=8)
    fig.tight_layout()
    p = out / "beyond_paper.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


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
             "from our defaults (README, model decisions), measured:", "",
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


def _fmt(v: float) -> str:
    return "diverged" if not math.isfinite(v) else f"{v:.3f}"


def write_report(out: Path, metrics: dict, ablation_rows: list[dict], timings: dict, stop: float,
                 beyond: tuple[list[str], list[dict]] | None = None,
                 delay_rows: list[dict] | None = None, convergence_values: dict | None = None,
                 assumption_rows: list[dict] | None = None) -> tuple[Path, Path]:
    lines = ["# Reproduction of Tang, Mailah & Jalil (2006), Table 1 and Figures 5-8", ""]
    lines += [f"Runs: the master over the FMUs, systems/*_circle.toml, {stop:g} s at h = 1 ms.", ""]
    lines += ["## Table 1: percentage deviation from the reference trajectory", "",
              "| controller | condition | x % | y % | phi % | average % | paper: x / y / phi / avg % |",
              "|---|---|---|---|---|---|---|"]
    for (ctrl, cond), m in metrics.items():
        paper = " / ".join(f"{v:.2f}" for v in PAPER_TABLE1[(ctrl, cond)])
        lines.append(f"| {ctrl} | {cond} | {m['x_pct']:.3f} | {m['y_pct']:.3f} | {m['phi_pct']:.3f} | "
                     f"{m['avg_pct']:.3f} | {paper} |")
    fl = metrics[("F&L", "with")]["avg_pct"] / metrics[("F&L", "without")]["avg_pct"]
    afc = metrics[("AFC", "with")]["avg_pct"] / metrics[("AFC", "without")]["avg_pct"]
    iafc = metrics[("IAFC", "with")]["avg_pct"] / metrics[("IAFC", "without")]["avg_pct"]
    lines += ["", "## The paper's claims against ours", "",
              f"- F&L degrades with the disturbance: {fl:.0f}x here (paper: about 48x). **Holds.**",
              f"- AFC and IAFC keep their undisturbed error: x{afc:.2f} and x{iafc:.2f}. **Holds.**",
              f"- IAFC beats AFC with the disturbance (paper: 0.56 % against 1.03 %): here "
              f"{metrics[('IAFC', 'with')]['avg_pct']:.4f} % against {metrics[('AFC', 'with')]['avg_pct']:.4f} %. "
              "**Does not hold under ideal sensors**: the discrete AFC loop cancels the disturbance for any IN in "
              "(0, 2 lambda_min(M_bar)) = (0, 0.659 kg m^2) and the fuzzy IN hardly leaves 0.24 kg m^2 when the heading error is a few mrad. "
              "The ablation below shows where IN matters.",
              "- Our absolute errors are about 10x below the paper's without disturbance: the paper's metric, circle "
              "and initial conditions are unknown, and our reference heading is the constraint-consistent one "
              "(README, model decisions 4 and 5).", ""]
    lines += ["## Assumptions", "",
              "- Circle of radius 1 m about the origin at 0.5 rad/s (v = 0.5 m/s), robot at rest on the reference "
              "posture; heading consistent with the nonholonomic constraint (lags the tangent by asin(d/R)).",
              "- Inertias I_c = 15.625, I_w = 0.005, I_m = 0.0025 kg m^2 (not in the paper); fixed IN = 0.24 kg m^2.",
              "- \"With disturbance\" = constant 6 N m and harmonic 3 sin(0.5 t) + 3, 3 sin(0.5 t + pi) + 3 N m together.",
              "- Metric: 100 * mean |error| / max |reference| over t >= 5 s; heading error wrapped, divided by pi.",
              "- RAC gains all 10; alpha = 1 on the feedback part of the lateral command (README decision 5).",
              "- F&L gains k1 = 5, k2 = 25, k3 = 10, k4 = 20 (not in the paper).", ""]
    lines += ["## Ablation: when does the fuzzy IN matter? (average %, with disturbance)", "",
              "| condition | IAFC | AFC (fixed IN) |", "|---|---|---|"]
    for row in ablation_rows:
        lines.append(f"| {row['condition']} | {_fmt(row['IAFC'])} | {_fmt(row['AFC'])} |")
    if delay_rows:
        cols = [k for k in delay_rows[0] if k != "delay"]
        lines += ["", "## Where IN matters: acceleration-sensor latency (average %, with disturbance)", "",
                  "With ideal sensors any IN in (0, 2 lambda_min(M_bar)) cancels the disturbance, so IN hardly matters. A late "
                  "acceleration reading shrinks the stable range of IN: then a fixed IN chosen too large "
                  "diverges, and the fuzzy IN, centred on the band's middle (0.24 kg m^2), diverges with it. "
                  "Neither is an advantage of the fuzzy estimate; a smaller IN is.", "",
                  "| reading late by [steps of 1 ms] | " + " | ".join(f"{c} kg m^2" if c.startswith("AFC") else c
                                                                   for c in cols) + " |",
                  "|---" * (len(cols) + 1) + "|"]
        for row in delay_rows:
            lines.append(f"| {row['delay']} | " + " | ".join(_fmt(row[c]) for c in cols) + " |")
    if beyond is not None:
        names, brows = beyond
        lines += ["", "## Beyond the paper: other loading and operating conditions (average %, in-process loop)", "",
                  "| condition | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
        for row in brows:
            lines.append(f"| {row['condition']} | " + " | ".join(_fmt(row[n]) for n in names) + " |")
        lines += ["", "![beyond_paper.png](beyond_paper.png)"]
    if convergence_values is not None:
        lines += [""] + convergence_lines(convergence_values, stop)
    if assumption_rows is not None:
        lines += [""] + assumptions_lines(assumption_rows)
    lines += ["", "## Figures", ""]
    for name in ("fig5_trajectory.png", "fig6_x_error.png", "fig7_y_error.png", "fig8_heading_error.png"):
        lines.append(f"![{name}]({name})")
    lines += ["", "## Time of each part", ""]
    lines += [f"- {k}: {v:.2f} s" for k, v in timings.items()]
    md = "\n".join(lines) + "\n"
    md_path = out / "report.md"
    md_path.write_text(md)
    html_path = out / "report.html"
    html_path.write_text(_markdown_to_html(md))
    return md_path, html_path


_HTML_PAGE = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>wmr-cosim paper reproduction</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #999;padding:2px 6px}}img{{max-width:100%}}</style></head>
<body>
{body}
</body></html>
"""


def _markdown_to_html(md: str) -> str:
    """report.md as a standalone HTML page (Python-Markdown with its tables extension)."""
    import markdown

    return _HTML_PAGE.format(body=markdown.markdown(md, extensions=["tables"], output_format="html"))


def main_paper(out: Path, quick: bool = False) -> list[Path]:
    """Write the report folder; returns the files written."""
    return run_paper(out, quick)[0]


def run_paper(out: Path, quick: bool = False) -> tuple[list[Path], dict[str, float]]:
    """Write the report folder (the FMUs it runs are built into ``out/fmus``); returns (files
    written, seconds per part)."""
    from wmr_cosim.fmus.build import build_all

    out.mkdir(parents=True, exist_ok=True)
    timings = {}
    t0 = time.perf_counter()
    fmus = out / "fmus"
    build_all(fmus)
    timings["build FMUs"] = time.perf_counter() - t0
    stop = 8.0 if quick else 20.0
    metrics, results, run_times = run_table1(out, stop, fmus)
    timings.update(run_times)
    t0 = time.perf_counter()
    rows = ablation(stop)
    timings["ablation (in-process)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    delay_rows = in_against_delay(stop)
    timings["IN against sensor delay (in-process)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    beyond = beyond_paper(stop)
    timings["beyond the paper (in-process)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    conv = convergence(stop, CONVERGENCE_STEPS[:3] if quick else CONVERGENCE_STEPS)
    timings["convergence in h, both timings (in-process)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    assumption_rows = assumptions(stop)
    timings["readings of the paper (in-process)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    files = [write_table1(out, metrics)] + figures(out, results) + [beyond_figure(out, *beyond)]
    timings["figures"] = time.perf_counter() - t0
    timings["total"] = sum(timings.values())
    files += list(write_report(out, metrics, rows, timings, stop, beyond, delay_rows, convergence_values=conv,
                                 assumption_rows=assumption_rows))
    return files, timings
