"""One matplotlib style for every figure of wmr-cosim: the paper report (``wmr-cosim paper``),
``wmr-cosim plot`` and the sweep summary (``wmr-cosim sweep``).

* :func:`figure_style` -- a context with the shared rc parameters (sizes, grid, colour-blind
  safe Okabe-Ito colours, embedded TrueType fonts in PDF, constrained layout);
* :data:`CONTROLLERS` / :func:`controller_kw` -- how each controller is drawn. IAFC and AFC
  usually coincide to micrometres, so AFC is a wide light band with hollow squares and IAFC a
  thin dark dashed line with small filled circles on top of it: both show where they overlap;
* :func:`save` -- PNG at :data:`DPI` and a vector copy (PDF) of the same figure;
* :func:`pretty_unit`, :func:`scaled`, :func:`axis_label` -- human labels with SI units
  (``kg·m²`` for ``kg.m2``; millimetres when the values are millimetres);
* `legend_outside` -- one legend below the panels, outside the data.

Headless: the Agg backend, no display needed.
"""
from __future__ import annotations

import contextlib
import math
import re
from pathlib import Path

import numpy as np

#: Resolution of every PNG [dots per inch]; each PNG also gets a PDF (vector) copy.
DPI = 200
#: Okabe & Ito's colour-blind safe palette (black first).
PALETTE = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000")

STYLE = {
    "figure.dpi": 100,
    "savefig.dpi": DPI,
    "figure.constrained_layout.use": True,
    "font.size": 9,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9,
    "legend.fontsize": 8.5,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.prop_cycle": __import__("cycler").cycler(color=list(PALETTE)),
    "axes.formatter.useoffset": False,
    "axes.formatter.use_mathtext": False,
    "lines.linewidth": 1.3,
    "legend.frameon": False,
    "legend.handlelength": 3.0,
    "image.cmap": "viridis",
    "pdf.fonttype": 42,    # TrueType in the PDF: selectable text, no Type 3 fonts
    "svg.fonttype": "none",
    "mathtext.default": "regular",
}

#: How each controller is drawn (the paper's three first). Drawing order = zorder: AFC lies
#: under IAFC so that the IAFC dashes show on the AFC band where the two coincide.
CONTROLLERS = {
    "AFC": dict(color="#E69F00", lw=3.6, alpha=0.55, ls="-", marker="s", ms=6.5, mfc="none",
                mew=1.2, zorder=2, solid_capstyle="butt"),
    "IAFC": dict(color="#0072B2", lw=1.3, ls=(0, (4, 2)), marker="o", ms=2.8, zorder=4),
    "F&L": dict(color="#009E73", lw=1.4, ls="-", marker="^", ms=5, mfc="none", zorder=3),
    "RAC": dict(color="#D55E00", lw=1.3, ls="-.", marker="v", ms=5, mfc="none", zorder=3),
    "DOB": dict(color="#CC79A7", lw=1.3, ls=":", marker="D", ms=4.5, mfc="none", zorder=3),
}
#: The reference trajectory: black dashes, on top of everything.
REFERENCE = dict(color="black", lw=1.0, ls=(0, (5, 3)), zorder=6)
#: Bar hatches per controller (figures with bars), so bars read without colour too.
HATCHES = {"IAFC": "", "AFC": "///", "F&L": "...", "RAC": "xx", "DOB": "\\\\"}
#: Shade of the metric window (t >= 5 s).
WINDOW = dict(color="0.6", alpha=0.12, lw=0, zorder=0)


def _agg():
    import matplotlib

    matplotlib.use("Agg")
    return matplotlib


@contextlib.contextmanager
def figure_style():
    """The shared rc parameters for the figures made inside the ``with`` block."""
    matplotlib = _agg()
    with matplotlib.rc_context(STYLE):
        yield


def controller_kw(name: str, index: int = 0, markers: int = 12) -> dict:
    """Line keywords of controller ``name`` (an unknown name gets the palette colour of
    ``index``), with about ``markers`` markers along the line."""
    kw = dict(CONTROLLERS.get(name) or dict(color=PALETTE[index % len(PALETTE)], lw=1.3,
                                             ls=["-", "--", "-.", ":"][index % 4],
                                             marker="osD^v<>"[index % 7], ms=4, mfc="none",
                                             zorder=3))
    if markers:
        kw["markevery"] = 1.0 / markers  # evenly along the line on screen
    else:
        kw.pop("marker", None)
    return kw


