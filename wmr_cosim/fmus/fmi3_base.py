"""The FMI 3.0 rendering of the slave classes: the same block as an FMI 3.0 co-simulation FMU (pythonfmu3).

An FMI 3.0 block is its FMI 2.0 slave class with :class:`Fmi3Block` in front and pythonfmu3's
``Fmi3Slave`` behind (:func:`fmi3_class`; the slave script ``fmus/build.py`` writes for
``--fmi-version 3`` spells out the same class statement, which pythonfmu3 looks for)::

    class WmrPlant(Fmi3Block, plant_fmu.WmrPlant, Fmi3Slave): ...

Everything a block is, is declared once, in the slave class and the component's parameter
dataclass: ``ComponentSlave`` registers the variables (names, causality, units, ranges, start
values, descriptions; ``RemotePlant`` its link diagnostics), and both FMI versions are rendered
from that one registration: pythonfmu's FMI 2.0 XML by ``ComponentSlave.to_xml``, the FMI 3.0 XML
here (:func:`model_description`). Every run-time method is the FMI 2.0 slave's own: ``do_step``
(grid-snapped time, refusals naming the variable), the requirement check at instantiation, the
FMU state with every hidden state (get/set/serialise), the errors that never reach pythonfmu3
(whose C++ layer, like pythonfmu 0.7.0's, releases the instance twice after an exception).
pythonfmu3 calls ``get_float64``/``set_float64`` where pythonfmu calls ``get_real``/``set_real``:
:class:`Fmi3Block` forwards them, so the per-call fast paths are the FMI 2.0 ones.

Types: ``Float64`` for every real; the integer parameters ``Int64``; the HIL link's counters
``UInt64`` (``RemotePlant.fmi3_types``); ``Boolean`` flags and ``String`` as they are. Units go into
FMI 3.0 ``UnitDefinitions`` (SI base-unit exponents), ranges into ``min``/``max``, outputs get an
empty ``dependencies`` (no output feeds through; without it FMI 3.0 means "every input").

What pythonfmu3 0.3.4 itself does not do, and what is done about it (docs/interop.md, "FMI 3.0"):
its ``fmi3EnterInitializationMode`` drops the start time (``setup_experiment`` is never called):
the first ``fmi3DoStep`` after initialisation takes its communication point as the start time
(:meth:`Fmi3Block._first_step`); its ``fmi3DoStep`` writes ``terminateSimulation`` only from a result object (``do_step`` returns
one) and never ``eventHandlingNeeded`` or ``earlyReturn``; its ``fmi3GetUInt64`` wants objects with a ``value`` (a plain int
leaves a Python error set in the host), so UInt64 values go out as ``ctypes.c_uint64``; it writes
Float64 start values with 16 significant digits, which do not round-trip: they are rewritten with
``repr``.
"""
from __future__ import annotations

import ctypes
import math
from xml.etree.ElementTree import Element

from pythonfmu import Fmi2Variability
from pythonfmu3 import Fmi3Slave
from pythonfmu3 import variables as v3
from pythonfmu3.enums import Fmi3Causality, Fmi3Initial, Fmi3Status, Fmi3Variability
from pythonfmu3.fmi3slave import Fmi3SlaveBase, Fmi3StepResult
from pythonfmu3.logmsg import LogMsg
from pythonfmu3.unit import Unit

from .base import UnitReal, _to_stderr, base_unit_exponents, check_requirements

#: pythonfmu3's model options (FMI 3.0 spells FMUState with a capital S) for our FMUs.
BUILD_OPTIONS3 = {
    "needsExecutionTool": True,
    "canHandleVariableCommunicationStepSize": True,
    "canBeInstantiatedOnlyOncePerProcess": False,
    "canGetAndSetFMUState": True,
    "canSerializeFMUState": True,
}

_V3 = {"Float64": v3.Float64, "Int64": v3.Int64, "UInt64": v3.UInt64, "Boolean": v3.Boolean,
       "String": v3.String}
#: the FMI 3.0 type of each pythonfmu (FMI 2.0) variable class; Integer: Int64 unless the block
#: says otherwise in ``fmi3_types``
_DEFAULT_TYPE = {"Real": "Float64", "Integer": "Int64", "Boolean": "Boolean", "String": "String"}


#: doStep's results: fmi3OK or fmi3Discard (the step refused, the message logged), never terminate
_STEP_OK = Fmi3StepResult(status=Fmi3Status.ok, terminateSimulation=False)
_STEP_DISCARD = Fmi3StepResult(status=Fmi3Status.discard, terminateSimulation=False)


