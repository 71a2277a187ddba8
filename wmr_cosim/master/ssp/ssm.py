"""Parameter mappings (``ssd:ParameterMapping``, inline or in ``.ssm`` files).

A mapping entry renames a parameter of the set it belongs to (one source may feed several
targets) and may transform its value: ``ssc:LinearTransformation``,
``ssc:BooleanMappingTransformation``, ``ssc:IntegerMappingTransformation``,
``ssc:EnumerationMappingTransformation``. Mapping types other than SSP's, ``sourceBase``
other than the SSD, and elements SSP does not define in a mapping are refused.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

from .common import (NS, PARAMETER_MAPPING_TYPE, TRANSFORMATIONS, bool_attr, float_attr, is_,
                     local, show, split_tag)


def mapping(state, el: ET.Element | None, member: str, where: str) -> dict:
    """``{source name: [(target, transformation, suppressUnitConversion, where)]}`` of the
    ``ssd:ParameterMapping`` ``el`` of a binding in SSD ``member`` ({} if none)."""
    if el is None:
        return {}
    err = state.err(where)
    mtype = el.get("type", PARAMETER_MAPPING_TYPE)
    if mtype != PARAMETER_MAPPING_TYPE:
        raise state.refuse(where, f"parameter mapping type {mtype!r} is not supported")
    if el.get("sourceBase", "SSD") != "SSD":
        raise state.refuse(where, f"ssd:ParameterMapping sourceBase={el.get('sourceBase')!r} "
                                  "is not supported")
    source = el.get("source")
    if source is not None:
        mmember = state.archive.member(source, member, err)
        where = f"{where} mapping {mmember}"
        root = state.parse_xml(state.archive.read(mmember, err), mmember, where)
    else:
        inner = [c for c in el if not local(c) in ("MetaData", "Signature")]
        if not inner:
            return {}
        if len(inner) != 1:
            raise state.refuse(where, "ssd:ParameterMapping must hold one ssm:ParameterMapping")
        root = inner[0]
        where = f"{where} inline mapping"
    if not is_(root, "ssm", "ParameterMapping"):
        raise state.refuse(where, f"<{show(root.tag)}> is not an ssm:ParameterMapping")
    return _entries(state, root, where)


def _entries(state, root: ET.Element, where: str) -> dict:
    out: dict[str, list] = {}
    for entry in root:
        if local(entry) in ("Annotations", "MetaData", "Signature"):
            continue
        if not is_(entry, "ssm", "MappingEntry"):
            raise state.refuse(where, f"<{show(entry.tag)}> is not supported in a mapping")
        src, dst = entry.get("source"), entry.get("target")
        ewhere = f"{where}, ssm:MappingEntry {src} -> {dst}"
        if not src or not dst:
            raise state.refuse(ewhere, "a mapping entry needs source and target")
        transform = None
        for c in entry:
            uri, local_ = split_tag(c.tag)
            if uri == NS["ssc"] and local_ in TRANSFORMATIONS:
                transform = transformation(state, c, ewhere)
            elif local_ != "Annotations":
                raise state.refuse(ewhere, f"<{show(c.tag)}> is not supported in a mapping entry")
        out.setdefault(src, []).append((dst, transform, bool_attr(entry.get("suppressUnitConversion")),
                                        ewhere))
    return out


def transformation(state, el: ET.Element, where: str) -> tuple:
    """``("linear", factor, offset)`` or ``(kind, {source: target})`` of a transformation."""
    local_ = local(el)
    err = state.err(where)
    if local_ == "LinearTransformation":
        return ("linear", float_attr(el, "factor", 1.0, err), float_attr(el, "offset", 0.0, err))
    table = {}
    for e in el:
        if not is_(e, "ssc", "MapEntry"):
            raise state.refuse(where, f"<{show(e.tag)}> in ssc:{local_}")
        s, t = e.get("source"), e.get("target")
        if s is None or t is None:
            raise state.refuse(where, f"ssc:{local_}: a MapEntry needs source and target")
        if local_ == "BooleanMappingTransformation":
            table[bool_attr(s)] = bool_attr(t)
        elif local_ == "IntegerMappingTransformation":
            try:
                table[int(s)] = int(t)
            except ValueError:
                raise state.refuse(where, f"ssc:{local_}: MapEntry {s!r} -> {t!r} is not integer") from None
        else:
            table[s] = t
    return (local_, table)
