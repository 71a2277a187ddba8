"""Test FMU: a linear spring F = -c x, a direct feedthrough from x to F."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial

from mstest_common import augment_xml


class MsTestSpring(Fmi2Slave):
    author = "wmr-cosim tests"
    description = "F = -c x (algebraic, direct feedthrough)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.c = 1.0
        self.x = 0.0
        self.register_variable(Real("c", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("x", causality=Fmi2Causality.input))
        # The getter makes F follow x instantly, as declared by dependencies="x".
        self.register_variable(Real("F", causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                    getter=lambda: -self.c * self.x))

    def to_xml(self, model_options=dict()):
        return augment_xml(self, super().to_xml(model_options),
                           units={"c": "N/m", "x": "m", "F": "N"}, deps={"F": ["x"]})

    def do_step(self, current_time, step_size):
        return True
