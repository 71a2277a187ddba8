"""The summary figure of a study (:func:`summary_figure`), in the shared style of
:mod:`wmr_cosim.figures.style`: heat maps per system over two grid parameters, lines over one,
box plots for random studies.  PNG, and a PDF beside it.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from .metrics import COLUMN_UNITS, METRIC_COLUMNS
from .model import Parameter, Study

#: Words for the metric columns on the figure's axes (units from COLUMN_UNITS).
METRIC_NAMES = {"x_pct": "x deviation (Table 1)", "y_pct": "y deviation (Table 1)",
                "phi_pct": "heading deviation (Table 1)", "avg_pct": "average deviation (Table 1)",
                "max_position_error": "largest position error", "rms_torque": "RMS motor torque",
                "time_saturated": "time saturated"}


def _metric_axis_label(metric: str) -> str:
    from wmr_cosim.figures.style import axis_label

    return axis_label(METRIC_NAMES.get(metric, metric), COLUMN_UNITS.get(metric))


def _parameter_units(study: Study) -> dict[str, str | None]:
    """The unit of each swept parameter, from the model description of the FMU of the
    instance it sets (the first system that has it); None when it has none or is unknown."""
    from wmr_cosim.master.system import load_system

    units: dict[str, str | None] = {}
    systems: dict = {}
    for p in study.parameters:
        units[p.name] = None
        if p.is_fmu:
            continue
        inst, _, var = p.targets[0].partition(".")
        for sys_path in study.systems.values():
            try:
                if sys_path not in systems:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        systems[sys_path] = load_system(sys_path, fmu_dirs=study.fmu_dirs)
                instance = systems[sys_path].instances.get(inst)
                if instance is not None and var in instance.variables:
                    units[p.name] = instance.unit(var)
                    break
            except Exception:   # a figure without a unit rather than no figure
                continue
    return units


def _parameter_axis_label(p: Parameter, unit: str | None) -> str:
    from wmr_cosim.figures.style import axis_label

    inst = {t.partition(".")[0] for t in p.targets}
    where = (f"{p.targets[0]}, " + ", ".join(t.partition(".")[2] for t in p.targets[1:])
             if len(inst) == 1 and len(p.targets) > 1 else ", ".join(p.targets))
    return axis_label(f"{p.name} ({where})", unit)


def _cell_edges(values: list, log: bool) -> np.ndarray:
    """Cell boundaries around sorted grid values (geometric midpoints on a log axis)."""
    v = np.log10(np.asarray(values, dtype=float)) if log else np.asarray(values, dtype=float)
    if len(v) == 1:
        mid = np.array([v[0] - 0.5, v[0] + 0.5]) if not log else np.array([v[0] - 0.25, v[0] + 0.25])
    else:
        inner = (v[1:] + v[:-1]) / 2
        mid = np.concatenate([[v[0] - (inner[0] - v[0])], inner, [v[-1] + (v[-1] - inner[-1])]])
    return 10 ** mid if log else mid


def summary_figure(study: Study, rows: list[dict], path: Path | None = None) -> Path | None:
    """The study at a glance, as PNG (and a PDF beside it), in the shared style of
    :mod:`wmr_cosim.figures.style`; ``avg_pct`` when Table 1 metrics are on, else the first metric.

    Two or more grid parameters: a heat map per system (small multiples) over the first two,
    each cell labelled with its value (the median over any further parameters); one grid
    parameter: the metric against it, a line per system; random studies: box plots per
    system. Axes carry the metric's unit and each parameter's unit from its FMU's model
    description; an axis whose values span a decade or more is logarithmic."""
    from wmr_cosim.figures.style import figure_style, log_spans_decades, save

    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return None
    metric = "avg_pct" if "table1" in study.metrics else METRIC_COLUMNS[study.metrics[0]][0]
    # One panel, line or box per system and swapped-in FMUs (a "controller").
    swaps = [p.name for p in study.parameters if p.is_fmu]

    def label_of(r):
        parts = ([r["system"]] if len(study.systems) > 1 or not swaps else []) + \
                [Path(str(r[n])).stem for n in swaps]
        return " ".join(parts)

    labels = list(dict.fromkeys(label_of(r) for r in ok))
    path = Path(path or study.figure)
    path.parent.mkdir(parents=True, exist_ok=True)
    grid = [p for p in study.parameters
            if p.values is not None and len(p.values) > 1 and not p.is_fmu]
    units = _parameter_units(study) if grid else {}
    values = [float(r[metric]) for r in ok if isinstance(r.get(metric), (int, float))]
    ylog = log_spans_decades(values, 1.0)
    import matplotlib.pyplot as plt

    with figure_style():
        if study.random or not grid:
            fig = _box_plot(plt, study, ok, labels, label_of, metric, ylog)
        elif len(grid) == 1:
            fig = _line_plot(plt, study, ok, labels, label_of, metric, grid[0], units, ylog)
        else:
            fig = _heatmaps(plt, study, ok, labels, label_of, metric, grid, units)
        formats: tuple[str, ...] = (path.suffix.lstrip(".") or "png",)
        formats += ("pdf",) if formats[0] != "pdf" else ("png",)
        save(fig, path, formats=formats)
    return path


def _box_plot(plt, study: Study, ok: list[dict], labels: list[str], label_of, metric: str, ylog: bool):
    """A box of the metric per system (random studies, or no grid parameter with two values)."""
    from wmr_cosim.figures.style import controller_kw

    fig, ax = plt.subplots(figsize=(max(4.5, 1.4 * len(labels) + 2), 4.2))
    data = [[r[metric] for r in ok if label_of(r) == lab] for lab in labels]
    box = ax.boxplot(data, patch_artist=True, widths=0.55)
    for patch, lab, i in zip(box["boxes"], labels, range(len(labels))):
        patch.set(facecolor=controller_kw(lab, i)["color"], alpha=0.35)
    ax.set_xticks(range(1, len(labels) + 1), labels)
    if ylog:
        ax.set_yscale("log")
    ax.set_ylabel(_metric_axis_label(metric))
    ax.set_title(f"{study.name}: {len(ok)} runs" + (f", {study.samples} draws" if study.random else ""))
    return fig


def _line_plot(plt, study: Study, ok: list[dict], labels: list[str], label_of, metric: str,
               p: Parameter, units: dict, ylog: bool):
    """The metric against the one grid parameter, a line per system (median over the rest)."""
    from wmr_cosim.figures.style import controller_kw, legend_outside, log_spans_decades

    fig, ax = plt.subplots(figsize=(7, 4.4))
    xs = list(dict.fromkeys(r[p.name] for r in ok))
    numeric = all(isinstance(x, (int, float)) for x in xs)
    if numeric:
        xs.sort()
    for i, lab in enumerate(labels):
        ys = [np.median([r[metric] for r in ok if label_of(r) == lab and r[p.name] == x] or [np.nan])
              for x in xs]
        ax.plot(xs if numeric else range(len(xs)), ys, label=lab,
                **{**controller_kw(lab, i), "markevery": None})   # a marker on every point
    if numeric and log_spans_decades(xs, 1.0):
        ax.set_xscale("log")
    if numeric and len(xs) <= 12:   # the swept values as the ticks
        from matplotlib.ticker import NullLocator

        ax.set_xticks(xs, [f"{x:g}" for x in xs])
        ax.xaxis.set_minor_locator(NullLocator())
    if not numeric:
        ax.set_xticks(range(len(xs)), [str(x) for x in xs], rotation=20)
    if ylog:
        ax.set_yscale("log")
    ax.set_xlabel(_parameter_axis_label(p, units.get(p.name)))
    ax.set_ylabel(_metric_axis_label(metric))
    legend_outside(fig, ncol=min(len(labels), 5))
    fig.suptitle(f"{study.name}: {len(ok)} runs")
    return fig


def _heatmaps(plt, study: Study, ok: list[dict], labels: list[str], label_of, metric: str,
              grid: list[Parameter], units: dict):
    """Small multiples: a heat map of the metric per system over the first two grid parameters."""
    from wmr_cosim.figures.style import log_spans_decades

    # The parameter whose values span decades goes on the x axis (logarithmic).
    py, px = grid[0], grid[1]
    if log_spans_decades(py.values, 1.0) and not log_spans_decades(px.values, 1.0):
        py, px = px, py
    rest = [p for p in grid if p not in (px, py)]
    axes_vals = {}
    for p in (px, py):
        vs = list(dict.fromkeys(r[p.name] for r in ok))
        numeric = all(isinstance(v, (int, float)) for v in vs)
        axes_vals[p.name] = (sorted(vs) if numeric else vs, numeric)
    n = len(labels)
    ncol = min(n, 3)
    nrow = -(-n // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.9 * nrow + 0.8), squeeze=False)
    letters = iter("abcdefghijklmnopqrstuvwxyz")
    for k, lab in enumerate(labels):
        ax = axes[k // ncol][k % ncol]
        xs, xnum = axes_vals[px.name]
        ys, ynum = axes_vals[py.name]
        z = _cell_medians([r for r in ok if label_of(r) == lab], metric, px, xs, py, ys)
        xlog = xnum and all(v > 0 for v in xs) and log_spans_decades(xs, 1.0)
        ylog = ynum and all(v > 0 for v in ys) and log_spans_decades(ys, 1.0)
        xe = _cell_edges(xs, xlog) if xnum else np.arange(len(xs) + 1) - 0.5
        ye = _cell_edges(ys, ylog) if ynum else np.arange(len(ys) + 1) - 0.5
        finite = z[np.isfinite(z)]
        norm = _colour_norm(finite)
        cmap = plt.get_cmap("viridis").with_extremes(bad="0.8")
        mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(z), cmap=cmap, norm=norm, shading="flat")
        if xlog:
            ax.set_xscale("log")
        if ylog:
            ax.set_yscale("log")
        xc = xs if xnum else range(len(xs))
        yc = ys if ynum else range(len(ys))
        mid = norm.inverse(0.5) if finite.size else 0
        for i, yv in enumerate(yc):
            for j, xv in enumerate(xc):
                v = z[i, j]
                ax.text(xv, yv, "–" if not np.isfinite(v) else f"{v:.3g}", ha="center", va="center",
                        fontsize=6.5, color="white" if np.isfinite(v) and v < mid else "black")
        ax.set_xticks(list(xc), [f"{v:g}" if xnum else str(v) for v in xs])
        ax.set_yticks(list(yc), [f"{v:g}" if ynum else str(v) for v in ys])
        ax.minorticks_off()
        ax.grid(False)
        ax.set_xlabel(_parameter_axis_label(px, units.get(px.name)))
        ax.set_ylabel(_parameter_axis_label(py, units.get(py.name)))
        ax.set_title(f"({next(letters)}) {lab}", loc="left")
        fig.colorbar(mesh, ax=ax, label=_metric_axis_label(metric))
    for k in range(n, nrow * ncol):
        axes[k // ncol][k % ncol].set_visible(False)
    note = f"; median over {', '.join(p.name for p in rest)}" if rest else ""
    fig.suptitle(f"{study.name}: {len(ok)} runs, {METRIC_NAMES.get(metric, metric)} per cell "
                 f"(each panel its own colour scale{note})")
    return fig


def _cell_medians(rows: list[dict], metric: str, px: Parameter, xs: list, py: Parameter, ys: list) -> np.ndarray:
    """z[i, j]: the median metric of the rows at (xs[j], ys[i]); NaN where there is none."""
    z = np.full((len(ys), len(xs)), np.nan)
    for i, yv in enumerate(ys):
        for j, xv in enumerate(xs):
            cell = [r[metric] for r in rows if r[px.name] == xv and r[py.name] == yv]
            if cell:
                z[i, j] = float(np.median(cell))
    return z


def _colour_norm(finite: np.ndarray):
    """The colour scale of one panel over its finite values (logarithmic over decades)."""
    from matplotlib.colors import LogNorm, Normalize

    from wmr_cosim.figures.style import log_spans_decades

    if not finite.size:
        return Normalize(0, 1)
    lo, hi = float(finite.min()), float(finite.max())
    hi = hi if hi > lo else lo * 1.001 + 1e-12
    return LogNorm(lo, hi) if lo > 0 and log_spans_decades([lo, hi], 1.0) else Normalize(lo, hi)
