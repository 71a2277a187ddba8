"""Test FMU: a first-order lag dx/dt = k (u - x) (with u = 0 the Dahlquist equation
dx/dt = -k x), integrated exactly over each step with u held constant."""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial

from mstest_common import augment_xml


class MsTestDahlquist(Fmi2Slave):
    author = "wmr-cosim tests"
    description = "dx/dt = k (u - x) (exact zero-order-hold step)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 1.0
        self.x0 = 1.0
        self.u = 0.0
        self.x = 1.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("x0", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact))

    def to_xml(self, model_options=dict()):
        return augment_xml(self, super().to_xml(model_options),
                           units={"k": "1/s", "x0": "m", "u": "m", "x": "m"},
                           deps={"x": []})

    def exit_initialization_mode(self):
        self.x = self.x0

    def do_step(self, current_time, step_size):
        # Exact solution of dx/dt = k (u - x) with u held constant over the step.
        a = math.exp(-self.k * step_size)
        self.x = self.u + (self.x - self.u) * a
        return True
