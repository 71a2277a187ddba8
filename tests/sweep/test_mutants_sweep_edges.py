"""Edges of the sweep's grids and metric window (issue 30, mutation testing of the sweeps): a
logspace may fall towards a stop between 0 and 1 but never reach 0; the torque's RMS window
includes the sample exactly at ``metrics_from``. No FMU, no system: the functions themselves.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_cosim.master.errors import UserError
from wmr_cosim.sweep import expand as ex
from wmr_cosim.sweep import metrics as mt

W = "s.toml: [parameters.p]"
ROLES = {"plant": "p", "trajectory": "t", "controller": "c"}


def test_a_logspace_may_fall_to_a_stop_below_one():
    assert ex.grid_values(W, "logspace", [1.0, 0.5, 2]) == [1.0, 0.5]
    assert ex.grid_values(W, "logspace", [0.01, 0.0001, 3]) == pytest.approx([0.01, 0.001, 0.0001], rel=1e-12)


def test_a_logspace_to_zero_is_refused_with_its_message():
    with pytest.raises(UserError) as e:
        ex.grid_values(W, "logspace", [1.0, 0, 3])
    assert str(e.value) == f"{W}: logspace = [1.0, 0, 3] needs start and stop > 0"


def _result(tau_at_start: float):
    t = np.linspace(0.0, 1.0, 11)           # t = 0.5 is a sample, exactly
    tau = np.where(np.isclose(t, 0.5, rtol=0, atol=1e-15), tau_at_start, 0.0)
    zero = np.zeros_like(t)
    return {"time": t, "p.x": zero, "p.y": zero, "p.phi": zero, "t.x_r": zero, "t.y_r": zero,
            "t.phi_r": zero, "c.tau_r": tau, "c.tau_l": tau, "c.time_saturated": zero}


def test_the_torque_window_includes_the_sample_at_its_start():
    # six samples in [0.5, 1.0]: only the first has a torque, 6 N m on both wheels
    out = mt.compute_metrics(_result(6.0), ["rms_torque"], ROLES, 0.5)
    assert out == {"rms_torque": pytest.approx(math.sqrt(36.0 / 6), rel=1e-12)}
    # the window starts at metrics_from: the same torque before it is left out
    assert mt.compute_metrics(_result(6.0), ["rms_torque"], ROLES, 0.6) == {"rms_torque": 0.0}
