"""SSP 1.0/2.0 export and import of a co-simulation system, independent of the master engine.

The system is a plain, engine-neutral dict::

    {
        "instances": {name: {"fmu": path, "parameters": {var: value}}},
        "connections": [("a.out", "b.in"), ...],
        "start": float, "stop": float, "step": float,
    }

An instance may also carry ``"decimation": n`` (it steps every ``n`` base steps); it is
written as the OSP ``osp:StepSizeHint`` annotation (``n * step`` seconds).

Export
======

The archive (``.ssp``) is a zip holding ``SystemStructure.ssd`` and the FMUs under
``resources/``. The SSD uses the literal prefixes ``ssd:``, ``ssc:``, ``ssv:`` and
``osp:`` because both libcosim (boost::property_tree) and ecos (pugixml) match element
names textually, prefix included. What each host needs, found by reading their parsers
and by running them (see ``docs/interop.md``):

* root ``ssd:SystemStructureDescription`` with ``name`` and ``version="1.0"`` (ecos
  rejects any other version; libcosim requires both attributes);
* a ``ssd:Connector`` (with a ``ssc:Real``/``ssc:Integer``/... type child) for every
  variable used in a connection: both hosts reject connections to undeclared connectors.
  We declare every input, output and parameter of each FMU, except Enumeration variables,
  declared (as ``ssc:Enumeration name="<type>"`` with the type in ``ssd:Enumerations``)
  only where connected: libcosim cannot parse Enumeration connectors at all;
* parameter values inline, ``ssd:ParameterBindings/ssd:ParameterBinding/
  ssd:ParameterValues/ssv:ParameterSet/ssv:Parameters/ssv:Parameter/ssv:Real@value``.
  libcosim applies the first parameter set of each component by default; ecos applies a
  set only when its name is passed to ``init`` (we always name it ``initialValues``);
* the step size: SSP 1.0 has no field for it. libcosim reads
  ``ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation[@type="com.opensimulationplatform"]
  /osp:Algorithm/osp:FixedStepAlgorithm@baseStepSize``; ecos takes it as an API argument.

Instance names are written decoded (see :func:`ssp_name`), so a component imported as
``gain_x2d_1`` is exported as ``gain-1`` again. An instance of the built-in
``SspLinearTransformation`` FMU that the importer inserted for a connection (see below) is
folded back into that connection's ``ssc:LinearTransformation`` (with
``suppressUnitConversion="true"``: the factor already holds any unit conversion).

Import
======

:func:`import_ssp` reads what other tools write (OMSimulator, libcosim, our own export) and
refuses, with one line naming the archive, the element and the SSP feature, whatever it
cannot honour; nothing is dropped silently. What it does, feature by feature:

* **step size**: the ``step`` argument (``import-ssp --step``), else libcosim's
  ``osp:FixedStepAlgorithm@baseStepSize``, else OMSimulator's
  ``oms:FixedStepMaster@stepSize`` in the root system's ``org.openmodelica`` annotation
  (with or without the ``oms:Annotations`` wrapper), else ``default_step``; otherwise, or
  for OMSimulator's variable-step master, an error that names ``--step``;
* **start/stop**: ``ssd:DefaultExperiment`` ``startTime`` (default 0) and ``stopTime``;
  ``stop_time`` (``--stop-time``) wins; without either, :data:`DEFAULT_STOP_TIME` (a note
  says so). ``stop - start`` must be a whole number of steps;
* **parameter bindings** on components and systems, inline (``ssd:ParameterValues``) or
  in ``.ssv`` files, with ``prefix``, hierarchical names (``inst.var``, ``sub.inst.var``,
  system connectors), ``ssv`` units converted to the target's unit, SSP's precedence
  (later bindings over earlier ones, higher levels over lower ones), and every binding
  applied, not only the first. A name that matches nothing is an error (SSP would ignore
  it: a misspelt name must not go unnoticed);
* **parameter mappings** (``ssd:ParameterMapping``, inline or ``.ssm``): renames (one source
  to several targets), ``ssc:LinearTransformation``, ``ssc:BooleanMappingTransformation``,
  ``ssc:IntegerMappingTransformation``, ``ssc:EnumerationMappingTransformation``;
* **connections**: ``ssc:LinearTransformation`` and unit conversion (``ssd:Units`` or the
  FMUs' ``UnitDefinitions``; conversion before the transformation, none with
  ``suppressUnitConversion``). The master's connections carry no gain, so a Real connection
  whose composed transformation is not the identity (or whose FMU units differ) becomes
  ``a.y -> lt.u``, ``lt.y -> b.u`` through an instance of the built-in
  ``SspLinearTransformation`` FMU (``y = factor * u + offset``, direct feedthrough, built
  once with pythonfmu into ``OUT/ssp_transforms/``), declared just before its consumer so
  that the Gauss-Seidel order passes the value on in the same step (with ``jacobi`` it adds
  a step of delay). Integer, Boolean and Enumeration connections between variables of the
  same type (Enumerations: the same items) are kept; a transformation on them is refused;
* **nested systems** (``ssd:System`` elements and components of type
  ``application/x-ssp-definition``) are flattened: a component ``gain`` in system ``sub``
  becomes instance ``sub__gain``; connections through systems' connectors (empty or missing
  ``startElement``/``endElement``) are followed to the FMU variables at both ends, their
  transformations composed; values bound to system connectors flow along parameter
  connections to the FMU parameters;
* **names** that are not identifiers are mapped to identifiers by :func:`safe_name`
  (``gain-1`` -> ``gain_x2d_1``), reversibly;
* **sources** are relative URIs, percent-decoded (``my%20model.fmu``), resolved against the
  SSD holding them;
* **refused**, each with its own message: SSD versions other than 1.x/2.x (drafts),
  component types other than FMUs and SSDs (``application/x-ssp-package``, anything else),
  ``implementation="ModelExchange"``, FMUs other than FMI 2.0 or without co-simulation,
  connectors whose kind, type or unit differ from the FMU variable's, components without
  ``source``, absolute or fragment URIs,
  signal dictionaries, array connectors and ``startIndices``/``endIndices``, clocks, binary
  values, connector kinds other than input/output/parameter/calculatedParameter, parameter
  connections from a ``calculatedParameter``, mapping transformations on connections,
  inputs fed twice, type mismatches, units without a definition or of other dimensions,
  ``sourceBase="component"``, unknown binding/mapping types, values for outputs or
  constants, an archive without any FMU component, flattened names that collide,
  OMSimulator's TLM systems and connections (``oms:TlmMaster``, ``oms:Connection`` with a
  delay or impedance), and any element that SSP does not define. Other annotations of
  other tools are ignored, as SSP asks.

Start values that cannot take effect are reported as notes (``notes=``; the CLI prints
them): a value for an input that a connection feeds, a value for a system connector that
reaches no FMU variable.

Only the standard library is used, plus pythonfmu (a dependency of the project) to build
the ``SspLinearTransformation`` FMU when an archive needs it.
"""

from __future__ import annotations

import math
import os
import posixpath
import re
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

