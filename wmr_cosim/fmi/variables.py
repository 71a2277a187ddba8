"""Facts about an FMU's variables: units, direct feedthrough, and the interface the SSP code reads.

Two views of one modelDescription.xml:

- over fmpy's ``ModelDescription`` (what the master runs with): :func:`variable_unit`,
  :func:`feedthrough`, :func:`feedthrough_outputs`;
- over the XML root itself (what the SSP import and export read, without fmpy):
  :func:`interface`, the variables as plain dicts with their units and declared types, the unit
  definitions as base units (:func:`base_unit`, shared with the SSD's own ``ssc:BaseUnit``) and
  the enumeration types.
"""
from __future__ import annotations

from dataclasses import dataclass
from xml.etree import ElementTree

#: The type elements of a ScalarVariable.
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
#: The exponents of a BaseUnit, in the order :func:`base_unit` gives them.
BASE_UNIT_EXPONENTS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


# -- over fmpy's ModelDescription -----------------------------------------------------------

#: The master's transfer type of each FMI 3.0 variable type: what it may be connected to and
#: how it is held (FMI 2.0 types are their own). Int64, UInt32 and UInt64 are "Integer64",
#: held as float64 (exact to 2**53) and connected only to each other.
FMI3_TRANSFER_TYPES = {"Float64": "Real", "Float32": "Real", "Int8": "Integer", "UInt8": "Integer",
                       "Int16": "Integer", "UInt16": "Integer", "Int32": "Integer",
                       "Int64": "Integer64", "UInt32": "Integer64", "UInt64": "Integer64",
                       "Boolean": "Boolean", "String": "String", "Enumeration": "Enumeration",
                       "Binary": "Binary", "Clock": "Clock"}


def transfer_type(sv) -> str:
    """The master's type of a model variable: FMI 2.0's ``Real``, ``Integer``, ``Boolean``,
    ``Enumeration``, ``String``, or for FMI 3.0 :data:`FMI3_TRANSFER_TYPES`'s."""
    return FMI3_TRANSFER_TYPES.get(sv.type, sv.type)


def variable_unit(sv) -> str | None:
    """The unit of a model variable: its own, else its declared type's."""
    if getattr(sv, "unit", None):
        return sv.unit
    dt = getattr(sv, "declaredType", None)
    return getattr(dt, "unit", None) or None


def feedthrough(md) -> dict[str, list[str]]:
    """``{input: [outputs depending on it at the same instant]}`` from a model description.

    An output without a ``dependencies`` attribute depends on every input (FMI 2.0)."""
    inputs = [v for v in md.modelVariables if v.causality == "input"]
    result: dict[str, list[str]] = {v.name: [] for v in inputs}
    for unknown in md.outputs:
        deps = unknown.dependencies
        sources = inputs if deps is None else [d for d in deps if d.causality == "input"]
        for d in sources:
            result[d.name].append(unknown.variable.name)
    return result


def feedthrough_outputs(md) -> set[str]:
    """The outputs that depend on an input at the same instant (see :func:`feedthrough`)."""
    return {o for outs in feedthrough(md).values() for o in outs}


# -- over the XML root ----------------------------------------------------------------------

@dataclass(frozen=True)
class Interface:
    """An FMU's variables, unit definitions and enumeration types, read from its XML.

    Attributes
    ----------
    variables : dict
        ``{name: {"causality", "variability", "type", "start", "unit", "declaredType"}}`` in
        modelDescription order; ``unit`` is the variable's own or its declared type's.
    units : dict
        ``{unit name: base unit}`` (see :func:`base_unit`).
    enums : dict
        ``{enumeration type: {item name: value}}``.
    """

    variables: dict[str, dict[str, str | None]]
    units: dict[str, tuple]
    enums: dict[str, dict[str, int]]


def interface(root: ElementTree.Element) -> Interface:
    """The :class:`Interface` of the modelDescription.xml root ``root`` (FMI 2.0 or 3.0)."""
    if (root.get("fmiVersion") or "").startswith("3."):
        return _interface3(root)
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
        units[u.get("name")] = base_unit(u.find("BaseUnit"))
    variables: dict[str, dict[str, str | None]] = {}
    for sv in root.iter("ScalarVariable"):
        typ = next((c for c in sv if c.tag in TYPES), None)
        declared = typ.get("declaredType") if typ is not None else None
        unit = typ.get("unit") if typ is not None else None
        if unit is None and declared is not None:
            unit = type_units.get(declared)
        variables[sv.get("name")] = {
            "causality": sv.get("causality", "local"),
            "variability": sv.get("variability", "continuous"),
            "type": typ.tag if typ is not None else "Real",
            "start": typ.get("start") if typ is not None else None,
            "unit": unit,
            "declaredType": declared,
        }
    return Interface(variables, units, enums)


