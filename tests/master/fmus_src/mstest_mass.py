"""Test FMU: a point mass m x'' = F, integrated exactly with F held over the step."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial

from mstest_common import augment_xml


class MsTestMass(Fmi2Slave):
    author = "wmr-cosim tests"
    description = "m x'' = F (exact zero-order-hold step)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.m = 1.0
        self.x0 = 1.0
        self.v0 = 0.0
        self.F = 0.0
        self.x = 1.0
        self.v = 0.0
        for name, var in (("m", Fmi2Variability.fixed), ("x0", Fmi2Variability.fixed),
                          ("v0", Fmi2Variability.fixed)):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=var))
        self.register_variable(Real("F", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))
        self.register_variable(Real("v", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))

    def to_xml(self, model_options=dict()):
        return augment_xml(self, super().to_xml(model_options),
                           units={"m": "kg", "x0": "m", "v0": "m/s", "F": "N", "x": "m", "v": "m/s"},
                           deps={"x": [], "v": []})

    def exit_initialization_mode(self):
        self.x = self.x0
        self.v = self.v0

    def do_step(self, current_time, step_size):
        a = self.F / self.m
        self.x = self.x + self.v * step_size + 0.5 * a * step_size * step_size
        self.v = self.v + a * step_size
        return True
