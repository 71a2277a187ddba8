"""The shared base of every slave class: FMI variables from a component's declarations.

A slave class in ``fmus/`` is a thin wrapper over one pure component of ``components/``.
It declares *what* to expose (the parameter dataclass, the input and output names with
their units) and *how* to drive the component (build it, advance it one step, read its
outputs); :class:`ComponentSlave` does the FMI side once for all of them:

- parameters are registered from ``Params.specs()`` (so defaults, units, descriptions and
  ranges are written once, in the component) as causality=parameter, variability=fixed,
  Real/Integer/Boolean/String by the declared kind;
- inputs and outputs are registered from name tuples with SI units; outputs carry
  ``initial="exact"`` and a start value (the component's outputs at t = 0 with default
  parameters), which ``fmpy validate`` needs for ModelStructure/InitialUnknowns;
- the model description gets the ``UnitDefinitions`` of every unit used (pythonfmu 0.7.0
  writes neither units nor their definitions);
- the component is (re)built from the parameter values when initialisation ends;
- the FMU state holds the component's hidden state (integrator, RNG, memories), not only
  the registered variables, and serialises to JSON (exact for floats, no pickle);
- no Python exception ever reaches pythonfmu. pythonfmu 0.7.0 turns one into fmi2Fatal and
  releases the instance's Python objects twice (once when handling the exception, once when
  the instance is freed), which later crashes the whole interpreter in the garbage collector.
  So every FMI entry point catches, logs an error naming the block, the instance and the
  variable, and reports failure the only ways pythonfmu allows: ``do_step`` returns False
  (fmi2Discard: the host may restore a state or change the input and retry). A bad parameter
  is reported when initialisation ends (logged with fmi2Error status; pythonfmu cannot make
  fmi2ExitInitializationMode itself fail without an exception) and then every ``do_step``
  fails with the same message, and the outputs are NaN.
- the Python modules a block imports at run time are declared once (``requires``, with the
  requirement lines of ``REQUIREMENTS``): ``fmus/build.py`` writes them into the FMU's
  ``resources/requirements.txt`` for ``pythonfmu deploy``, and every instantiation first checks
  that each of them can be found (``importlib.util.find_spec``: nothing is imported). A missing
  one makes the instantiation fail, the only failure pythonfmu 0.7.0 reports cleanly
  (fmi2Instantiate returns NULL), with one line naming the module, the Python that lacks it and
  the fix; it goes to the host's logger (pythonfmu forwards it only with logging on) and to
  stderr. So a block never runs into a missing module later, when a parameter needs it.

Inside an FMU this module lives in a content-addressed package ``wmrfmu_<Name>_<hash>`` next to a
copy of ``components/`` (see ``fmus/build.py``), so FMUs built from different sources never
share modules in one interpreter. In the repository it is ``wmr_cosim.fmus.base`` and the components
come from ``wmr_cosim.components``.
"""
from __future__ import annotations

import copy
import importlib
import importlib.util
import json
import math
import re
import sys
import types
from pathlib import Path
from typing import Any, ClassVar, Sequence
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real, String

# Inside an FMU, ``components`` is bundled as a subpackage of this module's package.
BUNDLED = (Path(__file__).resolve().parent / "components").is_dir() and bool(__package__) \
    and __package__.startswith("wmrfmu_")

STATE_FORMAT = "wmrfmu-state-1"


def component_module(name: str):
    """Import ``components.<name>``: the bundled copy inside an FMU, else the installed package's."""
    if BUNDLED:
        return importlib.import_module(f"{__package__}.components.{name}")
    return importlib.import_module(f"wmr_cosim.components.{name}")


# ---------------------------------------------------------------------------------------------
# Run-time requirements: every module outside the standard library and the FMU's own resources
# that a block may import, measured (tests/fmus/test_requirements.py), with the lower bounds the
# project tests (pyproject.toml). A slave class lists the ones it needs in ``requires``.
# ---------------------------------------------------------------------------------------------

#: import name -> the requirement (pip syntax) that provides it
REQUIREMENTS: dict[str, str] = {
    "numpy": "numpy>=1.26",
    "skfuzzy": "scikit-fuzzy>=0.5.0",
    # scikit-fuzzy 0.5.0 imports these two without declaring them as dependencies.
    "scipy": "scipy>=1.11",
    "packaging": "packaging>=22.0",
}

#: why a module is needed, written beside it in requirements.txt (default: nothing said)
REQUIREMENT_NOTES: dict[str, str] = {
    "scipy": "imported by scikit-fuzzy 0.5.0, which does not declare it",
    "packaging": "imported by scikit-fuzzy 0.5.0, which does not declare it",
}

_FOUND: set[str] = set()  # modules found once stay found: the check costs nothing after that


