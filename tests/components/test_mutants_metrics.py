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
    late = t >= 2.0
    x_r, y_r, phi_r = np.full_like(t, 2.0), np.full_like(t, 4.0), np.zeros_like(t)
    # before t = 2 s every error is large; from 2 s on they are 0.02 m, 0.08 m and 0.01 rad
    x = np.where(late, x_r - 0.02, -5.0)
    y = np.where(late, y_r - 0.08, -5.0)
    phi = np.where(late, -0.01, 3.0)
    row = table1_row(t, x, y, phi, x_r, y_r, phi_r, t_start=2.0)
    # tolerances: relative rounding of a mean over 801 equal samples
    assert row["x_pct"] == pytest.approx(1.0, rel=1e-12)     # 0.02 / 2
    assert row["y_pct"] == pytest.approx(2.0, rel=1e-12)     # 0.08 / 4
    assert row["phi_pct"] == pytest.approx(100 * 0.01 / math.pi, rel=1e-12)
    assert row["avg_pct"] == pytest.approx((1.0 + 2.0 + 100 * 0.01 / math.pi) / 3, rel=1e-12)


def test_errors_say_what_is_wrong():
    with pytest.raises(ValueError, match=r"differ in shape \(3,\) != \(2,\)"):
        percentage_deviation([5, 6, 7], [0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="give reference or scale"):
        percentage_deviation([5, 6], [0, 0])
    with pytest.raises(ValueError, match="scale must be > 0, got -1"):
        percentage_deviation([5, 6], [0, 0], scale=-1.0)
