"""Write SSP archives for the import tests.

Every archive is spelled out in the test that uses it, as SSD text; these helpers only add the
XML boilerplate (namespaces, declaration) and the connectors of ``SspTestBlock``
(``tests/interop/fmus_src/ssptest_block.py``), and zip the files.
"""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

NAMESPACES = (
    'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
    'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
    'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
    'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping" '
    'xmlns:ssb="http://ssp-standard.org/SSP1/SystemStructureSignalDictionary" '
    'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations" '
    'xmlns:oms="https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"'
)
BLOCK = "resources/SspTestBlock.fmu"
FMUS_SRC = Path(__file__).resolve().parents[1] / "fmus_src"

#: SspTestBlock's variables: name -> (kind, SSP type element).
BLOCK_VARIABLES = {
    "k": ("parameter", "Real"), "c": ("parameter", "Real"), "x0": ("parameter", "Real"),
    "n0": ("parameter", "Integer"), "on": ("parameter", "Boolean"),
    "mode": ("parameter", "Enumeration"),
    "u": ("input", "Real"), "i": ("input", "Integer"), "e": ("input", "Enumeration"),
    "y": ("output", "Real"), "y_mm": ("output", "Real"), "x": ("output", "Real"),
    "t": ("output", "Real"), "j": ("output", "Integer"), "f": ("output", "Enumeration"),
    "b": ("output", "Boolean"), "pk": ("output", "Real"), "pc": ("output", "Real"),
    "pn": ("output", "Integer"), "pmode": ("output", "Enumeration"),
}


def build_block(dest: Path) -> Path:
    """Build SspTestBlock.fmu into ``dest`` (pythonfmu in a subprocess, so the slave script
    is not imported into the test process)."""
    proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                           str(FMUS_SRC / "ssptest_block.py"), "-d", str(dest)],
                          capture_output=True, text=True, timeout=300)
    fmu = dest / "SspTestBlock.fmu"
    if proc.returncode != 0 or not fmu.is_file():
        raise RuntimeError(f"pythonfmu build of ssptest_block.py failed:\n{proc.stdout}\n{proc.stderr}")
    return fmu


def ssd(system: str, *, experiment: str = '<ssd:DefaultExperiment startTime="0" stopTime="0.5"/>',
        units: str = "", version: str = "1.0", name: str = "test") -> str:
    """A SystemStructure.ssd around ``system`` (an ``ssd:System`` element)."""
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<ssd:SystemStructureDescription {NAMESPACES} name="{name}" version="{version}">\n'
            f'{system}\n{units}\n{experiment}\n</ssd:SystemStructureDescription>\n')


def osp_step(step: float, stop: float | str = 0.5) -> str:
    """A DefaultExperiment with libcosim's step annotation."""
    stop_attr = f' stopTime="{stop}"' if stop is not None else ""
    return (f'<ssd:DefaultExperiment startTime="0"{stop_attr}><ssd:Annotations>'
            f'<ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>'
            f'<osp:FixedStepAlgorithm baseStepSize="{step}"/></osp:Algorithm></ssc:Annotation>'
            f'</ssd:Annotations></ssd:DefaultExperiment>')


def oms_step(step: float, wrapper: bool = True) -> str:
    """OMSimulator's system annotation with its fixed-step master (inside an ssd:System)."""
    inner = (f'<oms:SimulationInformation><oms:FixedStepMaster description="oms-ma" '
             f'stepSize="{step:f}" relativeTolerance="0.000100"/></oms:SimulationInformation>')
    if wrapper:
        inner = f"<oms:Annotations>{inner}</oms:Annotations>"
    return (f'<ssd:Annotations><ssc:Annotation type="org.openmodelica">{inner}'
            f'</ssc:Annotation></ssd:Annotations>')


