"""System structure descriptions (``.ssd``): systems, components, connectors and connections.

Reads what other tools write (OMSimulator, libcosim, our own export) into the hierarchy of
:mod:`.model`. Nested systems (``ssd:System`` elements and components of type
``application/x-ssp-definition``, an SSD of their own) are read in place. Refused, each with
its own message: SSD versions other than 1.x/2.x (drafts); component types other than FMUs and
SSDs (``application/x-ssp-package``, anything else); components without ``source``; signal dictionaries; array connectors and
``startIndices``/``endIndices``; clocks; connected binary connectors (an unconnected
``ssc:Binary`` connector is skipped with a note); connector kinds other than input,
output, parameter and calculatedParameter; transformations other than
``ssc:LinearTransformation`` on connections; inputs fed twice; OMSimulator's TLM systems and
connections (``oms:TlmMaster``, ``oms:Connection`` with a delay or impedance); and any element
SSP does not define. Other tools' annotations are ignored, as SSP asks; OMSimulator's
``org.openmodelica`` annotation gives a system's fixed step (``oms:FixedStepMaster``) or says it
is variable-step, and libcosim's ``osp:StepSizeHint`` a component's step.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

from .common import (FMU_TYPE, NS, OMS_ANNOTATION_TYPE, OSP_ANNOTATION_TYPE, SSD_TYPE, SSP_TYPE,
                     TRANSFORMATIONS, annotations_of, bool_attr, float_attr, is_, local, q, show,
                     split_tag, ssp_type)
from .model import Component, Connector, Edge, ImportState, System, label

_SIGNAL_KINDS = ("input", "output")
_PARAMETER_KINDS = ("parameter", "calculatedParameter")
_SYSTEM_CHILDREN = {"Connectors", "ElementGeometry", "ParameterBindings", "MetaData", "Signature",
                    "Elements", "Connections", "SignalDictionaries", "SystemGeometry",
                    "GraphicalElements", "Annotations"}
_COMPONENT_CHILDREN = {"Connectors", "ElementGeometry", "ParameterBindings", "MetaData",
                       "Signature", "Annotations"}
_ROOT_CHILDREN = {"System", "Enumerations", "Units", "DefaultExperiment", "MetaData", "Signature",
                  "Annotations"}
_TLM_ATTRIBUTES = ("delay", "alpha", "linearimpedance", "angularimpedance")


def parse_ssd(state: ImportState, xml: bytes, member: str, where: str) -> ET.Element:
    """The root of SSD ``member``, checked; its ``ssd:Units`` join the import's units."""
    root = state.parse_xml(xml, member, where)
    if root.tag != q("ssd", "SystemStructureDescription"):
        raise state.refuse(where, f"{member}: root element is <{show(root.tag)}>, expected "
                                  "ssd:SystemStructureDescription (SSP 1.0/2.0 namespace)")
    version = root.get("version", "")
    if not version.startswith(("1.", "2.")):
        raise state.refuse(where, f"{member}: SSD version {version!r} is not SSP 1.x or 2.x "
                                  "(a draft format?); not supported")
    state.check_children(root, f"{member}: ssd:SystemStructureDescription", _ROOT_CHILDREN)
    state.units.add_ssd(root.find(q("ssd", "Units")))
    return root


