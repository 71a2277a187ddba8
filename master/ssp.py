"""SSP 1.0 export and import of a co-simulation system, independent of the master engine.

The system is a plain, engine-neutral dict::

    {
        "instances": {name: {"fmu": path, "parameters": {var: value}}},
        "connections": [("a.out", "b.in"), ...],
        "start": float, "stop": float, "step": float,
    }

An instance may also carry ``"decimation": n`` (it steps every ``n`` base steps); it is
written as the OSP ``osp:StepSizeHint`` annotation (``n * step`` seconds).

The archive (``.ssp``) is a zip holding ``SystemStructure.ssd`` and the FMUs under
``resources/``. The SSD uses the literal prefixes ``ssd:``, ``ssc:``, ``ssv:`` and
``osp:`` because both libcosim (boost::property_tree) and ecos (pugixml) match element
names textually, prefix included. What each host needs, found by reading their parsers
and by running them (see ``docs/interop.md``):

* root ``ssd:SystemStructureDescription`` with ``name`` and ``version="1.0"`` (ecos
  rejects any other version; libcosim requires both attributes);
* a ``ssd:Connector`` (with a ``ssc:Real``/``ssc:Integer``/... type child) for every
  variable used in a connection: both hosts reject connections to undeclared connectors.
  We declare every input, output and parameter of each FMU;
* parameter values inline, ``ssd:ParameterBindings/ssd:ParameterBinding/
  ssd:ParameterValues/ssv:ParameterSet/ssv:Parameters/ssv:Parameter/ssv:Real@value``.
  libcosim applies the first parameter set of each component by default; ecos applies a
  set only when its name is passed to ``init`` (we always name it ``initialValues``);
* the step size: SSP 1.0 has no field for it. libcosim reads
  ``ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation[@type="com.opensimulationplatform"]
  /osp:Algorithm/osp:FixedStepAlgorithm@baseStepSize``; ecos takes it as an API argument.

Only the standard library is used.
"""

from __future__ import annotations

import math
import os
import shutil
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

