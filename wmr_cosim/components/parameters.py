"""One definition of every block parameter: default, unit, description and valid range.

Each block's parameters are a frozen dataclass whose fields are declared with :func:`param`.
The FMU wrappers register their FMI parameters from these declarations and the docs are
generated from them, so a default is written exactly once.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class ParamSpec:
    """Metadata of one parameter (what an FMU registers and the docs print)."""

    name: str
    default: Any
    unit: str
    description: str
    kind: type
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None


def param(default, unit: str, description: str, *, ge=None, gt=None, le=None, lt=None):
    """Declare a dataclass field that is a block parameter.

    ``unit`` is an SI unit string ("m", "kg.m2", "N.m", "rad/s", "1" for dimensionless,
    "" for integers, flags and counts). ``ge/gt/le/lt`` bound the valid range.
    """
    meta = dict(unit=unit, description=description, ge=ge, gt=gt, le=le, lt=lt)
    return field(default=default, metadata=meta)


def param_like(owner, name: str, description: str | None = None, prefix: str = ""):
    """A parameter declared like ``owner``'s field ``name`` (same default, unit and range), so a
    parameter shared by two blocks is still defined once."""
    f = owner.__dataclass_fields__[name]
    m = f.metadata
    return param(f.default, m["unit"], description or prefix + m["description"],
                 ge=m["ge"], gt=m["gt"], le=m["le"], lt=m["lt"])


class Params:
    """Mixin for frozen parameter dataclasses: range checks and introspection."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            kind = type(f.default)
            if kind is bool:
                if not isinstance(value, (bool, int)) or value not in (0, 1, True, False):
                    raise ValueError(f"{type(self).__name__}.{f.name}: expected a flag, got {value!r}")
                object.__setattr__(self, f.name, bool(value))
                continue
            if kind is int:
                if isinstance(value, float) and value.is_integer():
                    value = int(value)
                if not isinstance(value, int) or isinstance(value, bool):
                    raise ValueError(f"{type(self).__name__}.{f.name}: expected an integer, got {value!r}")
                object.__setattr__(self, f.name, value)
            elif kind is float:
                try:
                    value = float(value)
                except (TypeError, ValueError):
                    raise ValueError(f"{type(self).__name__}.{f.name}: expected a number, got {value!r}") from None
                if not math.isfinite(value):
                    raise ValueError(f"{type(self).__name__}.{f.name}: must be finite, got {value!r}")
                object.__setattr__(self, f.name, value)
            else:
                continue
            _check_range(type(self).__name__, f, value)
        self._validate()

    def _validate(self) -> None:
        """Cross-field checks; subclasses override."""

    @classmethod
    def specs(cls) -> list[ParamSpec]:
        out = []
        for f in dataclasses.fields(cls):
            m = f.metadata
            if "unit" not in m:
                continue
            out.append(ParamSpec(f.name, f.default, m["unit"], m["description"], type(f.default),
                                 m["ge"], m["gt"], m["le"], m["lt"]))
        return out

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def _check_range(owner: str, f: dataclasses.Field, value: float) -> None:
    m = f.metadata
    unit = f" {m['unit']}" if m.get("unit") else ""
    if m.get("ge") is not None and not value >= m["ge"]:
        raise ValueError(f"{owner}.{f.name}: must be >= {m['ge']}{unit}, got {value!r}")
    if m.get("gt") is not None and not value > m["gt"]:
        raise ValueError(f"{owner}.{f.name}: must be > {m['gt']}{unit}, got {value!r}")
    if m.get("le") is not None and not value <= m["le"]:
        raise ValueError(f"{owner}.{f.name}: must be <= {m['le']}{unit}, got {value!r}")
    if m.get("lt") is not None and not value < m["lt"]:
        raise ValueError(f"{owner}.{f.name}: must be < {m['lt']}{unit}, got {value!r}")


def markdown_table(cls) -> str:
    """A Markdown table of a parameter class, for the README and reports."""
    rows = ["| parameter | default | unit | description |", "|---|---|---|---|"]
    for s in cls.specs():
        rows.append(f"| `{s.name}` | {s.default} | {s.unit or '-'} | {s.description} |")
    return "\n".join(rows)


__all__ = ["ParamSpec", "Params", "param", "param_like", "markdown_table", "dataclass"]
