"""The ``RemotePlant`` FMU: the ``WmrPlant`` interface served by hardware over UDP or ROS 2.

Same inputs (``tau_r``, ``tau_l``, ``tau_d_r``, ``tau_d_l``) and outputs
(``wmr_cosim.components.plant.PLANT_OUTPUTS``) as ``WmrPlant``; its parameters are the link's
(``wmr_cosim.components.hil.HilParams``: transport, host, port, mode, timeouts, retries, the ROS 2
topics and joints). Each ``doStep`` sends the torque commands to the hardware and returns the
measured outputs: ``transport = "udp"``, wmr-cosim's protocol 2; ``"ros2"``, the topics of a
ros2_control robot (rclpy is imported only then; ``docs/hil.md`` has both). Link diagnostics are *local* variables (not part of the interface,
recordable by the master with ``record = [...]``): ``hil_<counter>`` for every counter of
``wmr_cosim.components.hil.COUNTERS``, ``hil_local_port``, ``hil_rtt``, ``hil_rtt_mean``,
``hil_rtt_max``, ``hil_rtt_p50``, ``hil_rtt_p99``, ``hil_rtt_p999`` and ``hil_hw_time``; the
master reads them at the end of every run into its summary (``wmr_cosim.master.observers.links``).

Faults: a lost or late reply holds the last measurement (counted, logged as a warning, rate
limited); a link silent past ``link_timeout`` commands zero torque, logs an error and makes
``doStep`` return fmi2Discard, so the master stops the run with that message. No reply at
start-up fails the same way at the first step. The FMU state holds the last measurement
and the counters; restoring it cannot rewind the hardware (a warning says so).
"""
from __future__ import annotations

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Integer

from .base import ComponentSlave, UnitReal, component_module

plant = component_module("plant")
hil = component_module("hil")

_LEVELS = {"info": Fmi2Status.ok, "warning": Fmi2Status.warning, "error": Fmi2Status.error}


