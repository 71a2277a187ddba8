"""The Table 1 percentage-deviation metric (model-notes §6)."""
import math

import numpy as np
import pytest

from wmr_cosim.components.metrics import max_position_error, percentage_deviation, table1_row, wrap


def test_constant_error_over_unit_reference():
    t = np.linspace(0, 20, 2001)
    ref = np.cos(t)
    err = np.full_like(t, 0.01)
    assert percentage_deviation(t, err, ref) == pytest.approx(1.0, rel=1e-3)


def test_window_excludes_transient():
    t = np.linspace(0, 20, 2001)
    err = np.where(t < 5.0, 100.0, 0.02)
    assert percentage_deviation(t, err, np.ones_like(t) * 2.0) == pytest.approx(1.0)


def test_heading_normalised_by_pi_and_wrapped():
    t = np.linspace(0, 10, 101)
    phi_r = np.full_like(t, math.pi - 0.01)
    phi = np.full_like(t, -math.pi + 0.01)   # 0.02 rad apart across the cut
    row = table1_row(t, np.cos(t), np.sin(t), phi, np.cos(t), np.sin(t), phi_r)
    assert row["phi_pct"] == pytest.approx(100 * 0.02 / math.pi)
    assert row["x_pct"] == 0.0 and row["y_pct"] == 0.0
    assert row["avg_pct"] == pytest.approx(row["phi_pct"] / 3)


def test_wrap():
    np.testing.assert_allclose(wrap([3 * math.pi, -math.pi, 0.1]), [math.pi, math.pi, 0.1])


def test_errors():
    with pytest.raises(ValueError, match="t_start"):
        percentage_deviation([0, 1], [0, 0], [1, 1], t_start=5)
    with pytest.raises(ValueError, match="scale"):
        percentage_deviation([5, 6], [0, 0], [0, 0])


def test_max_position_error():
    t = np.array([4.0, 5.0, 6.0])
    assert max_position_error(t, [0, 0, 0], [0, 0, 0], [9, 3, 0], [0, 4, 0]) == 5.0
