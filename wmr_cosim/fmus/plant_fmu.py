"""The ``WmrPlant`` FMU: the WMR dynamics of ``wmr_cosim.components.plant`` as an FMI co-simulation slave.

Inputs are the motor and disturbance torques, held over each communication step; outputs are
``wmr_cosim.components.plant.PlantOutputs`` (pose, velocities, wheel states and the sensor readings) at
the end of the step. Every ``WmrParams`` field is an FMU parameter. The integrator state, the
held inputs, the noise sample and the noise generator's state are all in the FMU state.
"""
from __future__ import annotations

from .base import ComponentSlave, component_module

plant = component_module("plant")


class WmrPlant(ComponentSlave):
    """Nonholonomic differential-drive WMR (reduced Lagrangian model, RK4)."""

    description = ("Differential-drive wheeled mobile robot: reduced Lagrangian dynamics with payload, "
                   "friction and sensor noise (wmr_cosim.components.plant)")
    params_class = plant.WmrParams
    input_names = plant.PLANT_INPUTS
    input_units = {n: "N.m" for n in plant.PLANT_INPUTS}
    output_names = plant.PLANT_OUTPUTS
    output_units = plant.OUTPUT_UNITS
    variable_descriptions = {
        "tau_r": "motor torque, right wheel", "tau_l": "motor torque, left wheel",
        "tau_d_r": "disturbance torque, right wheel (opposes positive motor torque)",
        "tau_d_l": "disturbance torque, left wheel (opposes positive motor torque)",
        "x": "x of the reference point P_c", "y": "y of the reference point P_c", "phi": "heading",
        "dx": "velocity of P_c along x", "dy": "velocity of P_c along y", "dphi": "heading rate",
        "v": "forward speed of the axle midpoint", "omega": "yaw rate",
        "theta_r": "right wheel angle", "theta_l": "left wheel angle",
        "dtheta_r": "right wheel speed", "dtheta_l": "left wheel speed",
        "ddtheta_r": "measured right wheel acceleration (under the inputs of the last step)",
        "ddtheta_l": "measured left wheel acceleration (under the inputs of the last step)",
        "tau_meas_r": "measured applied motor torque, right wheel (last step)",
        "tau_meas_l": "measured applied motor torque, left wheel (last step)",
    }

    def make_component(self, params):
        component = plant.WmrPlant(params)
        # WmrPlant.reset() starts at t = 0; its clock selects the payload phase of the outputs,
        # so align it with the experiment's start time.
        state = component.get_state()
        state["t"] = self._start_time
        component.set_state(state)
        return component

    def enter_initialization_mode(self):
        # In initialization mode the outputs already follow the parameters set before it (x0,
        # y0, phi0): a host that exchanges values then (libcosim) gives the controllers the
        # robot's real start, so their initial outputs match. Built again when it ends.
        super().enter_initialization_mode()
        try:
            self.component = self.make_component(self._make_params())
            self._refresh_outputs()
        except Exception:  # noqa: BLE001 - a bad parameter is reported when initialization ends
            pass

    def component_outputs(self, t):
        return self.component.output_list()

    def step_outputs(self, t, h, inputs):
        component = self.component
        component.step(t, h, *inputs)
        return component.output_list()

    def fast_outputs(self):
        step, output_list = self.component.step, self.component.output_list

        def outputs(t, h, inputs):
            step(t, h, *inputs)
            return output_list()
        return outputs
