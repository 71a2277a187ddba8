"""Interop test FMU: y = gain * u + offset, evaluated at each step from the input.

Used only by ``tests/interop``; the module name ``interop_gain`` is unique project-wide.
The output changes only in ``do_step``, so in a co-simulation ``y(t_{n+1}) = gain * u(t_n) +
offset`` and ``y(t_0) = 0`` whatever the parameters: its initial value then does not depend on
the order in which a host initialises and connects the FMUs.
"""
# pythonfmu 0.7.0 re-executes this script at every fmi2Instantiate and then releases a
# reference to the module globals it never owned; without adding it back the dict is freed
# early and a native host crashes at random ("corrupted double-linked list"). Same workaround
# as the generated slave scripts of fmus/build.py.
import ctypes as _ctypes  # noqa: E402

_ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class InteropGain(Fmi2Slave):
    author = "wmr-cosim"
    description = "Static gain y = gain*u + offset, sampled at the communication points"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.gain = 2.0
        self.offset = 0.0
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable, description="gain [1]"))
        self.register_variable(Real("offset", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable, description="offset [1]"))
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="input [1]"))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                    description="output [1]"))

    def do_step(self, current_time, step_size):
        self.y = self.gain * self.u + self.offset
        return True
