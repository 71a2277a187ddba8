"""The master's timing in an SSD: our own annotation (``org.wmr-cosim``), OMSimulator's fixed-step
master, and the one-line note on what other hosts make of an exported system.

SSP has no notion of a value passed within the macro step, nor of our sampling rule. The export
keeps them, with the algorithm, an explicit order and the Model Exchange solver settings, in
an annotation of ours on the root ``ssd:System`` that our import reads back, so that export then
import gives the same system::

    <ssc:Annotation type="org.wmr-cosim">
      <wmr:Timing sampling="newest" algorithm="jacobi" order="trajectory controller plant"/>
                                              <!-- each only when not the default -->
      <wmr:SameStep startElement="controller" startConnector="tau_r"
                    endElement="plant" endConnector="tau_r"/>          <!-- one per '=>' -->
      <wmr:Solver element="plant" method="rk4" step="0.0001"/>        <!-- non-default keys -->
    </ssc:Annotation>

Other tools ignore it, as SSP asks: libcosim, ecos and OMSimulator step every FMU from the
values at t_k (Jacobi), so a ``=>`` connection's value arrives one macro step late there, and
``sampling = "newest"`` (Gauss-Seidel's preview) is not reproduced. :func:`host_note` says so in
one line, at export, at import and at ``validate`` of an archive. Beside it the export writes OMSimulator's
``oms:SimulationInformation``/``oms:FixedStepMaster``, which OMSimulator needs to run the archive
at all (it takes the root system's type from that annotation only).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

from ..solvers import SolverSettings, solver_table
from .common import NS, OMS_ANNOTATION_TYPE, WMR_ANNOTATION_TYPE, annotations_of, q
from .names import safe_name, ssp_name

#: A system file's timing defaults (``[system]`` keys), not written.
_DEFAULTS = {"sampling": "sampled", "algorithm": "gauss-seidel"}
#: ``[instances.NAME.solver]`` keys and their attribute names in ``wmr:Solver``.
_SOLVER_KEYS = tuple(SolverSettings.__dataclass_fields__)


def write_annotations(sysel: ET.Element, system: dict, names: dict, step: float) -> None:
    """Append OMSimulator's fixed-step annotation and ours to the root ``ssd:System``."""
    anns = ET.SubElement(sysel, q("ssd", "Annotations"))
    oms = ET.SubElement(anns, q("ssc", "Annotation"), {"type": OMS_ANNOTATION_TYPE})
    info = ET.SubElement(ET.SubElement(oms, q("oms", "Annotations")), q("oms", "SimulationInformation"))
    ET.SubElement(info, q("oms", "FixedStepMaster"),
                  {"description": "oms-ma", "stepSize": repr(step),
                   "absoluteTolerance": "0.0001", "relativeTolerance": "0.0001"})
    ours = ET.SubElement(anns, q("ssc", "Annotation"), {"type": WMR_ANNOTATION_TYPE})
    # Only what differs from a system file's defaults, so an import gives back the same dict.
    timing = {k: system[k] for k, default in _DEFAULTS.items() if system.get(k) not in (None, default)}
    if system.get("order"):
        timing["order"] = " ".join(ssp_name(n) for n in system["order"])
    ET.SubElement(ours, q("wmr", "Timing"), timing)
    for src, dst in system.get("same_step") or ():
        (a, av), (b, bv) = src.split(".", 1), dst.split(".", 1)
        ET.SubElement(ours, q("wmr", "SameStep"), {"startElement": names.get(a, ssp_name(a)),
                                                   "startConnector": av,
                                                   "endElement": names.get(b, ssp_name(b)),
                                                   "endConnector": bv})
    for inst, spec in (system.get("instances") or {}).items():
        table = spec.get("solver")
        if table and inst in names:
            ET.SubElement(ours, q("wmr", "Solver"),
                          {"element": names[inst], **{k: str(v) for k, v in table.items()}})


def read_annotation(state, sysel: ET.Element, spec: dict) -> bool:
    """Put what our annotation on ``sysel`` says into the imported ``spec``; True if there was
    one. A ``wmr:SameStep`` that names no connection of the flat system is skipped with a note."""
    for ann in annotations_of(sysel):
        if ann.get("type") == WMR_ANNOTATION_TYPE:
            break
    else:
        return False
    where = f"ssc:Annotation[{WMR_ANNOTATION_TYPE}]"
    timing = ann.find(q("wmr", "Timing"))
    if timing is not None:
        for key in ("sampling", "algorithm"):
            if timing.get(key):
                spec[key] = timing.get(key)
        if timing.get("order"):
            spec["order"] = [safe_name(n) for n in timing.get("order").split()]
    pairs = {tuple(c) for c in spec.get("connections", [])}
    same = []
    for el in ann.findall(q("wmr", "SameStep")):
        pair = (f"{safe_name(el.get('startElement', ''))}.{el.get('startConnector')}",
                f"{safe_name(el.get('endElement', ''))}.{el.get('endConnector')}")
        if pair in pairs:
            same.append(pair)
        else:
            state.notes.append(f"{state.path}: {where}: '=>' {pair[0]} -> {pair[1]} names no "
                               f"connection of the system; skipped")
    if same:
        spec["same_step"] = same
    for el in ann.findall(q("wmr", "Solver")):
        inst = spec["instances"].get(safe_name(el.get("element", "")))
        if inst is not None:
            inst["solver"] = {k: _number(k, el.get(k)) for k in _SOLVER_KEYS if el.get(k) is not None}
    return True


def _number(key: str, text: str):
    if key == "method":
        return text
    return int(text) if key == "max_event_iterations" else float(text)


def host_note(system: dict, where) -> str | None:
    """One line on what a host other than wmr-cosim does with the timing of ``system`` (in the
    archive ``where``), or None when it steps the system as we do (sampled, no connection
    passed within the step)."""
    same = system.get("same_step") or []
    newest = (system.get("sampling") or "sampled") == "newest"
    if not same and not newest:
        return None
    what = []
    if same:
        shown = ", ".join(f"{a} => {b}" for a, b in same[:3]) + (", ..." if len(same) > 3 else "")
        what.append(f"{len(same)} '=>' connection{'s' if len(same) > 1 else ''} ({shown}) "
                    f"arrive{'' if len(same) > 1 else 's'} one macro step late there")
    if newest:
        what.append("sampling = \"newest\" (Gauss-Seidel's preview) is not reproduced")
    return (f"{where}: the timing is kept in the archive's {WMR_ANNOTATION_TYPE} annotation, "
            f"which only wmr-cosim reads; "
            f"libcosim, ecos and OMSimulator step every FMU from the values at t_k (Jacobi), "
            f"so {' and '.join(what)}")


__all__ = ["write_annotations", "read_annotation", "host_note", "solver_table", "NS"]
