"""Interop test FMU (FMI 3.0, pythonfmu3): a counter of its steps, built with pythonfmu3's
own builder, so without the exit fix of ``fmus/build.py``'s slave scripts.

Used only by ``tests/interop/test_fmi3_c_host.py`` (the upstream exit fault's control); the
module name ``interop_tiny3`` is unique project-wide.
"""
from pythonfmu3 import Fmi3Causality, Fmi3Slave, Float64


class InteropTiny3(Fmi3Slave):
    author = "wmr-cosim"
    description = "Counts its steps in n, a Float64 output"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.n = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent))
        self.register_variable(Float64("n", causality=Fmi3Causality.output))

    def do_step(self, current_time, step_size):
        self.n += 1.0
        return True
