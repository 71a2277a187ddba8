"""Tracking-error metrics: the percentage deviation of Table 1 (model-notes §6) and friends."""
from __future__ import annotations

import numpy as np


def wrap(a):
    """Wrap angles to (-pi, pi]."""
    w = np.remainder(np.asarray(a, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def percentage_deviation(t, error, reference=None, *, t_start: float = 5.0, scale: float | None = None) -> float:
    """100 * mean over t >= t_start of |error| / scale, in percent.

    ``scale`` defaults to max |reference| over the same window (positions); for the heading
    pass ``scale=np.pi`` and a wrapped error, as model-notes §6 decides.
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(error, dtype=float)
    if t.shape != e.shape:
        raise ValueError(f"percentage_deviation: t and error differ in shape {t.shape} != {e.shape}")
    window = t >= t_start - 1e-12
    if not window.any():
        raise ValueError(f"percentage_deviation: no samples at or after t_start = {t_start} s")
    if scale is None:
        if reference is None:
            raise ValueError("percentage_deviation: give reference or scale")
        scale = float(np.max(np.abs(np.asarray(reference, dtype=float)[window])))
    if not scale > 0.0:
        raise ValueError(f"percentage_deviation: scale must be > 0, got {scale}")
    return float(100.0 * np.mean(np.abs(e[window])) / scale)


def table1_row(t, x, y, phi, x_r, y_r, phi_r, *, t_start: float = 5.0) -> dict[str, float]:
    """x, y and heading percentage deviations and their average, as in the paper's Table 1."""
    ex = np.asarray(x_r) - np.asarray(x)
    ey = np.asarray(y_r) - np.asarray(y)
    ephi = wrap(np.asarray(phi_r) - np.asarray(phi))
    row = {
        "x_pct": percentage_deviation(t, ex, x_r, t_start=t_start),
        "y_pct": percentage_deviation(t, ey, y_r, t_start=t_start),
        "phi_pct": percentage_deviation(t, ephi, t_start=t_start, scale=np.pi),
    }
    row["avg_pct"] = (row["x_pct"] + row["y_pct"] + row["phi_pct"]) / 3.0
    return row


def max_position_error(t, x, y, x_r, y_r, *, t_start: float = 5.0) -> float:
    """Largest distance between P_c and its reference after t_start (m)."""
    t = np.asarray(t)
    w = t >= t_start - 1e-12
    return float(np.max(np.hypot(np.asarray(x_r)[w] - np.asarray(x)[w], np.asarray(y_r)[w] - np.asarray(y)[w])))