def fmi3_type(cls, var) -> str:
    """The FMI 3.0 type of registered variable ``var`` of block class ``cls``."""
    base = next(k.__name__ for k in type(var).__mro__ if k.__name__ in _DEFAULT_TYPE)
    if base != "Integer":
        return _DEFAULT_TYPE[base]
    return getattr(cls, "fmi3_types", {}).get(var.name, "Int64")


class Fmi3Block:
    """In front of a ``ComponentSlave`` subclass: pythonfmu3's names for the FMI calls, its log
    messages, and the FMI 3.0 model description from the block's one registration."""

    # A block may set ``fmi3_types`` (FMI 3.0 integer type of an Integer variable by name; default
    # Int64) and ``rebuild_for_start_time`` (default True); not here, where they would hide the
    # block's own (this class comes first).
    log_categories = Fmi3SlaveBase.log_categories
    deploy_tool = "pythonfmu3"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)  # ComponentSlave: the requirement check first, then registration
        self.modelName = type(self).__name__
        # FMI 3.0 wants exactly one independent variable (FMI 2.0 none): the block's time, after
        # the block's variables (their value references are the FMI 2.0 ones).
        self.register_variable(_Independent("time", unit="s", variability=Fmi2Variability.continuous,
                                            description="simulation time", getter=lambda: self._time))
        self._types3 = {vr: fmi3_type(type(self), var) for vr, var in self.vars.items()}

    # -- log: pythonfmu3's message (with ``debug``, which its C++ layer reads) -------------------
    def log(self, msg: str, status=Fmi3Status.ok, category=None, debug: bool = False):
        status = Fmi3Status(int(status))
        if category is None:
            category = f"logStatus{status.name.capitalize()}"
            if category not in self.log_categories:
                category = "logAll"
        self.log_queue.append(LogMsg(status, category, msg, debug))

    # -- the FMI 3.0 calls onto the FMI 2.0 slave's --------------------------------------------
    def get_float64(self, vrs):
        return self.get_real(vrs)

    def set_float64(self, vrs, values):
        self.set_real(vrs, values)

    def _typed(self, vrs, wanted: str) -> bool:
        types = self._types3
        wrong = [vr for vr in vrs if types.get(vr) != wanted]
        if wrong:
            names = [self.vars[vr].name if vr in self.vars else f"#{vr}" for vr in wrong]
            self.log(f"{self._where()}: value references {wrong} ({', '.join(names)}) are not {wanted} "
                     f"variables", Fmi3Status.error)
        return not wrong

    def get_int64(self, vrs):
        return self.get_integer(vrs) if self._typed(vrs, "Int64") else [0] * len(vrs)

    def set_int64(self, vrs, values):
        if self._typed(vrs, "Int64"):
            self.set_integer(vrs, values)

    def get_uint64(self, vrs):
        # pythonfmu3 reads ``.value`` of each item (a plain int would leave an AttributeError set)
        values = self.get_integer(vrs) if self._typed(vrs, "UInt64") else [0] * len(vrs)
        return [ctypes.c_uint64(max(0, int(v))) for v in values]

    def set_uint64(self, vrs, values):
        if self._typed(vrs, "UInt64"):
            self.set_integer(vrs, list(values))

    def get_int32(self, vrs):
        self._typed(vrs, "Int32")  # there are none: logs the error
        return [0] * len(vrs)

    def set_int32(self, vrs, values):
        self._typed(vrs, "Int32")

    # -- doStep: a result that sets terminateSimulation -----------------------------------------
    def do_step(self, current_time, step_size):
        # pythonfmu3 0.3.4 writes fmi3DoStep's terminateSimulation only from a result that has the
        # attribute (and never eventHandlingNeeded or earlyReturn): a bool would leave whatever
        # the host's variable held, and a C host that does not preset it may see "terminate".
        return _STEP_OK if super().do_step(current_time, step_size) else _STEP_DISCARD

    # -- the start time: pythonfmu3 0.3.4 drops fmi3EnterInitializationMode's startTime ----------
    def exit_initialization_mode(self):
        super().exit_initialization_mode()
        # Only the first step after initialisation goes through _first_step: an instance attribute
        # in front of the one a block may have set (_DiscreteBlock's), removed by that step.
        self._step_after_init = self.__dict__.get("do_step")
        self.do_step = self._first_step

    def _first_step(self, current_time, step_size):
        self._drop_first_step()
        if (math.isfinite(current_time) and current_time != self._start_time and self._failed is None
                and getattr(self, "rebuild_for_start_time", True)):
            self._restart_at(float(current_time))
        return self.do_step(current_time, step_size)

    def _drop_first_step(self) -> None:
        if "_step_after_init" in self.__dict__:
            later = self.__dict__.pop("_step_after_init")
            self.__dict__.pop("do_step", None)
            if later is not None:
                self.do_step = later

    def _restore(self, state: dict) -> None:
        # A restored state brings its own start time and time: no start time to take from the step.
        self._drop_first_step()
        super()._restore(state)

    def _restart_at(self, t0: float) -> None:
        """Take ``t0`` as the start time (the host's first communication point): the component
        rebuilt as at the end of initialisation, the inputs kept."""
        self._start_time = self._time = t0
        try:
            self.component = self.make_component(self._make_params())
            self._refresh_outputs()
            start = getattr(self, "_set_initial_outputs", None)
            if start is not None:
                start()
        except Exception as e:  # noqa: BLE001 - never raise into pythonfmu3
            self._fail(f"cannot start at t = {t0!r} s: {type(e).__name__}: {e}")

    # -- model description ---------------------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] = dict()) -> Element:
        return model_description(self, model_options)