def save(fig, stem: str | Path, formats=("png", "pdf")) -> list[Path]:
    """Write ``fig`` as ``stem.png`` (at :data:`DPI`) and ``stem.pdf``; close it; return the
    files. ``stem`` may carry a suffix (it is replaced)."""
    import matplotlib.pyplot as plt

    stem = Path(stem)
    paths = []
    for ext in formats:
        p = stem.with_suffix("." + ext)
        fig.savefig(p, dpi=DPI, metadata={"Creator": "wmr-cosim"} if ext in ("png", "pdf", "svg") else None)
        paths.append(p)
    plt.close(fig)
    return paths


_UNIT_TEXT = {"N.m": "N·m", "Nm": "N·m", "N m": "N·m", "kg.m2": "kg·m²", "kg m^2": "kg·m²",
              "kg.m^2": "kg·m²", "m/s2": "m/s²", "rad/s2": "rad/s²", "N.m.s/rad": "N·m·s/rad",
              "1": "", "-": ""}


def pretty_unit(unit: str | None) -> str:
    """A unit as printed: ``N.m`` -> ``N·m``, ``kg.m2`` -> ``kg·m²``; '' for none or 1."""
    if not unit:
        return ""
    if unit in _UNIT_TEXT:
        return _UNIT_TEXT[unit]
    unit = re.sub(r"(?<=[A-Za-z])\^?2(?![0-9])", "²", unit)
    unit = re.sub(r"(?<=[A-Za-z])\^?3(?![0-9])", "³", unit)
    return re.sub(r"(?<=[A-Za-z²³])[.](?=[A-Za-z])", "·", unit)


def axis_label(quantity: str, unit: str | None) -> str:
    """``"x error [mm]"``; the quantity alone when it has no unit."""
    u = pretty_unit(unit)
    return f"{quantity} [{u}]" if u else quantity


#: Units that take an SI prefix when the values are small: unit -> [(factor, unit)...]
_PREFIXED = {
    "m": [(1.0, "m"), (1e3, "mm"), (1e6, "µm"), (1e9, "nm")],
    "rad": [(1.0, "rad"), (1e3, "mrad"), (1e6, "µrad"), (1e9, "nrad")],
    "N.m": [(1.0, "N·m"), (1e3, "mN·m"), (1e6, "µN·m")],
    "kg.m2": [(1.0, "kg·m²"), (1e3, "g·m²"), (1e6, "mg·m²")],
}


def scaled(values, unit: str | None) -> tuple[float, str]:
    """``(factor, unit)`` that writes ``values`` (in ``unit``) with numbers of about 0.1-100:
    metres of 0.5e-3 become millimetres, radians of 2e-6 microradians."""
    unit = {"N m": "N.m", "Nm": "N.m", "kg m^2": "kg.m2"}.get(unit or "", unit or "")
    steps = _PREFIXED.get(unit)
    if not steps:
        return 1.0, pretty_unit(unit)
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    peak = float(np.max(np.abs(v))) if v.size else 0.0
    if peak == 0.0:
        return steps[0]
    for factor, u in steps:
        if peak * factor >= 0.1:
            return factor, u
    return steps[-1]


CONTROLLERS_ORDER = ("IAFC", "AFC", "F&L", "RAC", "DOB")


def _marker(handle) -> bool:
    get = getattr(handle, "get_marker", None)
    return get is not None and get() not in (None, "None", "none", "", " ")


def legend_outside(fig, handles=None, labels=None, ncol: int | None = None, **kw):
    """One legend for the whole figure, below the panels (outside the data; the title stays
    on top)."""
    if handles is None:
        seen = {}
        for ax in fig.axes:
            for h, lab in zip(*ax.get_legend_handles_labels()):
                old = seen.get(lab)
                # the first handle of a label, or a later one that shows its markers too
                if old is None or (_marker(h) and not _marker(old)):
                    seen[lab] = h
        rank = {n: i for i, n in enumerate([*CONTROLLERS_ORDER, "reference"])}
        labels = sorted(seen, key=lambda lab: rank.get(lab, len(rank)))
        handles = [seen[lab] for lab in labels]
    if not handles:
        return None
    ncol = ncol or min(len(handles), 6)
    return fig.legend(handles, labels, loc="outside lower center", ncol=ncol, **kw)


def log_spans_decades(values, decades: float = 1.5) -> bool:
    """True when the positive finite ``values`` span at least ``decades`` decades (a log axis
    then reads better than a linear one)."""
    v = np.asarray([x for x in values if isinstance(x, (int, float)) and math.isfinite(x) and x > 0])
    return v.size >= 2 and math.log10(v.max() / v.min()) >= decades