def system(state: ImportState, el: ET.Element, path: tuple, member: str, where: str,
           extra_bindings=()) -> System:
    """The ``ssd:System`` ``el`` at ``path`` in the hierarchy, with everything in it."""
    name = el.get("name")
    if not name:
        raise state.refuse(where, "an ssd:System has no name")
    where = f"{where}ssd:System '{name}'"
    state.check_children(el, where, _SYSTEM_CHILDREN)
    s = System(name=name, path=path, where=where)
    state.systems.append(s)
    if el.find(q("ssd", "SignalDictionaries")) is not None:
        raise state.refuse(where, "ssd:SignalDictionaries (signal dictionaries) are not supported")
    oms_annotation(state, el, s)
    for c in children(state, el, "Connectors", "Connector", where):
        conn = connector(state, c, where)
        if conn.name in s.connectors:
            raise state.refuse(where, f"connector {conn.name!r} is declared twice")
        s.connectors[conn.name] = conn
        state.add_node(path + (conn.name,), conn, system=s)
    for e in children(state, el, "Elements", None, where):
        ename = e.get("name")
        if not ename:
            raise state.refuse(where, f"a <{show(e.tag)}> has no name")
        if ename in s.elements:
            raise state.refuse(where, f"two elements are named {ename!r}")
        if is_(e, "ssd", "System"):
            s.elements[ename] = system(state, e, path + (ename,), member, where + "/")
        elif is_(e, "ssd", "Component"):
            s.elements[ename] = component(state, e, path + (ename,), member, where)
        elif is_(e, "ssd", "SignalDictionaryReference"):
            raise state.refuse(f"{where}/ssd:SignalDictionaryReference '{ename}'",
                               "signal dictionary references are not supported")
        else:
            raise state.refuse(where, f"<{show(e.tag)}> is not an SSP element; not supported")
    for c in children(state, el, "Connections", "Connection", where):
        connection(state, c, s, where)
    for i, b in enumerate(children(state, el, "ParameterBindings", "ParameterBinding", where)):
        s.bindings.append((b, member, f"{where}/ssd:ParameterBinding {i + 1}"))
    s.bindings.extend(extra_bindings)
    return s


def children(state: ImportState, el: ET.Element, container: str, child: str | None,
             where: str) -> list:
    """The children of ``el``'s ``ssd:<container>`` elements, each an ``ssd:<child>``."""
    out = []
    for box in el.findall(q("ssd", container)):
        for c in box:
            if child is not None and not is_(c, "ssd", child):
                raise state.refuse(where, f"<{show(c.tag)}> in ssd:{container} is not "
                                          "supported")
            out.append(c)
    return out


def oms_annotation(state: ImportState, el: ET.Element, s: System) -> None:
    """What OMSimulator's annotation of a system says about its master and solver."""
    for ann in annotations_of(el):
        if ann.get("type") != OMS_ANNOTATION_TYPE:
            continue
        err = state.err(f"{s.where}/ssc:Annotation[{OMS_ANNOTATION_TYPE}]")
        for x in ann.iter():
            local_ = local(x)
            if local_ == "FixedStepMaster":
                s.oms_step = float_attr(x, "stepSize", None, err)
            elif local_ == "VariableStepMaster":
                s.oms_variable = True
            elif local_ in ("VariableStepSolver", "FixedStepSolver"):
                s.oms_solver = x.get("description") or local_
            elif local_ == "TlmMaster":
                raise state.refuse(s.where, "OMSimulator TLM systems (oms:TlmMaster) are not "
                                            "supported")
            elif local_ == "Connection" and any(x.get(a) is not None for a in _TLM_ATTRIBUTES):
                raise state.refuse(s.where, "OMSimulator TLM connections (oms:Connection with "
                                            "delay/impedance) are not supported")


def connector(state: ImportState, el: ET.Element, where: str) -> Connector:
    name, kind = el.get("name"), el.get("kind")
    if not name:
        raise state.refuse(where, "an ssd:Connector has no name")
    cwhere = f"{where}/ssd:Connector '{name}'"
    if kind not in _SIGNAL_KINDS + _PARAMETER_KINDS:
        raise state.refuse(cwhere, f"kind {kind!r} is not supported (only input, output, "
                                   "parameter and calculatedParameter connectors)")
    typ = unit = None
    for c in el:
        uri, local_ = split_tag(c.tag)
        if uri == NS["ssc"] and ssp_type(local_):
            typ, unit = ssp_type(local_), c.get("unit")
        elif uri == NS["ssc"] and local_ == "Binary":
            typ = "Binary"   # kept so an unconnected one is skipped; connected: _end refuses
        elif uri == NS["ssc"] and local_ == "Clock":
            raise state.refuse(cwhere, f"ssc:{local_} connectors are not supported")
        elif local_ == "Dimension":
            raise state.refuse(cwhere, "array connectors (Dimension) are not supported")
        elif uri == NS["ssd"] and local_ == "Clock":
            raise state.refuse(cwhere, "clocked connectors (ssd:Clock) are not supported")
        elif uri == NS["ssd"] and local_ in ("ConnectorGeometry", "Annotations"):
            pass
        else:
            raise state.refuse(cwhere, f"<{show(c.tag)}> is not supported in a connector")
    return Connector(name=name, kind=kind, type=typ, unit=unit, where=cwhere)


