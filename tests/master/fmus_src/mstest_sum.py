"""Test FMU: two Real inputs a, b and the output y = a + 10 b, computed in do_step (no
feedthrough), for an instance whose inputs come from scattered positions (gathered)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real
from pythonfmu.enums import Fmi2Initial

from mstest_common import augment_xml


class MsTestSum(Fmi2Slave):
    author = "wmr-cosim tests"
    description = "y = a + 10 b, updated in do_step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.a = 0.0
        self.b = 0.0
        self.y = 0.0
        self.register_variable(Real("a", causality=Fmi2Causality.input))
        self.register_variable(Real("b", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))

    def to_xml(self, model_options=dict()):
        return augment_xml(self, super().to_xml(model_options), units={}, deps={"y": []})

    def do_step(self, current_time, step_size):
        self.y = self.a + 10.0 * self.b
        return True
