"""The ``Disturbance`` FMU: the disturbance torques of ``wmr_cosim.components.disturbances`` at the FMU's time.

No inputs; outputs ``tau_d_r``, ``tau_d_l`` at the current time (the start time after
initialisation, t + h after ``do_step(t, h)``). The models are pure functions of time (random
bumps are drawn from their seed when built), so the FMU state is the time and the parameters.
"""
from __future__ import annotations

from .base import TimeFunctionSlave, component_module

disturbances = component_module("disturbances")


class Disturbance(TimeFunctionSlave):
    """Disturbance torque generator (constant, harmonic, terrain bumps; summed)."""

    description = "Disturbance torques on the wheels (wmr_cosim.components.disturbances)"
    params_class = disturbances.DisturbanceParams
    output_names = ("tau_d_r", "tau_d_l")
    output_units = {"tau_d_r": "N.m", "tau_d_l": "N.m"}
    variable_descriptions = {
        "tau_d_r": "disturbance torque, right wheel (opposes positive motor torque)",
        "tau_d_l": "disturbance torque, left wheel (opposes positive motor torque)",
    }