def connectors(*names: str, units: dict | None = None) -> str:
    """``ssd:Connectors`` declaring these SspTestBlock variables."""
    units = units or {}
    out = []
    for n in names:
        kind, typ = BLOCK_VARIABLES[n]
        attrs = f' unit="{units[n]}"' if n in units else ""
        if typ == "Enumeration":
            attrs += ' name="SspMode"'
        out.append(f'<ssd:Connector name="{n}" kind="{kind}"><ssc:{typ}{attrs}/></ssd:Connector>')
    return "<ssd:Connectors>" + "".join(out) + "</ssd:Connectors>"


def params(values: dict, name: str = "values") -> str:
    """An ssv:ParameterSet; a value is a number, a bool, or (type, text[, unit])."""
    out = []
    for n, v in values.items():
        if isinstance(v, tuple):
            typ, text, *unit = v
        elif isinstance(v, bool):
            typ, text, unit = "Boolean", "true" if v else "false", []
        elif isinstance(v, int):
            typ, text, unit = "Integer", str(v), []
        else:
            typ, text, unit = "Real", repr(float(v)), []
        u = f' unit="{unit[0]}"' if unit else ""
        out.append(f'<ssv:Parameter name="{n}"><ssv:{typ} value="{text}"{u}/></ssv:Parameter>')
    return (f'<ssv:ParameterSet version="1.0" name="{name}"><ssv:Parameters>{"".join(out)}'
            f'</ssv:Parameters></ssv:ParameterSet>')


def ssv_file(values: dict, name: str = "values") -> str:
    """A stand-alone .ssv file (an ssv:ParameterSet with its namespace declarations)."""
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            + params(values, name).replace("<ssv:ParameterSet ", f"<ssv:ParameterSet {NAMESPACES} ", 1))


def inline_binding(values: dict, prefix: str | None = None) -> str:
    p = f' prefix="{prefix}"' if prefix is not None else ""
    return (f'<ssd:ParameterBinding{p}><ssd:ParameterValues>{params(values)}'
            f'</ssd:ParameterValues></ssd:ParameterBinding>')


def block(name: str, *conns: str, source: str = BLOCK, bindings: str = "", units=None,
          extra: str = "", attrs: str = "") -> str:
    """An ssd:Component of SspTestBlock with these connectors and ParameterBinding elements."""
    b = f"<ssd:ParameterBindings>{bindings}</ssd:ParameterBindings>" if bindings else ""
    return (f'<ssd:Component name="{name}" type="application/x-fmu-sharedlibrary" '
            f'source="{source}"{attrs}>{connectors(*conns, units=units)}{b}{extra}</ssd:Component>')


def connection(a, b, inner: str = "", attrs: str = "") -> str:
    """``a``/``b`` as ``"element.connector"`` (``".connector"`` for the system's own) or as
    ``(element, connector)`` for element names holding a dot."""
    (ae, ac), (be, bc) = [x if isinstance(x, tuple) else x.split(".", 1) for x in (a, b)]
    sa = f'startElement="{ae}" ' if ae else ""
    eb = f'endElement="{be}" ' if be else ""
    return (f'<ssd:Connection {sa}startConnector="{ac}" {eb}endConnector="{bc}"{attrs}>'
            f'{inner}</ssd:Connection>')


def system(name: str, elements: str, connections: str = "", *, conns: str = "",
           bindings: str = "", annotations: str = "") -> str:
    c = f"<ssd:Connections>{connections}</ssd:Connections>" if connections else ""
    b = f"<ssd:ParameterBindings>{bindings}</ssd:ParameterBindings>" if bindings else ""
    return (f'<ssd:System name="{name}">{conns}{b}<ssd:Elements>{elements}</ssd:Elements>{c}'
            f'{annotations}</ssd:System>')


def write_ssp(path: Path, ssd_text: str, fmu: Path | None, *, files: dict | None = None,
              fmu_name: str = BLOCK) -> Path:
    """Zip ``SystemStructure.ssd``, the block FMU as ``fmu_name`` and any other ``files``."""
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd_text)
        if fmu is not None:
            z.write(fmu, fmu_name)
        for name, data in (files or {}).items():
            z.writestr(name, data)
    return path