class MissingRequirementError(ImportError):
    """A module of the FMU's ``resources/requirements.txt`` is not installed in the Python
    running the FMU."""


def missing_modules(names) -> list[str]:
    """The modules of ``names`` that the running Python cannot import (none is imported)."""
    missing = []
    for name in names:
        if name in _FOUND:
            continue
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):  # a broken parent or a None entry in sys.modules
            found = False
        if found:
            _FOUND.add(name)
        else:
            missing.append(name)
    return missing


def missing_requirements_message(fmu: str, instance: str | None, missing, requires,
                                 deploy: str = "pythonfmu") -> str:
    """One line: which modules of FMU ``fmu`` are missing, in which Python, and the fix."""
    exe = sys.executable or "(no sys.executable)"
    # In a native host embedding Python, sys.executable is the host program, not a Python.
    python = exe if Path(exe).name.lower().startswith("python") else f"<the python of {sys.prefix}>"
    what = ", ".join(f"{m} ({REQUIREMENTS.get(m, m)})" for m in missing)
    specs = " ".join(f'"{REQUIREMENTS.get(m, m)}"' for m in missing)
    where = f"{fmu} FMU" + (f" (instance {instance!r})" if instance is not None else "")
    verb = "are" if len(missing) > 1 else "is"
    return (f"{where}: cannot instantiate: {what} {verb} not installed in the Python running this FMU, "
            f"{exe} (Python {sys.version.split()[0]}, sys.prefix {sys.prefix}); the FMU imports "
            f"{', '.join(requires)}. Fix: {python} -m pip install {specs}, or run `{deploy} deploy -f "
            f"{fmu}.fmu` with that Python (installs the FMU's resources/requirements.txt)")


def _to_stderr(message: str) -> None:
    # pythonfmu 0.7.0 hands an instantiation error to the host's logger only when the host
    # enabled logging; `fmpy simulate` would then just say "Failed to instantiate model".
    try:
        print(message, file=sys.stderr, flush=True)
    except Exception:  # noqa: BLE001 - no usable stderr in this host: the logger has it
        pass


def check_requirements(fmu: str, instance: str | None, requires, deploy: str = "pythonfmu") -> None:
    """Raise MissingRequirementError (after printing its one-line message to stderr) if a
    module of ``requires`` cannot be imported. ``deploy``: the tool whose ``deploy`` installs the
    FMU's requirements (pythonfmu, pythonfmu3 for an FMI 3.0 FMU)."""
    missing = missing_modules(requires)
    if missing:
        message = missing_requirements_message(fmu, instance, missing, requires, deploy)
        _to_stderr(message)
        raise MissingRequirementError(message)


# ---------------------------------------------------------------------------------------------
# Units: pythonfmu's Real has no unit attribute, and fmpy validate requires every unit used
# to be defined in UnitDefinitions. Unit strings follow the components' convention
# ("kg.m2", "N.m.s/rad", "rad/s2", "1" for dimensionless, "" for none).
# ---------------------------------------------------------------------------------------------

BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_SYMBOLS = {
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "K": {"K": 1},
    "mol": {"mol": 1}, "cd": {"cd": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2}, "W": {"kg": 1, "m": 2, "s": -3},
    "Hz": {"s": -1},
}
_TOKEN = re.compile(r"^([A-Za-z]+)(-?\d+)?$")


def base_unit_exponents(unit: str) -> dict[str, int]:
    """SI base-unit exponents of a unit string, e.g. "N.m.s/rad" -> {kg: 1, m: 2, s: -1, rad: -1}."""
    parts = unit.split("/")
    if len(parts) > 2:
        raise ValueError(f"unit {unit!r}: at most one '/' is allowed")
    exps: dict[str, int] = {}
    for sign, part in zip((1, -1), parts):
        for token in part.split("."):
            if token == "1":
                continue
            m = _TOKEN.match(token)
            if not m or m.group(1) not in _SYMBOLS:
                raise ValueError(f"unit {unit!r}: unknown symbol {token!r} (known: {', '.join(_SYMBOLS)})")
            power = int(m.group(2) or 1) * sign
            for base, e in _SYMBOLS[m.group(1)].items():
                exps[base] = exps.get(base, 0) + e * power
    return {k: v for k, v in exps.items() if v}


def _set_range(node: Element, tag: str, low, high) -> None:
    """FMI's min/max attributes (inclusive) on the type element of a variable."""
    element = node.find(tag)
    if low is not None:
        element.set("min", repr(low) if isinstance(low, float) else str(low))
    if high is not None:
        element.set("max", repr(high) if isinstance(high, float) else str(high))


