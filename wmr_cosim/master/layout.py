"""Where every value of a run lives: the global output arrays and the results' columns.

All outputs an instance must read (connected outputs and recorded variables) live in three
global arrays, one per kind (Real, Integer, Boolean). The arrays follow the results' columns:
instances in system-file order, each instance's variables by value reference. An FMU that
declares its outputs in that order then gets one getReal of exactly its outputs, which our
slaves answer without per-value work, and with every real output recorded (the default) a
results row is one copy of the real array.

Sampled-data timing (``sampling = "sampled"``): each kind's array is the first half of a
buffer twice its size whose second half, :attr:`ValueLayout.held`, is a copy of the values at
t_k taken at the start of each macro step (:meth:`ValueLayout.hold`). A connection read at t_k
takes its value from the held half, one passed within the step from the live half; the index
into the buffer says which, so a consumer still gets one fmi2SetXxx per kind.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from wmr_cosim.fmi import transfer_type

#: The array of each transfer type (:func:`wmr_cosim.fmi.transfer_type`; FMI 3.0's Int64, UInt32
#: and UInt64 are held as float64, exact to 2**53).
KIND_OF_TYPE = {"Real": "r", "Integer": "i", "Enumeration": "i", "Boolean": "b", "Integer64": "r"}
DTYPE_OF_KIND = {"r": np.float64, "i": np.int32, "b": np.int32}


class ValueLayout:
    """Positions of the values a run exchanges and records.

    Attributes
    ----------
    names : list[str]
        Instances in system-file order.
    needed : dict[str, list[str]]
        Per instance, the variables it must read after each step.
    position : dict[(instance, variable), (kind, index)]
    per_kind : dict[kind, list[(instance, ScalarVariable)]]
    values : dict[kind, numpy.ndarray]
        The global arrays, filled with start values (the live half of ``buffer``).
    buffer, held : dict[kind, numpy.ndarray]
        Per kind the buffer [live | held] and its held half (the values at t_k).
    held_kinds : list[kind]
        The kinds some connection reads at t_k: :meth:`hold` copies these.
    columns, units : list[str]
        The results' columns (``time`` first) and their units.
    """

    def __init__(self, system):
        self.names = list(system.instances)
        self.needed: dict[str, list[str]] = {n: [] for n in self.names}
        for c in system.connections:
            self.needed[c.src_instance].append(c.src_variable)
        for n, inst in system.instances.items():
            self.needed[n].extend(inst.record)
        self.position: dict[tuple[str, str], tuple[str, int]] = {}
        self.per_kind: dict[str, list[tuple[str, Any]]] = {"r": [], "i": [], "b": []}
        for n in self.names:
            inst = system.instances[n]
            for var in self.read_order(inst, n):
                sv = inst.variables[var]
                kind = KIND_OF_TYPE[transfer_type(sv)]
                self.position[(n, var)] = (kind, len(self.per_kind[kind]))
                self.per_kind[kind].append((n, sv))
        self.buffer = {k: np.zeros(2 * len(v), dtype=DTYPE_OF_KIND[k]) for k, v in self.per_kind.items()}
        self.values = {k: b[:len(b) // 2] for k, b in self.buffer.items()}
        self.held = {k: b[len(b) // 2:] for k, b in self.buffer.items()}
        self._held_connections = {c for c in system.connections
                                  if system.sampling == "sampled" and not system.in_step(c)}
        self.held_kinds = sorted({self.position[(c.src_instance, c.src_variable)][0]
                                  for c in self._held_connections})
        for kind, entries in self.per_kind.items():
            for j, (_, sv) in enumerate(entries):
                self.values[kind][j] = start_value(sv)
        self._columns(system)

    def source(self, c) -> tuple[str, int]:
        """(kind, index into ``buffer[kind]``) that connection ``c`` reads."""
        kind, j = self.position[(c.src_instance, c.src_variable)]
        return kind, (j + len(self.values[kind]) if c in self._held_connections else j)

    def hold(self) -> None:
        """Copy the live values into the held half (all kinds; the start of a macro step)."""
        for k in self.held_kinds:
            self.held[k][:] = self.values[k]

    def read_order(self, inst, name: str) -> list[str]:
        """The variables instance ``name`` reads, by value reference."""
        return sorted(dict.fromkeys(self.needed[name]), key=lambda v: inst.variables[v].valueReference)

    def _columns(self, system) -> None:
        self.columns, self.units = ["time"], ["s"]
        rec_real, self.rec_other = [], []   # other: (column, kind, index)
        for n in self.names:
            inst = system.instances[n]
            for var in inst.record:
                kind, j = self.position[(n, var)]
                col = len(self.columns)
                self.columns.append(f"{n}.{var}")
                self.units.append(inst.unit(var))
                if kind == "r":
                    rec_real.append((col, j))
                else:
                    self.rec_other.append((col, kind, j))
        real_cols = [c for c, _ in rec_real]
        self.n_real = len(self.per_kind["r"])
        #: Real columns form one block after the time column (filled with one np.take).
        self.real_block = real_cols == list(range(1, 1 + len(real_cols)))
        #: Every real value recorded, in position order: a row is ``data[k, 1:] = values``.
        self.real_identity = self.real_block and [j for _, j in rec_real] == list(range(self.n_real))
        self.rec_take = np.array([j for _, j in rec_real], dtype=np.intp)
        self.rec_cols = np.array(real_cols, dtype=np.intp)


def start_value(sv) -> float | int:
    s = sv.start
    if s is None:
        return 0
    t = transfer_type(sv)
    if t == "Boolean":
        return 1 if str(s).lower() in ("true", "1") else 0
    if t in ("Integer", "Enumeration"):
        return int(s)
    return float(s)
