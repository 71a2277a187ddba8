"""``export_ssp``: the engine-neutral dict as an SSP 1.0 archive that libcosim and ecos load.

The archive (``.ssp``) is a zip holding ``SystemStructure.ssd`` and the FMUs under
``resources/``. What each host needs, found by reading their parsers and by running them (see
``docs/interop.md``):

* root ``ssd:SystemStructureDescription`` with ``name`` and ``version="1.0"`` (ecos
  rejects any other version; libcosim requires both attributes), with the literal prefixes
  ``ssd:``, ``ssc:``, ``ssv:``, ``osp:`` (:mod:`.common`);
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
  /osp:Algorithm/osp:FixedStepAlgorithm@baseStepSize``; ecos takes it as an API argument. An
  instance's ``decimation`` is written as the ``osp:StepSizeHint`` annotation (``n * step``
  seconds);
* the master's own timing (``=>`` connections, sampling, algorithm, order, solver settings)
  in our ``org.wmr-cosim`` annotation, and OMSimulator's ``oms:FixedStepMaster`` (without which
  OMSimulator refuses the archive), on the root ``ssd:System`` (:mod:`.timing`).

Instance names are written decoded (:func:`.names.ssp_name`). An instance of the built-in
transformation FMU that the importer inserted for a connection is folded back into that
connection (:mod:`.linear_transformation`). Connections obey the master's rules
(:mod:`wmr_cosim.master.connections`).
"""
from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any, NamedTuple

from ..connections import ConnectionChecker
from .common import FMU_TYPE, OSP_ANNOTATION_TYPE, PARAMETER_SET_NAME, SSD_NAME, SspError, q
from .fmus import fmu_interface
from .linear_transformation import is_linear_transformation
from .names import ssp_name
from .timing import write_annotations

#: The causalities written as connectors (their SSP kind).
_KINDS = {"input": "input", "output": "output", "parameter": "parameter",
          "calculatedParameter": "calculatedParameter"}


def export_ssp(system: dict, out_path: str | os.PathLike, *, name: str = "system") -> Path:
    """Write ``system`` as an SSP 1.0 archive.

    Parameters
    ----------
    system : dict
        The neutral system dict (see :mod:`wmr_cosim.master.ssp`). ``start`` defaults to 0.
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
    fmus = _Fmus(out_path, instances)
    conns = _checked_connections(out_path, system, instances, fmus.variables)
    folded = _folded(instances, conns, fmus.transformations)
    connections = _through_folded(conns, folded)
    resources, sources, names = _resources(out_path, instances, fmus.paths, folded)
    root = ET.Element(q("ssd", "SystemStructureDescription"), {"name": name, "version": "1.0"})
    sysel = ET.SubElement(root, q("ssd", "System"), {"name": name})
    elements = ET.SubElement(sysel, q("ssd", "Elements"))
    enum_connected = {(a, av) for a, av, _, _, _ in connections} | {(b, bv) for _, _, b, bv, _ in connections}
    enumerations: dict[str, dict[str, int]] = {}
    for inst, spec in instances.items():
        if inst in folded:
            continue
        attrs = {"name": names[inst], "source": sources[inst], "type": FMU_TYPE}
        if spec.get("interface"):   # CoSimulation or ModelExchange, as the system file says
            attrs["implementation"] = spec["interface"]
        comp = ET.SubElement(elements, q("ssd", "Component"), attrs)
        _connectors(out_path, comp, inst, fmus, enum_connected, enumerations)
        _parameters(out_path, comp, inst, spec, fmus.variables[inst])
        _step_size_hint(out_path, comp, inst, spec, step)
    _connections(sysel, connections, names)
    write_annotations(sysel, system, names, step)
    _enumerations(root, enumerations)
    _experiment(root, start, stop, step)
    ET.indent(root)
    _write(out_path, ET.tostring(root, encoding="UTF-8", xml_declaration=True), resources)
    return out_path


class _Fmus:
    """The FMU of every instance, read for its interface."""

    def __init__(self, out_path: Path, instances: dict):
        self.paths: dict[str, Path] = {}
        self.variables: dict[str, dict[str, dict[str, str]]] = {}
        self.enum_types: dict[str, dict] = {}
        self.transformations: set[str] = set()
        for inst, spec in instances.items():
            if not inst or "." in inst or not isinstance(inst, str):
                raise SspError(f"{out_path}: instance name {inst!r} must be a non-empty string without '.'")
            self.paths[inst] = Path(spec["fmu"]).resolve()
            fmu = fmu_interface(self.paths[inst])
            self.variables[inst] = fmu.interface.variables
            self.enum_types[inst] = fmu.interface.enums
            if is_linear_transformation(fmu):
                self.transformations.add(inst)


# --------------------------------------------------------------------------- connections

class _Link(NamedTuple):
    where: str
    src: str
    dst: str


class _ExportConnections(ConnectionChecker):
    """The connection rules (:mod:`wmr_cosim.master.connections`) in the export's words."""

    def __init__(self, out_path: Path):
        super().__init__()
        self.out_path = out_path

    def causality(self, variable: dict) -> str:
        return variable["causality"]

    def type(self, variable: dict) -> str:
        return variable["type"]

    def target(self, c: _Link) -> str:
        return c.dst

    def not_from_output(self, c: _Link, src: dict) -> SspError:
        return SspError(f"{self.out_path}: {c.where}: {c.src} has causality {src['causality']!r}; "
                        "a connection must start at an output")

    def not_into_input(self, c: _Link, dst: dict) -> SspError:
        return SspError(f"{self.out_path}: {c.where}: {c.dst} has causality {dst['causality']!r}; "
                        "a connection must end at an input")

    def type_mismatch(self, c: _Link, src: dict, dst: dict) -> SspError:
        return SspError(f"{self.out_path}: {c.where}: type mismatch {src['type']} -> {dst['type']}")

    def fed_twice(self, c: _Link, first: _Link) -> SspError:
        return SspError(f"{self.out_path}: {c.where}: input {c.dst} is already fed by {first.src}")


