"""Test FMU: a static gain y = k u (direct feedthrough) and an Integer step counter n."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Initial

from mstest_common import augment_xml


class MsTestGain(Fmi2Slave):
    author = "wmr-cosim tests"
    description = "y = k u; n counts the steps taken"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 2.0
        self.u = 0.0
        self.n = 0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                    getter=lambda: self.k * self.u))
        self.register_variable(Integer("n", causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                       variability=Fmi2Variability.discrete))

    def to_xml(self, model_options=dict()):
        return augment_xml(self, super().to_xml(model_options), units={},
                           deps={"y": ["u"], "n": []})

    def do_step(self, current_time, step_size):
        self.n += 1
        return True