def unavailable_block(name: str, requires, error: BaseException | None = None):
    """A stand-in for block class ``name`` whose modules cannot be imported: instantiating it fails
    with the one-line message (missing requirements, else ``error``). pythonfmu3 0.3.4 crashes the
    host on an import error of the slave script (its uninitialised ``pClass_`` is released), but
    turns an exception at instantiation into a clean NULL from fmi3InstantiateCoSimulation."""

    class Unavailable:
        def __init__(self, **kwargs):
            instance = kwargs.get("instance_name")
            check_requirements(name, instance, requires, "pythonfmu3")  # prints and raises if missing
            message = (f"{name} FMU (instance {instance!r}): cannot instantiate: a module it needs failed "
                       f"to import: {type(error).__name__}: {error}; reinstall its resources/requirements.txt "
                       f"(pythonfmu3 deploy -f {name}.fmu)")
            _to_stderr(message)
            raise ImportError(message)

    Unavailable.__name__ = Unavailable.__qualname__ = name
    return Unavailable


def fmi3_class(block):
    """The FMI 3.0 class of FMI 2.0 slave class ``block`` (what the generated script defines)."""
    return type(block.__name__, (Fmi3Block, block, Fmi3Slave),
                {"__module__": block.__module__, "__doc__": block.__doc__})


class _Description(Fmi3Slave):
    """What pythonfmu3's ``to_xml`` renders: the block's variables as pythonfmu3 variables."""

    def do_step(self, current_time, step_size):  # never called: a description only
        return False


class _Independent(UnitReal):
    """The independent variable (pythonfmu's FMI 2.0 causalities have none; FMI 3.0 needs one)."""


def _variable3(slave, var):
    kind = slave._types3[var.value_reference]
    causality = Fmi3Causality.independent if isinstance(var, _Independent) else Fmi3Causality[var.causality.name]
    kwargs = dict(causality=causality,
                  variability=Fmi3Variability[var.variability.name], description=var.description,
                  getter=var.getter, setter=var.setter)
    if var.initial is not None:
        kwargs["initial"] = Fmi3Initial[var.initial.name]
    if kind == "Float64" and getattr(var, "unit", ""):
        kwargs["unit"] = var.unit
    return _V3[kind](var.name, **kwargs)


def model_description(slave, model_options) -> Element:
    """The FMI 3.0 modelDescription of ``slave`` (an :class:`Fmi3Block` instance), rendered by
    pythonfmu3 from the block's registered variables, with what pythonfmu3 does not write."""
    desc = _Description(instance_name=slave.instance_name)
    for attr in ("description", "author", "license", "version", "copyright", "default_experiment"):
        # the class's first, as pythonfmu does (its __init__ sets every one to None)
        setattr(desc, attr, getattr(type(slave), attr, getattr(slave, attr, None)))
    desc.modelName, desc.guid = slave.modelName, slave.guid
    desc.log_categories = slave.log_categories
    registered = list(slave.vars.values())
    for var in registered:
        desc.register_variable(_variable3(slave, var))
    units = sorted({v.unit for v in registered if isinstance(v, UnitReal) and v.unit})
    desc.register_units([Unit(u, **base_unit_exponents(u)) for u in units])
    root = desc.to_xml(model_options)
    elements = list(root.find("ModelVariables"))
    for var, node in zip(registered, elements):
        if node.tag == "Float64" and node.get("start") is not None:
            node.set("start", repr(float(var.getter())))   # exact: pythonfmu3 writes 16 digits
        for attr, bound in (("min", getattr(var, "low", None)), ("max", getattr(var, "high", None))):
            if bound is not None:
                node.set(attr, repr(float(bound)) if node.tag == "Float64" else str(int(bound)))
    # No output feeds through (outputs change only in doStep; see ComponentSlave.to_xml).
    for output in root.find("ModelStructure").findall("Output"):
        output.set("dependencies", "")
    return root
