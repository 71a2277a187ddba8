"""Plots of a closed-loop result CSV, like the paper's figures (headless, matplotlib Agg).

:func:`plot_results` draws whichever of these the columns allow, each as PNG (200 dpi) and
PDF, in the shared style of :mod:`.style`:

* ``trajectory`` (Fig. 5): the robot's path ``plant.x``/``plant.y`` against the reference
  ``trajectory.x_r``/``trajectory.y_r`` (drawn on top), a magnified inset around the
  reference point at the end of the run (in mm), and the distance to the reference point
  against time on a log scale;
* ``errors`` (Figs. 6-8): ``controller.e_x``, ``e_y`` and ``e_phi`` against time (computed
  from plant and trajectory when the controller does not output them), in mm / mrad when
  they are that small, the Table 1 metric window (t >= 5 s) shaded;
* ``torques``: per wheel the motor torque ``controller.tau_r``/``tau_l``, the disturbance
  ``disturbance.tau_d_r``/``tau_d_l`` and the AFC loop's estimate ``controller.tau_dstar_*``
  [N·m], each in its own line style, and the net torque tau - tau_d;
* ``inertia``: the estimated inertia ``controller.IN_r``/``IN_l`` in the fuzzy IN band of the
  default IAFC (0.12-0.36 kg·m², shaded) and magnified to its real variation.

Controller outputs are drawn from the first step on: their value at t = 0 is the FMU's
initial output, before it has seen any input. Column names follow the shipped systems'
instance names (trajectory, controller, plant, disturbance); a figure whose columns are
missing is skipped. Legends name each curve in words with its column in parentheses.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from wmr_cosim.master.errors import UserError
from wmr_cosim.master.results import read_results, read_units
from .style import (REFERENCE, WINDOW, axis_label, figure_style, legend_outside, pretty_unit, save,
                    scaled)

#: Start of the Table 1 metric window [s] (shaded when the run is longer)
T_METRIC = 5.0
ROBOT = dict(color="#0072B2", lw=1.4, zorder=3)
_WHEEL = {"r": "right", "l": "left"}


def _shade(ax, t):
    if t[-1] > T_METRIC:
        ax.axvspan(T_METRIC, t[-1], label="Table 1 metric window (t ≥ 5 s)", **WINDOW)


def _time_axis(ax, t):
    if len(t) and t[-1] > t[0]:
        ax.set_xlim(t[0], t[-1])


def _first_step(t, cols):
    """Index of the first sample after t = 0 (controller outputs before it are initial values)."""
    return 1 if len(t) > 1 and cols else 0


def _fit_settled(ax, t, curves, t_from: float = 1.0) -> float:
    """When the start transient dwarfs the rest, fit the y axis to t >= ``t_from`` and return
    the largest |value| that then runs off scale (0 when nothing does)."""
    w = t >= t_from
    if w.sum() < 2 or t[-1] < 3 * t_from:
        return 0.0
    lo = min(float(np.min(c[w])) for c in curves)
    hi = max(float(np.max(c[w])) for c in curves)
    full = max(float(np.max(c)) for c in curves) - min(float(np.min(c)) for c in curves)
    if full == 0 or (hi - lo) > 0.3 * full:
        return 0.0
    pad = 0.15 * (hi - lo or abs(hi) or 1.0)
    ax.set_ylim(lo - pad, hi + pad)
    return max(float(np.max(np.abs(c))) for c in curves)


def plot_results(csv_path: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """Write the figures for ``csv_path`` into ``out_dir`` (default: the CSV's folder);
    return the written files.  Raises UserError when no figure can be drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    csv_path = Path(csv_path)
    r, units = read_csv(csv_path)
    cols = set(r.dtype.names)
    out_dir = Path(out_dir) if out_dir is not None else csv_path.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = csv_path.stem
    written: list[Path] = []
    drawn = 0
    with figure_style():
        for name, draw in (("trajectory", _trajectory), ("errors", _errors), ("torques", _torques),
                           ("inertia", _inertia)):
            fig = draw(plt, r, cols, units)
            if fig is not None:
                drawn += 1
                written += save(fig, out_dir / f"{stem}_{name}")
    if not drawn:
        raise UserError(f"{csv_path}: nothing to plot; the CSV has none of plant.x/plant.y, "
                        f"controller.e_x/e_y/e_phi, controller.tau_r/tau_l or controller.IN_r/IN_l")
    return written


def read_csv(csv_path: Path):
    """``(results, units)`` of a results CSV with at least one row, else a one-line UserError."""
    if not csv_path.is_file():
        raise UserError(f"{csv_path}: results file not found; run a system first (wmr-cosim run)")
    try:
        r = read_results(csv_path)
        units = read_units(csv_path)
    except ValueError as e:   # UnicodeDecodeError included
        raise UserError(f"{csv_path}: not a results CSV ({' '.join(str(e).split())[:200]}); plot a "
                        f"CSV written by wmr-cosim run") from None
    cols = set(r.dtype.names)
    if "time" not in cols:
        raise UserError(f"{csv_path}: not a results CSV (no 'time [s]' column; its columns are "
                        f"{', '.join(sorted(cols)[:8])}); plot a CSV written by wmr-cosim run")
    if len(r) == 0:
        raise UserError(f"{csv_path}: the results hold no rows; run the system (longer) first")
    return r, units


#: What an overlay of several CSVs draws without ``--variables``: those of these all files have.
OVERLAY_DEFAULT = ("plant.x", "plant.y", "plant.phi", "controller.e_x", "controller.e_y", "controller.e_phi",
                   "controller.tau_r", "controller.tau_l", "controller.IN_r", "controller.IN_l")


def plot_overlay(csv_paths, variables=None, out_dir: str | Path | None = None) -> list[Path]:
    """One figure of ``variables`` (column names) against time, one panel per variable and one
    line per CSV (its legend entry the file's name), as ``<first CSV's name>_overlay`` PNG and PDF
    in ``out_dir`` (default: the first CSV's folder). Without ``variables``: those of
    :data:`OVERLAY_DEFAULT` every file has. A variable a file lacks is a one-line UserError
    naming both, with the near names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from wmr_cosim.master.near_names import did_you_mean, near_names

    paths = [Path(p) for p in csv_paths]
    data = [(p, *read_csv(p)) for p in paths]
    if variables is None:
        variables = [v for v in OVERLAY_DEFAULT if all(v in r.dtype.names for _, r, _ in data)]
        if not variables:
            raise UserError(f"{paths[0]}: the CSVs share none of {', '.join(OVERLAY_DEFAULT)}; "
                            f"name the columns to draw with --variables INST.VAR,...")
    for p, r, _ in data:
        for v in variables:
            if v not in r.dtype.names:
                near = near_names(v, [_Column(c) for c in r.dtype.names if c != "time"])
                raise UserError(f"{p}: --variables: no column '{v}'; "
                                + (did_you_mean(near) if near else
                                   f"its columns are {', '.join(c for c in r.dtype.names if c != 'time')[:300]}"))
    labels = [p.name for p in paths] if len({p.name for p in paths}) == len(paths) else [str(p) for p in paths]
    out_dir = Path(out_dir) if out_dir is not None else paths[0].parent
    out_dir.mkdir(parents=True, exist_ok=True)
    with figure_style():
        fig, axes = plt.subplots(len(variables), 1, sharex=True, squeeze=False,
                                 figsize=(7.0, 1.2 + 1.6 * len(variables)))
        for ax, v in zip(axes[:, 0], variables):
            for (p, r, units), label in zip(data, labels):
                ax.plot(r["time"], r[v], lw=1.2, label=label)
            unit = next((u.get(v) for _, _, u in data if u.get(v)), None)
            ax.set_ylabel(axis_label(v, unit))
        axes[-1, 0].set_xlabel(axis_label("time", "s"))
        axes[0, 0].legend(loc="best", fontsize="small")
        return save(fig, out_dir / f"{paths[0].stem}_overlay")


class _Column:
    """A column name with the attributes :func:`near_names` reads."""

    def __init__(self, name: str):
        self.name, self.causality = name, None


def _unit(units, col, fallback):
    return units.get(col) or fallback


def _trajectory(plt, r, cols, units):
    if not {"plant.x", "plant.y"} <= cols:
        return None
    t = r["time"]
    has_ref = {"trajectory.x_r", "trajectory.y_r"} <= cols
    if has_ref:
        fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 5.2), gridspec_kw={"width_ratios": [1.1, 1]})
    else:
        fig, ax = plt.subplots(figsize=(6, 6))
    u = pretty_unit(_unit(units, "plant.x", "m"))
    ax.plot(r["plant.x"], r["plant.y"], label="robot (plant.x, plant.y)", **ROBOT)
    ax.plot(r["plant.x"][:1], r["plant.y"][:1], "o", color="#0072B2", ms=5, zorder=7, label="start (t = 0)")
    if has_ref:
        ax.plot(r["trajectory.x_r"], r["trajectory.y_r"], label="reference (trajectory.x_r, y_r)", **REFERENCE)
    ax.set(xlabel=f"x [{u}]", ylabel=f"y [{u}]", title="x-y path")
    ax.set_aspect("equal", adjustable="datalim")
    if has_ref:
        ex, ey = r["trajectory.x_r"] - r["plant.x"], r["trajectory.y_r"] - r["plant.y"]
        dist = np.hypot(ex, ey)
        k = len(t) - 1
        half = 1.6 * float(dist[k]) or 1e-3
        span_xy = max(np.ptp(r["trajectory.x_r"]), np.ptp(r["trajectory.y_r"]), 1e-9)
        if half < 0.05 * span_xy:   # the end is too close to see: magnify it
            factor, mu = scaled([half], _unit(units, "plant.x", "m"))
            axin = ax.inset_axes([0.3, 0.3, 0.4, 0.4])
            cx, cy = r["trajectory.x_r"][k], r["trajectory.y_r"][k]
            near = np.hypot(r["trajectory.x_r"] - cx, r["trajectory.y_r"] - cy) < 4 * half
            axin.plot((r["plant.x"][near] - cx) * factor, (r["plant.y"][near] - cy) * factor, **ROBOT)
            axin.plot((r["trajectory.x_r"][near] - cx) * factor, (r["trajectory.y_r"][near] - cy) * factor,
                      **REFERENCE)
            axin.plot(0, 0, "k+", ms=10, mew=1.5, zorder=8)
            axin.plot((r["plant.x"][k] - cx) * factor, (r["plant.y"][k] - cy) * factor, "o", color="#0072B2",
                      ms=5, zorder=8)
            h = half * factor
            axin.set(xlim=(-h, h), ylim=(-h, h), title=f"end, t = {t[k]:g} s", xlabel=f"Δx [{mu}]",
                     ylabel=f"Δy [{mu}]")
            axin.set_aspect("equal")
            axin.tick_params(labelsize=7)
            axin.title.set_fontsize(8)
            axin.xaxis.label.set_fontsize(7)
            axin.yaxis.label.set_fontsize(7)
            axin.set_facecolor("white")
            for sp in axin.spines.values():
                sp.set_visible(True)
            ax.indicate_inset([cx - half, cy - half, 2 * half, 2 * half], inset_ax=axin, edgecolor="0.3")
        f, du = scaled(dist, _unit(units, "plant.x", "m"))
        _shade(ax2, t)
        pos = dist > 0
        ax2.plot(t[pos], dist[pos] * f, label="distance to the reference point", **ROBOT)
        if pos.any():
            ax2.set_yscale("log")
        ax2.set(xlabel="time [s]", ylabel=axis_label("distance to reference", du),
                title="position error |e| (log scale)")
        _time_axis(ax2, t)
    legend_outside(fig, ncol=4)
    return fig


def _errors(plt, r, cols, units):
    errors = {}
    names = {"e_x": ("$e_x$", "plant.x", "trajectory.x_r", "m"), "e_y": ("$e_y$", "plant.y", "trajectory.y_r", "m"),
             "e_phi": (r"$e_\phi$", "plant.phi", "trajectory.phi_r", "rad")}
    for e, (sym, p, ref, si) in names.items():
        if f"controller.{e}" in cols:
            errors[e] = (sym, r[f"controller.{e}"], units.get(f"controller.{e}") or si, f"controller.{e}", True)
        elif {p, ref} <= cols:
            # Reference minus actual, the sign convention of the paper's error plots.
            v = r[ref] - r[p]
            if e == "e_phi":
                from wmr_cosim.components.metrics import wrap

                v = wrap(v)
            errors[e] = (sym, v, units.get(p) or si, f"{ref} − {p}", False)
    if not errors:
        return None
    t = r["time"]
    fig, axes = plt.subplots(len(errors), 1, figsize=(8.5, 2.3 * len(errors) + 0.8), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, (e, (sym, values, unit, source, output)) in zip(axes, errors.items()):
        _shade(ax, t)
        k0 = _first_step(t, [output] if output else [])   # a controller output: from the first step on
        f, u = scaled(values[k0:], unit)
        ax.plot(t[k0:], values[k0:] * f, label="tracking error (reference − actual)", **ROBOT)
        ax.axhline(0.0, color="0.5", lw=0.6, zorder=1)
        ax.set_ylabel(axis_label(sym, u))
        ax.set_title(f"{sym} ({source})", loc="left")
    axes[-1].set_xlabel("time [s]")
    _time_axis(axes[-1], t)
    legend_outside(fig, ncol=2)
    fig.suptitle("tracking errors")
    return fig


def _torques(plt, r, cols, units):
    sides = [s for s in "rl" if f"controller.tau_{s}" in cols]
    if not sides:
        return None
    t = r["time"]
    k0 = _first_step(t, sides)
    has_d = all(f"disturbance.tau_d_{s}" in cols for s in sides)
    rows = len(sides) + has_d
    fig, axes = plt.subplots(rows, 1, figsize=(8.5, 2.6 * rows + 0.9), sharex=True)
    axes = np.atleast_1d(axes)
    off = 0.0
    for ax, s in zip(axes, sides):
        u = pretty_unit(_unit(units, f"controller.tau_{s}", "N.m"))
        curves = [r[f"controller.tau_{s}"][k0:]]
        ax.plot(t[k0:], curves[0], color="#0072B2", lw=2.4, alpha=0.8, zorder=3,
                label="motor torque τ (controller.tau_r, tau_l)")
        if f"disturbance.tau_d_{s}" in cols:
            curves.append(r[f"disturbance.tau_d_{s}"][k0:])
            ax.plot(t[k0:], curves[-1], color="black", lw=1.5, ls=(0, (1, 1.6)), zorder=6,
                    label="disturbance torque τ_d (disturbance.tau_d_r, tau_d_l)")
        if f"controller.tau_dstar_{s}" in cols:
            curves.append(r[f"controller.tau_dstar_{s}"][k0:])
            ax.plot(t[k0:], curves[-1], color="#CC79A7", lw=1.2, ls="-.", zorder=5,
                    label="estimated disturbance τ_d* (controller.tau_dstar_r, tau_dstar_l)")
        off = max(off, _fit_settled(ax, t[k0:], curves))
        ax.set_ylabel(f"{_WHEEL[s]} wheel [{u}]")
        ax.set_title(f"{_WHEEL[s]} wheel", loc="left")
    if has_d:
        ax = axes[-1]
        nets = []
        for s, ls in zip(sides, ("-", (0, (5, 2)))):
            nets.append(r[f"controller.tau_{s}"][k0:] - r[f"disturbance.tau_d_{s}"][k0:])
            ax.plot(t[k0:], nets[-1], color="#009E73", ls=ls, lw=1.3, zorder=3,
                    label=f"net torque τ − τ_d, {_WHEEL[s]} wheel")
        ax.axhline(0.0, color="0.5", lw=0.6, zorder=1)
        off = max(off, _fit_settled(ax, t[k0:], nets))
        ax.set_ylabel(f"τ − τ_d [{pretty_unit(_unit(units, 'controller.tau_r', 'N.m'))}]")
        ax.set_title("net torque that moves the robot", loc="left")
    axes[-1].set_xlabel("time [s]")
    _time_axis(axes[-1], t)
    legend_outside(fig, ncol=2)
    note = f"\n(y axes fit t ≥ 1 s; the start transient, up to {off:.3g} N·m, runs off scale)" if off else ""
    fig.suptitle("wheel torques, from the first step on" + note)
    return fig


def _band():
    try:
        from wmr_cosim.components.controllers import IafcParams

        p = IafcParams()
        return p.IN_min, p.IN_max
    except Exception:   # pragma: no cover - the components always import
        return 0.12, 0.36


def _inertia(plt, r, cols, units):
    in_cols = [c for c in ("controller.IN_r", "controller.IN_l") if c in cols]
    if not in_cols:
        return None
    t = r["time"]
    k0 = _first_step(t, in_cols)
    vals = np.concatenate([r[c][k0:] for c in in_cols])
    lo, hi = _band()
    span = float(vals.max() - vals.min())
    fig, axes = plt.subplots(2 if span > 0 else 1, 1, figsize=(8.5, 6.0 if span > 0 else 3.4), sharex=True)
    axes = np.atleast_1d(axes)
    u = pretty_unit(_unit(units, in_cols[0], "kg.m2"))
    style = {"controller.IN_r": dict(color="#0072B2", lw=1.4, ls="-", label="IN, right wheel (controller.IN_r)"),
             "controller.IN_l": dict(color="#56B4E9", lw=1.6, ls=(0, (5, 2)), label="IN, left wheel (controller.IN_l)")}
    for ax in axes:
        ax.axhspan(lo, hi, color="#0072B2", alpha=0.08, lw=0, zorder=0,
                   label=f"fuzzy IN band of the default IAFC ({lo:g}–{hi:g} {u})")
        for y in (lo, hi):
            ax.axhline(y, color="#0072B2", lw=0.6, alpha=0.5, zorder=0)
        for c in in_cols:
            ax.plot(t[k0:], r[c][k0:], zorder=3, **style[c])
        ax.set_ylabel(f"IN [{u}]")
    axes[0].set_ylim(min(lo, vals.min()) - 0.1 * (hi - lo), max(hi, vals.max()) + 0.1 * (hi - lo))
    axes[0].set_title("estimated inertia in the fuzzy band" if span > 0
                      else f"estimated inertia, fixed at {vals[0]:.4g} {u}", loc="left")
    if span > 0:
        axes[1].set_ylim(vals.min() - 0.15 * span, vals.max() + 0.15 * span)
        axes[1].set_title(f"magnified: IN between {vals.min():.4f} and {vals.max():.4f} {u}", loc="left")
    axes[-1].set_xlabel("time [s]")
    _time_axis(axes[-1], t)
    legend_outside(fig, ncol=2)
    fig.suptitle("estimated inertia IN of the AFC loop, from the first step on")
    return fig
