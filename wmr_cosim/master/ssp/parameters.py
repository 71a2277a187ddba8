"""Parameter bindings: the values an SSD binds to connectors and FMU variables.

Bindings (``ssd:ParameterBinding``) on components and systems are applied, inline
(``ssd:ParameterValues``) or from ``.ssv`` files, with ``prefix``, a parameter mapping
(:mod:`.ssm`), hierarchical names (``inst.var``, ``sub.inst.var``, a system's own connectors)
and ``ssv`` units converted to the target's unit. SSP's precedence: lower levels first, then an
element's own bindings in order, so later bindings win over earlier ones and higher levels over
lower ones; every binding is applied, not only the first (unless ``--parameter-set NAME`` picks
sets by name). A name that matches nothing is an error (SSP would ignore it: a misspelt name must
not go unnoticed). Binding types other than parameter sets and ``sourceBase="component"`` are
refused, and so are values for outputs or constants, and values of another type than the
variable's.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any

from .common import PARAMETER_SET_TYPE, is_, q
from .model import Component, ImportState, Node, System, Value
from .ssm import mapping
from .ssv import parameter_set_values


def apply_bindings(state: ImportState, element) -> None:
    """Lower levels first, then this element's own bindings in order: later bindings and
    higher levels win (SSP's precedence)."""
    if isinstance(element, System):
        for e in element.elements.values():
            apply_bindings(state, e)
    for b, member, where in element.bindings:
        binding(state, element, b, member, where)


def binding(state: ImportState, scope, el: ET.Element, member: str, where: str) -> None:
    """Apply the ``ssd:ParameterBinding`` ``el`` of ``scope`` (in SSD ``member``)."""
    state.check_children(el, where, {"ParameterValues", "ParameterMapping", "Annotations",
                                     "MetaData", "Signature"})
    pset, where = _parameter_set(state, el, member, where)
    if pset is None:
        return
    if state.parameter_set is not None and pset.get("name") != state.parameter_set:
        return
    entries_of = mapping(state, el.find(q("ssd", "ParameterMapping")), member, where)
    prefix = el.get("prefix", "")
    params, local_units = parameter_set_values(pset, where, state.refuse)
    for pname, value in params:
        name = prefix + pname
        entries = entries_of.get(name, entries_of.get(pname)) if entries_of else None
        for target, transform, suppress, mwhere in entries or [(name, None, False, where)]:
            key = resolve(state, scope, target)
            if key is None:
                raise state.refuse(mwhere, f"parameter {target!r} matches no connector or "
                                           f"variable of {describe(scope)}")
            state.values[key] = bound_value(state, value, state.nodes[key], transform, suppress,
                                            local_units, f"{mwhere}, parameter {target!r}")


def _parameter_set(state: ImportState, el: ET.Element, member: str, where: str):
    """(the ssv:ParameterSet a binding gives, or None; the binding's ``where``)."""
    err = state.err(where)
    btype = el.get("type", PARAMETER_SET_TYPE)
    if btype != PARAMETER_SET_TYPE:
        raise state.refuse(where, f"parameter source type {btype!r} is not supported (only "
                                  f"{PARAMETER_SET_TYPE})")
    if el.get("sourceBase", "SSD") != "SSD":
        raise state.refuse(where, f"sourceBase={el.get('sourceBase')!r} is not supported "
                                  "(sources relative to the SSD only)")
    source = el.get("source")
    inline = el.find(q("ssd", "ParameterValues"))
    if source is not None and inline is not None:
        raise state.refuse(where, "has both a source and inline ParameterValues")
    if source is not None:
        set_member = state.archive.member(source, member, err)
        where = f"{where} ({set_member})"
        pset = state.parse_xml(state.archive.read(set_member, err), set_member, where)
        if not is_(pset, "ssv", "ParameterSet"):
            raise state.refuse(where, f"{set_member} is not an ssv:ParameterSet")
        return pset, where
    if inline is not None:
        sets = list(inline)
        if not sets:
            return None, where
        if len(sets) != 1 or not is_(sets[0], "ssv", "ParameterSet"):
            raise state.refuse(where, "ssd:ParameterValues must hold one ssv:ParameterSet")
        return sets[0], where
    return None, where


def describe(scope) -> str:
    kind = "system" if isinstance(scope, System) else "component"
    return f"{kind} {scope.name!r}"


def resolve(state: ImportState, scope, name: str) -> tuple | None:
    """The node a parameter name of a binding on ``scope`` names (SSP's hierarchical
    names: a system's own connector, ``element.connector``, ``sub.element.variable``)."""
    if isinstance(scope, Component):
        if name in scope.variables:
            return state.var_node(scope, name).key
        return None
    if name in scope.connectors:
        return scope.path + (name,)
    best = max((e for e in scope.elements if name.startswith(e + ".")), key=len, default=None)
    if best is None:
        return None
    return resolve(state, scope.elements[best], name[len(best) + 1:])


def bound_value(state: ImportState, v: Value, node: Node, transform, suppress: bool,
                local_units: dict, where: str) -> Value:
    """The value a binding gives ``node``: converted to its unit, then transformed."""
    value, unit = v.value, v.unit
    if v.type == "Real" and not suppress and unit and node.unit and unit != node.unit:
        f, o = state.units.conversion(unit, node.unit, where, local_units)
        value = f * value + o
    if node.unit:
        unit = node.unit
    if transform is not None:
        kind = transform[0]
        if kind == "linear":
            if v.type not in ("Real", "Integer"):
                raise state.refuse(where, f"ssc:LinearTransformation on a {v.type} value")
            value = transform[1] * value + transform[2]
            return Value("Real", value, unit, where)
        expect = {"BooleanMappingTransformation": "Boolean", "IntegerMappingTransformation": "Integer",
                  "EnumerationMappingTransformation": "EnumName"}[kind]
        if v.type != expect:
            raise state.refuse(where, f"ssc:{kind} on a {v.type} value")
        if value not in transform[1]:
            raise state.refuse(where, f"ssc:{kind} has no entry for value {value!r}")
        value = transform[1][value]
    return Value(v.type, value, unit, where)


def fmu_value(state: ImportState, node: Node, v: Value, where: str) -> Any:
    """``v`` as a start value of the FMU variable ``node`` (type checked and converted)."""
    comp, var = node.comp, node.key[-1]
    info = comp.variables[var]
    if info["causality"] not in ("parameter", "input") or info["variability"] == "constant":
        raise state.refuse(where, f"{comp.member} variable {var!r} has causality "
                                  f"{info['causality']} and variability {info['variability']}; "
                                  "wmr-cosim sets values of parameters and inputs only")
    t = info["type"]
    bad = state.refuse(where, f"a {v.type} value {v.value!r} for the {t} variable {var!r}")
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
        return _enumeration_value(state, comp, var, info, v, where, bad)
    if t == "Boolean":
        if v.type != "Boolean":
            raise bad
        return bool(v.value)
    if t == "String" and v.type == "String":
        return v.value
    raise bad


def _enumeration_value(state: ImportState, comp: Component, var: str, info: dict, v: Value,
                       where: str, bad) -> int:
    items = comp.interface.enums.get(info["declaredType"], {})
    if v.type == "EnumName":
        if v.value not in items:
            raise state.refuse(where, f"{v.value!r} is not an item of {var!r}'s enumeration "
                                      f"{info['declaredType']} ({', '.join(items) or 'none'})")
        return items[v.value]
    if v.type == "Integer":
        return int(v.value)
    raise bad
