"""What every file of the SSP package shares: its error, SSP's namespaces and media types, and
helpers for reading SSP's XML (qualified tags, typed attributes, SSP types as FMI types).

The SSD we write uses the literal prefixes ``ssd:``, ``ssc:``, ``ssv:``, ``osp:`` (and ``oms:``,
``wmr:`` in the annotations): both
libcosim (boost::property_tree) and ecos (pugixml) match element names textually, prefix
included. Registering them here, once, makes ElementTree write them.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    # OMSimulator's annotations (its fixed-step master) and ours (the timing: .timing)
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
    "wmr": "https://github.com/wmr-cosim/wmr-cosim/ssp-annotations/1",
}
#: Namespaces only read (never written, so not registered as prefixes).
NS_READ = {
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
}
OSP_ANNOTATION_TYPE = "com.opensimulationplatform"
OMS_ANNOTATION_TYPE = "org.openmodelica"
WMR_ANNOTATION_TYPE = "org.wmr-cosim"
PARAMETER_SET_NAME = "initialValues"
SSD_NAME = "SystemStructure.ssd"
#: Stop time [s] of an archive whose DefaultExperiment has no stopTime (FMI's default too).
DEFAULT_STOP_TIME = 1.0
FMU_TYPE = "application/x-fmu-sharedlibrary"
SSD_TYPE = "application/x-ssp-definition"
SSP_TYPE = "application/x-ssp-package"
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
PARAMETER_MAPPING_TYPE = "application/x-ssp-parameter-mapping"
#: The transformations SSP defines (on connections and parameter mappings).
TRANSFORMATIONS = ("LinearTransformation", "BooleanMappingTransformation",
                   "IntegerMappingTransformation", "EnumerationMappingTransformation")

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


class SspError(ValueError):
    """An invalid system or SSP archive; the message names the file, instance and variable."""


# --------------------------------------------------------------------------- tags

_PREFIX_OF = {uri: p for p, uri in (NS | NS_READ).items()}


def q(prefix: str, tag: str) -> str:
    """``{namespace}tag`` for ``prefix:tag``."""
    return f"{{{(NS | NS_READ)[prefix]}}}{tag}"


def split_tag(tag: str) -> tuple[str | None, str]:
    if tag.startswith("{"):
        uri, local = tag[1:].split("}", 1)
        return uri, local
    return None, tag


def show(tag: str) -> str:
    """``ssd:Component`` for ``{ssd namespace}Component``."""
    uri, local = split_tag(tag)
    if uri is None:
        return local
    prefix = _PREFIX_OF.get(uri)
    return f"{prefix}:{local}" if prefix else f"{{{uri}}}{local}"


def is_(el: ET.Element, prefix: str, *locals_: str) -> bool:
    """Whether ``el`` is one of ``prefix:local`` for ``locals_``."""
    uri, local = split_tag(el.tag)
    return uri == (NS | NS_READ)[prefix] and local in locals_


def local(el: ET.Element) -> str:
    return split_tag(el.tag)[1]


def annotations_of(el: ET.Element) -> list[ET.Element]:
    """The ``ssd:Annotations/ssc:Annotation`` children of ``el``."""
    return el.findall(f"{q('ssd', 'Annotations')}/{q('ssc', 'Annotation')}")


# --------------------------------------------------------------------------- values

_REAL = {"Real", "Float64", "Float32"}
_INTEGER = {"Integer", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"}


def ssp_type(local_: str) -> str | None:
    """The FMI 2.0 type of an SSP 1.0/2.0 type element (Float64 -> Real, Int8 -> Integer)."""
    if local_ in _REAL:
        return "Real"
    if local_ in _INTEGER:
        return "Integer"
    if local_ in ("Boolean", "String", "Enumeration"):
        return local_
    return None


def bool_attr(text: str | None) -> bool:
    return (text or "").strip().lower() in ("true", "1")


def float_attr(el: ET.Element, name: str, default: float | None, err) -> float | None:
    """Attribute ``name`` of ``el`` as a finite number (``default`` if absent); ``err(message)``
    makes the error to raise."""
    text = el.get(name)
    if text is None:
        return default
    try:
        v = float(text)
    except ValueError:
        raise err(f"{show(el.tag)}@{name} = {text!r} is not a number") from None
    if not math.isfinite(v):
        raise err(f"{show(el.tag)}@{name} = {text!r} is not finite")
    return v
