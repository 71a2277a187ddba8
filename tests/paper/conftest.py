"""The quick paper report, made once per session for every test of tests/paper."""
from __future__ import annotations

import io
import sys
from pathlib import Path

import numpy as np
import pytest

#: {file name: what each saved figure showed}, recorded as the report's figures are saved
SAVED: dict[str, dict] = {}


class _Terminal(io.StringIO):
    """A stderr that says it is a terminal (so the progress display is on) and keeps the text."""

    def isatty(self) -> bool:
        return True


def _record(fig, fname) -> None:
    """Labels, scales, legends and the legend/axes overlap of a figure just saved."""
    renderer = fig.canvas.get_renderer()
    axes = [ax for ax in fig.axes if ax.get_visible()]
    legends = list(fig.legends)
    covered = []
    for leg in legends:
        box = leg.get_window_extent(renderer)
        for ax in axes:
            if box.overlaps(ax.get_window_extent(renderer)):
                covered.append(ax.get_title(loc="left") or ax.get_ylabel())
    insets = [child for ax in axes for child in ax.child_axes]
    lines = {}
    for ax in axes:
        for line in ax.get_lines():
            lab = line.get_label()
            if not lab.startswith("_"):
                lines.setdefault(lab, (line.get_linestyle(), line.get_linewidth(), line.get_marker(),
                                       line.get_color()))
    for leg in legends:
        for handle, text in zip(leg.legend_handles, leg.get_texts()):
            if hasattr(handle, "get_linestyle") and hasattr(handle, "get_marker"):
                lines.setdefault(text.get_text(), (handle.get_linestyle(), handle.get_linewidth(),
                                                   handle.get_marker(), handle.get_color()))
    # What is drawn, per panel (keyed by its title, or its y label): line data, image arrays,
    # bar heights; so tests check the plotted numbers, not only that a file was written.
    data = {}
    for ax in axes + insets:
        key = ax.get_title(loc="left") or ax.get_title() or ax.get_ylabel()
        data.setdefault(key, []).append({
            "ylabel": ax.get_ylabel(),
            "lines": [(line.get_label(), np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float),
                       line.get_color()) for line in ax.get_lines()],
            "images": [np.ma.filled(np.ma.asarray(im.get_array(), float), np.nan) for im in ax.get_images()],
            "bars": [(c.get_label(), [b.get_height() for b in c]) for c in ax.containers],
        })
    SAVED[Path(fname).name] = {
        "data": data,
        "labels": [(ax.get_xlabel(), ax.get_ylabel()) for ax in axes + insets],
        "scales": [(ax.get_xscale(), ax.get_yscale()) for ax in axes],
        "axes_legends": sum(ax.get_legend() is not None for ax in axes + insets),
        "figure_legends": len(legends),
        "covered_by_legend": covered,
        "insets": len(insets),
        "lines": lines,
        "size_inches": tuple(fig.get_size_inches()),
        "titles": [ax.get_title(loc="left") for ax in axes],
    }


@pytest.fixture(scope="session")
def quick_report(tmp_path_factory):
    """``wmr-cosim paper --quick`` into a folder, with every saved figure recorded (SAVED) and
    the progress display captured (stderr made to look like a terminal); returns (folder,
    stderr text)."""
    from matplotlib.figure import Figure

    from wmr_cosim.cli import main

    out = tmp_path_factory.mktemp("paper")
    original = Figure.savefig

    def recording_savefig(fig, fname, *args, **kwargs):
        result = original(fig, fname, *args, **kwargs)
        _record(fig, fname)
        return result

    err = _Terminal()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Figure, "savefig", recording_savefig)
        mp.setattr(sys, "stderr", err)
        assert main(["paper", "--quick", "--out", str(out)]) == 0
    return out, err.getvalue()
