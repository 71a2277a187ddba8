"""Test FMU that fails on purpose at time t_fail: y = t until then.

mode 0: never fails; 1: y becomes NaN; 2: y becomes +inf; 3: do_step returns False
(error status); 4: do_step raises; 5: get_real breaks pythonfmu's contract (a tuple, not a
list), so pythonfmu returns with a Python error still set.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Initial

from mstest_common import augment_xml


class MsTestFaulty(Fmi2Slave):
    author = "wmr-cosim tests"
    description = "fails at t_fail in the selected mode"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mode = 0
        self.t_fail = 1.0
        self.y = 0.0
        self.register_variable(Integer("mode", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))
        self.register_variable(Real("t_fail", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))

    def to_xml(self, model_options=dict()):
        return augment_xml(self, super().to_xml(model_options),
                           units={"t_fail": "s", "y": "s"}, deps={"y": []})

    def get_real(self, vrs):
        values = super().get_real(vrs)
        return tuple(values) if self.mode == 5 and self.y >= self.t_fail - 1e-12 else values

    def do_step(self, current_time, step_size):
        t = current_time + step_size
        failing = self.mode != 0 and t >= self.t_fail - 1e-12
        if failing and self.mode == 3:
            return False
        if failing and self.mode == 4:
            raise RuntimeError("deliberate failure in MsTestFaulty")
        if failing and self.mode == 1:
            self.y = float("nan")
        elif failing and self.mode == 2:
            self.y = float("inf")
        else:
            self.y = t
        return True