def _interface3(root: ElementTree.Element) -> Interface:
    """:func:`interface` of an FMI 3.0 model description: each variable's type as its transfer
    type (Float64 -> Real, ..., Int64 -> Integer for SSP connectors); array variables, clocks
    and Binary variables are left out (SSP connectors cannot carry them here)."""
    type_units: dict[str, str | None] = {}
    enums: dict[str, dict[str, int]] = {}
    for t in root.iter():
        if t.tag in ("Float64Type", "Float32Type"):
            type_units[t.get("name")] = t.get("unit")
        elif t.tag == "EnumerationType":
            enums[t.get("name")] = {it.get("name"): int(it.get("value")) for it in t.iter("Item")}
    units = {u.get("name"): base_unit(u.find("BaseUnit")) for u in root.iter("Unit")}
    variables: dict[str, dict[str, str | None]] = {}
    mv = root.find("ModelVariables")
    for v in (mv if mv is not None else []):
        kind = FMI3_TRANSFER_TYPES.get(v.tag)
        if kind in (None, "Binary", "Clock") or v.find("Dimension") is not None:
            continue
        declared = v.get("declaredType")
        unit = v.get("unit") or (type_units.get(declared) if declared else None)
        variables[v.get("name")] = {
            "causality": v.get("causality", "local"),
            "variability": v.get("variability", "continuous" if kind == "Real" else "discrete"),
            "type": "Integer" if kind == "Integer64" else kind,
            "start": v.get("start"),
            "unit": unit,
            "declaredType": declared,
        }
    return Interface(variables, units, enums)


def base_unit(bu: ElementTree.Element | None) -> tuple:
    """(exponents kg m s A K mol cd rad, factor, offset) of an FMI or SSP BaseUnit."""
    if bu is None:
        return ((0,) * 8, 1.0, 0.0)
    exps = tuple(int(bu.get(k, 0)) for k in BASE_UNIT_EXPONENTS)
    return (exps, float(bu.get("factor", 1.0)), float(bu.get("offset", 0.0)))


# -- FMI 3.0 arrays, flattened ---------------------------------------------------------------

class ArrayElement:
    """One element of an FMI 3.0 array variable, as a scalar variable of its own: named
    ``A[i]`` or ``A[i,j]`` (1-based, row-major, FMI 3.0's structured names), with the array's
    value reference, type, causality and unit, its own start value, and ``index``/``size``
    (its position in the array's values and their number)."""

    def __init__(self, array, indices: tuple[int, ...], index: int, size: int, start):
        self.array, self.index, self.size, self.start = array, index, size, start
        self.name = f"{array.name}[{','.join(str(i) for i in indices)}]"

    def __getattr__(self, attribute):
        return getattr(self.array, attribute)


def _array_shape(sv, by_vr: dict) -> tuple[int, ...]:
    shape = []
    for d in sv.dimensions:
        if d.start is not None:
            shape.append(int(d.start))
        else:
            shape.append(int(by_vr[d.valueReference].start))
    return tuple(shape)


def flatten_arrays(md) -> list[str]:
    """Replace each FMI 3.0 array variable of fmpy's ``md`` by its elements (:class:`ArrayElement`)
    in ``md.modelVariables`` and ``md.outputs`` (dependencies on an array: on each of its
    elements); the sizes are the structural parameters' start values. Returns the arrays' names."""
    import copy
    import itertools

    by_vr = {v.valueReference: v for v in md.modelVariables}
    elements: dict[int, list] = {}
    variables = []
    for v in md.modelVariables:
        if not getattr(v, "dimensions", None):
            variables.append(v)
            continue
        shape = _array_shape(v, by_vr)
        size = 1
        for s in shape:
            size *= s
        starts = str(v.start).split() if v.start is not None else [None] * size
        if len(starts) == 1 and size > 1:
            starts = starts * size
        elements[id(v)] = [ArrayElement(v, tuple(i + 1 for i in idx), k, size, starts[k])
                           for k, idx in enumerate(itertools.product(*(range(s) for s in shape)))]
        variables.extend(elements[id(v)])
    if not elements:
        return []
    md.modelVariables[:] = variables
    outputs = []
    for u in md.outputs:
        deps = None if u.dependencies is None else [
            e for d in u.dependencies for e in elements.get(id(d), [d])]
        for e in elements.get(id(u.variable), [u.variable]):
            w = copy.copy(u)
            w.variable, w.dependencies = e, deps
            outputs.append(w)
    md.outputs[:] = outputs
    return [v.name for v in by_vr.values() if id(v) in elements]
