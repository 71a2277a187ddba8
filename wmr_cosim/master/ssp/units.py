"""Units: their definitions and the conversions an import applies.

A unit is defined by the SSD (``ssd:Units``), by a parameter set (``ssv:Units``, for its own
values) or by an FMU (``UnitDefinitions``), looked up in that order; two units convert into
each other when their base units have the same exponents (``value_b = factor * value_a +
offset``). A unit without a definition, or of other dimensions, is refused. On a connection the
conversion comes before the connection's ``ssc:LinearTransformation``, and there is none with
``suppressUnitConversion``.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

from wmr_cosim.fmi import base_unit

from .common import is_, q


def unit_table(units: ET.Element | None) -> dict[str, tuple]:
    """``{name: base unit}`` of the ``ssc:Unit`` children of ``units`` (ssd:Units, ssv:Units)."""
    table = {}
    for u in (units if units is not None else []):
        if is_(u, "ssc", "Unit"):
            table[u.get("name")] = base_unit(u.find(q("ssc", "BaseUnit")))
    return table


class Units:
    """The unit definitions of the SSDs and FMUs read so far; ``refuse(where, message)`` makes
    the error to raise."""

    def __init__(self, refuse):
        self.refuse = refuse
        self.ssd: dict[str, tuple] = {}
        self.fmu: dict[str, tuple] = {}

    def add_ssd(self, units: ET.Element | None) -> None:
        """An SSD's ``ssd:Units`` (the first definition of a name counts)."""
        for u in (units if units is not None else []):
            if is_(u, "ssc", "Unit"):
                self.ssd.setdefault(u.get("name"), base_unit(u.find(q("ssc", "BaseUnit"))))

    def add_fmu(self, units: dict[str, tuple]) -> None:
        for u, d in units.items():
            self.fmu.setdefault(u, d)

    def definition(self, name: str, local: dict, where: str) -> tuple:
        for table in (local, self.ssd, self.fmu):
            if name in table:
                return table[name]
        raise self.refuse(where, f"unit {name!r} has no definition (ssd:Units, ssv:Units or the "
                                 "FMUs' UnitDefinitions); cannot convert")

    def conversion(self, a: str, b: str, where: str, local=None) -> tuple[float, float]:
        """(factor, offset) with value_b = factor * value_a + offset."""
        ea, fa, oa = self.definition(a, local or {}, where)
        eb, fb, ob = self.definition(b, local or {}, where)
        if ea != eb:
            raise self.refuse(where, f"units {a!r} and {b!r} are of different dimensions; "
                                     "cannot convert")
        return fa / fb, (oa - ob) / fb

    def compose(self, edges: list, unit: str | None, nodes: dict) -> tuple[float, float, str | None]:
        """The affine map of a chain of connections ``edges`` (over ``nodes``) carrying a value
        in ``unit``: unit conversion (unless suppressed), then each connection's linear
        transformation; and the unit the value ends in."""
        f, o = 1.0, 0.0
        for e in edges:
            dst_unit = nodes[e.dst].unit
            if not e.suppress and unit and dst_unit and unit != dst_unit:
                cf, co = self.conversion(unit, dst_unit, e.where)
                f, o = cf * f, cf * o + co
            if dst_unit:
                unit = dst_unit
            if e.linear is not None:
                lf, lo = e.linear
                f, o = lf * f, lf * o + lo
        return f, o, unit
