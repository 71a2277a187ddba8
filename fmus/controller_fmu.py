"""Controller FMUs: the exchangeable controllers and the paper's Fig. 2 split into blocks.

Every controller FMU has the same interface (README "FMU interface"): inputs are the
trajectory outputs and the plant outputs under the same names, outputs the wheel torque
commands and the diagnostics of ``components.controllers.ControlOutput``. Swapping one for
another in a system file needs no rewiring.

A controller is a discrete-time block: ``do_step(t, h)`` samples its inputs, computes the
command and holds it as its output over the interval (in Gauss-Seidel order, the plant that
steps after it integrates with that command). Its memories (AFC estimate, observer filter,
saturation clock) are in the FMU state.

The split blocks ``Rac`` -> ``InertiaEstimator`` -> ``Afc`` compute the same thing as
``IafcController`` (or ``AfcController`` with ``source = "fixed"``) when stepped in that
order within one macro step, so a user can replace only the IN estimator.
"""
from __future__ import annotations

from .base import ComponentSlave, component_module

controllers = component_module("controllers")
plant = component_module("plant")
trajectories = component_module("trajectories")

_REF_N = len(trajectories.REFERENCE_OUTPUTS)

CONTROLLER_DESCRIPTIONS = {
    "tau_r": "motor torque command, right wheel", "tau_l": "motor torque command, left wheel",
    "IN_r": "estimated inertia IN used for the right wheel", "IN_l": "estimated inertia IN used for the left wheel",
    "tau_dstar_r": "estimated disturbance torque, right wheel", "tau_dstar_l": "estimated disturbance torque, left wheel",
    "e_x": "tracking error x_r - x", "e_y": "tracking error y_r - y", "e_phi": "heading error wrap(phi_r - phi)",
    "saturated": "1 when a torque command was clipped at tau_max in the last step",
    "time_saturated": "total time spent saturated",
}


class _ControllerSlave(ComponentSlave):
    """Common part of the whole-controller FMUs."""

    controller_class: type = None
    input_names = trajectories.REFERENCE_OUTPUTS + plant.PLANT_OUTPUTS
    input_units = {**trajectories.REFERENCE_UNITS, **plant.OUTPUT_UNITS}
    output_names = controllers.CONTROL_OUTPUTS
    output_units = controllers.CONTROL_UNITS
    variable_descriptions = CONTROLLER_DESCRIPTIONS

    def make_component(self, params):
        self._last = controllers.ControlOutput(*([0.0] * len(controllers.CONTROL_OUTPUTS)))
        return self.controller_class(params)

    def component_outputs(self, t):
        return self._last

    def advance(self, t, h, inputs):
        ref = trajectories.Reference(*inputs[:_REF_N])
        meas = plant.PlantOutputs(*inputs[_REF_N:])
        self._last = self.component.step(ref, meas, h)

    def component_state(self):
        return {"controller": self.component.get_state(), "last": list(self._last)}

    def restore_component_state(self, state):
        self.component.set_state(state["controller"])
        self._last = controllers.ControlOutput(*state["last"])


class IafcController(_ControllerSlave):
    """RAC + AFC with the fuzzy IN estimator: the paper's IAFC."""

    description = "RAC + active force control with fuzzy-estimated IN (IAFC; wmr-cosim components.controllers)"
    params_class = controllers.IafcParams
    controller_class = controllers.IafcController


class AfcController(_ControllerSlave):
    description = "RAC + active force control with a fixed IN (the paper's AFC benchmark)"
    params_class = controllers.AfcParams
    controller_class = controllers.AfcController


class FlController(_ControllerSlave):
    description = "Fierro & Lewis (1995) backstepping kinematics into computed torque, no disturbance compensation"
    params_class = controllers.FlParams
    controller_class = controllers.FlController


class RacController(_ControllerSlave):
    description = "RAC with computed torque on the nominal model, no disturbance compensation"
    params_class = controllers.RacParams
    controller_class = controllers.RacController


class DobController(_ControllerSlave):
    description = "RAC with a velocity-form disturbance observer per wheel (Ohnishi et al. 1996)"
    params_class = controllers.DobParams
    controller_class = controllers.DobController


