"""Interop test FMU: a first-order lag dx/dt = -k*x + u, discretised exactly.

Used only by ``tests/interop`` to exercise FMI hosts other than fmpy. The module name
``interop_counter`` is unique project-wide (pythonfmu imports every slave script by
module name into one interpreter). It imports numpy and scikit-fuzzy on purpose: a C/C++
host must then find the site-packages of the project's environment (scikit-fuzzy is
installed only there, not in the base interpreter), which is the point of the test.
"""
# pythonfmu 0.7.0 re-executes this script at every fmi2Instantiate and then releases a
# reference to the module globals it never owned; without adding it back the dict is freed
# early and a native host crashes at random ("corrupted double-linked list"). Same workaround
# as the generated slave scripts of fmus/build.py.
import ctypes as _ctypes  # noqa: E402

_ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))

import numpy as np
import skfuzzy  # noqa: F401  (probe: proves the host found the project's site-packages)
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real, Integer


class InteropCounter(Fmi2Slave):
    author = "wmr-cosim"
    description = "First-order lag dx/dt = -k*x + u (exact zero-order-hold discretisation)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 1.0
        self.x0 = 0.5
        self.u = 0.0
        self.x = 0.5
        self.t = 0.0
        self.n = 0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable,
                                    description="rate constant [1/s]"))
        # Setting x0 sets the state at once, so that the output x is right while the FMU is
        # still in initialisation mode (hosts read outputs there, before exit_initialization_mode).
        self.register_variable(Real("x0", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable,
                                    description="initial state [1]", setter=self._set_x0))
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    description="input [1/s]"))
        self.register_variable(Real("x", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact, description="state [1]"))
        self.register_variable(Real("t", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact, description="time at the end of the last step [s]"))
        self.register_variable(Integer("n", causality=Fmi2Causality.output,
                                       initial=Fmi2Initial.exact,
                                       variability=Fmi2Variability.discrete,
                                       description="number of steps taken"))

    def _set_x0(self, value):
        self.x0 = float(value)
        self.x = self.x0

    def do_step(self, current_time, step_size):
        a = float(np.exp(-self.k * step_size))
        if self.k != 0.0:
            self.x = a * self.x + (1.0 - a) / self.k * self.u
        else:
            self.x = self.x + step_size * self.u
        self.t = current_time + step_size
        self.n += 1
        return True