def component(state: ImportState, el: ET.Element, path: tuple, member: str, swhere: str):
    """An ``ssd:Component``: an FMU (a :class:`Component`) or an SSD (its :class:`System`)."""
    name = el.get("name")
    where = f"{swhere}/ssd:Component '{name}'"
    state.check_children(el, where, _COMPONENT_CHILDREN)
    ctype = el.get("type", FMU_TYPE)
    source = el.get("source")
    if source is None:
        raise state.refuse(where, "the component has no source (no implementation); "
                                  "nothing to simulate")
    bindings = [(b, member, f"{where}/ssd:ParameterBinding {i + 1}")
                for i, b in enumerate(children(state, el, "ParameterBindings", "ParameterBinding", where))]
    connectors = [connector(state, c, where) for c in children(state, el, "Connectors", "Connector", where)]
    if ctype == SSD_TYPE:
        return _ssd_component(state, name, path, member, where, source, bindings, connectors)
    if ctype == SSP_TYPE:
        raise state.refuse(where, f"components of type {SSP_TYPE} (a nested .ssp) are not "
                                  f"supported; unpack it and reference its SSD ({SSD_TYPE})")
    if ctype != FMU_TYPE:
        raise state.refuse(where, f"component type {ctype!r} is not supported (only FMUs, "
                                  f"{FMU_TYPE}, and SSDs, {SSD_TYPE})")
    implementation = el.get("implementation", "any")
    if implementation not in ("any", "CoSimulation", "ModelExchange"):
        raise state.refuse(where, f"implementation={implementation!r} is not supported; "
                                  "use any, CoSimulation or ModelExchange")
    err = state.err(where)
    comp = Component(name=name, path=path, where=where,
                     member=state.archive.member(source, member, err),
                     implementation=implementation, bindings=bindings)
    for c in connectors:
        if c.name in comp.connectors:
            raise state.refuse(where, f"connector {c.name!r} is declared twice")
        comp.connectors[c.name] = c
    for ann in annotations_of(el):
        if ann.get("type") == OSP_ANNOTATION_TYPE:
            hint = ann.find(q("osp", "StepSizeHint"))
            if hint is not None:
                comp.hint = float_attr(hint, "value", None, err)
    state.components.append(comp)
    return comp


def _ssd_component(state: ImportState, name: str, path: tuple, member: str, where: str,
                   source: str, bindings: list, connectors: list) -> System:
    """A component that is an SSD of its own: its system, read in place."""
    err = state.err(where)
    sub_member = state.archive.member(source, member, err)
    if sub_member in state.ssds_open:
        raise state.refuse(where, f"{sub_member} includes itself")
    state.ssds_open.append(sub_member)
    root = parse_ssd(state, state.archive.read(sub_member, err), sub_member, where)
    s = system(state, root.find(q("ssd", "System")), path, sub_member, where + " -> ",
               extra_bindings=bindings)
    state.ssds_open.pop()
    s.name = name
    for c in connectors:
        sc = s.connectors.get(c.name)
        if sc is None or sc.kind != c.kind:
            raise state.refuse(c.where, f"the system in {sub_member} has no {c.kind} "
                                        f"connector {c.name!r}")
    return s