__all__ = ["SspError", "export_ssp", "import_ssp", "read_model_variables", "safe_name",
           "ssp_name", "PARAMETER_SET_NAME", "DEFAULT_STOP_TIME", "LINEAR_TRANSFORMATION_FMU"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
#: Namespaces only read (never written, so not registered as prefixes).
NS_READ = {
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
}
OSP_ANNOTATION_TYPE = "com.opensimulationplatform"
OMS_ANNOTATION_TYPE = "org.openmodelica"
PARAMETER_SET_NAME = "initialValues"
SSD_NAME = "SystemStructure.ssd"
#: Stop time [s] of an archive whose DefaultExperiment has no stopTime (FMI's default too).
DEFAULT_STOP_TIME = 1.0
#: Model name of the built-in FMU that carries a connection's linear transformation.
LINEAR_TRANSFORMATION_FMU = "SspLinearTransformation"
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
_KINDS = {"input": "input", "output": "output", "parameter": "parameter",
          "calculatedParameter": "calculatedParameter"}
FMU_TYPE = "application/x-fmu-sharedlibrary"
SSD_TYPE = "application/x-ssp-definition"
SSP_TYPE = "application/x-ssp-package"
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
PARAMETER_MAPPING_TYPE = "application/x-ssp-parameter-mapping"

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


class SspError(ValueError):
    """An invalid system or SSP archive; the message names the file, instance and variable."""


def _q(prefix: str, tag: str) -> str:
    return f"{{{(NS | NS_READ)[prefix]}}}{tag}"


# --------------------------------------------------------------------------- names

_ESCAPE = re.compile(r"_x([0-9a-f]+)_")
_UNDERSCORE_TO_ESCAPE = re.compile(r"_x[0-9a-f]")
#: Separator of the levels of a flattened nested system in an instance name.
HIERARCHY_SEPARATOR = "__"


def safe_name(name: str) -> str:
    """An identifier for an SSP element name, reversible with :func:`ssp_name`.

    Letters and digits of ASCII stay, and ``_`` too; any other character ``c`` (and a
    leading digit) becomes ``_x<hex code of c>_``, so ``gain-1`` -> ``gain_x2d_1``. An
    ``_`` that is followed by ``x`` and a lowercase hex digit is escaped as ``_x5f_`` so the
    escapes stay unambiguous. A name that is an identifier without such a sequence is
    returned unchanged.
    """
    out = []
    for i, ch in enumerate(name):
        if ch.isascii() and ch.isalnum() and not (i == 0 and ch.isdigit()):
            out.append(ch)
        elif ch == "_" and not _UNDERSCORE_TO_ESCAPE.match(name, i):
            out.append(ch)
        else:
            out.append(f"_x{ord(ch):x}_")
    return "".join(out)


def ssp_name(name: str) -> str:
    """The SSP element name of an instance name: the inverse of :func:`safe_name`."""

    def sub(m: re.Match) -> str:
        code = int(m.group(1), 16)
        return chr(code) if code <= sys.maxunicode else m.group(0)

    return _ESCAPE.sub(sub, name)


# --------------------------------------------------------------------------- FMU metadata

def read_model_variables(fmu_path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """Read the scalar variables of an FMI 2.0 FMU.

    Returns
    -------
    dict
        ``{name: {"causality": ..., "variability": ..., "type": "Real"|..., "start": str|None,
        "unit": str|None, "declaredType": str|None}}`` in modelDescription order (``unit`` is
        the variable's own or its declared type's).

    Raises
    ------
    SspError
        If the file is missing, not a zip, or has no modelDescription.xml.
    """
    return _fmu_description(Path(fmu_path))["variables"]


def _fmu_description(fmu_path: Path) -> dict[str, Any]:
    """Variables, unit definitions, enumeration types and kinds of an FMI 2.0 FMU."""
    if not fmu_path.is_file():
        raise SspError(f"{fmu_path}: FMU file not found; build the FMUs first or fix the path")
    try:
        with zipfile.ZipFile(fmu_path) as z:
            xml = z.read("modelDescription.xml")
    except (zipfile.BadZipFile, KeyError) as exc:
        raise SspError(f"{fmu_path}: not an FMU (no modelDescription.xml in a zip): {exc}") from exc
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise SspError(f"{fmu_path}: malformed modelDescription.xml ({exc})") from exc
    type_units: dict[str, str | None] = {}
    enums: dict[str, dict[str, int]] = {}
    for st in root.iter("SimpleType"):
        for c in st:
            if c.tag == "Real":
                type_units[st.get("name")] = c.get("unit")
            elif c.tag == "Enumeration":
                enums[st.get("name")] = {it.get("name"): int(it.get("value"))
                                         for it in c.iter("Item")}
    units: dict[str, tuple] = {}
    for u in root.iter("Unit"):
        bu = u.find("BaseUnit")
        units[u.get("name")] = _base_unit(bu)
    out: dict[str, dict[str, str]] = {}
    for sv in root.iter("ScalarVariable"):
        typ = next((c for c in sv if c.tag in _TYPES), None)
        declared = typ.get("declaredType") if typ is not None else None
        unit = typ.get("unit") if typ is not None else None
        if unit is None and declared is not None:
            unit = type_units.get(declared)
        out[sv.get("name")] = {
            "causality": sv.get("causality", "local"),
            "variability": sv.get("variability", "continuous"),
            "type": typ.tag if typ is not None else "Real",
            "start": typ.get("start") if typ is not None else None,
            "unit": unit,
            "declaredType": declared,
        }
    return {"variables": out, "units": units, "enums": enums,
            "model_name": root.get("modelName"), "description": root.get("description") or "",
            "fmi_version": root.get("fmiVersion"),
            "cs": root.find("CoSimulation") is not None,
            "me": root.find("ModelExchange") is not None}


def _base_unit(bu: ET.Element | None) -> tuple:
    """(exponents kg m s A K mol cd rad, factor, offset) of an FMI or SSP BaseUnit."""
    if bu is None:
        return ((0,) * 8, 1.0, 0.0)
    exps = tuple(int(bu.get(k, 0)) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"))
    return (exps, float(bu.get("factor", 1.0)), float(bu.get("offset", 0.0)))


# --------------------------------------------------------------------------- the built-in transformation FMU

_LT_MODULE = "wmr_ssp_linear_transformation"
_LT_MARKER = "wmr-cosim: the ssc:LinearTransformation of an SSP connection"
_LT_SCRIPT = f'''"""Built-in FMU of wmr-cosim's SSP import: y = factor * u + offset.

It carries an ssc:LinearTransformation (and any unit conversion) of a connection, because the
master's connections have no gain. Generated by wmr_cosim.master.ssp; export-ssp folds it back
into the connection.
"""
# pythonfmu 0.7.0 re-executes this file at every fmi2Instantiate and releases a reference to
# the module globals it never owned; add it back (see wmr_cosim/fmus/build.py).
import ctypes as _ctypes  # noqa: E402

_ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real  # noqa: E402


class {LINEAR_TRANSFORMATION_FMU}(Fmi2Slave):
    author = "wmr-cosim"
    description = "{_LT_MARKER}: y = factor * u + offset"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.factor = 1.0
        self.offset = 0.0
        self.u = 0.0
        self.register_variable(Real("factor", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description="factor [1]"))
        self.register_variable(Real("offset", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed,
                                    description="offset, in the unit of y"))
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="input"))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                    description="factor * u + offset",
                                    getter=lambda: self.factor * self.u + self.offset))

    def do_step(self, current_time, step_size):
        return True
'''


def linear_transformation_fmu(out_dir: str | os.PathLike) -> Path:
    """The ``SspLinearTransformation`` FMU in ``out_dir``, built with pythonfmu if missing or
    stale (about a second; pythonfmu runs in a subprocess so its import of the slave script
    stays out of this interpreter)."""
    out_dir = Path(out_dir)
    fmu = out_dir / f"{LINEAR_TRANSFORMATION_FMU}.fmu"
    member = f"resources/{_LT_MODULE}.py"
    if fmu.is_file():
        try:
            with zipfile.ZipFile(fmu) as z:
                if z.read(member).decode() == _LT_SCRIPT:
                    return fmu
        except (zipfile.BadZipFile, KeyError, OSError):
            pass
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="wmr_ssp_lt_") as tmp:
        script = Path(tmp) / f"{_LT_MODULE}.py"
        script.write_text(_LT_SCRIPT)
        proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script),
                               "-d", tmp], capture_output=True, text=True, timeout=300)
        built = Path(tmp) / f"{LINEAR_TRANSFORMATION_FMU}.fmu"
        if proc.returncode != 0 or not built.is_file():
            detail = " ".join((proc.stderr or proc.stdout).split())[-300:]
            raise SspError(f"cannot build the {LINEAR_TRANSFORMATION_FMU} FMU that carries SSP "
                           f"linear transformations (python -m pythonfmu build failed: {detail})")
        shutil.copyfile(built, fmu)
    return fmu


def _is_linear_transformation(desc: dict) -> bool:
    """Whether an FMU (its :func:`_fmu_description`) is the built-in transformation FMU."""
    return desc["model_name"] == LINEAR_TRANSFORMATION_FMU and desc["description"].startswith(_LT_MARKER)


# --------------------------------------------------------------------------- export

def _split(ref: str, where: str) -> tuple[str, str]:
    if not isinstance(ref, str) or "." not in ref:
        raise SspError(f"{where}: {ref!r} is not of the form 'instance.variable'")
    inst, var = ref.split(".", 1)
    return inst, var


def _format_value(typ: str, value: Any, where: str) -> str:
    if typ == "Real":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SspError(f"{where}: Real parameter needs a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise SspError(f"{where}: Real parameter must be finite, got {value!r}")
        return repr(v)
    if typ in ("Integer", "Enumeration"):
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float)
                                                                      and value.is_integer())):
            raise SspError(f"{where}: {typ} parameter needs an integer, got {value!r}")
        return str(int(value))
    if typ == "Boolean":
        if not isinstance(value, bool):
            raise SspError(f"{where}: Boolean parameter needs true/false, got {value!r}")
        return "true" if value else "false"
    return str(value)