class RemotePlant(ComponentSlave):
    """The WMR plant on real (or emulated) hardware behind the wmr-cosim UDP protocol."""

    description = ("Wheeled mobile robot on hardware in the loop: torque commands out and measured "
                   "outputs back over UDP (wmr-cosim protocol v2) or ROS 2 topics (ros2_control); "
                   "interface of WmrPlant")
    params_class = hil.HilParams
    input_names = plant.PLANT_INPUTS
    input_units = {n: "N.m" for n in plant.PLANT_INPUTS}
    output_names = plant.PLANT_OUTPUTS
    output_units = plant.OUTPUT_UNITS
    variable_descriptions = {
        "tau_r": "motor torque command, right wheel (sent to the hardware)",
        "tau_l": "motor torque command, left wheel (sent to the hardware)",
        "tau_d_r": "disturbance torque, right wheel (sent to the hardware, which may inject it)",
        "tau_d_l": "disturbance torque, left wheel (sent to the hardware, which may inject it)",
        **{n: f"measured {n} (from the hardware)" for n in plant.PLANT_OUTPUTS},
    }
    #: as FMI 3.0 (fmus/fmi3_base.py): the link's counters are UInt64 (hil_local_port stays Int64),
    #: and no rebuild when the first step shows the start time (the link connects at initialisation)
    fmi3_types = {f"hil_{name}": "UInt64" for name in hil.COUNTERS}
    rebuild_for_start_time = False

    def _register_all(self) -> None:
        super()._register_all()
        link = lambda: self.component  # noqa: E731 - the current link, rebuilt at initialisation
        for name in hil.COUNTERS:
            self.register_variable(Integer(
                f"hil_{name}", causality=Fmi2Causality.local, variability=Fmi2Variability.discrete,
                initial=Fmi2Initial.exact, description=hil.COUNTER_DESCRIPTIONS[name],
                getter=(lambda n=name: link().counts[n] if self._online() else 0)))
        self.register_variable(Integer(
            "hil_local_port", causality=Fmi2Causality.local, variability=Fmi2Variability.discrete,
            initial=Fmi2Initial.exact, description="the local UDP port the FMU receives on (0 before initialisation)",
            getter=lambda: link().local_port if self._online() else 0))
        for name, attr, desc in (
                ("hil_rtt", "rtt_last", "round trip of the last acknowledged command"),
                ("hil_rtt_mean", "rtt_mean", "mean round trip of the acknowledged commands"),
                ("hil_rtt_max", "rtt_max", "largest round trip of an acknowledged command"),
                ("hil_hw_time", "hw_time", "hardware time of the measurement held in the outputs")):
            unit = "s"
            self.register_variable(UnitReal(
                name, unit=unit, causality=Fmi2Causality.local, variability=Fmi2Variability.continuous,
                initial=Fmi2Initial.exact, description=desc,
                getter=(lambda a=attr: float(getattr(link(), a)) if self._online() else 0.0)))
        for name, q in (("hil_rtt_p50", 50.0), ("hil_rtt_p99", 99.0), ("hil_rtt_p999", 99.9)):
            self.register_variable(UnitReal(
                name, unit="s", causality=Fmi2Causality.local, variability=Fmi2Variability.continuous,
                initial=Fmi2Initial.exact,
                description=f"{'median' if q == 50 else f'{q:g}th percentile'} round trip of the acknowledged "
                            f"commands so far (to 1 us)",
                getter=(lambda q=q: float(link().rtt_percentile(q)) if self._online() else 0.0)))

    def _online(self) -> bool:
        return isinstance(self.component, hil.HardwareLink)

    # -- component -----------------------------------------------------------------------------
    def make_component(self, params):
        old = getattr(self, "component", None)
        if isinstance(old, hil.HardwareLink):
            old.close(self._time)
        self._missing = None
        if not self._initialized:
            # Instantiation only: no socket, outputs at WmrPlant's defaults (the model
            # description's start values).
            return _Offline()
        try:
            return hil.open_link(params, _Offline.OUTPUTS)
        except hil.RequirementMissing as e:   # not a bad parameter: the line says what to install
            self._missing = str(e)
            return _Offline()

    def exit_initialization_mode(self):
        super().exit_initialization_mode()
        if self._failed is None and getattr(self, "_missing", None):
            # outputs stay finite (WmrPlant's defaults): the first doStep is refused with the line
            self._failed = self._missing
            self.log(f"{self._where()}: {self._missing}", Fmi2Status.error)
            return
        if self._failed is None and self._online():
            try:
                self.component.connect(self._start_time)
            except Exception as e:  # noqa: BLE001 - never raise into pythonfmu
                self._flush()
                # Failed, but the outputs stay finite (WmrPlant's defaults): the host's first
                # doStep is refused with this message rather than a NaN output at t0.
                problem = str(e) if isinstance(e, hil.HardwareLinkLost) else \
                    f"cannot reach the hardware: {type(e).__name__}: {e}"
                self._failed = problem
                self.log(f"{self._where()}: {problem}", Fmi2Status.error)
                return
            self._flush()
            self._refresh_outputs()

    def component_outputs(self, t):
        return self.component.measurement

    def advance(self, t, h, inputs):
        try:
            self.component.step(t, h, inputs)
        finally:
            self._flush()

    def _flush(self) -> None:
        if self._online():
            for level, text in self.component.take_messages():
                self.log(f"{self._where()}: {text}", _LEVELS[level])

    def terminate(self):
        if self._online():
            link = self.component
            self.log(f"{self._where()}: {link.where}: {link.summary()}", Fmi2Status.ok)
            link.close(self._time)

    def component_state(self):
        return self.component.get_state() if self._online() else None

    def restore_component_state(self, state):
        if state is not None and self._online():
            self.component.set_state(state)
            self.log(f"{self._where()}: restored the held measurement and counters; the hardware "
                     f"itself is not rewound", Fmi2Status.warning)


class _Offline:
    """The component before initialisation: WmrPlant's default outputs, no link."""

    OUTPUTS = tuple(float(v) for v in plant.WmrPlant().outputs())
    measurement = OUTPUTS

    def get_state(self):
        return None