def _split(ref: str, where: str) -> tuple[str, str]:
    if not isinstance(ref, str) or "." not in ref:
        raise SspError(f"{where}: {ref!r} is not of the form 'instance.variable'")
    inst, var = ref.split(".", 1)
    return inst, var


def _checked_connections(out_path: Path, system: dict, instances: dict,
                         variables: dict) -> list[tuple[str, str, str, str]]:
    """``(a, a's variable, b, b's variable)`` of every connection, each checked."""

    def var_info(ref: str, where: str) -> tuple[str, str, dict[str, str]]:
        inst, var = _split(ref, where)
        if inst not in variables:
            raise SspError(f"{out_path}: {where}: unknown instance {inst!r} (instances: {sorted(variables)})")
        if var not in variables[inst]:
            raise SspError(f"{out_path}: {where}: instance {inst!r} ({instances[inst]['fmu']}) "
                           f"has no variable {var!r}")
        return inst, var, variables[inst][var]

    rules = _ExportConnections(out_path)
    conns: list[tuple[str, str, str, str]] = []
    for i, conn in enumerate(system.get("connections") or []):
        src, dst = conn
        link = _Link(f"connection {i} ({src} -> {dst})", src, dst)
        a, av, ai = var_info(src, link.where)
        b, bv, bi = var_info(dst, link.where)
        rules.check(link, ai, bi)
        conns.append((a, av, b, bv))
    return conns


def _folded(instances: dict, conns: list, transformations: set) -> dict[str, tuple]:
    """Instances of the built-in transformation FMU fed by one output, which become the
    LinearTransformation of the connections they stand for: ``{instance: (source instance,
    source variable, factor, offset)}``."""
    folded: dict[str, tuple[str, str, float, float]] = {}
    for inst in transformations:
        feeds = [c for c in conns if c[2] == inst]
        outs = [c for c in conns if c[0] == inst]
        if (len(feeds) == 1 and feeds[0][0] not in transformations and outs
                and all(c[1] == "y" for c in outs)):
            params = instances[inst].get("parameters") or {}
            folded[inst] = (feeds[0][0], feeds[0][1], float(params.get("factor", 1.0)),
                            float(params.get("offset", 0.0)))
    return folded


def _through_folded(conns: list, folded: dict) -> list[tuple]:
    """The connections to write: ``(a, av, b, bv, (factor, offset) or None)``."""
    connections: list[tuple[str, str, str, str, tuple[float, float] | None]] = []
    for a, av, b, bv in conns:
        if b in folded:
            continue
        if a in folded:
            sa, sav, factor, offset = folded[a]
            connections.append((sa, sav, b, bv, (factor, offset)))
        else:
            connections.append((a, av, b, bv, None))
    return connections


# --------------------------------------------------------------------------- the SSD

def _resources(out_path: Path, instances: dict, fmus: dict[str, Path], folded: dict):
    """({resource name: FMU file}, {instance: source}, {instance: SSP name})."""
    resources: dict[str, Path] = {}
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
    return resources, sources, names