__all__ = ["SspError", "export_ssp", "import_ssp", "read_model_variables", "PARAMETER_SET_NAME"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
OSP_ANNOTATION_TYPE = "com.opensimulationplatform"
PARAMETER_SET_NAME = "initialValues"
SSD_NAME = "SystemStructure.ssd"
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
_KINDS = {"input": "input", "output": "output", "parameter": "parameter",
          "calculatedParameter": "calculatedParameter"}

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


class SspError(ValueError):
    """An invalid system or SSP archive; the message names the file, instance and variable."""


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


# --------------------------------------------------------------------------- FMU metadata

def read_model_variables(fmu_path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """Read the scalar variables of an FMI 2.0 FMU.

    Returns
    -------
    dict
        ``{name: {"causality": ..., "variability": ..., "type": "Real"|..., "start": str|None}}``
        in modelDescription order.

    Raises
    ------
    SspError
        If the file is missing, not a zip, or has no modelDescription.xml.
    """
    fmu_path = Path(fmu_path)
    if not fmu_path.is_file():
        raise SspError(f"{fmu_path}: FMU file not found; build the FMUs first or fix the path")
    try:
        with zipfile.ZipFile(fmu_path) as z:
            xml = z.read("modelDescription.xml")
    except (zipfile.BadZipFile, KeyError) as exc:
        raise SspError(f"{fmu_path}: not an FMU (no modelDescription.xml in a zip): {exc}") from exc
    root = ET.fromstring(xml)
    out: dict[str, dict[str, str]] = {}
    for sv in root.iter("ScalarVariable"):
        typ = next((c for c in sv if c.tag in _TYPES), None)
        out[sv.get("name")] = {
            "causality": sv.get("causality", "local"),
            "variability": sv.get("variability", "continuous"),
            "type": typ.tag if typ is not None else "Real",
            "start": typ.get("start") if typ is not None else None,
        }
    return out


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
    resources: dict[str, Path] = {}  # resource name -> file
    sources: dict[str, str] = {}
    for inst, spec in instances.items():
        if not inst or "." in inst or not isinstance(inst, str):
            raise SspError(f"{out_path}: instance name {inst!r} must be a non-empty string without '.'")
        fmu = Path(spec["fmu"]).resolve()
        variables[inst] = read_model_variables(fmu)
        res = fmu.name
        if res in resources and resources[res] != fmu:
            res = f"{inst}_{fmu.name}"
        resources[res] = fmu
        sources[inst] = f"resources/{res}"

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

    root = ET.Element(_q("ssd", "SystemStructureDescription"), {"name": name, "version": "1.0"})
    sysel = ET.SubElement(root, _q("ssd", "System"), {"name": name})
    elements = ET.SubElement(sysel, _q("ssd", "Elements"))
    for inst, spec in instances.items():
        comp = ET.SubElement(elements, _q("ssd", "Component"), {
            "name": inst, "source": sources[inst],
            "type": "application/x-fmu-sharedlibrary"})
        connectors = ET.SubElement(comp, _q("ssd", "Connectors"))
        for var, info in variables[inst].items():
            kind = _KINDS.get(info["causality"])
            if kind is None:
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
    if conns:
        cel = ET.SubElement(sysel, _q("ssd", "Connections"))
        for a, av, b, bv in conns:
            ET.SubElement(cel, _q("ssd", "Connection"), {
                "startElement": a, "startConnector": av, "endElement": b, "endConnector": bv})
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

def _parse_value(typ: str, text: str | None, where: str) -> Any:
    if text is None:
        raise SspError(f"{where}: parameter has no value attribute")
    try:
        if typ == "Real":
            return float(text)
        if typ in ("Integer", "Enumeration"):
            return int(text)
        if typ == "Boolean":
            if text.strip().lower() in ("true", "1"):
                return True
            if text.strip().lower() in ("false", "0"):
                return False
            raise ValueError(text)
    except ValueError as exc:
        raise SspError(f"{where}: bad {typ} value {text!r}") from exc
    return text


def _parameter_set(pset: ET.Element, where: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    params = pset.find(_q("ssv", "Parameters"))
    for p in (params if params is not None else []):
        pname = p.get("name")
        typed = next((c for c in p if c.tag.startswith(f"{{{NS['ssv']}}}")), None)
        if typed is None:
            raise SspError(f"{where}: parameter {pname!r} has no typed value element")
        typ = typed.tag.split("}", 1)[1]
        out[pname] = _parse_value(typ, typed.get("value"), f"{where}: parameter {pname!r}")
    return out


def import_ssp(ssp_path: str | os.PathLike, out_dir: str | os.PathLike, *,
               parameter_set: str | None = None,
               default_step: float | None = None) -> dict:
    """Read an SSP 1.0 archive (or a folder holding SystemStructure.ssd) into the neutral dict.

    The FMUs are extracted to ``out_dir/resources/`` and the returned ``"fmu"`` paths
    point there (so ``import_ssp(export_ssp(x))`` equals ``x`` except for those paths,
    whose files are byte-identical).

    Parameters
    ----------
    ssp_path : path-like
        ``.ssp`` zip or a folder with ``SystemStructure.ssd``.
    out_dir : path-like
        Where to extract the resources (created if missing).
    parameter_set : str, optional
        Name of the parameter set to read per component; default: the first one
        (libcosim's rule).
    default_step : float, optional
        Used when the SSD carries no ``osp:FixedStepAlgorithm`` step size.

    Raises
    ------
    SspError
        On a malformed archive, a connection to an undeclared component, or no step size.
    """
    ssp_path = Path(ssp_path)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if ssp_path.is_dir():
        base = ssp_path
        ssd_file = base / SSD_NAME
        if not ssd_file.is_file():
            raise SspError(f"{ssp_path}: no {SSD_NAME} in this folder")

        def extract(source: str) -> Path:
            dst = out_dir / source
            dst.parent.mkdir(parents=True, exist_ok=True)
            src = base / source
            if not src.is_file():
                raise SspError(f"{ssp_path}: component source {source!r} not found")
            if src.resolve() != dst.resolve():
                shutil.copyfile(src, dst)
            return dst

        return _import(ssp_path, ssd_file.read_bytes(), extract, parameter_set, default_step)

    if not ssp_path.is_file():
        raise SspError(f"{ssp_path}: SSP file not found")
    try:
        zf = zipfile.ZipFile(ssp_path)
    except zipfile.BadZipFile as exc:
        raise SspError(f"{ssp_path}: not an SSP archive (not a zip)") from exc
    with zf:
        try:
            xml = zf.read(SSD_NAME)
        except KeyError as exc:
            raise SspError(f"{ssp_path}: no {SSD_NAME} at the root of the archive") from exc

        def extract_zip(source: str) -> Path:
            name = source[2:] if source.startswith("./") else source
            if name.startswith("/") or ".." in Path(name).parts:
                raise SspError(f"{ssp_path}: component source {source!r} points outside the archive")
            try:
                data = zf.read(name)
            except KeyError as exc:
                raise SspError(f"{ssp_path}: component source {source!r} is not in the archive") from exc
            dst = out_dir / name
            dst.parent.mkdir(parents=True, exist_ok=True)
            dst.write_bytes(data)
            return dst

        return _import(ssp_path, xml, extract_zip, parameter_set, default_step)


def _import(ssp_path: Path, xml: bytes, extract, parameter_set: str | None,
            default_step: float | None) -> dict:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise SspError(f"{ssp_path}: {SSD_NAME} is not valid XML: {exc}") from exc
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise SspError(f"{ssp_path}: root element is {root.tag!r}, expected ssd:SystemStructureDescription "
                       "(SSP 1.0 namespace)")
    sysel = root.find(_q("ssd", "System"))
    if sysel is None:
        raise SspError(f"{ssp_path}: no ssd:System")
    instances: dict[str, dict] = {}
    connectors: dict[str, set[str]] = {}
    elements = sysel.find(_q("ssd", "Elements"))
    for comp in (elements if elements is not None else []):
        if comp.tag != _q("ssd", "Component"):
            continue
        name = comp.get("name")
        source = comp.get("source")
        if not name or not source:
            raise SspError(f"{ssp_path}: a ssd:Component lacks name or source")
        where = f"{ssp_path}: component {name!r}"
        spec: dict[str, Any] = {"fmu": str(extract(source)), "parameters": {}}
        cons = comp.find(_q("ssd", "Connectors"))
        connectors[name] = {c.get("name") for c in (cons if cons is not None else [])}
        sets = comp.findall(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}")
        chosen = None
        for b in sets:
            pset = b.find(f"{_q('ssd', 'ParameterValues')}/{_q('ssv', 'ParameterSet')}")
            if pset is None and b.get("source"):
                src = b.get("source")
                ssv_path = extract(src)
                pset = ET.parse(ssv_path).getroot()
                if pset.tag != _q("ssv", "ParameterSet"):
                    raise SspError(f"{where}: {src} is not an ssv:ParameterSet")
            if pset is None:
                continue
            if parameter_set is None or pset.get("name") == parameter_set:
                chosen = pset
                break
        if chosen is not None:
            spec["parameters"] = _parameter_set(chosen, where)
        for ann in comp.findall(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}"):
            if ann.get("type") == OSP_ANNOTATION_TYPE:
                hint = ann.find(_q("osp", "StepSizeHint"))
                if hint is not None:
                    spec["_hint"] = float(hint.get("value"))
        instances[name] = spec

    connections: list[tuple[str, str]] = []
    cel = sysel.find(_q("ssd", "Connections"))
    for c in (cel if cel is not None else []):
        a, av = c.get("startElement"), c.get("startConnector")
        b, bv = c.get("endElement"), c.get("endConnector")
        for e, v in ((a, av), (b, bv)):
            if e not in instances:
                raise SspError(f"{ssp_path}: connection {a}.{av} -> {b}.{bv}: no component {e!r}")
            if v not in connectors[e]:
                raise SspError(f"{ssp_path}: connection {a}.{av} -> {b}.{bv}: component {e!r} declares "
                               f"no connector {v!r}")
        connections.append((f"{a}.{av}", f"{b}.{bv}"))

    start, stop, step = 0.0, None, None
    exp = root.find(_q("ssd", "DefaultExperiment"))
    if exp is not None:
        start = float(exp.get("startTime", 0.0))
        stop = float(exp.get("stopTime")) if exp.get("stopTime") is not None else None
        for ann in exp.findall(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}"):
            if ann.get("type") == OSP_ANNOTATION_TYPE:
                fs = ann.find(f"{_q('osp', 'Algorithm')}/{_q('osp', 'FixedStepAlgorithm')}")
                if fs is not None:
                    step = float(fs.get("baseStepSize"))
    if step is None:
        if default_step is None:
            raise SspError(f"{ssp_path}: no step size (ssd:DefaultExperiment annotation "
                           "osp:FixedStepAlgorithm@baseStepSize); pass default_step=")
        step = float(default_step)
    for spec in instances.values():
        hint = spec.pop("_hint", None)
        if hint is not None and hint > 0:
            spec["decimation"] = max(1, round(hint / step))

    system: dict[str, Any] = {"instances": instances, "connections": connections,
                              "start": start, "step": step}
    if stop is not None:
        system["stop"] = stop
    return system
