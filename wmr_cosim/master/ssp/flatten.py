"""The flat system of an import: nested systems flattened, connections followed, values landed.

- **nested systems** are flattened: a component ``gain`` in system ``sub`` becomes instance
  ``sub__gain`` (:mod:`.names`); flattened names that collide are refused;
- **connections** through systems' connectors (empty or missing ``startElement``/``endElement``)
  are followed to the FMU variables at both ends, their transformations composed (unit
  conversion first, :mod:`.units`). A Real connection whose composed map is not the identity (or
  whose FMU units differ) becomes ``a.y -> lt.u``, ``lt.y -> b.u`` through an instance of the
  built-in FMU of :mod:`.linear_transformation`, declared just before its consumer so that the
  Gauss-Seidel order passes the value on in the same step (with ``jacobi`` it adds a step of
  delay). Integer, Boolean and Enumeration connections between variables of the same type
  (Enumerations: the same items) are kept; a transformation on them is refused, and so are
  String connections, type mismatches, and parameter connections from a ``calculatedParameter``;
- **values** bound to system connectors flow along parameter connections to the FMU
  parameters; start values that cannot take effect are notes: a value for an input that a
  connection feeds, a value for a system connector that reaches no FMU variable;
- **decimation**: a component's ``osp:StepSizeHint``, or a nested OMSimulator system's own fixed
  step, as a whole multiple of the base step.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from .linear_transformation import linear_transformation_fmu
from .model import ImportState, Node, System, Value, label
from .names import HIERARCHY_SEPARATOR, safe_name
from .parameters import fmu_value


def upstream(state: ImportState, key: tuple) -> tuple[list, list]:
    """The nodes from the origin of the value that reaches ``key`` down to ``key``, and
    the connections between them."""
    keys, edges = [key], []
    while key in state.incoming:
        edge = state.incoming[key]
        key = edge.src
        if key in keys:
            raise state.refuse(edge.where, "the connections through system connectors form a loop")
        edges.append(edge)
        keys.append(key)
        if state.nodes[key].comp is not None:
            break
    keys.reverse()
    edges.reverse()
    return keys, edges


def decimate(state: ImportState, s: System, top: System, step: float, inherited: int = 1) -> None:
    """Set the decimation of every component in ``s``: its osp:StepSizeHint, else that of the
    nearest OMSimulator system with a fixed step of its own, else 1."""
    dec = inherited
    if s is not top and s.oms_step is not None and s.oms_step != top.oms_step:
        ratio = s.oms_step / step
        dec = round(ratio)
        if dec < 1 or abs(ratio - dec) > 1e-9 * max(1.0, ratio):
            raise state.refuse(s.where, f"its fixed step {s.oms_step:g} s is not a whole "
                                        f"multiple of the base step {step:g} s")
    if s is not top and s.oms_solver:
        state.notes.append(f"{state.path}: {s.where} is an OMSimulator strongly coupled system "
                           f"(solver {s.oms_solver}); here its FMUs are coupled at the macro step "
                           f"(inputs held over it), a Model Exchange FMU integrated alone by "
                           f"the master's solver")
    for e in s.elements.values():
        if isinstance(e, System):
            decimate(state, e, top, step, dec)
        else:
            e.decimation = dec
            if e.hint is not None and e.hint > 0:
                e.decimation = max(1, round(e.hint / step))


class Flow:
    """The values and signals reaching the FMU variables, after the bindings are applied:
    :attr:`params` (``{component path: {variable: start value}}``) and :attr:`connections`
    (``(source node, target node, factor, offset)`` between FMU variables)."""

    def __init__(self, state: ImportState):
        self.state = state
        self.params: dict[tuple, dict[str, Any]] = {c.path: {} for c in state.components}
        self.consumed: set[tuple] = set()
        self.connections: list[tuple] = []
        for edge in state.edges:
            node = state.nodes[edge.dst]
            if node.comp is not None:
                self.into_fmu(edge, node)
        self.leftovers()

    def land(self, node: Node, v: Value, where: str) -> None:
        self.params[node.comp.path][node.key[-1]] = fmu_value(self.state, node, v, where)

    def into_fmu(self, edge, node: Node) -> None:
        """The connection ``edge`` into FMU variable ``node``, followed to its origin."""
        state = self.state
        keys, edges = upstream(state, edge.dst)
        origin = state.nodes[keys[0]]
        if origin.comp is not None and origin.kind == "calculatedParameter":
            raise state.refuse(edges[0].where, "a parameter connection from a calculatedParameter "
                                               "needs its value after initialization; not supported")
        if origin.comp is None:
            self.through(keys, edges, node)
        else:
            self.signal(keys, edges, origin, node)

    def through(self, keys: list, edges: list, node: Node) -> None:
        """Give ``node`` the value of the most upstream node of the chain that has one."""
        state = self.state
        for i, k in enumerate(keys):
            v = state.values.get(k)
            if v is None:
                continue
            if v.type in ("Real", "Integer") and node.type == "Real":
                f, o, unit = state.units.compose(edges[i:], v.unit, state.nodes)
                v = Value("Real", f * v.value + o, unit, v.where)
            elif any(e.linear is not None for e in edges[i:]):
                raise state.refuse(edges[i].where, f"ssc:LinearTransformation on a {v.type} value")
            self.land(node, v, f"{v.where} via {label(k)}")
            self.consumed.update(keys[i:])
            for later in keys[i + 1:]:
                if later in state.values:
                    state.notes.append(f"{state.path}: {state.values[later].where}: the value for "
                                       f"{label(later)} is overridden by the one of {label(k)}")
            return

    def signal(self, keys: list, edges: list, origin: Node, node: Node) -> None:
        """A signal connection from the FMU output ``origin`` to the FMU input ``node``."""
        state = self.state
        info = node.comp.variables[node.key[-1]]
        for k in keys[1:]:
            if k in state.values:
                self.consumed.add(k)
                state.notes.append(f"{state.path}: {state.values[k].where}: the start value of "
                                   f"{label(k)} is superseded by the connection from "
                                   f"{label(keys[0])}")
        src_info = origin.comp.variables[origin.key[-1]]
        where = edges[-1].where
        if src_info["type"] != info["type"]:
            raise state.refuse(where, f"type mismatch: {label(keys[0])} is {src_info['type']} but "
                                      f"{label(node.key)} is {info['type']} (FMI 2.0 connects "
                                      "variables of the same type)")
        for k in keys[1:-1]:
            t = state.nodes[k].type
            if t is not None and t != info["type"]:
                raise state.refuse(where, f"system connector {label(k)} is {t} but the variables "
                                          f"it connects are {info['type']}")
        if info["type"] == "String":
            raise state.refuse(where, "String connections are not supported by the master")
        if info["type"] == "Enumeration":
            ea = origin.comp.interface.enums.get(src_info["declaredType"])
            eb = node.comp.interface.enums.get(info["declaredType"])
            if ea != eb:
                raise state.refuse(where, f"the enumerations {src_info['declaredType']} and "
                                          f"{info['declaredType']} have different items")
        f, o = 1.0, 0.0
        if info["type"] == "Real":
            f, o, _ = state.units.compose(edges, origin.unit, state.nodes)
        elif any(e.linear is not None for e in edges):
            raise state.refuse(where, f"ssc:LinearTransformation on an {info['type']} connection "
                                      "(valid for Real values only)")
        self.connections.append((origin, node, f, o))

    def leftovers(self) -> None:
        """Values bound to FMU variables directly, and notes for those that reach none."""
        state = self.state
        for key, v in state.values.items():
            if key in self.consumed:
                continue
            node = state.nodes[key]
            if node.comp is None:
                state.notes.append(f"{state.path}: {v.where}: the value of system connector "
                                   f"{label(key)} reaches no FMU variable; it has no effect")
                continue
            self.land(node, v, v.where)


def flat_system(state: ImportState, flow: Flow, out_dir: Path, start: float, stop: float,
                step: float) -> dict:
    """The engine-neutral dict of the flattened system (see :mod:`wmr_cosim.master.ssp`)."""
    names, seen = _flat_names(state)
    instances_of: dict[tuple, dict] = {}
    for comp in state.components:
        spec: dict[str, Any] = {"fmu": str(comp.fmu), "parameters": flow.params[comp.path]}
        if comp.decimation != 1:
            spec["decimation"] = comp.decimation
        if comp.implementation != "any":   # the system file's interface = "..."
            spec["interface"] = comp.implementation
        instances_of[comp.path] = spec
    before: dict[tuple, list] = {}   # the transformation instances declared before a component
    flat: list[tuple[str, str]] = []
    lt_fmu = None
    for origin, node, f, o in flow.connections:
        src = f"{names[origin.comp.path]}.{origin.key[-1]}"
        dst = f"{names[node.comp.path]}.{node.key[-1]}"
        u_src = origin.comp.variables[origin.key[-1]]["unit"]
        u_dst = node.comp.variables[node.key[-1]]["unit"]
        if f == 1.0 and o == 0.0 and not (u_src and u_dst and u_src != u_dst):
            flat.append((src, dst))
            continue
        if lt_fmu is None:
            lt_fmu = linear_transformation_fmu(out_dir / "ssp_transforms")
        base = f"lt_{names[node.comp.path]}_{safe_name(node.key[-1])}"
        gname, i = base, 1
        while gname in seen:
            i += 1
            gname = f"{base}_{i}"
        seen[gname] = ()
        before.setdefault(node.comp.path, []).append(
            (gname, {"fmu": str(lt_fmu), "parameters": {"factor": f, "offset": o}}))
        flat.append((src, f"{gname}.u"))
        flat.append((f"{gname}.y", dst))
    instances: dict[str, dict] = {}
    for comp in state.components:
        for gname, gspec in before.get(comp.path, []):
            instances[gname] = gspec
        instances[names[comp.path]] = instances_of[comp.path]
    return {"instances": instances, "connections": flat, "start": start, "stop": stop, "step": step}


def _flat_names(state: ImportState) -> tuple[dict[tuple, str], dict[str, tuple]]:
    """({component path: instance name}, {instance name: component path})."""
    names: dict[tuple, str] = {}
    seen: dict[str, tuple] = {}
    for comp in state.components:
        name = HIERARCHY_SEPARATOR.join(safe_name(p) for p in comp.path)
        if name in seen:
            raise state.refuse(comp.where, f"flattened, its name {name!r} is also the name of "
                                           f"{label(seen[name])}; rename one of them")
        seen[name] = comp.path
        names[comp.path] = name
    return names, seen
