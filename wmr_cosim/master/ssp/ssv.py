"""Parameter sets (``ssv:ParameterSet``, inline or in ``.ssv`` files): their values and units.

A parameter holds one typed value (``ssv:Real``, ``ssv:Float64``, ``ssv:Integer``, ``ssv:Int32``,
..., ``ssv:Boolean``, ``ssv:String``, ``ssv:Enumeration``, the last by item name); a Real may
carry a unit, defined in the set's ``ssv:Units`` or elsewhere (:mod:`.units`). Array values
(``Dimension``, several values) and binary values are refused, and so is any element SSP does
not define in a parameter set.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

from .common import NS, bool_attr, is_, local, q, show, split_tag, ssp_type
from .model import Value
from .units import unit_table


def parameter_set_values(pset: ET.Element, where: str, refuse) -> tuple[list, dict]:
    """``([(name, Value)], {unit: base unit})`` of the parameter set ``pset``;
    ``refuse(where, message)`` makes the error to raise."""
    for c in pset:
        if local(c) not in ("Parameters", "Enumerations", "Units", "MetaData", "Signature",
                            "Annotations"):
            raise refuse(where, f"<{show(c.tag)}> is not supported in ssv:ParameterSet")
    local_units = unit_table(pset.find(q("ssv", "Units")))
    out = []
    params = pset.find(q("ssv", "Parameters"))
    for p in (params if params is not None else []):
        if not is_(p, "ssv", "Parameter"):
            raise refuse(where, f"<{show(p.tag)}> is not supported in ssv:Parameters")
        pname = p.get("name")
        pwhere = f"{where}, ssv:Parameter {pname!r}"
        typed = None
        for c in p:
            uri, local_ = split_tag(c.tag)
            if local_ == "Dimension":
                raise refuse(pwhere, "array parameters (Dimension) are not supported")
            if local_ == "Annotations":
                continue
            if uri != NS["ssv"] or typed is not None:
                raise refuse(pwhere, f"<{show(c.tag)}> is not supported here")
            typed = c
        if not pname or typed is None:
            raise refuse(pwhere, "a parameter needs a name and one typed value")
        out.append((pname, typed_value(typed, pwhere, refuse)))
    return out, local_units


def typed_value(el: ET.Element, where: str, refuse) -> Value:
    """The value of a typed element (``ssv:Real value="1.5"``, ...)."""
    local_ = local(el)
    typ = ssp_type(local_)
    if typ is None:
        raise refuse(where, f"ssv:{local_} values are not supported")
    values = [v.get("value") for v in el if local(v) == "Value"]
    if el.get("value") is not None:
        values.append(el.get("value"))
    if typ in ("Real", "Integer", "Boolean") and len(values) == 1:
        values = values[0].split()
    if len(values) != 1:
        raise refuse(where, f"ssv:{local_} needs exactly one value (arrays are not supported)")
    text = values[0]
    try:
        if typ == "Real":
            v = float(text)
            if not math.isfinite(v):
                raise ValueError(text)
            return Value("Real", v, el.get("unit"), where)
        if typ == "Integer":
            return Value("Integer", int(text), None, where)
        if typ == "Boolean":
            if text.strip().lower() not in ("true", "false", "1", "0"):
                raise ValueError(text)
            return Value("Boolean", bool_attr(text), None, where)
    except ValueError:
        raise refuse(where, f"bad ssv:{local_} value {text!r}") from None
    if typ == "Enumeration":
        return Value("EnumName", text, None, where)
    return Value("String", text, None, where)
