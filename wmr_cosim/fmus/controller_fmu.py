"""Controller FMUs: the exchangeable controllers and the paper's Fig. 2 split into blocks.

Every controller FMU has the same interface (docs/fmus.md, "FMUs and their interface"): inputs are the
trajectory outputs and the plant outputs under the same names, outputs the wheel torque
commands and the diagnostics of ``wmr_cosim.components.controllers.ControlOutput``. Swapping one for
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

import math
from pathlib import Path

from .base import BUNDLED, ComponentSlave, component_module

controllers = component_module("controllers")
fuzzy = component_module("fuzzy")
plant = component_module("plant")
trajectories = component_module("trajectories")

#: Where fmus/build.py puts the fuzzy IN tables of the default parameters (see PRECOMPUTED).
TABLE_FOLDER = "fuzzy_tables"
if BUNDLED:
    fuzzy.TABLE_DIRS.append(Path(__file__).resolve().parent / TABLE_FOLDER)


def _write_default_tables(package_dir: Path) -> None:
    fuzzy.save_table(controllers.IafcParams().fuzzy(), package_dir / TABLE_FOLDER)


#: FMU name -> writes resources computed at build time into the FMU's bundled package.
PRECOMPUTED = {"IafcController": _write_default_tables, "InertiaEstimator": _write_default_tables}

#: What the fuzzy blocks import at run time: numpy only. The shipped table of the default
#: parameters is loaded, any other IN_min or IN_max makes ``fuzzy`` compute its table with its
#: own numpy Mamdani path (scikit-fuzzy is only the tests' reference).
FUZZY_REQUIRES = ("numpy",)

_REF_N = len(trajectories.REFERENCE_OUTPUTS)
_Reference, _PlantOutputs, _new = trajectories.Reference, plant.PlantOutputs, tuple.__new__

CONTROLLER_DESCRIPTIONS = {
    "tau_r": "motor torque command, right wheel", "tau_l": "motor torque command, left wheel",
    "IN_r": "estimated inertia IN used for the right wheel", "IN_l": "estimated inertia IN used for the left wheel",
    "tau_dstar_r": "estimated disturbance torque, right wheel", "tau_dstar_l": "estimated disturbance torque, left wheel",
    "e_x": "tracking error x_r - x", "e_y": "tracking error y_r - y", "e_phi": "heading error wrap(phi_r - phi)",
    "saturated": "1 when a torque command was clipped at tau_max in the last step",
    "time_saturated": "total time spent saturated",
}


class _DiscreteBlock(ComponentSlave):
    """A sampled block: ``do_step`` computes its outputs from the inputs at t_k and holds them.

    Subclasses name the component to build (``block_class``) and how one sample maps inputs to
    outputs (``compute``). The held outputs and the component's own memory are the FMU state.
    """

    block_class: type = None

    def make_component(self, params):
        self._last = [0.0] * len(self.output_names)
        return self.block_class(params)

    def component_outputs(self, t):
        return self._last

    def compute(self, h, inputs):
        raise NotImplementedError

    def initial_outputs(self, inputs) -> list[float]:
        """The outputs after initialization, from the inputs at the start time: no command yet
        (torques, acceleration commands, estimates 0), the diagnostics a block can give then
        (tracking errors, IN). Default: all 0."""
        return [0.0] * len(self.output_names)

    def exit_initialization_mode(self):
        # Until the first step the outputs follow the inputs (the host sets them after this
        # call too): set_real and do_step are swapped for instance attributes that do so, and
        # the first step removes them, so the per-step path is the class's, untouched.
        super().exit_initialization_mode()
        self._set_initial_outputs()
        self.set_real = self._set_real_before_first_step
        self.do_step = self._first_do_step

    def _set_initial_outputs(self) -> None:
        if self._failed is None and math.isfinite(sum(self._in)):
            try:
                self._last = self._out = [float(v) for v in self.initial_outputs(self._in)]
            except Exception as e:  # noqa: BLE001 - never raise into pythonfmu
                self._fail(f"bad input at the start time: {type(e).__name__}: {e}")

    def _set_real_before_first_step(self, vrs, values):
        type(self).set_real(self, vrs, values)
        self._set_initial_outputs()

    def _first_do_step(self, current_time, step_size):
        self.__dict__.pop("set_real", None)
        self.__dict__.pop("do_step", None)
        return type(self).do_step(self, current_time, step_size)

    def step_outputs(self, t, h, inputs):
        # The held outputs and the FMU's output list are one list; neither is mutated.
        self._last = out = list(self.compute(h, inputs))
        return out

    def component_state(self):
        get = getattr(self.component, "get_state", None)
        return {"component": get() if get is not None else None, "last": list(self._last)}

    def restore_component_state(self, state):
        if state["component"] is not None:
            self.component.set_state(state["component"])
        self._last = [float(v) for v in state["last"]]


class _ControllerSlave(_DiscreteBlock):
    """Common part of the whole-controller FMUs."""

    input_names = trajectories.REFERENCE_OUTPUTS + plant.PLANT_OUTPUTS
    input_units = {**trajectories.REFERENCE_UNITS, **plant.OUTPUT_UNITS}
    output_names = controllers.CONTROL_OUTPUTS
    output_units = controllers.CONTROL_UNITS
    variable_descriptions = CONTROLLER_DESCRIPTIONS

    def initial_outputs(self, inputs):
        ref, meas = _new(_Reference, inputs[:_REF_N]), _new(_PlantOutputs, inputs[_REF_N:])
        c = self.component
        IN = (c.inertia(ref, meas) if hasattr(c, "inertia") else
              (c.Jn, c.Jn) if hasattr(c, "Jn") else (0.0, 0.0))
        ex, ey, ephi = controllers.tracking_errors(ref, meas)
        return [0.0, 0.0, IN[0], IN[1], 0.0, 0.0, ex, ey, ephi, 0.0, 0.0]

    def compute(self, h, inputs):
        # tuple.__new__ skips the named tuples' argument parsing (the lengths are fixed by
        # input_names); a measurable part of a microseconds-long step.
        return self.component.step(_new(_Reference, inputs[:_REF_N]), _new(_PlantOutputs, inputs[_REF_N:]), h)

    def step_outputs(self, t, h, inputs):
        # compute() written in: one Python call less per step. do_step has checked h and
        # every input, so the controller's own checks (the same tests) are skipped.
        self._last = out = list(self.component.step_prechecked(
            _new(_Reference, inputs[:_REF_N]), _new(_PlantOutputs, inputs[_REF_N:]), h))
        return out

    def fast_outputs(self):
        step = self.component.step_prechecked

        def outputs(t, h, inputs):
            self._last = out = list(step(_new(_Reference, inputs[:_REF_N]), _new(_PlantOutputs, inputs[_REF_N:]), h))
            return out
        return outputs


class IafcController(_ControllerSlave):
    """RAC + AFC with the fuzzy IN estimator: the paper's IAFC."""

    description = "RAC + active force control with fuzzy-estimated IN (IAFC; wmr_cosim.components.controllers)"
    params_class = controllers.IafcParams
    block_class = controllers.IafcController
    requires = FUZZY_REQUIRES


