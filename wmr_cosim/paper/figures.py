"""The report's figures: the paper's Figures 5-8 and what the paper's claims need besides.

Every figure is written as PNG (:data:`wmr_cosim.figures.style.DPI` dpi) and PDF, in the
shared style of :mod:`wmr_cosim.figures.style`. IAFC and AFC coincide to micrometres under
ideal sensors; they are drawn so that both show (AFC a wide light band with hollow squares,
IAFC a thin dashed line with dots on it) and every error figure has an IAFC - AFC panel.
Errors of millimetres get magnified views: insets in Fig. 5, a metric-window panel in
Figs. 6-8, all in mm / mrad. Legends sit above the panels, outside the data.

Each function takes the Table 1 results ``{(controller, "without" | "with"): structured
array}`` (columns as in the run CSVs) and returns the files it wrote.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from wmr_cosim.figures.style import (CONTROLLERS, HATCHES, REFERENCE, WINDOW, axis_label, controller_kw,
                                    figure_style, legend_outside, log_spans_decades, save, scaled)

CONDITIONS = ("without", "with")
COND_TITLE = {"without": "without disturbance", "with": "with disturbance"}
#: Drawing order: AFC under IAFC (so IAFC shows on it), F&L last.
DRAW_ORDER = ("AFC", "IAFC", "F&L")
#: Start of the Table 1 metric window [s].
T_METRIC = 5.0
DIFF = dict(color="black", lw=0.9, ls="-", zorder=4)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def error_of(r, kind: str) -> np.ndarray:
    """Reference minus actual (the paper's sign): ``x`` and ``y`` [m], ``phi`` [rad, wrapped]."""
    from wmr_cosim.components.metrics import wrap

    if kind == "phi":
        return wrap(r["trajectory.phi_r"] - r["plant.phi"])
    return r[f"trajectory.{kind}_r"] - r[f"plant.{kind}"]


def _shade_window(ax, t_end: float, label: bool = False) -> None:
    ax.axvspan(T_METRIC, t_end, label="metric window (t ≥ 5 s)" if label else None, **WINDOW)


def _panel_title(ax, letter: str, text: str) -> None:
    ax.set_title(f"({letter}) {text}", loc="left")


# -- Fig. 5: circular trajectory tracking ------------------------------------------------------


def _inset(ax, results, cond, ctrls, t_c, half, bounds, title):
    """A magnified view of the x-y plane around the reference point at time ``t_c``, in mm from
    it: the paths near it, and where the reference (+) and each robot are at ``t_c``."""
    ref = results[("IAFC", cond)]
    t = ref["time"]
    k = int(np.searchsorted(t, t_c))
    cx, cy = ref["trajectory.x_r"][k], ref["trajectory.y_r"][k]
    factor, unit = scaled([half], "m")
    axin = ax.inset_axes(bounds, transform=ax.transData)
    v = max(float(np.hypot(ref["trajectory.dx_r"][k], ref["trajectory.dy_r"][k])), 1e-6)
    span = (t > t_c - 4 * half / v) & (t < t_c + 4 * half / v)

    def rel(x, y):
        return (x - cx) * factor, (y - cy) * factor

    for ctrl in ctrls:
        r = results[(ctrl, cond)]
        axin.plot(*rel(r["plant.x"][span], r["plant.y"][span]), **controller_kw(ctrl, markers=0))
        axin.plot(*rel(r["plant.x"][k], r["plant.y"][k]),
                  **{**controller_kw(ctrl), "ls": "none", "markevery": None, "zorder": 7})
    axin.plot(*rel(ref["trajectory.x_r"][span], ref["trajectory.y_r"][span]), **REFERENCE)
    axin.plot(0.0, 0.0, "k+", ms=10, mew=1.5, zorder=8)
    h = half * factor
    axin.set(xlim=(-h, h), ylim=(-h, h))
    axin.set_aspect("equal")
    axin.tick_params(labelsize=7, pad=1.5)
    axin.locator_params(nbins=4)
    axin.set_xlabel(f"Δx [{unit}]", fontsize=7, labelpad=1)
    axin.set_ylabel(f"Δy [{unit}]", fontsize=7, labelpad=0)
    axin.set_title(title, fontsize=7.5, pad=3)
    axin.grid(True, alpha=0.3)
    axin.set_facecolor("white")
    for sp in axin.spines.values():
        sp.set_visible(True)
    ax.indicate_inset([cx - half, cy - half, 2 * half, 2 * half], inset_ax=axin, edgecolor="0.3", lw=0.8)
    return axin


def _distance(r) -> np.ndarray:
    return np.hypot(error_of(r, "x"), error_of(r, "y"))


def fig5_trajectory(out: Path, results: dict) -> list[Path]:
    """Fig. 5: the x-y paths against the reference circle, magnified where they differ, and
    the distance to the reference point on a log scale."""
    plt = _plt()
    with figure_style():
        fig = plt.figure(figsize=(10.5, 8.6))
        gs = fig.add_gridspec(2, 2, height_ratios=[3.2, 1.3])
        letters = iter("abcd")
        for j, cond in enumerate(CONDITIONS):
            ax = fig.add_subplot(gs[0, j])
            ref = results[("IAFC", cond)]
            for ctrl in DRAW_ORDER:
                r = results[(ctrl, cond)]
                ax.plot(r["plant.x"], r["plant.y"], **controller_kw(ctrl, markers=0))
            ax.plot(ref["trajectory.x_r"], ref["trajectory.y_r"], label="reference", **REFERENCE)
            ax.set_aspect("equal")
            ax.set(xlim=(-1.2, 1.2), ylim=(-1.2, 1.2), xlabel="x [m]", ylabel="y [m]")
            _panel_title(ax, next(letters), f"x-y path, {COND_TITLE[cond]}")
            # Magnified views at the end of the run (steady state, as the paper's figures).
            t = ref["time"]
            k = len(t) - 1
            dist = {c: _distance(results[(c, cond)]) for c in DRAW_ORDER}
            half_all = 1.6 * max(dist[c][k] for c in DRAW_ORDER)
            half_afc = 1.6 * max(dist[c][k] for c in ("IAFC", "AFC"))
            if half_all > 4 * half_afc:
                _inset(ax, results, cond, DRAW_ORDER, t[k], half_all, [-0.72, -0.32, 0.62, 0.62],
                       f"all, end of run (t = {t[k]:g} s)")
                _inset(ax, results, cond, ("AFC", "IAFC"), t[k], half_afc, [0.10, -0.32, 0.62, 0.62],
                       f"IAFC and AFC, t = {t[k]:g} s")
            else:
                _inset(ax, results, cond, DRAW_ORDER, t[k], half_all, [-0.40, -0.40, 0.80, 0.80],
                       f"all, end of run (t = {t[k]:g} s)")
        for j, cond in enumerate(CONDITIONS):
            ax = fig.add_subplot(gs[1, j])
            t = results[("IAFC", cond)]["time"]
            _shade_window(ax, t[-1], label=j == 0)
            d = {c: _distance(results[(c, cond)]) for c in DRAW_ORDER}
            factor, unit = scaled(np.concatenate([d[c] for c in DRAW_ORDER]), "m")
            floor = min(float(np.min(d[c][t >= 1.0])) for c in DRAW_ORDER) * factor
            for ctrl in DRAW_ORDER:
                ax.plot(t[1:], d[ctrl][1:] * factor, label=ctrl, **controller_kw(ctrl))
            ax.set_yscale("log")
            ax.set_ylim(bottom=max(floor / 2, 1e-6 * max(float(d[c].max()) for c in DRAW_ORDER) * factor))
            ax.set(xlabel="time [s]", ylabel=axis_label("distance to reference", unit), xlim=(0, t[-1]))
            _panel_title(ax, next(letters), f"position error |e|, {COND_TITLE[cond]} (log scale)")
        legend_outside(fig)
        fig.suptitle("Fig. 5: circular trajectory tracking (1 m circle, 0.5 m/s)", fontsize=10.5)
        return save(fig, out / "fig5_trajectory.png")


# -- Figs. 6-8: tracking errors -------------------------------------------------------------------

ERROR_FIGS = [  # (file, paper figure, quantity, kind, SI unit)
    ("fig6_x_error.png", "Fig. 6: track error in x, $e_x = x_r - x$", "$e_x$", "x", "m"),
    ("fig7_y_error.png", "Fig. 7: track error in y, $e_y = y_r - y$", "$e_y$", "y", "m"),
    ("fig8_heading_error.png", r"Fig. 8: orientation error, $e_\phi = \phi_r - \phi$ (wrapped)", r"$e_\phi$",
     "phi", "rad"),
]


def error_figures(out: Path, results: dict) -> list[Path]:
    """Figs. 6-8: the error of every controller; IAFC and AFC magnified in the metric window;
    IAFC - AFC."""
    plt = _plt()
    paths = []
    for name, title, quantity, kind, si in ERROR_FIGS:
        with figure_style():
            fig, axes = plt.subplots(3, 2, figsize=(10.5, 8.4),
                                     gridspec_kw={"height_ratios": [1.5, 1.2, 0.9]})
            letters = iter("abcdef")
            for j, cond in enumerate(CONDITIONS):
                err = {c: error_of(results[(c, cond)], kind) for c in DRAW_ORDER}
                t = results[("IAFC", cond)]["time"]
                w = t >= T_METRIC
                ax = axes[0, j]
                _shade_window(ax, t[-1], label=j == 0)
                f, unit = scaled(np.concatenate([err[c] for c in DRAW_ORDER]), si)
                for ctrl in DRAW_ORDER:
                    ax.plot(t, err[ctrl] * f, label=ctrl, **controller_kw(ctrl))
                ax.set_ylabel(axis_label(quantity, unit))
                ax.set_xlim(0, t[-1])
                _panel_title(ax, next(letters), f"{COND_TITLE[cond]}: all controllers")
                ax = axes[1, j]
                f, unit = scaled(np.concatenate([err[c][w] for c in ("IAFC", "AFC")]), si)
                for ctrl in ("AFC", "IAFC"):
                    ax.plot(t[w], err[ctrl][w] * f, **controller_kw(ctrl, markers=10))
                lo, hi = (min(float(err[c][w].min()) for c in ("IAFC", "AFC")) * f,
                          max(float(err[c][w].max()) for c in ("IAFC", "AFC")) * f)
                pad = 0.12 * (hi - lo or abs(hi) or 1.0)
                ax.set_ylim(lo - pad, hi + pad)
                ax.set_xlim(T_METRIC, t[-1])
                ax.set_ylabel(axis_label(quantity, unit))
                _panel_title(ax, next(letters), "IAFC and AFC magnified, metric window t ≥ 5 s")
                ax = axes[2, j]
                d = err["IAFC"] - err["AFC"]
                f, unit = scaled(d, si)
                ax.plot(t, d * f, label="IAFC − AFC", **DIFF)
                ax.axhline(0.0, color="0.5", lw=0.6, zorder=1)
                ax.set_ylabel(axis_label(rf"$\Delta${quantity}", unit))
                ax.set_xlabel("time [s]")
                ax.set_xlim(0, t[-1])
                _panel_title(ax, next(letters), f"IAFC − AFC (largest |difference| {np.max(np.abs(d)) * f:.3g} {unit})")
            legend_outside(fig)
            fig.suptitle(title, fontsize=10.5)
            paths += save(fig, out / name)
    return paths


# -- IN(t) and torques ------------------------------------------------------------------------


def inertia_figure(out: Path, results: dict, band=(0.12, 0.36)) -> list[Path]:
    """The fuzzy IN of IAFC against time, in the whole band and magnified, with AFC's fixed IN
    and the fuzzy system's input (the heading error)."""
    plt = _plt()
    lo, hi = band
    wheel = {"controller.IN_r": dict(color="#0072B2", ls="-", lw=1.3, label=r"IAFC: $IN_r$ (right wheel)"),
             "controller.IN_l": dict(color="#56B4E9", ls=(0, (5, 2)), lw=1.5, label=r"IAFC: $IN_l$ (left wheel)")}
    afc = dict(color=CONTROLLERS["AFC"]["color"], lw=3.0, alpha=0.55, zorder=1,
               label=r"AFC: $IN_r = IN_l$ (fixed)")
    with figure_style():
        fig, axes = plt.subplots(3, 2, figsize=(10.5, 7.8), sharex="col",
                                 gridspec_kw={"height_ratios": [1.3, 1.3, 1.0]})
        letters = iter("abcdef")
        for j, cond in enumerate(CONDITIONS):
            r, a = results[("IAFC", cond)], results[("AFC", cond)]
            t = r["time"][1:]   # controller outputs from the first step on (t = 0: the initial output)
            for row in (0, 1):
                ax = axes[row, j]
                ax.axhspan(lo, hi, color="#0072B2", alpha=0.08, lw=0, zorder=0,
                           label=f"fuzzy IN band {lo:g}–{hi:g} kg·m²")
                for y in (lo, hi):
                    ax.axhline(y, color="#0072B2", lw=0.6, alpha=0.5, zorder=0)
                ax.plot(t, a["controller.IN_r"][1:], **afc)
                for col, kw in wheel.items():
                    ax.plot(t, r[col][1:], zorder=3, **kw)
                ax.set_ylabel("IN [kg·m²]")
            axes[0, j].set_ylim(lo - 0.03, hi + 0.03)
            _panel_title(axes[0, j], next(letters), f"{COND_TITLE[cond]}: IN in its band")
            vals = np.concatenate([r["controller.IN_r"][1:], r["controller.IN_l"][1:]])
            span = float(vals.max() - vals.min()) or 1e-3
            axes[1, j].set_ylim(vals.min() - 0.15 * span, vals.max() + 0.15 * span)
            _panel_title(axes[1, j], next(letters),
                         f"magnified: IN between {vals.min():.4f} and {vals.max():.4f} kg·m²")
            ax = axes[2, j]
            f, unit = scaled(np.concatenate([error_of(r, "phi"), error_of(a, "phi")]), "rad")
            ax.plot(r["time"], error_of(a, "phi") * f, **controller_kw("AFC"), label="AFC")
            ax.plot(r["time"], error_of(r, "phi") * f, **controller_kw("IAFC"), label="IAFC")
            ax.set(ylabel=axis_label(r"$e_\phi$", unit), xlabel="time [s]", xlim=(0, r["time"][-1]))
            _panel_title(ax, next(letters), r"the fuzzy system's input: heading error $e_\phi$")
        legend_outside(fig, ncol=3)
        fig.suptitle("Estimated inertia IN of the AFC loop: IAFC's fuzzy IN against AFC's fixed IN",
                     fontsize=10.5)
        return save(fig, out / "fig9_inertia.png")


def _settled_ylim(ax, t, curves, t_from: float = 1.0, unit: str = "N·m") -> str:
    """Limit the y axis to the ``curves`` after ``t_from`` (the start transient would squeeze
    the rest flat); returns the largest |value| that goes off scale (0 if none)."""
    w = t >= t_from
    lo = min(float(np.min(c[w])) for c in curves)
    hi = max(float(np.max(c[w])) for c in curves)
    pad = 0.15 * (hi - lo or abs(hi) or 1.0)
    ax.set_ylim(lo - pad, hi + pad)
    peak = max(curves, key=lambda c: float(np.max(np.abs(c))))
    k = int(np.argmax(np.abs(peak)))
    return abs(float(peak[k])) if not lo - pad <= peak[k] <= hi + pad else 0.0


def torque_figure(out: Path, results: dict) -> list[Path]:
    """Motor torque of IAFC and AFC per wheel with the disturbance torque and the AFC loop's
    estimate of it; the net torque tau - tau_d that is left to move the robot; IAFC - AFC."""
    plt = _plt()
    dist = dict(color="black", lw=1.6, ls=(0, (1, 1.6)), zorder=6, label=r"disturbance torque $\tau_d$")
    est = dict(color="#CC79A7", lw=1.2, ls="-.", zorder=5, label=r"IAFC's estimate $\tau_d^*$")
    with figure_style():
        fig, axes = plt.subplots(4, 2, figsize=(10.5, 10.0), sharex="col",
                                 gridspec_kw={"height_ratios": [1.3, 1.3, 1.1, 0.8]})
        letters = iter("abcdefgh")
        off = []
        for j, cond in enumerate(CONDITIONS):
            r, a = results[("IAFC", cond)], results[("AFC", cond)]
            t = r["time"][1:]   # controller outputs from the first step on
            for row, (side, name) in enumerate((("r", "right"), ("l", "left"))):
                ax = axes[row, j]
                curves = [a[f"controller.tau_{side}"][1:], r[f"controller.tau_{side}"][1:],
                          r[f"controller.tau_dstar_{side}"][1:], r[f"disturbance.tau_d_{side}"][1:]]
                ax.plot(t, curves[0], label=r"AFC: motor torque $\tau$", **controller_kw("AFC"))
                ax.plot(t, curves[1], label=r"IAFC: motor torque $\tau$", **controller_kw("IAFC"))
                ax.plot(t, curves[2], **est)
                ax.plot(t, curves[3], **dist)
                ax.set_ylabel(f"{name} wheel [N·m]")
                off.append(_settled_ylim(ax, t, curves))
                _panel_title(ax, next(letters), f"{COND_TITLE[cond]}: {name} wheel")
            ax = axes[2, j]
            nets = []
            for side, color, ecolor, ls in (("r", "#0072B2", "#CC79A7", "-"), ("l", "#56B4E9", "#E0A8C8", (0, (5, 2)))):
                wheel = "right" if side == "r" else "left"
                nets.append(r[f"controller.tau_{side}"][1:] - r[f"disturbance.tau_d_{side}"][1:])
                ax.plot(t, nets[-1], color=color, ls=ls, lw=1.4, zorder=3,
                        label=rf"IAFC: net torque $\tau - \tau_d$, {wheel} wheel")
                nets.append(r[f"controller.tau_dstar_{side}"][1:] - r[f"disturbance.tau_d_{side}"][1:])
                ax.plot(t, nets[-1], color=ecolor, ls=ls, lw=1.1, zorder=4, marker="x", ms=4, markevery=1 / 12,
                        label=rf"IAFC: estimate error $\tau_d^* - \tau_d$, {wheel} wheel")
            ax.axhline(0.0, color="0.5", lw=0.6, zorder=1)
            ax.set_ylabel("difference [N·m]")
            off.append(_settled_ylim(ax, t, nets))
            _panel_title(ax, next(letters), r"what the AFC loop leaves: $\tau - \tau_d$ and $\tau_d^* - \tau_d$")
            ax = axes[3, j]
            d = {s: r[f"controller.tau_{s}"][1:] - a[f"controller.tau_{s}"][1:] for s in "rl"}
            f, unit = scaled(np.concatenate(list(d.values())), "N.m")
            ax.plot(t, d["r"] * f, label="IAFC − AFC, right wheel", **DIFF)
            ax.plot(t, d["l"] * f, label="IAFC − AFC, left wheel", color="0.55", lw=0.9, ls=(0, (3, 1.5)))
            ax.set(ylabel=axis_label(r"$\Delta\tau$", unit), xlabel="time [s]", xlim=(0, r["time"][-1]))
            big = max(float(np.max(np.abs(v))) for v in d.values()) * f
            _panel_title(ax, next(letters), f"motor torque IAFC − AFC (largest |difference| {big:.3g} {unit})")
        legend_outside(fig, ncol=4)
        note = (f"\ny axes of the upper three rows fit t ≥ 1 s: the start transient (up to {max(off):.3g} N·m) "
                "runs off scale" if max(off) else "")
        fig.suptitle("Motor torques of IAFC and AFC, the disturbance and its estimate" + note, fontsize=10.5)
        return save(fig, out / "fig10_torques.png")


# -- the ablation and beyond the paper ------------------------------------------------------------


def latency_figure(out: Path, delay_rows: list[dict]) -> list[Path]:
    """Average deviation against acceleration-sensor latency, for each fixed IN and the fuzzy IN:
    a map, diverged runs marked."""
    from matplotlib.colors import LogNorm, Normalize

    plt = _plt()
    cols = [k for k in delay_rows[0] if k != "delay"]
    rows = [c for c in cols if c != "IAFC"] + ["IAFC"]
    grid = np.array([[row[c] for row in delay_rows] for c in rows], dtype=float)
    finite = grid[np.isfinite(grid)]
    with figure_style():
        fig, ax = plt.subplots(figsize=(7.5, 3.9))
        masked = np.ma.masked_invalid(grid)
        cmap = plt.get_cmap("viridis").with_extremes(bad="0.25")
        lo, hi = float(finite.min()), float(max(finite.max(), finite.min() * 1.01))
        norm = LogNorm(vmin=lo, vmax=hi) if log_spans_decades([lo, hi], 1.0) else Normalize(vmin=lo, vmax=hi)
        im = ax.imshow(masked, cmap=cmap, aspect="auto", norm=norm)
        for i in range(grid.shape[0]):
            for k in range(grid.shape[1]):
                v = grid[i, k]
                ax.text(k, i, "diverged" if not math.isfinite(v) else f"{v:.4f}", ha="center", va="center",
                        fontsize=8, color="white" if not math.isfinite(v) or v < np.sqrt(finite.min() * finite.max())
                        else "black")
        ax.set_xticks(range(len(delay_rows)), [f"{row['delay']} ms" for row in delay_rows])
        ax.set_yticks(range(len(rows)), [f"AFC, IN = {c.split()[1]}" if c != "IAFC" else "IAFC (fuzzy IN)"
                                         for c in rows])
        ax.grid(False)
        ax.set_xlabel("latency of the acceleration reading [ms]")
        ax.set_ylabel("estimated inertia IN [kg·m²]")
        fig.colorbar(im, ax=ax, label="average deviation [%]")
        ax.set_title("Where IN matters: AFC loop with a late acceleration reading\n"
                     "(paper disturbance; dark cells: the loop diverged)")
        return save(fig, out / "fig11_in_latency.png")


def beyond_figure(out: Path, names: list[str], rows: list[dict]) -> list[Path]:
    """Every controller under other loading and operating conditions (log scale)."""
    plt = _plt()
    with figure_style():
        fig, ax = plt.subplots(figsize=(10.5, 4.8))
        width = 0.8 / len(names)
        x = np.arange(len(rows))
        finite = [r[n] for r in rows for n in names if math.isfinite(r[n])]
        top = max(finite) * 3
        for i, name in enumerate(names):
            vals = np.array([r[name] for r in rows], dtype=float)
            kw = CONTROLLERS.get(name, {})
            bars = ax.bar(x + (i - (len(names) - 1) / 2) * width, np.where(np.isfinite(vals), vals, top), width,
                          label=name, color=kw.get("color"), hatch=HATCHES.get(name, ""),
                          edgecolor="white" if not HATCHES.get(name) else "0.15", lw=0.5)
            for b, v in zip(bars, vals):
                if not math.isfinite(v):
                    ax.text(b.get_x() + b.get_width() / 2, top, "diverged", rotation=90, ha="center",
                            va="top", fontsize=7)
        ax.set_xticks(x, [r["condition"] for r in rows], rotation=18, ha="right")
        ax.set_yscale("log")
        ax.grid(True, axis="y", which="both", alpha=0.3)
        ax.grid(False, axis="x")
        ax.set_ylabel("average deviation [%]")
        legend_outside(fig, ncol=len(names))
        fig.suptitle("Beyond the paper: every controller under other loading and operating conditions",
                     fontsize=10.5)
        return save(fig, out / "beyond_paper.png")


def n_figure_jobs(delay: bool, beyond: bool) -> int:
    """How many steps :func:`all_figures` reports (progress)."""
    return 4 + delay + beyond


def all_figures(out: Path, results: dict, delay_rows: list[dict] | None = None,
                beyond: tuple[list[str], list[dict]] | None = None, progress=None, done=None) -> list[Path]:
    """Every figure of the report (PNG and PDF); ``progress(name)`` is called before each
    figure job and ``done()`` after it."""
    jobs = [("Fig. 5", lambda: fig5_trajectory(out, results)),
            ("Figs. 6-8", lambda: error_figures(out, results)),
            ("IN(t)", lambda: inertia_figure(out, results)),
            ("torques", lambda: torque_figure(out, results))]
    if delay_rows:
        jobs.append(("IN against latency", lambda: latency_figure(out, delay_rows)))
    if beyond is not None:
        jobs.append(("beyond the paper", lambda: beyond_figure(out, *beyond)))
    paths = []
    for name, job in jobs:
        if progress is not None:
            progress(name)
        paths += job()
        if done is not None:
            done()
    return paths
