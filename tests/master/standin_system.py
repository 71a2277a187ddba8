"""A stand-in for a loaded system: the attributes master/layout.py's ValueLayout and
master/instance.py's bind read (instances with typed variables and a record list, connections,
the sampling), so that their tests need no FMU (the mutation tests of issue 30)."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Var:
    name: str
    type: str
    valueReference: int
    start: object = None
    unit: str | None = None


@dataclass
class Inst:
    name: str
    vars: list[Var]
    record: list[str]
    variables: dict = field(init=False)

    def __post_init__(self):
        self.variables = {v.name: v for v in self.vars}

    def unit(self, var):
        return self.variables[var].unit


@dataclass(frozen=True)
class Conn:
    src_instance: str
    src_variable: str
    dst_instance: str
    dst_variable: str
    same_step: bool = False


class FakeSystem:
    def __init__(self, instances, connections, sampling="sampled"):
        self.instances = {i.name: i for i in instances}
        self.connections = connections
        self.sampling = sampling

    def in_step(self, c) -> bool:
        return self.sampling == "sampled" and c.same_step