class AfcController(_ControllerSlave):
    description = "RAC + active force control with a fixed IN (the paper's AFC benchmark)"
    params_class = controllers.AfcParams
    block_class = controllers.AfcController


class FlController(_ControllerSlave):
    description = "Fierro & Lewis (1995) backstepping kinematics into computed torque, no disturbance compensation"
    params_class = controllers.FlParams
    block_class = controllers.FlController


class RacController(_ControllerSlave):
    description = "RAC with computed torque on the nominal model, no disturbance compensation"
    params_class = controllers.RacParams
    block_class = controllers.RacController


class DobController(_ControllerSlave):
    description = "RAC with a velocity-form disturbance observer per wheel (Ohnishi et al. 1996)"
    params_class = controllers.DobParams
    block_class = controllers.DobController


class Rac(_DiscreteBlock):
    """Fig. 2 block: RAC (eqs. 14-16) with the inverse motion transform and eq. (13)."""

    description = "Resolved acceleration control with the motion transforms: wheel acceleration commands"
    params_class = controllers.RacParams
    input_names = trajectories.REFERENCE_OUTPUTS + plant.PLANT_OUTPUTS
    input_units = {**trajectories.REFERENCE_UNITS, **plant.OUTPUT_UNITS}
    output_names = controllers.RAC_BLOCK_OUTPUTS
    output_units = controllers.RAC_BLOCK_UNITS
    variable_descriptions = {"ddtheta_cmd_r": "wheel acceleration command, right", "ddtheta_cmd_l": "wheel acceleration command, left",
                             **{k: CONTROLLER_DESCRIPTIONS[k] for k in ("e_x", "e_y", "e_phi")}}

    block_class = controllers.RacBlock

    def initial_outputs(self, inputs):
        ref, meas = _new(_Reference, inputs[:_REF_N]), _new(_PlantOutputs, inputs[_REF_N:])
        return [0.0, 0.0, *controllers.tracking_errors(ref, meas)]

    def compute(self, h, inputs):
        return self.component.step(_new(_Reference, inputs[:_REF_N]), _new(_PlantOutputs, inputs[_REF_N:]))


class InertiaEstimator(_DiscreteBlock):
    """Fig. 2 block: the IN estimator (fuzzy or fixed) from the heading error."""

    description = "Estimated inertia IN for the AFC loop from the heading error: fuzzy (IAFC) or fixed"
    params_class = controllers.InertiaEstimatorParams
    input_names = ("e_phi",)
    input_units = {"e_phi": "rad"}
    output_names = ("IN_r", "IN_l")
    output_units = {"IN_r": "kg.m2", "IN_l": "kg.m2"}
    variable_descriptions = {k: CONTROLLER_DESCRIPTIONS[k] for k in ("e_phi", "IN_r", "IN_l")}

    block_class = controllers.InertiaEstimatorBlock
    requires = FUZZY_REQUIRES

    def initial_outputs(self, inputs):
        return list(self.component.step(inputs[0]))   # IN from e_phi at the start (no memory)

    def compute(self, h, inputs):
        return self.component.step(inputs[0])


class Afc(_DiscreteBlock):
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

    block_class = controllers.AfcBlock

    def compute(self, h, inputs):
        return self.component.step(h, *inputs)
