"""Test FMU of the SSP import tests: a small block whose outputs show what it was given.

``y = k*u + c`` [m] and ``y_mm`` (the same in mm) feed through; ``x`` integrates ``u``
(``x(t_{n+1}) = x(t_n) + h*u(t_n)``, ``x(t_0) = x0``); ``t`` is the time at the end of the
last step; ``j = i + n0`` (Integer) and ``f = e`` (Enumeration ``SspMode``) feed through;
``pk``, ``pc``, ``pn``, ``pmode``, ``b`` echo the parameters ``k``, ``c``, ``n0``, ``mode``,
``on``. pythonfmu 0.7 writes neither units, enumerations nor dependencies, so ``to_xml``
adds them. The module name ``ssptest_block`` is unique project-wide (pythonfmu imports
every FMU's script by module name into one interpreter).
"""
# pythonfmu 0.7.0 re-executes this script at every fmi2Instantiate and releases a reference to
# the module globals it never owned; add it back (same workaround as fmus/build.py).
import ctypes as _ctypes  # noqa: E402

_ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))

from xml.etree.ElementTree import Element, SubElement  # noqa: E402

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real  # noqa: E402

UNITS = {"c": "m", "x0": "m", "u": "m", "y": "m", "y_mm": "mm", "x": "m", "t": "s", "pc": "m"}
BASE_UNITS = {"m": {"m": "1"}, "mm": {"m": "1", "factor": "0.001"}, "s": {"s": "1"}}
ENUMS = ("mode", "e", "f", "pmode")
DEPS = {"y": ["u"], "y_mm": ["u"], "x": [], "t": [], "j": ["i"], "f": ["e"], "b": [],
        "pk": [], "pc": [], "pn": [], "pmode": []}


class SspTestBlock(Fmi2Slave):
    author = "wmr-cosim tests"
    description = "y = k u + c, x' = u, j = i + n0, f = e; echoes of the parameters"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k, self.c, self.x0, self.n0, self.on, self.mode = 1.0, 0.0, 0.0, 0, False, 1
        self.u, self.i, self.e = 0.0, 0, 1
        self.x, self.t = 0.0, 0.0
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)
        self.register_variable(Real("k", **par))
        self.register_variable(Real("c", **par))
        self.register_variable(Real("x0", **par))
        self.register_variable(Integer("n0", **par))
        self.register_variable(Boolean("on", **par))
        self.register_variable(Integer("mode", **par))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Integer("i", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Integer("e", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete))
        out = dict(causality=Fmi2Causality.output, initial=Fmi2Initial.exact)
        self.register_variable(Real("y", **out, getter=lambda: self.k * self.u + self.c))
        self.register_variable(Real("y_mm", **out, getter=lambda: 1000.0 * (self.k * self.u + self.c)))
        self.register_variable(Real("x", **out))
        self.register_variable(Real("t", **out))
        disc = dict(out, variability=Fmi2Variability.discrete)
        self.register_variable(Integer("j", **disc, getter=lambda: self.i + self.n0))
        self.register_variable(Integer("f", **disc, getter=lambda: self.e))
        self.register_variable(Boolean("b", **disc, getter=lambda: self.on))
        self.register_variable(Real("pk", **out, getter=lambda: self.k))
        self.register_variable(Real("pc", **out, getter=lambda: self.c))
        self.register_variable(Integer("pn", **disc, getter=lambda: self.n0))
        self.register_variable(Integer("pmode", **disc, getter=lambda: self.mode))

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        names = [v.name for v in self.vars.values()]
        index = {n: i + 1 for i, n in enumerate(names)}
        for sv in root.find("ModelVariables"):
            name = sv.get("name")
            if name in UNITS:
                sv.find("Real").set("unit", UNITS[name])
            if name in ENUMS:
                typed = sv.find("Integer")
                typed.tag = "Enumeration"
                typed.set("declaredType", "SspMode")
        pos = list(root).index(root.find("CoSimulation")) + 1
        ud = Element("UnitDefinitions")
        for u, base in BASE_UNITS.items():
            SubElement(SubElement(ud, "Unit", name=u), "BaseUnit", **base)
        td = Element("TypeDefinitions")
        enum = SubElement(SubElement(td, "SimpleType", name="SspMode"), "Enumeration")
        SubElement(enum, "Item", name="slow", value="1")
        SubElement(enum, "Item", name="fast", value="2")
        root.insert(pos, ud)
        root.insert(pos + 1, td)
        for unknown in root.find("ModelStructure/Outputs"):
            name = names[int(unknown.get("index")) - 1]
            unknown.set("dependencies", " ".join(str(index[d]) for d in DEPS[name]))
        return root

    def exit_initialization_mode(self):
        self.x = self.x0

    def do_step(self, current_time, step_size):
        self.x = self.x + step_size * self.u
        self.t = current_time + step_size
        return True