def connection(state: ImportState, el: ET.Element, s: System, swhere: str) -> None:
    """An ``ssd:Connection`` of system ``s``: an edge from the end whose value it carries."""
    a, av = el.get("startElement") or None, el.get("startConnector")
    b, bv = el.get("endElement") or None, el.get("endConnector")
    where = f"{swhere}/ssd:Connection {a + '.' if a else ''}{av} -> {b + '.' if b else ''}{bv}"
    if not av or not bv:
        raise state.refuse(where, "startConnector and endConnector are required")
    for attr in ("startIndices", "endIndices"):
        if el.get(attr) is not None:
            raise state.refuse(where, f"{attr} (connections of array elements) is not supported")
    linear = _linear_transformation(state, el, where)
    (r1, k1, c1), (r2, k2, c2) = (_end(state, s, elem, conn, where)
                                  for elem, conn in ((a, av), (b, bv)))
    for elem, c in ((a, c1), (b, c2)):
        if c.type == "Binary":
            raise state.refuse(where, f"connector {c.name!r} of {elem or s.name!r} is an "
                                      "ssc:Binary connector; wmr-cosim does not exchange Binary "
                                      "values: remove the connection (an unconnected Binary "
                                      "connector is skipped)")
    if r1 == r2:
        raise state.refuse(where, f"both ends are {r1}s of values ({c1.kind} and {c2.kind}); "
                                  "a connection goes from an output (or a system's input) to "
                                  "an input (or a system's output)")
    if (c1.kind in _SIGNAL_KINDS) != (c2.kind in _SIGNAL_KINDS):
        raise state.refuse(where, f"connects a {c1.kind} to a {c2.kind}; signals and "
                                  "parameters cannot be mixed")
    src, dst = (k1, k2) if r1 == "source" else (k2, k1)
    edge = Edge(src=src, dst=dst, linear=linear,
                suppress=bool_attr(el.get("suppressUnitConversion")), where=where)
    if dst in state.incoming:
        raise state.refuse(where, f"{label(dst)} is fed twice (also by "
                                  f"{state.incoming[dst].where.rsplit('/', 1)[-1]})")
    state.incoming[dst] = edge
    state.edges.append(edge)


def _linear_transformation(state: ImportState, el: ET.Element, where: str):
    """(factor, offset) of a connection's ``ssc:LinearTransformation``, or None."""
    linear = None
    for c in el:
        uri, local_ = split_tag(c.tag)
        if uri == NS["ssc"] and local_ == "LinearTransformation":
            err = state.err(where)
            linear = (float_attr(c, "factor", 1.0, err), float_attr(c, "offset", 0.0, err))
        elif uri == NS["ssc"] and local_ in TRANSFORMATIONS:
            raise state.refuse(where, f"ssc:{local_} on a connection is not supported (the "
                                      "master passes Integer, Boolean and Enumeration values "
                                      "unchanged)")
        elif uri == NS["ssd"] and local_ in ("ConnectionGeometry", "Annotations"):
            pass
        else:
            raise state.refuse(where, f"<{show(c.tag)}> is not supported in a connection")
    return linear


def _end(state: ImportState, s: System, elem: str | None, conn: str, where: str):
    """(``"source"`` or ``"sink"``, node key, connector) of one end of a connection in ``s``;
    no element names a connector of ``s`` itself."""
    if elem is None:
        c = s.connectors.get(conn)
        if c is None:
            raise state.refuse(where, f"system {s.name!r} has no connector {conn!r} (an "
                                      "empty or missing start/endElement names a connector "
                                      "of the system itself)")
        return ("source" if c.kind in ("input", "parameter") else "sink"), s.path + (conn,), c
    e = s.elements.get(elem)
    if e is None:
        raise state.refuse(where, f"system {s.name!r} has no element {elem!r}")
    c = e.connectors.get(conn)
    if c is None:
        what = "component" if isinstance(e, Component) else "system"
        raise state.refuse(where, f"{what} {elem!r} declares no connector {conn!r}")
    key = e.path + (conn,)
    if isinstance(e, Component) and key not in state.nodes:
        state.add_node(key, c, comp=e)
    return ("source" if c.kind in ("output", "calculatedParameter") else "sink"), key, c