def export_ssp(system: dict, out_path: str | os.PathLike, *, name: str = "system") -> Path:
    """Write ``system`` as an SSP 1.0 archive.

    Parameters
    ----------
    system : dict
        The neutral system dict (see the module docstring). ``start`` defaults to 0.
    out_path : path-like
        The ``.ssp`` file to write (parent folders are created; an existing file is replaced).
    name : str
        The SSD's ``name`` and the ``ssd:System`` name.

    Returns
    -------
    pathlib.Path
        ``out_path``.

    Raises
    ------
    SspError
        On a missing FMU, an unknown instance or variable, a connection from a non-output
        or into a non-input, mismatched types, an input fed twice, or a bad value.
    """
    out_path = Path(out_path)
    instances = system.get("instances") or {}
    if not instances:
        raise SspError(f"{out_path}: the system has no instances")
    step = float(system["step"])
    start = float(system.get("start", 0.0))
    stop = system.get("stop")
    if not (math.isfinite(step) and step > 0):
        raise SspError(f"{out_path}: step must be a positive number, got {system['step']!r}")

    variables: dict[str, dict[str, dict[str, str]]] = {}
    fmus: dict[str, Path] = {}
    transformations: set[str] = set()
    enum_types: dict[str, dict] = {}
    for inst, spec in instances.items():
        if not inst or "." in inst or not isinstance(inst, str):
            raise SspError(f"{out_path}: instance name {inst!r} must be a non-empty string without '.'")
        fmus[inst] = Path(spec["fmu"]).resolve()
        desc = _fmu_description(fmus[inst])
        variables[inst] = desc["variables"]
        enum_types[inst] = desc["enums"]
        if _is_linear_transformation(desc):
            transformations.add(inst)

    def var_info(ref: str, where: str) -> tuple[str, str, dict[str, str]]:
        inst, var = _split(ref, where)
        if inst not in variables:
            raise SspError(f"{out_path}: {where}: unknown instance {inst!r} (instances: {sorted(variables)})")
        if var not in variables[inst]:
            raise SspError(f"{out_path}: {where}: instance {inst!r} ({instances[inst]['fmu']}) "
                           f"has no variable {var!r}")
        return inst, var, variables[inst][var]

    conns: list[tuple[str, str, str, str]] = []
    fed: dict[str, str] = {}
    for i, conn in enumerate(system.get("connections") or []):
        src, dst = conn
        where = f"connection {i} ({src} -> {dst})"
        a, av, ai = var_info(src, where)
        b, bv, bi = var_info(dst, where)
        if ai["causality"] != "output":
            raise SspError(f"{out_path}: {where}: {src} has causality {ai['causality']!r}; "
                           "a connection must start at an output")
        if bi["causality"] != "input":
            raise SspError(f"{out_path}: {where}: {dst} has causality {bi['causality']!r}; "
                           "a connection must end at an input")
        if ai["type"] != bi["type"]:
            raise SspError(f"{out_path}: {where}: type mismatch {ai['type']} -> {bi['type']}")
        if dst in fed:
            raise SspError(f"{out_path}: {where}: input {dst} is already fed by {fed[dst]}")
        fed[dst] = src
        conns.append((a, av, b, bv))

    # Instances of the built-in transformation FMU fed by one output become the
    # LinearTransformation of the connections they stand for.
    folded: dict[str, tuple[str, str, float, float]] = {}
    for inst in transformations:
        feeds = [c for c in conns if c[2] == inst]
        outs = [c for c in conns if c[0] == inst]
        if (len(feeds) == 1 and feeds[0][0] not in transformations and outs
                and all(c[1] == "y" for c in outs)):
            params = instances[inst].get("parameters") or {}
            folded[inst] = (feeds[0][0], feeds[0][1], float(params.get("factor", 1.0)),
                            float(params.get("offset", 0.0)))
    connections: list[tuple[str, str, str, str, tuple[float, float] | None]] = []
    for a, av, b, bv in conns:
        if b in folded:
            continue
        if a in folded:
            sa, sav, factor, offset = folded[a]
            connections.append((sa, sav, b, bv, (factor, offset)))
        else:
            connections.append((a, av, b, bv, None))

    resources: dict[str, Path] = {}  # resource name -> file
    sources: dict[str, str] = {}
    names: dict[str, str] = {}
    for inst in instances:
        if inst in folded:
            continue
        names[inst] = ssp_name(inst)
        fmu = fmus[inst]
        res = fmu.name
        if res in resources and resources[res] != fmu:
            res = f"{inst}_{fmu.name}"
        resources[res] = fmu
        sources[inst] = f"resources/{res}"
    if len(set(names.values())) != len(names):
        raise SspError(f"{out_path}: two instance names decode to the same SSP name")

    enum_connected = {(a, av) for a, av, _, _, _ in connections} | {(b, bv) for _, _, b, bv, _ in connections}
    enumerations: dict[str, dict[str, int]] = {}
    root = ET.Element(_q("ssd", "SystemStructureDescription"), {"name": name, "version": "1.0"})
    sysel = ET.SubElement(root, _q("ssd", "System"), {"name": name})
    elements = ET.SubElement(sysel, _q("ssd", "Elements"))
    for inst, spec in instances.items():
        if inst in folded:
            continue
        comp = ET.SubElement(elements, _q("ssd", "Component"), {
            "name": names[inst], "source": sources[inst], "type": FMU_TYPE})
        connectors = ET.SubElement(comp, _q("ssd", "Connectors"))
        for var, info in variables[inst].items():
            kind = _KINDS.get(info["causality"])
            if kind is None:
                continue
            if info["type"] == "Enumeration":
                # SSP wants the enumeration's name and definition; libcosim cannot parse
                # Enumeration connectors at all, so they are declared only where connected.
                if (inst, var) not in enum_connected:
                    continue
                etype = info["declaredType"]
                items = enum_types[inst].get(etype, {})
                if enumerations.setdefault(etype, items) != items:
                    raise SspError(f"{out_path}: instance {inst!r} variable {var!r}: two FMUs define "
                                   f"the enumeration {etype!r} with different items")
                c = ET.SubElement(connectors, _q("ssd", "Connector"), {"name": var, "kind": kind})
                ET.SubElement(c, _q("ssc", "Enumeration"), {"name": etype})
                continue
            c = ET.SubElement(connectors, _q("ssd", "Connector"), {"name": var, "kind": kind})
            ET.SubElement(c, _q("ssc", info["type"]))
        params = spec.get("parameters") or {}
        if params:
            bindings = ET.SubElement(comp, _q("ssd", "ParameterBindings"))
            binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
            values = ET.SubElement(binding, _q("ssd", "ParameterValues"))
            pset = ET.SubElement(values, _q("ssv", "ParameterSet"),
                                 {"version": "1.0", "name": PARAMETER_SET_NAME})
            plist = ET.SubElement(pset, _q("ssv", "Parameters"))
            for var, value in params.items():
                where = f"instance {inst!r} parameter {var!r}"
                if var not in variables[inst]:
                    raise SspError(f"{out_path}: {where}: {spec['fmu']} has no such variable")
                info = variables[inst][var]
                if info["causality"] not in ("parameter", "input"):
                    raise SspError(f"{out_path}: {where}: causality is {info['causality']!r}; only "
                                   "parameters and inputs can be given values")
                p = ET.SubElement(plist, _q("ssv", "Parameter"), {"name": var})
                typ = "Integer" if info["type"] == "Enumeration" else info["type"]
                ET.SubElement(p, _q("ssv", typ), {"value": _format_value(info["type"], value, where)})
        dec = spec.get("decimation")
        if dec is not None:
            if isinstance(dec, bool) or not isinstance(dec, int) or dec < 1:
                raise SspError(f"{out_path}: instance {inst!r}: decimation must be an integer >= 1")
            ann = ET.SubElement(comp, _q("ssd", "Annotations"))
            a = ET.SubElement(ann, _q("ssc", "Annotation"), {"type": OSP_ANNOTATION_TYPE})
            ET.SubElement(a, _q("osp", "StepSizeHint"), {"value": repr(dec * step)})
    if connections:
        cel = ET.SubElement(sysel, _q("ssd", "Connections"))
        for a, av, b, bv, lt in connections:
            attrs = {"startElement": names[a], "startConnector": av,
                     "endElement": names[b], "endConnector": bv}
            if lt is not None:
                attrs["suppressUnitConversion"] = "true"
            c = ET.SubElement(cel, _q("ssd", "Connection"), attrs)
            if lt is not None:
                ET.SubElement(c, _q("ssc", "LinearTransformation"),
                              {"factor": repr(lt[0]), "offset": repr(lt[1])})
    if enumerations:
        enums = ET.SubElement(root, _q("ssd", "Enumerations"))
        for etype, items in enumerations.items():
            e = ET.SubElement(enums, _q("ssc", "Enumeration"), {"name": etype})
            for item, value in items.items():
                ET.SubElement(e, _q("ssc", "Item"), {"name": item, "value": str(value)})
    exp_attrs = {"startTime": repr(start)}
    if stop is not None:
        exp_attrs["stopTime"] = repr(float(stop))
    exp = ET.SubElement(root, _q("ssd", "DefaultExperiment"), exp_attrs)
    ann = ET.SubElement(exp, _q("ssd", "Annotations"))
    a = ET.SubElement(ann, _q("ssc", "Annotation"), {"type": OSP_ANNOTATION_TYPE})
    alg = ET.SubElement(a, _q("osp", "Algorithm"))
    ET.SubElement(alg, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": repr(step)})

    ET.indent(root)
    xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr(SSD_NAME, xml)
        for res, fmu in resources.items():
            z.write(fmu, f"resources/{res}", compress_type=zipfile.ZIP_STORED)
    os.replace(tmp, out_path)
    return out_path


# --------------------------------------------------------------------------- import

_REAL = {"Real", "Float64", "Float32"}
_INTEGER = {"Integer", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"}
_SIGNAL_KINDS = ("input", "output")
_PARAMETER_KINDS = ("parameter", "calculatedParameter")
_PREFIX_OF = {uri: p for p, uri in (NS | NS_READ).items()}


def _ssp_type(local: str) -> str | None:
    """The FMI 2.0 type of an SSP 1.0/2.0 type element (Float64 -> Real, Int8 -> Integer)."""
    if local in _REAL:
        return "Real"
    if local in _INTEGER:
        return "Integer"
    if local in ("Boolean", "String", "Enumeration"):
        return local
    return None


def _split_tag(tag: str) -> tuple[str | None, str]:
    if tag.startswith("{"):
        uri, local = tag[1:].split("}", 1)
        return uri, local
    return None, tag


def _show(tag: str) -> str:
    """``ssd:Component`` for ``{ssd namespace}Component``."""
    uri, local = _split_tag(tag)
    if uri is None:
        return local
    prefix = _PREFIX_OF.get(uri)
    return f"{prefix}:{local}" if prefix else f"{{{uri}}}{local}"


def _is(el: ET.Element, prefix: str, *locals_: str) -> bool:
    uri, local = _split_tag(el.tag)
    return uri == (NS | NS_READ)[prefix] and local in locals_


def _local(el: ET.Element) -> str:
    return _split_tag(el.tag)[1]


def _bool_attr(text: str | None) -> bool:
    return (text or "").strip().lower() in ("true", "1")


def _float_attr(el: ET.Element, name: str, default: float | None, err) -> float | None:
    text = el.get(name)
    if text is None:
        return default
    try:
        v = float(text)
    except ValueError:
        raise err(f"{_show(el.tag)}@{name} = {text!r} is not a number") from None
    if not math.isfinite(v):
        raise err(f"{_show(el.tag)}@{name} = {text!r} is not finite")
    return v


@dataclass
class _Connector:
    name: str
    kind: str
    type: str | None
    unit: str | None
    where: str


@dataclass
class _Component:
    name: str
    path: tuple[str, ...]
    where: str
    member: str                   # the FMU inside the archive
    implementation: str
    connectors: dict[str, _Connector] = field(default_factory=dict)
    bindings: list = field(default_factory=list)    # (ssd:ParameterBinding, SSD member, where)
    hint: float | None = None     # osp:StepSizeHint [s]
    fmu: Path | None = None
    desc: dict | None = None
    decimation: int = 1

    @property
    def variables(self) -> dict:
        return self.desc["variables"]


@dataclass
class _System:
    name: str
    path: tuple[str, ...]
    where: str
    connectors: dict[str, _Connector] = field(default_factory=dict)
    elements: dict[str, Any] = field(default_factory=dict)
    bindings: list = field(default_factory=list)
    oms_step: float | None = None
    oms_variable: bool = False
    oms_solver: str | None = None


@dataclass
class _Node:
    """A connector (or a bound FMU variable) anywhere in the hierarchy."""
    key: tuple[str, ...]
    kind: str | None
    unit: str | None
    type: str | None
    comp: _Component | None = None   # set for an FMU variable
    system: _System | None = None    # set for a system's own connector
    where: str = ""


@dataclass
class _Edge:
    src: tuple[str, ...]
    dst: tuple[str, ...]
    linear: tuple[float, float] | None
    suppress: bool
    where: str


@dataclass
class _Value:
    type: str            # Real, Integer, Boolean, String, EnumName
    value: Any
    unit: str | None
    where: str


def _label(key: tuple[str, ...]) -> str:
    return ".".join(key)


class _Archive:
    """The files of an .ssp zip or of an unpacked folder, and where they are extracted to."""

    def __init__(self, ssp_path: Path, out_dir: Path):
        self.path, self.out_dir = ssp_path, out_dir
        self.zf = None
        if ssp_path.is_dir():
            if not (ssp_path / SSD_NAME).is_file():
                raise SspError(f"{ssp_path}: no {SSD_NAME} in this folder")
            return
        if not ssp_path.is_file():
            raise SspError(f"{ssp_path}: SSP file not found")
        try:
            self.zf = zipfile.ZipFile(ssp_path)
        except zipfile.BadZipFile as exc:
            raise SspError(f"{ssp_path}: not an SSP archive (not a zip)") from exc
        if SSD_NAME not in self.zf.namelist():
            self.zf.close()
            raise SspError(f"{ssp_path}: no {SSD_NAME} at the root of the archive")

    def close(self) -> None:
        if self.zf is not None:
            self.zf.close()

    def member(self, uri: str, base: str, err) -> str:
        """The archive member a relative URI names, seen from the file ``base``."""
        uri = uri.strip().replace("\\", "/")
        parts = urlsplit(uri)
        if parts.scheme or parts.netloc:
            raise err(f"source {uri!r} is an absolute URI; only relative sources inside the "
                      "archive are supported")
        if parts.fragment or parts.query:
            raise err(f"source {uri!r} has a fragment or query (a reference into another "
                      "document); only plain relative file sources are supported")
        path = unquote(parts.path)
        if not path:
            raise err("source is empty")
        if path.startswith("/"):
            raise err(f"source {uri!r} is an absolute path; only relative sources are supported")
        name = posixpath.normpath(posixpath.join(posixpath.dirname(base), path))
        if name == ".." or name.startswith("../"):
            raise err(f"source {uri!r} points outside the archive")
        return name

    def read(self, name: str, err) -> bytes:
        if self.zf is None:
            f = self.path / name
            if not f.is_file():
                raise err(f"{name!r} is not in the archive")
            return f.read_bytes()
        try:
            return self.zf.read(name)
        except KeyError:
            raise err(f"{name!r} is not in the archive") from None

    def extract(self, name: str, err) -> Path:
        dst = self.out_dir / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        if self.zf is None:
            src = self.path / name
            if not src.is_file():
                raise err(f"{name!r} is not in the archive")
            if src.resolve() != dst.resolve():
                shutil.copyfile(src, dst)
            return dst
        dst.write_bytes(self.read(name, err))
        return dst


_SYSTEM_CHILDREN = {"Connectors", "ElementGeometry", "ParameterBindings", "MetaData", "Signature",
                    "Elements", "Connections", "SignalDictionaries", "SystemGeometry",
                    "GraphicalElements", "Annotations"}
_COMPONENT_CHILDREN = {"Connectors", "ElementGeometry", "ParameterBindings", "MetaData",
                       "Signature", "Annotations"}
_ROOT_CHILDREN = {"System", "Enumerations", "Units", "DefaultExperiment", "MetaData", "Signature",
                  "Annotations"}
_TLM_ATTRIBUTES = ("delay", "alpha", "linearimpedance", "angularimpedance")
_TRANSFORMATIONS = ("LinearTransformation", "BooleanMappingTransformation",
                    "IntegerMappingTransformation", "EnumerationMappingTransformation")


class _Importer:
    def __init__(self, ssp_path: Path, archive: _Archive, parameter_set: str | None, notes: list):
        self.path, self.archive, self.parameter_set, self.notes = ssp_path, archive, parameter_set, notes
        self.ssd_units: dict[str, tuple] = {}
        self.fmu_units: dict[str, tuple] = {}
        self.components: list[_Component] = []
        self.systems: list[_System] = []
        self.nodes: dict[tuple, _Node] = {}
        self.edges: list[_Edge] = []
        self.incoming: dict[tuple, _Edge] = {}
        self.values: dict[tuple, _Value] = {}
        self.ssds_open: list[str] = []

    # -- errors ----------------------------------------------------------------------

    def err(self, where: str):
        def make(msg: str) -> SspError:
            return SspError(f"{self.path}: {where}: {msg}")
        return make

    def refuse(self, where: str, msg: str) -> SspError:
        return SspError(f"{self.path}: {where}: {msg}")

    def check_children(self, el: ET.Element, where: str, allowed: set, prefixes=("ssd",)) -> None:
        for c in el:
            uri, local = _split_tag(c.tag)
            if local in allowed and (uri in {(NS | NS_READ)[p] for p in prefixes}
                                     or local in ("MetaData", "Signature")):
                continue
            raise self.refuse(where, f"<{_show(c.tag)}> is not an element SSP defines here; "
                                     "it is not supported")

    # -- structure -------------------------------------------------------------------

    def parse_ssd(self, xml: bytes, member: str, where: str) -> ET.Element:
        try:
            root = ET.fromstring(xml)
        except ET.ParseError as exc:
            raise self.refuse(where, f"{member} is not valid XML: {exc}") from None
        if root.tag != _q("ssd", "SystemStructureDescription"):
            raise self.refuse(where, f"{member}: root element is <{_show(root.tag)}>, expected "
                                     "ssd:SystemStructureDescription (SSP 1.0/2.0 namespace)")
        version = root.get("version", "")
        if not version.startswith(("1.", "2.")):
            raise self.refuse(where, f"{member}: SSD version {version!r} is not SSP 1.x or 2.x "
                                     "(a draft format?); not supported")
        self.check_children(root, f"{member}: ssd:SystemStructureDescription", _ROOT_CHILDREN)
        units = root.find(_q("ssd", "Units"))
        if units is not None:
            for u in units:
                if _is(u, "ssc", "Unit"):
                    self.ssd_units.setdefault(u.get("name"), _base_unit(u.find(_q("ssc", "BaseUnit"))))
        return root

    def system(self, el: ET.Element, path: tuple, member: str, where: str,
               extra_bindings=()) -> _System:
        name = el.get("name")
        if not name:
            raise self.refuse(where, "an ssd:System has no name")
        where = f"{where}ssd:System '{name}'"
        self.check_children(el, where, _SYSTEM_CHILDREN)
        s = _System(name=name, path=path, where=where)
        self.systems.append(s)
        if el.find(_q("ssd", "SignalDictionaries")) is not None:
            raise self.refuse(where, "ssd:SignalDictionaries (signal dictionaries) are not supported")
        self.oms_annotation(el, s)
        for c in self.children(el, "Connectors", "Connector", where):
            conn = self.connector(c, where)
            if conn.name in s.connectors:
                raise self.refuse(where, f"connector {conn.name!r} is declared twice")
            s.connectors[conn.name] = conn
            self.add_node(path + (conn.name,), conn, system=s)
        for e in self.children(el, "Elements", None, where):
            ename = e.get("name")
            if not ename:
                raise self.refuse(where, f"a <{_show(e.tag)}> has no name")
            if ename in s.elements:
                raise self.refuse(where, f"two elements are named {ename!r}")
            if _is(e, "ssd", "System"):
                s.elements[ename] = self.system(e, path + (ename,), member, where + "/")
            elif _is(e, "ssd", "Component"):
                s.elements[ename] = self.component(e, path + (ename,), member, where)
            elif _is(e, "ssd", "SignalDictionaryReference"):
                raise self.refuse(f"{where}/ssd:SignalDictionaryReference '{ename}'",
                                  "signal dictionary references are not supported")
            else:
                raise self.refuse(where, f"<{_show(e.tag)}> is not an SSP element; not supported")
        for c in self.children(el, "Connections", "Connection", where):
            self.connection(c, s, where)
        for i, b in enumerate(self.children(el, "ParameterBindings", "ParameterBinding", where)):
            s.bindings.append((b, member, f"{where}/ssd:ParameterBinding {i + 1}"))
        s.bindings.extend(extra_bindings)
        return s

    def children(self, el: ET.Element, container: str, child: str | None, where: str) -> list:
        out = []
        for box in el.findall(_q("ssd", container)):
            for c in box:
                if child is not None and not _is(c, "ssd", child):
                    raise self.refuse(where, f"<{_show(c.tag)}> in ssd:{container} is not "
                                             "supported")
                out.append(c)
        return out

    def oms_annotation(self, el: ET.Element, s: _System) -> None:
        for ann in el.findall(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}"):
            if ann.get("type") != OMS_ANNOTATION_TYPE:
                continue
            err = self.err(f"{s.where}/ssc:Annotation[{OMS_ANNOTATION_TYPE}]")
            for x in ann.iter():
                local = _local(x)
                if local == "FixedStepMaster":
                    s.oms_step = _float_attr(x, "stepSize", None, err)
                elif local == "VariableStepMaster":
                    s.oms_variable = True
                elif local in ("VariableStepSolver", "FixedStepSolver"):
                    s.oms_solver = x.get("description") or local
                elif local == "TlmMaster":
                    raise self.refuse(s.where, "OMSimulator TLM systems (oms:TlmMaster) are not "
                                               "supported")
                elif local == "Connection" and any(x.get(a) is not None for a in _TLM_ATTRIBUTES):
                    raise self.refuse(s.where, "OMSimulator TLM connections (oms:Connection with "
                                               "delay/impedance) are not supported")

    def connector(self, el: ET.Element, where: str) -> _Connector:
        name, kind = el.get("name"), el.get("kind")
        if not name:
            raise self.refuse(where, "an ssd:Connector has no name")
        cwhere = f"{where}/ssd:Connector '{name}'"
        if kind not in _SIGNAL_KINDS + _PARAMETER_KINDS:
            raise self.refuse(cwhere, f"kind {kind!r} is not supported (only input, output, "
                                      "parameter and calculatedParameter connectors)")
        typ = unit = None
        for c in el:
            uri, local = _split_tag(c.tag)
            if uri == NS["ssc"] and _ssp_type(local):
                typ, unit = _ssp_type(local), c.get("unit")
            elif uri == NS["ssc"] and local in ("Binary", "Clock"):
                raise self.refuse(cwhere, f"ssc:{local} connectors are not supported")
            elif local == "Dimension":
                raise self.refuse(cwhere, "array connectors (Dimension) are not supported")
            elif uri == NS["ssd"] and local == "Clock":
                raise self.refuse(cwhere, "clocked connectors (ssd:Clock) are not supported")
            elif uri == NS["ssd"] and local in ("ConnectorGeometry", "Annotations"):
                pass
            else:
                raise self.refuse(cwhere, f"<{_show(c.tag)}> is not supported in a connector")
        return _Connector(name=name, kind=kind, type=typ, unit=unit, where=cwhere)

    def component(self, el: ET.Element, path: tuple, member: str, swhere: str):
        name = el.get("name")
        where = f"{swhere}/ssd:Component '{name}'"
        self.check_children(el, where, _COMPONENT_CHILDREN)
        ctype = el.get("type", FMU_TYPE)
        source = el.get("source")
        if source is None:
            raise self.refuse(where, "the component has no source (no implementation); "
                                     "nothing to simulate")
        err = self.err(where)
        bindings = [(b, member, f"{where}/ssd:ParameterBinding {i + 1}")
                    for i, b in enumerate(self.children(el, "ParameterBindings", "ParameterBinding", where))]
        connectors = [self.connector(c, where) for c in self.children(el, "Connectors", "Connector", where)]
        if ctype == SSD_TYPE:
            sub_member = self.archive.member(source, member, err)
            if sub_member in self.ssds_open:
                raise self.refuse(where, f"{sub_member} includes itself")
            self.ssds_open.append(sub_member)
            root = self.parse_ssd(self.archive.read(sub_member, err), sub_member, where)
            s = self.system(root.find(_q("ssd", "System")), path, sub_member, where + " -> ",
                            extra_bindings=bindings)
            self.ssds_open.pop()
            s.name = name
            for c in connectors:
                sc = s.connectors.get(c.name)
                if sc is None or sc.kind != c.kind:
                    raise self.refuse(c.where, f"the system in {sub_member} has no {c.kind} "
                                               f"connector {c.name!r}")
            return s
        if ctype == SSP_TYPE:
            raise self.refuse(where, f"components of type {SSP_TYPE} (a nested .ssp) are not "
                                     f"supported; unpack it and reference its SSD ({SSD_TYPE})")
        if ctype != FMU_TYPE:
            raise self.refuse(where, f"component type {ctype!r} is not supported (only FMUs, "
                                     f"{FMU_TYPE}, and SSDs, {SSD_TYPE})")
        implementation = el.get("implementation", "any")
        if implementation not in ("any", "CoSimulation"):
            raise self.refuse(where, f"implementation={implementation!r} is not supported; "
                                     "wmr-cosim runs FMUs as co-simulation FMUs")
        comp = _Component(name=name, path=path, where=where,
                          member=self.archive.member(source, member, err),
                          implementation=implementation, bindings=bindings)
        for c in connectors:
            if c.name in comp.connectors:
                raise self.refuse(where, f"connector {c.name!r} is declared twice")
            comp.connectors[c.name] = c
        for ann in el.findall(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}"):
            if ann.get("type") == OSP_ANNOTATION_TYPE:
                hint = ann.find(_q("osp", "StepSizeHint"))
                if hint is not None:
                    comp.hint = _float_attr(hint, "value", None, err)
        self.components.append(comp)
        return comp

    def add_node(self, key: tuple, conn: _Connector, *, comp=None, system=None) -> _Node:
        node = _Node(key=key, kind=conn.kind, unit=conn.unit, type=conn.type, comp=comp,
                     system=system, where=conn.where)
        self.nodes[key] = node
        return node

    def connection(self, el: ET.Element, s: _System, swhere: str) -> None:
        a, av = el.get("startElement") or None, el.get("startConnector")
        b, bv = el.get("endElement") or None, el.get("endConnector")
        label = f"{a + '.' if a else ''}{av} -> {b + '.' if b else ''}{bv}"
        where = f"{swhere}/ssd:Connection {label}"
        if not av or not bv:
            raise self.refuse(where, "startConnector and endConnector are required")
        for attr in ("startIndices", "endIndices"):
            if el.get(attr) is not None:
                raise self.refuse(where, f"{attr} (connections of array elements) is not supported")
        linear = None
        for c in el:
            uri, local = _split_tag(c.tag)
            if uri == NS["ssc"] and local == "LinearTransformation":
                err = self.err(where)
                linear = (_float_attr(c, "factor", 1.0, err), _float_attr(c, "offset", 0.0, err))
            elif uri == NS["ssc"] and local in _TRANSFORMATIONS:
                raise self.refuse(where, f"ssc:{local} on a connection is not supported (the "
                                         "master passes Integer, Boolean and Enumeration values "
                                         "unchanged)")
            elif uri == NS["ssd"] and local in ("ConnectionGeometry", "Annotations"):
                pass
            else:
                raise self.refuse(where, f"<{_show(c.tag)}> is not supported in a connection")
        ends = []
        for elem, conn in ((a, av), (b, bv)):
            if elem is None:
                c = s.connectors.get(conn)
                if c is None:
                    raise self.refuse(where, f"system {s.name!r} has no connector {conn!r} (an "
                                             "empty or missing start/endElement names a connector "
                                             "of the system itself)")
                role = "source" if c.kind in ("input", "parameter") else "sink"
                key = s.path + (conn,)
            else:
                e = s.elements.get(elem)
                if e is None:
                    raise self.refuse(where, f"system {s.name!r} has no element {elem!r}")
                c = e.connectors.get(conn)
                if c is None:
                    what = "component" if isinstance(e, _Component) else "system"
                    raise self.refuse(where, f"{what} {elem!r} declares no connector {conn!r}")
                role = "source" if c.kind in ("output", "calculatedParameter") else "sink"
                key = e.path + (conn,)
                if isinstance(e, _Component) and key not in self.nodes:
                    self.add_node(key, c, comp=e)
            ends.append((role, key, c))
        (r1, k1, c1), (r2, k2, c2) = ends
        if r1 == r2:
            raise self.refuse(where, f"both ends are {r1}s of values ({c1.kind} and {c2.kind}); "
                                     "a connection goes from an output (or a system's input) to "
                                     "an input (or a system's output)")
        if (c1.kind in _SIGNAL_KINDS) != (c2.kind in _SIGNAL_KINDS):
            raise self.refuse(where, f"connects a {c1.kind} to a {c2.kind}; signals and "
                                     "parameters cannot be mixed")
        src, dst = (k1, k2) if r1 == "source" else (k2, k1)
        edge = _Edge(src=src, dst=dst, linear=linear,
                     suppress=_bool_attr(el.get("suppressUnitConversion")), where=where)
        if dst in self.incoming:
            raise self.refuse(where, f"{_label(dst)} is fed twice (also by "
                                     f"{self.incoming[dst].where.rsplit('/', 1)[-1]})")
        self.incoming[dst] = edge
        self.edges.append(edge)

    # -- FMUs ------------------------------------------------------------------------

    def read_fmus(self) -> None:
        descs: dict[str, tuple[Path, dict]] = {}
        for comp in self.components:
            err = self.err(comp.where)
            if comp.member not in descs:
                fmu = self.archive.extract(comp.member, err)
                try:
                    desc = _fmu_description(fmu)
                except SspError as exc:
                    raise self.refuse(comp.where, f"{comp.member}: {exc}".replace(f"{fmu}: ", "")) from None
                descs[comp.member] = (fmu, desc)
                for u, d in desc["units"].items():
                    self.fmu_units.setdefault(u, d)
            comp.fmu, comp.desc = descs[comp.member]
            if comp.desc["fmi_version"] != "2.0":
                raise self.refuse(comp.where, f"{comp.member} is an FMI {comp.desc['fmi_version']} "
                                              "FMU; wmr-cosim runs FMI 2.0 co-simulation FMUs")
            if not comp.desc["cs"]:
                raise self.refuse(comp.where, f"{comp.member} has no co-simulation interface "
                                              "(Model Exchange only); wmr-cosim runs FMI 2.0 "
                                              "co-simulation FMUs")
            for c in comp.connectors.values():
                v = comp.variables.get(c.name)
                if v is None:
                    raise self.refuse(c.where, f"{comp.member} has no variable {c.name!r}")
                if v["causality"] != c.kind:
                    raise self.refuse(c.where, f"kind {c.kind} but the FMU variable has causality "
                                               f"{v['causality']}")
                if c.type is not None and c.type != v["type"] and not (
                        c.type == "Integer" and v["type"] == "Enumeration"):
                    raise self.refuse(c.where, f"type {c.type} but the FMU variable is {v['type']}")
                if c.unit and v["unit"] and c.unit != v["unit"]:
                    raise self.refuse(c.where, f"unit {c.unit!r} but the FMU variable's unit is "
                                               f"{v['unit']!r}")
                node = self.nodes.get(comp.path + (c.name,))
                if node is not None:
                    node.type = v["type"]
                    node.unit = c.unit or v["unit"]

    def var_node(self, comp: _Component, var: str) -> _Node:
        key = comp.path + (var,)
        node = self.nodes.get(key)
        if node is None:
            v = comp.variables[var]
            node = _Node(key=key, kind=v["causality"], unit=v["unit"], type=v["type"], comp=comp,
                         where=f"{comp.where} variable {var!r}")
            self.nodes[key] = node
        return node

    # -- units -----------------------------------------------------------------------

    def unit_def(self, name: str, local: dict, where: str) -> tuple:
        for table in (local, self.ssd_units, self.fmu_units):
            if name in table:
                return table[name]
        raise self.refuse(where, f"unit {name!r} has no definition (ssd:Units, ssv:Units or the "
                                 "FMUs' UnitDefinitions); cannot convert")

    def conversion(self, a: str, b: str, where: str, local=None) -> tuple[float, float]:
        """(factor, offset) with value_b = factor * value_a + offset."""
        ea, fa, oa = self.unit_def(a, local or {}, where)
        eb, fb, ob = self.unit_def(b, local or {}, where)
        if ea != eb:
            raise self.refuse(where, f"units {a!r} and {b!r} are of different dimensions; "
                                     "cannot convert")
        return fa / fb, (oa - ob) / fb

    def compose(self, edges: list[_Edge], unit: str | None) -> tuple[float, float, str | None]:
        """The affine map of a chain of connections: unit conversion (unless suppressed), then
        each connection's linear transformation."""
        f, o = 1.0, 0.0
        for e in edges:
            dst_unit = self.nodes[e.dst].unit
            if not e.suppress and unit and dst_unit and unit != dst_unit:
                cf, co = self.conversion(unit, dst_unit, e.where)
                f, o = cf * f, cf * o + co
            if dst_unit:
                unit = dst_unit
            if e.linear is not None:
                lf, lo = e.linear
                f, o = lf * f, lf * o + lo
        return f, o, unit

    # -- parameter values ------------------------------------------------------------

    def apply_bindings(self, element) -> None:
        """Lower levels first, then this element's own bindings in order: later bindings and
        higher levels win (SSP's precedence)."""
        if isinstance(element, _System):
            for e in element.elements.values():
                self.apply_bindings(e)
        for b, member, where in element.bindings:
            self.binding(element, b, member, where)

    def binding(self, scope, el: ET.Element, member: str, where: str) -> None:
        self.check_children(el, where, {"ParameterValues", "ParameterMapping", "Annotations",
                                        "MetaData", "Signature"})
        err = self.err(where)
        btype = el.get("type", PARAMETER_SET_TYPE)
        if btype != PARAMETER_SET_TYPE:
            raise self.refuse(where, f"parameter source type {btype!r} is not supported (only "
                                     f"{PARAMETER_SET_TYPE})")
        if el.get("sourceBase", "SSD") != "SSD":
            raise self.refuse(where, f"sourceBase={el.get('sourceBase')!r} is not supported "
                                     "(sources relative to the SSD only)")
        source = el.get("source")
        inline = el.find(_q("ssd", "ParameterValues"))
        if source is not None and inline is not None:
            raise self.refuse(where, "has both a source and inline ParameterValues")
        if source is not None:
            set_member = self.archive.member(source, member, err)
            where = f"{where} ({set_member})"
            pset = self.parse_xml(self.archive.read(set_member, err), set_member, where)
            if not _is(pset, "ssv", "ParameterSet"):
                raise self.refuse(where, f"{set_member} is not an ssv:ParameterSet")
        elif inline is not None:
            sets = list(inline)
            if not sets:
                return
            if len(sets) != 1 or not _is(sets[0], "ssv", "ParameterSet"):
                raise self.refuse(where, "ssd:ParameterValues must hold one ssv:ParameterSet")
            pset = sets[0]
        else:
            return
        if self.parameter_set is not None and pset.get("name") != self.parameter_set:
            return
        mapping = self.mapping(el.find(_q("ssd", "ParameterMapping")), member, where)
        prefix = el.get("prefix", "")
        params, local_units = self.parameter_set_values(pset, where)
        for pname, value in params:
            name = prefix + pname
            entries = mapping.get(name, mapping.get(pname)) if mapping else None
            for target, transform, suppress, mwhere in entries or [(name, None, False, where)]:
                key = self.resolve(scope, target)
                if key is None:
                    raise self.refuse(mwhere, f"parameter {target!r} matches no connector or "
                                              f"variable of {self.describe(scope)}")
                self.values[key] = self.bound_value(value, self.nodes[key], transform, suppress,
                                                    local_units, f"{mwhere}, parameter {target!r}")

    def describe(self, scope) -> str:
        kind = "system" if isinstance(scope, _System) else "component"
        return f"{kind} {scope.name!r}"

    def parse_xml(self, data: bytes, member: str, where: str) -> ET.Element:
        try:
            return ET.fromstring(data)
        except ET.ParseError as exc:
            raise self.refuse(where, f"{member} is not valid XML: {exc}") from None

    def mapping(self, el: ET.Element | None, member: str, where: str) -> dict:
        if el is None:
            return {}
        err = self.err(where)
        mtype = el.get("type", PARAMETER_MAPPING_TYPE)
        if mtype != PARAMETER_MAPPING_TYPE:
            raise self.refuse(where, f"parameter mapping type {mtype!r} is not supported")
        if el.get("sourceBase", "SSD") != "SSD":
            raise self.refuse(where, f"ssd:ParameterMapping sourceBase={el.get('sourceBase')!r} "
                                     "is not supported")
        source = el.get("source")
        if source is not None:
            mmember = self.archive.member(source, member, err)
            where = f"{where} mapping {mmember}"
            root = self.parse_xml(self.archive.read(mmember, err), mmember, where)
        else:
            inner = [c for c in el if not _local(c) in ("MetaData", "Signature")]
            if not inner:
                return {}
            if len(inner) != 1:
                raise self.refuse(where, "ssd:ParameterMapping must hold one ssm:ParameterMapping")
            root = inner[0]
            where = f"{where} inline mapping"
        if not _is(root, "ssm", "ParameterMapping"):
            raise self.refuse(where, f"<{_show(root.tag)}> is not an ssm:ParameterMapping")
        out: dict[str, list] = {}
        for entry in root:
            if _local(entry) in ("Annotations", "MetaData", "Signature"):
                continue
            if not _is(entry, "ssm", "MappingEntry"):
                raise self.refuse(where, f"<{_show(entry.tag)}> is not supported in a mapping")
            src, dst = entry.get("source"), entry.get("target")
            ewhere = f"{where}, ssm:MappingEntry {src} -> {dst}"
            if not src or not dst:
                raise self.refuse(ewhere, "a mapping entry needs source and target")
            transform = None
            for c in entry:
                uri, local = _split_tag(c.tag)
                if uri == NS["ssc"] and local in _TRANSFORMATIONS:
                    transform = self.transformation(c, ewhere)
                elif local != "Annotations":
                    raise self.refuse(ewhere, f"<{_show(c.tag)}> is not supported in a mapping entry")
            out.setdefault(src, []).append((dst, transform, _bool_attr(entry.get("suppressUnitConversion")),
                                            ewhere))
        return out

    def transformation(self, el: ET.Element, where: str) -> tuple:
        local = _local(el)
        err = self.err(where)
        if local == "LinearTransformation":
            return ("linear", _float_attr(el, "factor", 1.0, err), _float_attr(el, "offset", 0.0, err))
        table = {}
        for e in el:
            if not _is(e, "ssc", "MapEntry"):
                raise self.refuse(where, f"<{_show(e.tag)}> in ssc:{local}")
            s, t = e.get("source"), e.get("target")
            if s is None or t is None:
                raise self.refuse(where, f"ssc:{local}: a MapEntry needs source and target")
            if local == "BooleanMappingTransformation":
                table[_bool_attr(s)] = _bool_attr(t)
            elif local == "IntegerMappingTransformation":
                try:
                    table[int(s)] = int(t)
                except ValueError:
                    raise self.refuse(where, f"ssc:{local}: MapEntry {s!r} -> {t!r} is not integer") from None
            else:
                table[s] = t
        return (local, table)

    def parameter_set_values(self, pset: ET.Element, where: str) -> tuple[list, dict]:
        for c in pset:
            if _local(c) not in ("Parameters", "Enumerations", "Units", "MetaData", "Signature",
                                 "Annotations"):
                raise self.refuse(where, f"<{_show(c.tag)}> is not supported in ssv:ParameterSet")
        local_units = {}
        units = pset.find(_q("ssv", "Units"))
        for u in (units if units is not None else []):
            if _is(u, "ssc", "Unit"):
                local_units[u.get("name")] = _base_unit(u.find(_q("ssc", "BaseUnit")))
        out = []
        params = pset.find(_q("ssv", "Parameters"))
        for p in (params if params is not None else []):
            if not _is(p, "ssv", "Parameter"):
                raise self.refuse(where, f"<{_show(p.tag)}> is not supported in ssv:Parameters")
            pname = p.get("name")
            pwhere = f"{where}, ssv:Parameter {pname!r}"
            typed = None
            for c in p:
                uri, local = _split_tag(c.tag)
                if local == "Dimension":
                    raise self.refuse(pwhere, "array parameters (Dimension) are not supported")
                if local == "Annotations":
                    continue
                if uri != NS["ssv"] or typed is not None:
                    raise self.refuse(pwhere, f"<{_show(c.tag)}> is not supported here")
                typed = c
            if not pname or typed is None:
                raise self.refuse(pwhere, "a parameter needs a name and one typed value")
            out.append((pname, self.typed_value(typed, pwhere)))
        return out, local_units

    def typed_value(self, el: ET.Element, where: str) -> _Value:
        local = _local(el)
        typ = _ssp_type(local)
        if typ is None:
            raise self.refuse(where, f"ssv:{local} values are not supported")
        values = [v.get("value") for v in el if _local(v) == "Value"]
        if el.get("value") is not None:
            values.append(el.get("value"))
        if typ in ("Real", "Integer", "Boolean") and len(values) == 1:
            values = values[0].split()
        if len(values) != 1:
            raise self.refuse(where, f"ssv:{local} needs exactly one value (arrays are not supported)")
        text = values[0]
        try:
            if typ == "Real":
                v = float(text)
                if not math.isfinite(v):
                    raise ValueError(text)
                return _Value("Real", v, el.get("unit"), where)
            if typ == "Integer":
                return _Value("Integer", int(text), None, where)
            if typ == "Boolean":
                if text.strip().lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                return _Value("Boolean", _bool_attr(text), None, where)
        except ValueError:
            raise self.refuse(where, f"bad ssv:{local} value {text!r}") from None
        if typ == "Enumeration":
            return _Value("EnumName", text, None, where)
        return _Value("String", text, None, where)

    def resolve(self, scope, name: str) -> tuple | None:
        """The node a parameter name of a binding on ``scope`` names (SSP's hierarchical
        names: a system's own connector, ``element.connector``, ``sub.element.variable``)."""
        if isinstance(scope, _Component):
            if name in scope.variables:
                return self.var_node(scope, name).key
            return None
        if name in scope.connectors:
            return scope.path + (name,)
        best = max((e for e in scope.elements if name.startswith(e + ".")), key=len, default=None)
        if best is None:
            return None
        return self.resolve(scope.elements[best], name[len(best) + 1:])

    def bound_value(self, v: _Value, node: _Node, transform, suppress: bool, local_units: dict,
                    where: str) -> _Value:
        """The value a binding gives ``node``: converted to its unit, then transformed."""
        value, unit = v.value, v.unit
        if v.type == "Real" and not suppress and unit and node.unit and unit != node.unit:
            f, o = self.conversion(unit, node.unit, where, local_units)
            value = f * value + o
        if node.unit:
            unit = node.unit
        if transform is not None:
            kind = transform[0]
            if kind == "linear":
                if v.type not in ("Real", "Integer"):
                    raise self.refuse(where, f"ssc:LinearTransformation on a {v.type} value")
                value = transform[1] * value + transform[2]
                return _Value("Real", value, unit, where)
            expect = {"BooleanMappingTransformation": "Boolean", "IntegerMappingTransformation": "Integer",
                      "EnumerationMappingTransformation": "EnumName"}[kind]
            if v.type != expect:
                raise self.refuse(where, f"ssc:{kind} on a {v.type} value")
            if value not in transform[1]:
                raise self.refuse(where, f"ssc:{kind} has no entry for value {value!r}")
            value = transform[1][value]
        return _Value(v.type, value, unit, where)

    def fmu_value(self, node: _Node, v: _Value, where: str) -> Any:
        """``v`` as a start value of the FMU variable ``node`` (type checked and converted)."""
        comp, var = node.comp, node.key[-1]
        info = comp.variables[var]
        if info["causality"] not in ("parameter", "input") or info["variability"] == "constant":
            raise self.refuse(where, f"{comp.member} variable {var!r} has causality "
                                     f"{info['causality']} and variability {info['variability']}; "
                                     "wmr-cosim sets values of parameters and inputs only")
        t = info["type"]
        bad = self.refuse(where, f"a {v.type} value {v.value!r} for the {t} variable {var!r}")
        if t == "Real":
            if v.type not in ("Real", "Integer"):
                raise bad
            return float(v.value)
        if t == "Integer":
            if v.type == "Integer":
                return int(v.value)
            if v.type == "Real" and float(v.value).is_integer():
                return int(v.value)
            raise bad
        if t == "Enumeration":
            items = comp.desc["enums"].get(info["declaredType"], {})
            if v.type == "EnumName":
                if v.value not in items:
                    raise self.refuse(where, f"{v.value!r} is not an item of {var!r}'s enumeration "
                                             f"{info['declaredType']} ({', '.join(items) or 'none'})")
                return items[v.value]
            if v.type == "Integer":
                return int(v.value)
            raise bad
        if t == "Boolean":
            if v.type != "Boolean":
                raise bad
            return bool(v.value)
        if t == "String" and v.type == "String":
            return v.value
        raise bad

    # -- flattening ------------------------------------------------------------------

    def upstream(self, key: tuple) -> tuple[list, list]:
        """The nodes from the origin of the value that reaches ``key`` down to ``key``, and
        the connections between them."""
        keys, edges = [key], []
        while key in self.incoming:
            edge = self.incoming[key]
            key = edge.src
            if key in keys:
                raise self.refuse(edge.where, "the connections through system connectors form a loop")
            edges.append(edge)
            keys.append(key)
            if self.nodes[key].comp is not None:
                break
        keys.reverse()
        edges.reverse()
        return keys, edges


def import_ssp(ssp_path: str | os.PathLike, out_dir: str | os.PathLike, *,
               step: float | None = None, stop_time: float | None = None,
               parameter_set: str | None = None, default_step: float | None = None,
               notes: list | None = None) -> dict:
    """Read an SSP 1.0/2.0 archive (or a folder holding SystemStructure.ssd) into the neutral
    dict; what is honoured and what refused is in the module docstring.

    The FMUs are extracted to ``out_dir`` under their archive paths and the returned
    ``"fmu"`` paths point there (so ``import_ssp(export_ssp(x))`` equals ``x`` except for
    those paths, whose files are byte-identical).

    Parameters
    ----------
    ssp_path : path-like
        ``.ssp`` zip or a folder with ``SystemStructure.ssd``.
    out_dir : path-like
        Where to extract the resources (created if missing).
    step : float, optional
        The base step [s], whatever the archive says (``import-ssp --step``).
    stop_time : float, optional
        The stop time [s], whatever the archive says (``import-ssp --stop-time``).
    parameter_set : str, optional
        Apply only the parameter sets of this name (default: every binding, as SSP says).
    default_step : float, optional
        The step when the archive gives none (neither libcosim's nor OMSimulator's annotation).
    notes : list, optional
        Receives one line per thing worth knowing that is not an error (the default stop
        time used, start values superseded by connections, values that reach no FMU).

    Raises
    ------
    SspError
        On anything the import cannot honour, with one line naming the archive, the element
        and the SSP feature.
    """
    ssp_path = Path(ssp_path)
    out_dir = Path(out_dir)
    notes = [] if notes is None else notes
    archive = _Archive(ssp_path, out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        return _import(_Importer(ssp_path, archive, parameter_set, notes), out_dir, step,
                       stop_time, default_step)
    finally:
        archive.close()


def _import(imp: _Importer, out_dir: Path, step_arg, stop_arg, default_step) -> dict:
    path = imp.path
    err = imp.err(SSD_NAME)
    root = imp.parse_ssd(imp.archive.read(SSD_NAME, err), SSD_NAME, SSD_NAME)
    imp.ssds_open.append(SSD_NAME)
    sysel = root.find(_q("ssd", "System"))
    if sysel is None:
        raise imp.refuse(SSD_NAME, "no ssd:System")
    top = imp.system(sysel, (), SSD_NAME, "")
    if not imp.components:
        raise imp.refuse(top.where, "no FMU component anywhere in the system (only systems, "
                                    "connectors or parameters): nothing to simulate")
    imp.read_fmus()

    # -- times
    start, stop, osp_step = 0.0, None, None
    exp = root.find(_q("ssd", "DefaultExperiment"))
    if exp is not None:
        xerr = imp.err("ssd:DefaultExperiment")
        start = _float_attr(exp, "startTime", 0.0, xerr)
        stop = _float_attr(exp, "stopTime", None, xerr)
        for ann in exp.findall(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}"):
            if ann.get("type") == OSP_ANNOTATION_TYPE:
                fs = ann.find(f"{_q('osp', 'Algorithm')}/{_q('osp', 'FixedStepAlgorithm')}")
                if fs is not None:
                    osp_step = _float_attr(fs, "baseStepSize", None,
                                           imp.err("ssd:DefaultExperiment osp:FixedStepAlgorithm"))
    if step_arg is not None:
        step = float(step_arg)
    elif osp_step is not None:
        step = osp_step
    elif top.oms_step is not None:
        step = top.oms_step
    elif top.oms_variable and default_step is None:
        raise SspError(f"{path}: {top.where}: OMSimulator's variable-step master "
                       "(oms:VariableStepMaster) cannot be honoured by a fixed-step master; pass "
                       "--step H (import_ssp(step=H)) to run it with a fixed step")
    elif default_step is not None:
        step = float(default_step)
    else:
        raise SspError(f"{path}: no step size in the archive (neither libcosim's "
                       "osp:FixedStepAlgorithm@baseStepSize nor OMSimulator's "
                       "oms:FixedStepMaster@stepSize); pass --step H (import_ssp(step=H))")
    if not (math.isfinite(step) and step > 0):
        raise SspError(f"{path}: step {step!r} s must be a positive number")
    if stop_arg is not None:
        stop = float(stop_arg)
    elif stop is None:
        stop = start + DEFAULT_STOP_TIME
        imp.notes.append(f"{path}: ssd:DefaultExperiment gives no stopTime; stop = {stop:g} s "
                         f"(start + {DEFAULT_STOP_TIME:g} s; --stop-time T to change it)")
    if not stop > start:
        raise SspError(f"{path}: stop time {stop:g} s is not after the start time {start:g} s")
    n = round((stop - start) / step)
    if n < 1 or abs((stop - start) - n * step) > 1e-9 * step:
        raise SspError(f"{path}: stop - start = {stop - start:g} s is not a whole number of steps "
                       f"of {step:g} s; pass --stop-time T or --step H")

    # -- decimation: osp:StepSizeHint, or a nested system's own fixed step
    def decimate(s: _System, inherited: int) -> None:
        dec = inherited
        if s is not top and s.oms_step is not None and s.oms_step != top.oms_step:
            ratio = s.oms_step / step
            dec = round(ratio)
            if dec < 1 or abs(ratio - dec) > 1e-9 * max(1.0, ratio):
                raise imp.refuse(s.where, f"its fixed step {s.oms_step:g} s is not a whole "
                                          f"multiple of the base step {step:g} s")
        if s is not top and s.oms_solver:
            imp.notes.append(f"{path}: {s.where} is an OMSimulator strongly coupled system "
                             f"(solver {s.oms_solver}); its FMUs run as co-simulation FMUs")
        for e in s.elements.values():
            if isinstance(e, _System):
                decimate(e, dec)
            else:
                e.decimation = dec
                if e.hint is not None and e.hint > 0:
                    e.decimation = max(1, round(e.hint / step))
    decimate(top, 1)

    # -- parameter values, then the signal and parameter flow
    imp.apply_bindings(top)
    params: dict[tuple, dict[str, Any]] = {c.path: {} for c in imp.components}
    consumed: set[tuple] = set()
    connections: list[tuple] = []   # (src node, dst node, factor, offset)

    def land(node: _Node, v: _Value, where: str) -> None:
        params[node.comp.path][node.key[-1]] = imp.fmu_value(node, v, where)

    def through(keys: list, edges: list, node: _Node) -> bool:
        """Give ``node`` the value of the most upstream node of the chain that has one."""
        for i, k in enumerate(keys):
            v = imp.values.get(k)
            if v is None:
                continue
            if v.type in ("Real", "Integer") and node.type == "Real":
                f, o, unit = imp.compose(edges[i:], v.unit)
                v = _Value("Real", f * v.value + o, unit, v.where)
            elif any(e.linear is not None for e in edges[i:]):
                raise imp.refuse(edges[i].where, f"ssc:LinearTransformation on a {v.type} value")
            land(node, v, f"{v.where} via {_label(k)}")
            consumed.update(keys[i:])
            for later in keys[i + 1:]:
                if later in imp.values:
                    imp.notes.append(f"{path}: {imp.values[later].where}: the value for "
                                     f"{_label(later)} is overridden by the one of {_label(k)}")
            return True
        return False

    for edge in imp.edges:
        node = imp.nodes[edge.dst]
        if node.comp is None:
            continue
        keys, edges = imp.upstream(edge.dst)
        origin = imp.nodes[keys[0]]
        info = node.comp.variables[node.key[-1]]
        if origin.comp is not None and origin.kind == "calculatedParameter":
            raise imp.refuse(edges[0].where, "a parameter connection from a calculatedParameter "
                                             "needs its value after initialization; not supported")
        if origin.comp is None:
            through(keys, edges, node)
            continue
        # a signal connection from an FMU output to an FMU input
        for k in keys[1:]:
            if k in imp.values:
                consumed.add(k)
                imp.notes.append(f"{path}: {imp.values[k].where}: the start value of "
                                 f"{_label(k)} is superseded by the connection from "
                                 f"{_label(keys[0])}")
        src_info = origin.comp.variables[origin.key[-1]]
        where = edges[-1].where
        if src_info["type"] != info["type"]:
            raise imp.refuse(where, f"type mismatch: {_label(keys[0])} is {src_info['type']} but "
                                    f"{_label(edge.dst)} is {info['type']} (FMI 2.0 connects "
                                    "variables of the same type)")
        for k in keys[1:-1]:
            t = imp.nodes[k].type
            if t is not None and t != info["type"]:
                raise imp.refuse(where, f"system connector {_label(k)} is {t} but the variables "
                                        f"it connects are {info['type']}")
        if info["type"] == "String":
            raise imp.refuse(where, "String connections are not supported by the master")
        if info["type"] == "Enumeration":
            ea = origin.comp.desc["enums"].get(src_info["declaredType"])
            eb = node.comp.desc["enums"].get(info["declaredType"])
            if ea != eb:
                raise imp.refuse(where, f"the enumerations {src_info['declaredType']} and "
                                        f"{info['declaredType']} have different items")
        f, o = 1.0, 0.0
        if info["type"] == "Real":
            f, o, _ = imp.compose(edges, origin.unit)
        elif any(e.linear is not None for e in edges):
            raise imp.refuse(where, f"ssc:LinearTransformation on an {info['type']} connection "
                                    "(valid for Real values only)")
        connections.append((origin, node, f, o))

    for key, v in imp.values.items():
        if key in consumed:
            continue
        node = imp.nodes[key]
        if node.comp is None:
            imp.notes.append(f"{path}: {v.where}: the value of system connector {_label(key)} "
                             "reaches no FMU variable; it has no effect")
            continue
        land(node, v, v.where)

    # -- names and the flat system
    names: dict[tuple, str] = {}
    seen: dict[str, tuple] = {}
    for comp in imp.components:
        name = HIERARCHY_SEPARATOR.join(safe_name(p) for p in comp.path)
        if name in seen:
            raise imp.refuse(comp.where, f"flattened, its name {name!r} is also the name of "
                                         f"{_label(seen[name])}; rename one of them")
        seen[name] = comp.path
        names[comp.path] = name
    instances_of: dict[tuple, dict] = {}
    for comp in imp.components:
        spec: dict[str, Any] = {"fmu": str(comp.fmu), "parameters": params[comp.path]}
        if comp.decimation != 1:
            spec["decimation"] = comp.decimation
        instances_of[comp.path] = spec
    before: dict[tuple, list] = {}
    flat: list[tuple[str, str]] = []
    lt_fmu = None
    for origin, node, f, o in connections:
        src = f"{names[origin.comp.path]}.{origin.key[-1]}"
        dst = f"{names[node.comp.path]}.{node.key[-1]}"
        u_src = origin.comp.variables[origin.key[-1]]["unit"]
        u_dst = node.comp.variables[node.key[-1]]["unit"]
        if f == 1.0 and o == 0.0 and not (u_src and u_dst and u_src != u_dst):
            flat.append((src, dst))
            continue
        if lt_fmu is None:
            lt_fmu = linear_transformation_fmu(out_dir / "ssp_transforms")
        base = f"lt_{names[node.comp.path]}_{safe_name(node.key[-1])}"
        gname, i = base, 1
        while gname in seen:
            i += 1
            gname = f"{base}_{i}"
        seen[gname] = ()
        before.setdefault(node.comp.path, []).append(
            (gname, {"fmu": str(lt_fmu), "parameters": {"factor": f, "offset": o}}))
        flat.append((src, f"{gname}.u"))
        flat.append((f"{gname}.y", dst))
    instances: dict[str, dict] = {}
    for comp in imp.components:
        for gname, gspec in before.get(comp.path, []):
            instances[gname] = gspec
        instances[names[comp.path]] = instances_of[comp.path]
    return {"instances": instances, "connections": flat, "start": start, "stop": stop, "step": step}