class UnitReal(Real):
    """A pythonfmu Real with ``unit`` and, for parameters, ``min``/``max`` on its <Real> element
    (pythonfmu 0.7.0 writes none of them)."""

    def __init__(self, name: str, unit: str = "", low=None, high=None, **kwargs):
        super().__init__(name, **kwargs)
        self.unit, self.low, self.high = unit, low, high

    def to_xml(self) -> Element:
        node = super().to_xml()
        if self.unit:
            node.find("Real").set("unit", self.unit)
        _set_range(node, "Real", self.low, self.high)
        return node


class RangedInteger(Integer):
    """A pythonfmu Integer with ``min``/``max`` on its <Integer> element."""

    def __init__(self, name: str, low=None, high=None, **kwargs):
        super().__init__(name, **kwargs)
        self.low, self.high = low, high

    def to_xml(self) -> Element:
        node = super().to_xml()
        _set_range(node, "Integer", self.low, self.high)
        return node


# ---------------------------------------------------------------------------------------------
# JSON state codec: exact for floats (repr round-trips), keeps tuples and numpy arrays.
# ---------------------------------------------------------------------------------------------

def _encode(obj: Any) -> Any:
    if isinstance(obj, dict):
        if not all(isinstance(k, str) for k in obj):
            raise TypeError(f"FMU state: dict keys must be strings, got {list(obj)!r}")
        return {k: _encode(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return {"__tuple__": [_encode(v) for v in obj]}
    if isinstance(obj, list):
        return [_encode(v) for v in obj]
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    np = _numpy()
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": _encode(obj.tolist()), "dtype": obj.dtype.str, "shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"FMU state: cannot serialise a {type(obj).__name__}")


def _decode(obj: Any) -> Any:
    if isinstance(obj, dict):
        if "__tuple__" in obj:
            return tuple(_decode(v) for v in obj["__tuple__"])
        if "__ndarray__" in obj:
            np = _numpy()
            return np.array(_decode(obj["__ndarray__"]), dtype=np.dtype(obj["dtype"])).reshape(obj["shape"])
        return {k: _decode(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_decode(v) for v in obj]
    return obj


def _numpy():
    import numpy
    return numpy


def state_to_bytes(state: dict) -> bytes:
    return json.dumps(_encode(state), allow_nan=True, separators=(",", ":")).encode("utf-8")


def state_from_bytes(data: bytes) -> dict:
    state = _decode(json.loads(bytes(data).decode("utf-8")))
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise ValueError(f"not a serialised wmr-cosim FMU state (expected format {STATE_FORMAT!r})")
    return state


# ---------------------------------------------------------------------------------------------
# The base slave
# ---------------------------------------------------------------------------------------------

_VARIABLE_CLASS = {float: UnitReal, int: RangedInteger, bool: Boolean, str: String}
_CONVERT = {float: float, int: int, bool: bool, str: str}


#: A communication point this close to origin + k * step (relative to the step), or a step this
#: close to the grid's step, is taken as the grid's (ComponentSlave.do_step): far above the
#: rounding of a host's time keeping (about 1e-16 s per step), far below any change of time or
#: step a host would make on purpose.
GRID_SNAP = 1e-6

# Module constants for the per-step path (a global name costs one look-up, math.inf two).
_INF = math.inf
_isfinite = math.isfinite
#: the thread-state marker of a class whose methods fmus/thread_states.py has not wrapped (a
#: Python host calling the slave class directly, keeping switched off): every thread is "kept"
_ALWAYS_KEPT = types.SimpleNamespace(kept=True)


def fast_step(slave, general, marker):
    """The per-instance ``do_step`` of ``slave`` (ComponentSlave._install_fast_step): one Python
    frame for the usual step, where the class's path takes three (the thread-state wrapper,
    ``do_step``, ``step_outputs``) and a bound method per call.

    It takes the step only when the host calls at the grid point after the last step with the
    grid's own step (what fmpy and our master do), the slave has not failed and the inputs are
    finite, and then does exactly what ``general`` (the class's ``do_step``) does there, in the
    same order: the snapped time is the grid point itself (so a -0.0 becomes the grid's 0.0), the
    grid index advances before the component steps, the outputs come from
    ``slave.fast_outputs()`` (what ``step_outputs`` computes), an exception is logged with the
    same message. Anything else goes to ``general``, which also keeps the calling thread's Python
    thread state on the first call of a native thread (``marker``: fmus/thread_states.py's
    ``_thread._local``, whose ``kept`` exists on a thread that needs no more check). Dropped
    (ComponentSlave._drop_fast_step) whenever the grid, the component or the failed state is set
    anew, so the component and its bound methods held here are always the slave's.
    """
    outputs = slave.fast_outputs()

    def do_step(current_time, step_size):
        try:
            marker.kept
        except AttributeError:   # this thread's first call: the wrapper keeps its thread state
            return general(slave, current_time, step_size)
        snap = slave._snap
        inputs = slave._in
        if (current_time == snap[4] and step_size == snap[1] and -_INF < current_time < _INF
                and slave._failed is None and _isfinite(sum(inputs))):
            current_time = snap[4]
            snap[3] = n = snap[3] + 1
            snap[4] = snap[0] + n * step_size
            try:
                slave._out = outputs(current_time, step_size, inputs)
            except Exception as e:  # noqa: BLE001 - never let an exception reach pythonfmu (fmi2Fatal)
                return slave._step_failed(current_time, e)
            slave._time = current_time + step_size
            return True
        return general(slave, current_time, step_size)

    do_step.__name__ = do_step.__qualname__ = "do_step"
    return do_step


def grid_step(h: float) -> float:
    """The step of a time grid: ``h`` as its shortest decimal within rounding of it (1e-14
    relative, about 64 ulps), so that the rounding in a host's first step (libcosim passes
    (t0 + dt) - t0: 1e-3 + 9e-19 for t0 = 0.25 s) does not become the grid's step. A step that is
    no short decimal (1/3 s) moves by at most 1e-14 of itself."""
    for digits in range(1, 18):
        d = float(f"{h:.{digits}g}")
        if abs(d - h) <= 1e-14 * h:
            return d
    return h


class ComponentSlave(Fmi2Slave):
    """FMI 2.0 co-simulation slave over one pure component.

    Subclasses set the class attributes and implement :meth:`make_component`,
    :meth:`component_outputs` and (for blocks with dynamics) :meth:`advance`. Time convention:
    after ``do_step(t, h)`` the outputs are the component's at t + h; after initialisation they
    are at the start time.
    """

    #: the component's parameter dataclass (a ``wmr_cosim.components.parameters.Params``); None: none
    params_class: ClassVar[type | None] = None
    input_names: ClassVar[tuple[str, ...]] = ()
    input_units: ClassVar[dict[str, str]] = {}
    output_names: ClassVar[tuple[str, ...]] = ()
    output_units: ClassVar[dict[str, str]] = {}
    #: variable descriptions for inputs and outputs (parameters carry their own)
    variable_descriptions: ClassVar[dict[str, str]] = {}
    #: the modules (keys of ``REQUIREMENTS``) this block may import at run time, with any
    #: parameters; checked at every instantiation, written to resources/requirements.txt
    requires: ClassVar[tuple[str, ...]] = ("numpy",)
    #: the tool whose ``deploy -f X.fmu`` installs resources/requirements.txt (fmus/fmi3_base.py: pythonfmu3)
    deploy_tool: ClassVar[str] = "pythonfmu"
    #: The modelDescription's DefaultExperiment: the design step h = 1 ms and the paper's 20 s,
    #: so that a plain FMI tool (``fmpy simulate X.fmu``) runs the FMU as the shipped systems do.
    default_experiment: ClassVar[DefaultExperiment] = DefaultExperiment(start_time=0.0, stop_time=20.0,
                                                                        step_size=0.001)
    author = "wmr-cosim"
    license = "MIT"

    def __init__(self, **kwargs):
        # First: an exception here is the one failure pythonfmu 0.7.0 turns into a clean
        # fmi2Instantiate = NULL (with the message, when logging is on); see check_requirements.
        check_requirements(type(self).__name__, kwargs.get("instance_name"), self.requires, self.deploy_tool)
        super().__init__(**kwargs)
        self._specs = list(self.params_class.specs()) if self.params_class is not None else []
        self._kinds = {s.name: s.kind for s in self._specs}
        # Parameter values by name; inputs and outputs are lists in the order of input_names
        # and output_names (the per-step hot path indexes them, see set_real/get_real).
        self._values: dict[str, Any] = {s.name: s.default for s in self._specs}
        self._in: list[float] = [0.0] * len(self.input_names)
        self._out: list[float] = [math.nan] * len(self.output_names)
        self._start_time = 0.0
        self._time = 0.0
        self._grid = None
        self._snap = None   # do_step's working copy of the grid (see _new_grid)
        self._fast = None   # the per-instance do_step (fast_step), False: this class has none
        self._initialized = False
        self._failed: str | None = None
        # The outputs' start values: the component with default parameters at t = 0, so the
        # model description states what the FMU really outputs before its first step.
        self.component = self.make_component(self._make_params())
        self._refresh_outputs()
        self._register_all()
        # Hot-path maps. A host that reads all outputs (or writes all inputs) in declaration
        # order in one call, as our master does, hits a list comparison and no per-value work;
        # other orders and subsets go through the index maps; anything else (parameters,
        # unknown references) through pythonfmu's checked per-variable path.
        by_name = {v.name: vr for vr, v in self.vars.items()}
        self._in_vrs = [by_name[n] for n in self.input_names]
        self._out_vrs = [by_name[n] for n in self.output_names]
        self._in_index = {vr: i for i, vr in enumerate(self._in_vrs)}
        self._out_index = {vr: i for i, vr in enumerate(self._out_vrs)}
        self._get_plans: dict[tuple[int, ...], Any] = {}

    # -- to implement ------------------------------------------------------------------------
    def make_component(self, params):
        """Build the component from a parameter dataclass instance (start time in self._start_time)."""
        raise NotImplementedError

    def component_outputs(self, t: float) -> Sequence[float]:
        """The outputs at time t, in the order of ``output_names``."""
        raise NotImplementedError

    def fast_outputs(self):
        """``f(t, h, inputs)``: what :meth:`step_outputs` returns, over the component as it is
        now, with as few Python calls as the block allows (the per-instance step, fast_step).
        Default: ``step_outputs`` itself."""
        return self.step_outputs

    def advance(self, t: float, h: float, inputs: tuple[float, ...]) -> None:
        """Advance the component from t to t + h with the inputs held. Default: nothing (the
        block is a pure function of time)."""

    def component_state(self) -> Any:
        """The component's hidden state (JSON-able: dicts with str keys, lists, tuples, numbers,
        strings, numpy arrays). Default: the component's ``get_state()`` if it has one."""
        get = getattr(self.component, "get_state", None)
        return get() if get is not None else None

    def restore_component_state(self, state: Any) -> None:
        set_ = getattr(self.component, "set_state", None)
        if set_ is not None:
            set_(state)

    # -- registration --------------------------------------------------------------------------
    def _register_all(self) -> None:
        for s in self._specs:
            cls = _VARIABLE_CLASS.get(s.kind)
            if cls is None:
                raise TypeError(f"{type(self).__name__}: parameter {s.name} has unsupported kind {s.kind.__name__}")
            extra = {"unit": s.unit} if cls is UnitReal else {}
            if cls in (UnitReal, RangedInteger):
                # The range as FMI min/max, so every FMI tool can check a value before it is set
                # (inclusive: a strict bound > 0 is min = 0, and the block refuses 0 itself).
                extra.update(low=s.ge if s.ge is not None else s.gt,
                             high=s.le if s.le is not None else s.lt)
            self.register_variable(cls(
                s.name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=self._describe_param(s), getter=self._getter(s.name),
                setter=self._param_setter(s.name), **extra))
        for n in self.input_names:
            self.register_variable(UnitReal(
                n, unit=self.input_units.get(n, ""), causality=Fmi2Causality.input,
                variability=Fmi2Variability.continuous, description=self.variable_descriptions.get(n),
                getter=self._getter(n), setter=self._input_setter(n)))
        for n in self.output_names:
            self.register_variable(UnitReal(
                n, unit=self.output_units.get(n, ""), causality=Fmi2Causality.output,
                variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact,
                description=self.variable_descriptions.get(n),
                getter=self._getter(n), setter=self._output_setter(n)))

    @staticmethod
    def _describe_param(s) -> str:
        bounds = [f"{op} {v}" for op, v in ((">=", s.ge), (">", s.gt), ("<=", s.le), ("<", s.lt)) if v is not None]
        return s.description + (f" (valid: {', '.join(bounds)})" if bounds else "")

    def _getter(self, name: str):
        if name in self.input_names:
            i = self.input_names.index(name)
            return lambda: self._in[i]
        if name in self.output_names:
            i = self.output_names.index(name)
            return lambda: self._out[i]
        return lambda: self._values[name]

    def _param_setter(self, name: str):
        convert = _CONVERT[self._kinds[name]]

        def set_(value):
            if self._initialized:
                # Fixed parameters cannot change after initialisation (FMI 2.0 §2.2.7);
                # pythonfmu cannot return fmi2Error from a setter, so refuse loudly instead.
                self.log(f"{self._where()}: parameter {name} is fixed; set it before initialisation "
                         f"(value {value!r} ignored)", Fmi2Status.error)
                return
            self._values[name] = convert(value)
        return set_

    def _input_setter(self, name: str):
        i = self.input_names.index(name)

        def set_(value):
            self._in[i] = float(value)
        return set_

    def _output_setter(self, name: str):
        def set_(value):
            self.log(f"{self._where()}: {name} is an output and cannot be set (value {value!r} ignored)",
                     Fmi2Status.error)
        return set_

    def _where(self) -> str:
        return f"{type(self).__name__} FMU (instance {self.instance_name!r})"

    # -- model description: unit definitions ---------------------------------------------------
    def to_xml(self, model_options: dict[str, str] = dict()) -> Element:
        root = super().to_xml(model_options)
        units = sorted({v.unit for v in self.vars.values() if isinstance(v, UnitReal) and v.unit})
        if units:
            defs = Element("UnitDefinitions")
            for u in units:
                node = SubElement(defs, "Unit", name=u)
                exps = base_unit_exponents(u)
                SubElement(node, "BaseUnit", {k: str(v) for k, v in exps.items()})
            # The FMI 2.0 schema orders UnitDefinitions right after the CoSimulation element.
            index = list(root).index(root.find("CoSimulation")) + 1
            root.insert(index, defs)
        # No output feeds through: outputs change only in do_step. Without an explicit empty
        # dependency list FMI 2.0 means "depends on every input", and a master sees the
        # controller-plant feedback as an algebraic loop.
        structure = root.find("ModelStructure")
        if structure is not None:
            for section in ("Outputs", "InitialUnknowns"):
                node = structure.find(section)
                if node is None:
                    continue
                for unknown in node.findall("Unknown"):
                    unknown.set("dependencies", "")
        return root

    # -- life cycle ----------------------------------------------------------------------------
    def _make_params(self):
        if self.params_class is None:
            return None
        return self.params_class(**{s.name: self._values[s.name] for s in self._specs})

    def _refresh_outputs(self) -> None:
        # Components return Python floats (or float subclasses such as numpy.float64).
        self._out = list(self.component_outputs(self._time))

    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        self._start_time = float(start_time)
        self._time = self._start_time

    def exit_initialization_mode(self):
        self._drop_fast_step()
        self._initialized = True
        self._time = self._start_time
        self._grid = None   # (origin, step) of the communication points, set by the first step
        self._snap = None
        try:
            self.component = self.make_component(self._make_params())
            self._refresh_outputs()
            self._failed = None
        except ImportError as e:  # found at instantiation but broken (e.g. a binary mismatch)
            self._fail(f"a module this FMU needs failed to import: {type(e).__name__}: {e} (Python "
                       f"{sys.executable or 'python'}); reinstall its resources/requirements.txt there")
        except Exception as e:  # noqa: BLE001 - see the module docstring: never raise into pythonfmu
            self._fail(f"bad parameter: {e}. Set it in range before initialisation")

    def _fail(self, problem: str) -> None:
        """Enter the failed state: every later step is refused with this message."""
        self._drop_fast_step()
        self._failed = problem
        self._out = [math.nan] * len(self.output_names)
        self.log(f"{self._where()}: {problem}", Fmi2Status.error)

    def step_outputs(self, t: float, h: float, inputs: list[float]) -> list[float]:
        """Advance from t to t + h and return the outputs at t + h as a new list. Default:
        ``advance`` then ``component_outputs``; blocks override it to save a call per step."""
        self.advance(t, h, inputs)
        return list(self.component_outputs(t + h))

    def do_step(self, current_time: float, step_size: float) -> bool:
        inputs = self._in
        # The usual case in one expression (a chained comparison is false for NaN); any
        # failure goes to _check_step, which says what is wrong.
        if (self._failed is None and self._initialized and 0.0 < step_size < _INF
                and -_INF < current_time < _INF and _isfinite(sum(inputs))):
            try:
                # Hosts keep time in their own ways: ecos adds the step to its time, libcosim
                # counts nanoseconds and passes (t + dt) - t as the step; both are a few ulps off
                # t0 + k h. Snapped to the grid of the first step (origin and size), the block
                # sees the same times and steps in every host, so its results do not depend on
                # how the host keeps time. Only within GRID_SNAP: a step of another size starts
                # a new grid, and a time off the grid is kept.
                snap = self._snap
                if snap is None or (step_size != snap[1] and abs(step_size - snap[1]) > snap[2]):
                    snap = self._new_grid(current_time, step_size)
                step_size = snap[1]
                if current_time == snap[4]:
                    # The grid point after the last step, as the host usually passes it (fmpy,
                    # our master): the general path below would give this very float.
                    current_time, n = snap[4], snap[3]
                else:
                    origin = snap[0]
                    n = round((current_time - origin) / step_size)
                    on_grid = origin + n * step_size
                    if abs(on_grid - current_time) <= snap[2]:
                        current_time = on_grid
                snap[3] = n = n + 1
                snap[4] = snap[0] + n * step_size
                self._out = self.step_outputs(current_time, step_size, inputs)
                self._time = current_time + step_size
            except Exception as e:  # noqa: BLE001 - never let an exception reach pythonfmu (fmi2Fatal)
                return self._step_failed(current_time, e)
            if self._fast is None:
                self._install_fast_step()
            return True
        problem = self._check_step(current_time, step_size, inputs)
        if problem is None:  # cannot happen: the test above and _check_step agree
            problem = "internal error: step refused without a reason"
        self.log(f"{self._where()}: {problem}", Fmi2Status.error)
        return False

    def _step_failed(self, t: float, e: Exception) -> bool:
        """Log the exception out of the step from ``t`` (the snapped time); False (fmi2Discard)."""
        self.log(f"{self._where()}: step from t = {t!r} s failed: {type(e).__name__}: {e}", Fmi2Status.error)
        return False

    def _install_fast_step(self) -> None:
        """After a step of the class's path: the per-instance ``do_step`` (:func:`fast_step`) in
        the instance's dict, where pythonfmu's method look-up finds it first. Not for a class with
        a ``do_step`` of its own (FMI 3.0's, which returns result objects), and not (yet) while an
        instance-level step is in front (a block's first-step path)."""
        general = type(self).do_step
        if getattr(general, "__wrapped__", general) is not ComponentSlave.do_step:
            self._fast = False
            return
        if "do_step" in self.__dict__:
            return
        marker = getattr(type(self), "_thread_states_marker", None) or _ALWAYS_KEPT
        self._fast = self.do_step = fast_step(self, general, marker)

    def _drop_fast_step(self) -> None:
        """Back to the class's path (until its next step): the grid, the component or the failed
        state is about to be set anew."""
        fast = self._fast
        if fast:
            if self.__dict__.get("do_step") is fast:
                del self.__dict__["do_step"]
            self._fast = None

    def _new_grid(self, origin: float, step_size: float) -> list:
        """Start the time grid of the communication points at ``origin`` with the step
        ``grid_step(step_size)``; returns do_step's working copy ``[origin, step, tolerance,
        n, origin + n * step]``: the snap tolerance GRID_SNAP * step, and the grid point (index
        n) the next step most likely starts from. That point is only a short cut: a time equal
        to it is the point the general snap (round to the nearest grid point) gives, for any
        grid of fewer than 2**50 steps since its origin."""
        step = grid_step(step_size)
        self._grid = (origin, step)
        self._snap = snap = [origin, step, GRID_SNAP * step, 0, origin + 0 * step]
        return snap

    def _check_step(self, t: float, h: float, inputs: Sequence[float]) -> str | None:
        if not self._initialized:
            return "do_step called before initialisation ended (call exitInitializationMode first)"
        if self._failed is not None:
            return f"cannot step: {self._failed}"
        if not (math.isfinite(h) and h > 0.0):
            return f"communication step size must be > 0 and finite, got step_size = {h!r} s"
        if not math.isfinite(t):
            return f"current communication point must be finite, got {t!r} s"
        # One C-level sum detects any NaN/inf (or an overflowing set of inputs) before the
        # per-input loop that names the culprit.
        if not math.isfinite(sum(inputs)):
            for n, v in zip(self.input_names, inputs):
                if not math.isfinite(v):
                    return f"input {n} must be finite, got {v!r} {self.input_units.get(n, '')}".rstrip()
        return None

    # -- FMU state -----------------------------------------------------------------------------
    def _get_fmu_state(self) -> dict:
        # pythonfmu keeps the returned object as the fmi2FMUstate; deep copies make it a
        # snapshot that later steps cannot mutate.
        return {
            "format": STATE_FORMAT,
            "model": type(self).__name__,
            "values": {**self._values, **dict(zip(self.input_names, self._in)),
                       **dict(zip(self.output_names, self._out))},
            "start_time": self._start_time,
            "time": self._time,
            "grid": self._grid,
            "initialized": self._initialized,
            "component": copy.deepcopy(self.component_state()) if self._initialized else None,
        }

    def _set_fmu_state(self, state: dict) -> None:
        try:
            self._restore(state)
        except Exception as e:  # noqa: BLE001 - never raise into pythonfmu
            self._fail(f"cannot restore the FMU state: {type(e).__name__}: {e}")

    def _restore(self, state: dict) -> None:
        self._drop_fast_step()
        if not isinstance(state, dict) or "error" in state:
            raise ValueError(state.get("error") if isinstance(state, dict) else "not a state")
        if state.get("format") != STATE_FORMAT or state.get("model") != type(self).__name__:
            raise ValueError(f"not a state of this FMU (format {state.get('format')!r}, "
                             f"model {state.get('model')!r})")
        try:
            params_before = self._make_params()
        except ValueError:  # the current values are bad (e.g. a failed initialisation)
            params_before = None
        values = dict(state["values"])
        self._in = [float(values.pop(n)) for n in self.input_names]
        self._out = [float(values.pop(n)) for n in self.output_names]
        self._values = values
        self._start_time = float(state["start_time"])
        self._time = float(state["time"])
        grid = state.get("grid")
        self._grid = (float(grid[0]), float(grid[1])) if grid is not None else None
        # No next point known after a restore: the first step snaps by the general rule.
        self._snap = (None if grid is None else
                      [self._grid[0], self._grid[1], GRID_SNAP * self._grid[1], 0, math.nan])
        self._initialized = bool(state["initialized"])
        self._failed = None
        if self._initialized:
            # Rebuild only when the parameters differ (e.g. a state restored after reset).
            params = self._make_params()
            if params != params_before or self.component is None:
                self.component = self.make_component(params)
            self.restore_component_state(copy.deepcopy(state["component"]))

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        return state_to_bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict:
        # A static method has no instance to log to: a bad byte string becomes a state that
        # _set_fmu_state reports.
        try:
            return state_from_bytes(state)
        except Exception as e:  # noqa: BLE001 - never raise into pythonfmu
            return {"error": f"cannot deserialise the FMU state: {type(e).__name__}: {e}"}

    # -- variable access: a wrong value reference or type must not raise either ----------------
    def _guarded_get(self, getter, vrs, fallback):
        try:
            return getter(vrs)
        except Exception as e:  # noqa: BLE001
            self.log(f"{self._where()}: cannot get value references {list(vrs)}: {e}", Fmi2Status.error)
            return [fallback] * len(vrs)

    def _guarded_set(self, setter, vrs, values):
        try:
            setter(vrs, values)
        except Exception as e:  # noqa: BLE001
            self.log(f"{self._where()}: cannot set value references {list(vrs)}: {e}", Fmi2Status.error)

    def get_real(self, vrs):
        # Called every step by the host. All outputs in declaration order: the output list
        # itself (pythonfmu only reads it, and do_step replaces rather than mutates it).
        if vrs == self._out_vrs:
            return self._out
        key = tuple(vrs)
        plan = self._get_plans.get(key)
        if plan is None:
            plan = self._get_plan(key)
        if plan is not None:
            return plan()
        # Parameters, unknown or non-Real references: pythonfmu's checked path, which logs.
        return self._guarded_get(super().get_real, vrs, math.nan)

    def _get_plan(self, vrs: tuple[int, ...]):
        """A reader for one set of value references of inputs and outputs, or None."""
        where = []
        for vr in vrs:
            if vr in self._out_index:
                where.append((True, self._out_index[vr]))
            elif vr in self._in_index:
                where.append((False, self._in_index[vr]))
            else:
                return None
        if all(is_out for is_out, _ in where):
            idx = [i for _, i in where]
            plan = lambda: [self._out[i] for i in idx]  # noqa: E731
        else:
            plan = lambda: [(self._out if is_out else self._in)[i] for is_out, i in where]  # noqa: E731
        if len(self._get_plans) < 64:  # a host asking for ever new sets must not grow memory
            self._get_plans[vrs] = plan
        return plan

    def get_integer(self, vrs):
        return self._guarded_get(super().get_integer, vrs, 0)

    def get_boolean(self, vrs):
        return self._guarded_get(super().get_boolean, vrs, False)

    def get_string(self, vrs):
        return self._guarded_get(super().get_string, vrs, "")

    def set_real(self, vrs, values):
        # pythonfmu hands over a new list of Python floats per call. All inputs in
        # declaration order: keep that list as the inputs (no copy).
        if vrs == self._in_vrs:
            self._in = values if type(values) is list else list(values)
            return
        index, inputs = self._in_index, self._in
        try:
            for vr, v in zip(vrs, values):
                inputs[index[vr]] = v
        except Exception:  # noqa: BLE001 - parameters, outputs, bad refs: the checked path logs
            self._guarded_set(super().set_real, vrs, values)

    def set_integer(self, vrs, values):
        self._guarded_set(super().set_integer, vrs, values)

    def set_boolean(self, vrs, values):
        self._guarded_set(super().set_boolean, vrs, values)

    def set_string(self, vrs, values):
        self._guarded_set(super().set_string, vrs, values)


class TimeFunctionSlave(ComponentSlave):
    """A block whose outputs are a function of time only: the component is built by the
    parameters' ``build()`` and called with the time (the trajectory, the disturbance)."""

    def make_component(self, params):
        return params.build()

    def component_outputs(self, t):
        return self.component(t)

    def step_outputs(self, t, h, inputs):
        return list(self.component(t + h))

    def fast_outputs(self):
        component = self.component
        return lambda t, h, inputs: list(component(t + h))


if BUNDLED and not (Path(__file__).parent / "fmi3_base.py").is_file():
    # Inside an FMU this module is imported before the slave module imports the components
    # (and with them numpy): a missing numpy gets the same one-line message, here at import
    # (pythonfmu 0.7.0 then returns NULL from fmi2Instantiate as well). Not in an FMI 3.0 FMU
    # (its package holds fmi3_base.py): pythonfmu3 0.3.4 crashes the host on an import error of
    # the slave script, whose generated code checks before it imports (fmus/build.py).
    check_requirements(__package__[len("wmrfmu_"):].rsplit("_", 1)[0], None, ComponentSlave.requires)
