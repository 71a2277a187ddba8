"""The ``Trajectory`` FMU: the reference posture of ``wmr_cosim.components.trajectories`` at the FMU's time.

No inputs; outputs ``wmr_cosim.components.trajectories.Reference`` at the current time (the start time
after initialisation, t + h after ``do_step(t, h)``). The block is a pure function of time,
so its FMU state is the time and the parameters.
"""
from __future__ import annotations

from .base import TimeFunctionSlave, component_module

trajectories = component_module("trajectories")


class Trajectory(TimeFunctionSlave):
    """Reference trajectory generator (circle, line, figure-eight, waypoint spline)."""

    description = "Reference trajectory of the point P_c and its derivatives (wmr_cosim.components.trajectories)"
    params_class = trajectories.TrajectoryParams
    output_names = trajectories.REFERENCE_OUTPUTS
    output_units = trajectories.REFERENCE_UNITS
    variable_descriptions = {
        "x_r": "reference x", "y_r": "reference y", "phi_r": "reference heading (heading_mode: 'constraint', the default, lags the path tangent by the heading the nonholonomic constraint allows; 'tangent', the path tangent)",
        "dx_r": "reference velocity along x", "dy_r": "reference velocity along y",
        "dphi_r": "reference heading rate", "ddx_r": "reference acceleration along x",
        "ddy_r": "reference acceleration along y", "ddphi_r": "reference heading acceleration",
        "v_r": "reference speed", "omega_r": "reference yaw rate",
    }
