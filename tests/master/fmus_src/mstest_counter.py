"""Test FMU: an Integer input m and two outputs, the Integer n = m + the steps taken and the
Real y = 2 m (no feedthrough: both computed in do_step), for Integer connections."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Initial

from mstest_common import augment_xml


class MsTestCounter(Fmi2Slave):
    author = "wmr-cosim tests"
    description = "n = m + steps, y = 2 m, updated in do_step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.m = 0
        self.n = 0
        self.y = 0.0
        self.steps = 0
        self.register_variable(Integer("m", causality=Fmi2Causality.input))
        self.register_variable(Integer("n", causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))

    def to_xml(self, model_options=dict()):
        return augment_xml(self, super().to_xml(model_options), units={}, deps={"n": [], "y": []})

    def do_step(self, current_time, step_size):
        self.steps += 1
        self.n = self.m + self.steps
        self.y = 2.0 * self.m
        return True
