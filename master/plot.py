"""Plots of a closed-loop result CSV, like the paper's figures (headless, matplotlib Agg).

:func:`plot_results` draws whichever of these the columns allow, each as PNG and PDF:

* ``trajectory`` (Fig. 5): the robot's path ``plant.x``/``plant.y`` against the
  reference ``trajectory.x_r``/``trajectory.y_r``;
* ``errors`` (Figs. 6-8): ``controller.e_x``, ``e_y`` [m] and ``e_phi`` [rad] against
  time (computed from plant and trajectory when the controller does not output them);
* ``torques``: ``controller.tau_r``/``tau_l`` (and the estimated disturbance torques
  ``tau_dstar_r``/``tau_dstar_l``, and ``disturbance.tau_d_r``/``tau_d_l``) [N.m];
* ``inertia``: the estimated inertia ``controller.IN_r``/``IN_l``.

Column names follow the shipped systems' instance names (trajectory, controller, plant,
disturbance); a figure whose columns are missing is skipped.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import UserError
from .results import read_results, read_units


def _label(name: str, units: dict, fallback: str) -> str:
    unit = units.get(name) or fallback
    return f"{name} [{unit}]" if unit else name


def plot_results(csv_path: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """Write the figures for ``csv_path`` into ``out_dir`` (default: the CSV's folder);
    return the written files.  Raises UserError when no figure can be drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    csv_path = Path(csv_path)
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
    out_dir = Path(out_dir) if out_dir is not None else csv_path.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    t = r["time"]
    stem = csv_path.stem
    figures: list[tuple[str, object]] = []

    def has(*names):
        return all(n in cols for n in names)

    if has("plant.x", "plant.y"):
        fig, ax = plt.subplots(figsize=(6, 6))
        if has("trajectory.x_r", "trajectory.y_r"):
            ax.plot(r["trajectory.x_r"], r["trajectory.y_r"], "k--", lw=1.2, label="reference")
        ax.plot(r["plant.x"], r["plant.y"], "b-", lw=1.2, label="robot")
        ax.plot(r["plant.x"][:1], r["plant.y"][:1], "bo", ms=4, label="start")
        ax.set_xlabel(_label("x", {"x": units.get("plant.x")}, "m"))
        ax.set_ylabel(_label("y", {"y": units.get("plant.y")}, "m"))
        ax.set_title("x-y trajectory")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend()
        figures.append(("trajectory", fig))

    errors = {}
    for e, (p, ref) in {"e_x": ("plant.x", "trajectory.x_r"), "e_y": ("plant.y", "trajectory.y_r"),
                        "e_phi": ("plant.phi", "trajectory.phi_r")}.items():
        if has(f"controller.{e}"):
            errors[e] = (r[f"controller.{e}"], units.get(f"controller.{e}"))
        elif has(p, ref):
            # Reference minus actual, the sign convention of the paper's error plots.
            errors[e] = (r[ref] - r[p], units.get(p))
    if errors:
        fig, axes = plt.subplots(len(errors), 1, figsize=(8, 2.4 * len(errors)), sharex=True)
        axes = np.atleast_1d(axes)
        for ax, (e, (values, unit)) in zip(axes, errors.items()):
            ax.plot(t, values, lw=1.0)
            ax.set_ylabel(f"{e} [{unit or ('rad' if e == 'e_phi' else 'm')}]")
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("time [s]")
        axes[0].set_title("tracking errors")
        figures.append(("errors", fig))

    torque_cols = [c for c in ("controller.tau_r", "controller.tau_l", "controller.tau_dstar_r",
                               "controller.tau_dstar_l", "disturbance.tau_d_r",
                               "disturbance.tau_d_l") if c in cols]
    if torque_cols:
        fig, ax = plt.subplots(figsize=(8, 4))
        for c in torque_cols:
            ax.plot(t, r[c], lw=1.0, label=c)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"torque [{units.get(torque_cols[0]) or 'N.m'}]")
        ax.set_title("torques")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        figures.append(("torques", fig))

    in_cols = [c for c in ("controller.IN_r", "controller.IN_l") if c in cols]
    if in_cols:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for c in in_cols:
            ax.plot(t, r[c], lw=1.0, label=c)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"estimated inertia IN [{units.get(in_cols[0]) or 'kg.m2'}]")
        ax.set_title("estimated inertia")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        figures.append(("inertia", fig))

    if not figures:
        raise UserError(f"{csv_path}: nothing to plot; the CSV has none of plant.x/plant.y, "
                        f"controller.e_x/e_y/e_phi, controller.tau_r/tau_l or controller.IN_r/IN_l")
    written = []
    for name, fig in figures:
        fig.tight_layout()
        for ext in ("png", "pdf"):
            p = out_dir / f"{stem}_{name}.{ext}"
            fig.savefig(p, dpi=150)
            written.append(p)
        plt.close(fig)
    return written