class Rac(ComponentSlave):
    """Fig. 2 block: RAC (eqs. 14-16) with the inverse motion transform and eq. (13)."""

    description = "Resolved acceleration control with the motion transforms: wheel acceleration commands"
    params_class = controllers.RacParams
    input_names = trajectories.REFERENCE_OUTPUTS + plant.PLANT_OUTPUTS
    input_units = {**trajectories.REFERENCE_UNITS, **plant.OUTPUT_UNITS}
    output_names = controllers.RAC_BLOCK_OUTPUTS
    output_units = controllers.RAC_BLOCK_UNITS
    variable_descriptions = {"ddtheta_cmd_r": "wheel acceleration command, right", "ddtheta_cmd_l": "wheel acceleration command, left",
                             **{k: CONTROLLER_DESCRIPTIONS[k] for k in ("e_x", "e_y", "e_phi")}}

    def make_component(self, params):
        self._last = (0.0,) * len(controllers.RAC_BLOCK_OUTPUTS)
        return controllers.RacBlock(params)

    def component_outputs(self, t):
        return self._last

    def advance(self, t, h, inputs):
        self._last = self.component.step(trajectories.Reference(*inputs[:_REF_N]), plant.PlantOutputs(*inputs[_REF_N:]))

    def component_state(self):
        return {"last": list(self._last)}

    def restore_component_state(self, state):
        self._last = tuple(state["last"])


class InertiaEstimator(ComponentSlave):
    """Fig. 2 block: the IN estimator (fuzzy or fixed) from the heading error."""

    description = "Estimated inertia IN for the AFC loop from the heading error: fuzzy (IAFC) or fixed"
    params_class = controllers.InertiaEstimatorParams
    input_names = ("e_phi",)
    input_units = {"e_phi": "rad"}
    output_names = ("IN_r", "IN_l")
    output_units = {"IN_r": "kg.m2", "IN_l": "kg.m2"}
    variable_descriptions = {k: CONTROLLER_DESCRIPTIONS[k] for k in ("e_phi", "IN_r", "IN_l")}

    def make_component(self, params):
        self._last = (0.0, 0.0)
        return controllers.InertiaEstimatorBlock(params)

    def component_outputs(self, t):
        return self._last

    def advance(self, t, h, inputs):
        self._last = self.component.step(inputs[0])

    def component_state(self):
        return {"last": list(self._last)}

    def restore_component_state(self, state):
        self._last = tuple(state["last"])


class Afc(ComponentSlave):
    """Fig. 2 block: the AFC inner loop (eq. 17) with the actuator limit."""

    description = "Active force control inner loop (eq. 17): torque commands from acceleration commands, IN and sensors"
    params_class = controllers.AfcBlockParams
    input_names = controllers.AFC_BLOCK_INPUTS
    input_units = {"ddtheta_cmd_r": "rad/s2", "ddtheta_cmd_l": "rad/s2", "IN_r": "kg.m2", "IN_l": "kg.m2",
                   "tau_meas_r": "N.m", "tau_meas_l": "N.m", "ddtheta_r": "rad/s2", "ddtheta_l": "rad/s2"}
    output_names = controllers.AFC_BLOCK_OUTPUTS
    output_units = {k: controllers.CONTROL_UNITS[k] for k in controllers.AFC_BLOCK_OUTPUTS}
    variable_descriptions = {**CONTROLLER_DESCRIPTIONS, "ddtheta_cmd_r": "wheel acceleration command, right",
                             "ddtheta_cmd_l": "wheel acceleration command, left",
                             "tau_meas_r": "measured applied torque, right", "tau_meas_l": "measured applied torque, left",
                             "ddtheta_r": "measured wheel acceleration, right", "ddtheta_l": "measured wheel acceleration, left"}

    def make_component(self, params):
        self._last = (0.0,) * len(controllers.AFC_BLOCK_OUTPUTS)
        return controllers.AfcBlock(params)

    def component_outputs(self, t):
        return self._last

    def advance(self, t, h, inputs):
        self._last = self.component.step(h, *inputs)

    def component_state(self):
        return {"afc": self.component.get_state(), "last": list(self._last)}

    def restore_component_state(self, state):
        self.component.set_state(state["afc"])
        self._last = tuple(state["last"])
