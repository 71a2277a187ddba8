"""The FMUs of an SSP: read through :mod:`wmr_cosim.fmi` for their interface, and, on import,
checked against the components that use them.

The SSP code reads an FMU's interface only (:func:`wmr_cosim.fmi.describe_fmu`: the archive and
its XML; nothing is checked against this platform and fmpy is not needed). An imported component
must be an FMU of a kind the master runs (:data:`wmr_cosim.fmi.kinds.SUPPORTED`), and each of its
connectors must match the FMU's variable of that name: the same kind (causality), type (an SSP
Integer connector may stand for an Enumeration variable) and unit.
"""
from __future__ import annotations

import os
from pathlib import Path

from wmr_cosim.fmi import Fmu, FmuError, describe_fmu

from .common import SspError


def fmu_interface(fmu_path: str | os.PathLike) -> Fmu:
    """The FMU at ``fmu_path`` read for its interface; an :class:`SspError` if it cannot be."""
    try:
        return describe_fmu(Path(fmu_path))
    except FmuError as exc:
        raise SspError(str(exc)) from exc.cause


def read_model_variables(fmu_path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """Read the scalar variables of an FMI 2.0 FMU.

    Returns
    -------
    dict
        ``{name: {"causality": ..., "variability": ..., "type": "Real"|..., "start": str|None,
        "unit": str|None, "declaredType": str|None}}`` in modelDescription order (``unit`` is
        the variable's own or its declared type's).

    Raises
    ------
    SspError
        If the file is missing, not a zip, or has no modelDescription.xml.
    """
    return fmu_interface(fmu_path).interface.variables


def read_component_fmus(state) -> None:
    """Extract and read the FMU of every component of the import ``state`` (each file once),
    require a supported kind and check the component's connectors against its variables."""
    read: dict[str, tuple[Path, Fmu]] = {}
    for comp in state.components:
        err = state.err(comp.where)
        if comp.member not in read:
            fmu = state.archive.extract(comp.member, err)
            try:
                file = fmu_interface(fmu)
            except SspError as exc:
                raise state.refuse(comp.where, f"{comp.member}: {exc}".replace(f"{fmu}: ", "")) from None
            read[comp.member] = (fmu, file)
            state.units.add_fmu(file.interface.units)
        comp.fmu, file = read[comp.member]
        comp.interface = file.interface
        if file.unsupported is not None:
            raise state.refuse(comp.where, file.unsupported.brief(comp.member))
        if comp.implementation != "any" and file.root.find(comp.implementation) is None:
            raise state.refuse(comp.where, f"implementation={comp.implementation!r} but "
                                           f"{comp.member} has no {comp.implementation} interface")
        _check_connectors(state, comp)


def _check_connectors(state, comp) -> None:
    for c in comp.connectors.values():
        if c.type == "Binary":   # unconnected (a connected one is refused): nothing to pass
            state.notes.append(f"{state.path}: {c.where}: ssc:Binary connector skipped "
                               f"(wmr-cosim does not exchange Binary values; it is unconnected)")
            continue
        v = comp.variables.get(c.name)
        if v is None:
            raise state.refuse(c.where, f"{comp.member} has no variable {c.name!r}")
        if v["causality"] != c.kind:
            raise state.refuse(c.where, f"kind {c.kind} but the FMU variable has causality "
                                        f"{v['causality']}")
        if c.type is not None and c.type != v["type"] and not (
                c.type == "Integer" and v["type"] == "Enumeration"):
            raise state.refuse(c.where, f"type {c.type} but the FMU variable is {v['type']}")
        if c.unit and v["unit"] and c.unit != v["unit"]:
            raise state.refuse(c.where, f"unit {c.unit!r} but the FMU variable's unit is "
                                        f"{v['unit']!r}")
        node = state.nodes.get(comp.path + (c.name,))
        if node is not None:
            node.type = v["type"]
            node.unit = c.unit or v["unit"]
