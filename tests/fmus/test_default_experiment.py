"""Every FMU carries the design step and the paper's stop time as its DefaultExperiment, and its
outputs hold their initial values once initialization has ended (no 0 before the first step),
seen through fmpy as a plain FMI tool sees them."""
from __future__ import annotations

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description


def test_every_fmu_has_the_design_step_and_the_papers_stop_time(built):
    assert len(built["paths"]) == 12
    for name, path in built["paths"].items():
        de = read_model_description(str(path)).defaultExperiment
        assert de is not None, name
        assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 20.0, 0.001), name


def test_fmpy_simulate_runs_on_the_design_step(built):
    r = fmpy.simulate_fmu(str(built["paths"]["Trajectory"]), stop_time=0.01)
    np.testing.assert_allclose(np.diff(r["time"]), 0.001, rtol=0, atol=1e-12)
    assert r["time"][0] == 0.0 and r["time"][-1] == pytest.approx(0.01, abs=1e-12)


@pytest.mark.parametrize("name, outputs", [
    ("IafcController", {"IN_r": 0.24, "IN_l": 0.24, "e_x": 1.0, "e_phi": 0.0, "tau_r": 0.0}),
    ("AfcController", {"IN_r": 0.24, "IN_l": 0.24, "e_x": 1.0, "tau_r": 0.0}),
    ("InertiaEstimator", {"IN_r": 0.24, "IN_l": 0.24}),
    ("Rac", {"e_x": 1.0, "e_y": 0.0, "ddtheta_cmd_r": 0.0}),
    ("WmrPlant", {"x": 1.0, "phi": 1.5407918249714196}),
])
def test_outputs_hold_their_initial_values_after_initialization(built, name, outputs):
    # the start values of a plain FMI tool: x_r = 1 on the controllers' inputs, phi0 on the plant
    start = {"x_r": 1.0} if "x_r" in _names(built, name) else {}
    if name == "WmrPlant":
        start = {"phi0": 1.5407918249714196}
    r = fmpy.simulate_fmu(str(built["paths"][name]), stop_time=0.002, start_values=start,
                          output=list(outputs))
    for var, value in outputs.items():
        assert r[var][0] == pytest.approx(value, abs=1e-12), (name, var, r[var][:3])


def _names(built, name):
    return {v.name for v in read_model_description(str(built["paths"][name])).modelVariables}