def _connectors(out_path: Path, comp: ET.Element, inst: str, fmus: _Fmus, enum_connected: set,
                enumerations: dict) -> None:
    connectors = ET.SubElement(comp, q("ssd", "Connectors"))
    for var, info in fmus.variables[inst].items():
        kind = _KINDS.get(info["causality"])
        if kind is None:
            continue
        if info["type"] == "Enumeration":
            # SSP wants the enumeration's name and definition; libcosim cannot parse
            # Enumeration connectors at all, so they are declared only where connected.
            if (inst, var) not in enum_connected:
                continue
            etype = info["declaredType"]
            items = fmus.enum_types[inst].get(etype, {})
            if enumerations.setdefault(etype, items) != items:
                raise SspError(f"{out_path}: instance {inst!r} variable {var!r}: two FMUs define "
                               f"the enumeration {etype!r} with different items")
            c = ET.SubElement(connectors, q("ssd", "Connector"), {"name": var, "kind": kind})
            ET.SubElement(c, q("ssc", "Enumeration"), {"name": etype})
            continue
        c = ET.SubElement(connectors, q("ssd", "Connector"), {"name": var, "kind": kind})
        ET.SubElement(c, q("ssc", info["type"]))


def _parameters(out_path: Path, comp: ET.Element, inst: str, spec: dict, variables: dict) -> None:
    params = spec.get("parameters") or {}
    if not params:
        return
    bindings = ET.SubElement(comp, q("ssd", "ParameterBindings"))
    binding = ET.SubElement(bindings, q("ssd", "ParameterBinding"))
    values = ET.SubElement(binding, q("ssd", "ParameterValues"))
    pset = ET.SubElement(values, q("ssv", "ParameterSet"),
                         {"version": "1.0", "name": PARAMETER_SET_NAME})
    plist = ET.SubElement(pset, q("ssv", "Parameters"))
    for var, value in params.items():
        where = f"instance {inst!r} parameter {var!r}"
        if var not in variables:
            raise SspError(f"{out_path}: {where}: {spec['fmu']} has no such variable")
        info = variables[var]
        if info["causality"] not in ("parameter", "input"):
            raise SspError(f"{out_path}: {where}: causality is {info['causality']!r}; only "
                           "parameters and inputs can be given values")
        p = ET.SubElement(plist, q("ssv", "Parameter"), {"name": var})
        typ = "Integer" if info["type"] == "Enumeration" else info["type"]
        ET.SubElement(p, q("ssv", typ), {"value": _format_value(info["type"], value, where)})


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


def _step_size_hint(out_path: Path, comp: ET.Element, inst: str, spec: dict, step: float) -> None:
    dec = spec.get("decimation")
    if dec is None:
        return
    if isinstance(dec, bool) or not isinstance(dec, int) or dec < 1:
        raise SspError(f"{out_path}: instance {inst!r}: decimation must be an integer >= 1")
    ann = ET.SubElement(comp, q("ssd", "Annotations"))
    a = ET.SubElement(ann, q("ssc", "Annotation"), {"type": OSP_ANNOTATION_TYPE})
    ET.SubElement(a, q("osp", "StepSizeHint"), {"value": repr(dec * step)})


def _connections(sysel: ET.Element, connections: list, names: dict) -> None:
    if not connections:
        return
    cel = ET.SubElement(sysel, q("ssd", "Connections"))
    for a, av, b, bv, lt in connections:
        attrs = {"startElement": names[a], "startConnector": av,
                 "endElement": names[b], "endConnector": bv}
        if lt is not None:
            attrs["suppressUnitConversion"] = "true"
        c = ET.SubElement(cel, q("ssd", "Connection"), attrs)
        if lt is not None:
            ET.SubElement(c, q("ssc", "LinearTransformation"),
                          {"factor": repr(lt[0]), "offset": repr(lt[1])})


def _enumerations(root: ET.Element, enumerations: dict) -> None:
    if not enumerations:
        return
    enums = ET.SubElement(root, q("ssd", "Enumerations"))
    for etype, items in enumerations.items():
        e = ET.SubElement(enums, q("ssc", "Enumeration"), {"name": etype})
        for item, value in items.items():
            ET.SubElement(e, q("ssc", "Item"), {"name": item, "value": str(value)})


def _experiment(root: ET.Element, start: float, stop, step: float) -> None:
    exp_attrs = {"startTime": repr(start)}
    if stop is not None:
        exp_attrs["stopTime"] = repr(float(stop))
    exp = ET.SubElement(root, q("ssd", "DefaultExperiment"), exp_attrs)
    ann = ET.SubElement(exp, q("ssd", "Annotations"))
    a = ET.SubElement(ann, q("ssc", "Annotation"), {"type": OSP_ANNOTATION_TYPE})
    alg = ET.SubElement(a, q("osp", "Algorithm"))
    ET.SubElement(alg, q("osp", "FixedStepAlgorithm"), {"baseStepSize": repr(step)})


def _write(out_path: Path, xml: bytes, resources: dict[str, Path]) -> None:
    """The archive, written beside ``out_path`` and then moved there (never half written)."""
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr(SSD_NAME, xml)
        for res, fmu in resources.items():
            z.write(fmu, f"resources/{res}", compress_type=zipfile.ZIP_STORED)
    os.replace(tmp, out_path)
