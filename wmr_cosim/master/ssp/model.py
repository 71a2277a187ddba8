"""What an SSP import has read: the hierarchy of systems and components, their connectors and
connections, the values bound to them, and the state every step of the import shares.

Every connector anywhere in the hierarchy is a node keyed by its path (``("sub", "gain", "u")``
for connector ``u`` of component ``gain`` in system ``sub``; a system's own connectors end in
the connector name too); a connection is an edge from the node whose value it carries to the
node it feeds. The import refuses what it cannot honour with one line naming the archive and the
element (:meth:`ImportState.refuse`).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .common import NS, NS_READ, SspError, show, split_tag
from .units import Units


@dataclass
class Connector:
    name: str
    kind: str
    type: str | None
    unit: str | None
    where: str


@dataclass
class Component:
    name: str
    path: tuple[str, ...]
    where: str
    member: str                   # the FMU inside the archive
    implementation: str
    connectors: dict[str, Connector] = field(default_factory=dict)
    bindings: list = field(default_factory=list)    # (ssd:ParameterBinding, SSD member, where)
    hint: float | None = None     # osp:StepSizeHint [s]
    fmu: Path | None = None
    interface: Any = None         # the FMU's wmr_cosim.fmi.Interface
    decimation: int = 1

    @property
    def variables(self) -> dict:
        return self.interface.variables


@dataclass
class System:
    name: str
    path: tuple[str, ...]
    where: str
    connectors: dict[str, Connector] = field(default_factory=dict)
    elements: dict[str, Any] = field(default_factory=dict)
    bindings: list = field(default_factory=list)
    oms_step: float | None = None
    oms_variable: bool = False
    oms_solver: str | None = None


@dataclass
class Node:
    """A connector (or a bound FMU variable) anywhere in the hierarchy."""
    key: tuple[str, ...]
    kind: str | None
    unit: str | None
    type: str | None
    comp: Component | None = None   # set for an FMU variable
    system: System | None = None    # set for a system's own connector
    where: str = ""


@dataclass
class Edge:
    src: tuple[str, ...]
    dst: tuple[str, ...]
    linear: tuple[float, float] | None
    suppress: bool
    where: str


@dataclass
class Value:
    type: str            # Real, Integer, Boolean, String, EnumName
    value: Any
    unit: str | None
    where: str


def label(key: tuple[str, ...]) -> str:
    return ".".join(key)


class ImportState:
    """The archive being imported and everything read from it so far."""

    def __init__(self, ssp_path: Path, archive, parameter_set: str | None, notes: list):
        self.path, self.archive, self.parameter_set, self.notes = ssp_path, archive, parameter_set, notes
        self.units = Units(self.refuse)
        self.components: list[Component] = []
        self.systems: list[System] = []
        self.nodes: dict[tuple, Node] = {}
        self.edges: list[Edge] = []
        self.incoming: dict[tuple, Edge] = {}
        self.values: dict[tuple, Value] = {}
        self.ssds_open: list[str] = []

    # -- errors ----------------------------------------------------------------------

    def err(self, where: str):
        """A function making the error for ``where`` from a message."""
        def make(msg: str) -> SspError:
            return SspError(f"{self.path}: {where}: {msg}")
        return make

    def refuse(self, where: str, msg: str) -> SspError:
        return SspError(f"{self.path}: {where}: {msg}")

    def check_children(self, el: ET.Element, where: str, allowed: set, prefixes=("ssd",)) -> None:
        """Refuse any child of ``el`` that SSP does not define there."""
        for c in el:
            uri, local = split_tag(c.tag)
            if local in allowed and (uri in {(NS | NS_READ)[p] for p in prefixes}
                                     or local in ("MetaData", "Signature")):
                continue
            raise self.refuse(where, f"<{show(c.tag)}> is not an element SSP defines here; "
                                     "it is not supported")

    def parse_xml(self, data: bytes, member: str, where: str) -> ET.Element:
        try:
            return ET.fromstring(data)
        except ET.ParseError as exc:
            raise self.refuse(where, f"{member} is not valid XML: {exc}") from None

    # -- nodes -----------------------------------------------------------------------

    def add_node(self, key: tuple, conn: Connector, *, comp=None, system=None) -> Node:
        node = Node(key=key, kind=conn.kind, unit=conn.unit, type=conn.type, comp=comp,
                    system=system, where=conn.where)
        self.nodes[key] = node
        return node

    def var_node(self, comp: Component, var: str) -> Node:
        """The node of FMU variable ``var`` of ``comp`` (made if no connector declared it)."""
        key = comp.path + (var,)
        node = self.nodes.get(key)
        if node is None:
            v = comp.variables[var]
            node = Node(key=key, kind=v["causality"], unit=v["unit"], type=v["type"], comp=comp,
                        where=f"{comp.where} variable {var!r}")
            self.nodes[key] = node
        return node
