"""Table 1 metrics: the behaviour mutation testing found unchecked (docs/mutation.md)."""
import math

import numpy as np
import pytest

from wmr_cosim.components.metrics import max_position_error, percentage_deviation, table1_row


def _accumulated_time(h: float, n: int) -> np.ndarray:
    """A time axis built the way a fixed-step loop builds it, t += h, with its rounding."""
    t, out = 0.0, [0.0]
    for _ in range(n):
        t += h
        out.append(t)
    return np.array(out)


def test_the_sample_at_t_start_counts_though_rounding_put_it_just_below():
    t = _accumulated_time(0.1, 100)
    assert t[50] < 5.0   # 4.999999999999998: fifty additions of 0.1
    err = np.zeros_like(t)
    err[50] = 1.0         # the only nonzero error is at the sample of t = 5 s
    # 51 samples from t[50] to t[100]; scale 1: one of them at 1 -> 100 / 51 percent
    assert percentage_deviation(t, err, np.ones_like(t)) == pytest.approx(100.0 / 51, rel=1e-12)
    x_r = np.ones_like(t)
    x = x_r.copy()
    x[50] = 0.0
    assert max_position_error(t, x, np.zeros_like(t), x_r, np.zeros_like(t)) == 1.0


def test_table1_row_uses_its_window_for_every_column_and_averages_them():
    t = np.linspace(0.0, 10.0, 1001)
    x_r, y_r, phi_r = np.full_like(t, 2.0), np.full_like(t, 4.0), np.zeros_like(t)
    # large errors before 2 s; from 2 s to 6 s (400 samples) and from 6 s on (401 samples) two
    # levels, so that the window's start shows in every column
    def levels(before, early, late):
        return np.where(t < 2.0 - 1e-9, before, np.where(t < 6.0 - 1e-9, early, late))
    x = x_r - levels(5.0, 0.02, 0.06)
    y = y_r - levels(-5.0, 0.08, 0.0)
    phi = -levels(3.0, 0.01, 0.03)
    row = table1_row(t, x, y, phi, x_r, y_r, phi_r, t_start=2.0)
    mean = lambda early, late: (400 * early + 401 * late) / 801
    # tolerances: relative rounding of means over 801 samples
    assert row["x_pct"] == pytest.approx(100 * mean(0.02, 0.06) / 2.0, rel=1e-12)
    assert row["y_pct"] == pytest.approx(100 * mean(0.08, 0.0) / 4.0, rel=1e-12)
    assert row["phi_pct"] == pytest.approx(100 * mean(0.01, 0.03) / math.pi, rel=1e-12)
    assert row["avg_pct"] == pytest.approx((row["x_pct"] + row["y_pct"] + row["phi_pct"]) / 3, rel=1e-15)
    # about 2 %, 1 % and 0.64 % (tolerance: 400 vs 401 samples at the two levels)
    assert row["avg_pct"] == pytest.approx((2.0 + 1.0 + 2.0 / math.pi) / 3, rel=1e-2)


def test_errors_say_what_is_wrong():
    with pytest.raises(ValueError, match=r"differ in shape \(3,\) != \(2,\)"):
        percentage_deviation([5, 6, 7], [0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="give reference or scale"):
        percentage_deviation([5, 6], [0, 0])
    with pytest.raises(ValueError, match="scale must be > 0, got -1"):
        percentage_deviation([5, 6], [0, 0], scale=-1.0)


def test_the_table1_window_starts_at_5_s_by_default():
    # model-notes §6: the deviations are averaged from t = 5 s on
    t = np.linspace(0.0, 10.0, 1001)
    ref = np.ones_like(t)
    x = np.where(t < 5.0 - 1e-9, 0.0, np.where(t < 6.0 - 1e-9, 0.9, 0.99))   # 10 % then 1 %
    row = table1_row(t, x, ref, np.zeros_like(t), ref, ref, np.zeros_like(t))
    # 100 samples at 10 % and 401 at 1 % (tolerance: rounding)
    assert row["x_pct"] == pytest.approx((100 * 10.0 + 401 * 1.0) / 501, rel=1e-9)
