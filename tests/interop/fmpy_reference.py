"""Reference runs through fmpy's FMU2Slave, with the scheme libcosim and ecos use.

Fixed step, Jacobi: every FMU steps from the inputs it was given before the step, then all
outputs are copied to the connected inputs. Time is ``start + k * step`` (no drift).
Values are set before initialisation mode; outputs are copied to inputs once during
initialisation and once after it, before the first step.
"""
from __future__ import annotations

import shutil

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def run_jacobi(instances: dict[str, dict], connections: list[tuple[str, str]], *,
               start: float, step: float, n: int, record: list[str] | None = None) -> dict[str, np.ndarray]:
    """Run ``instances`` ({name: {"fmu": path, "parameters": {...}}}) for ``n`` steps.

    Returns ``{"time": ..., "inst.var": ...}`` with ``n + 1`` samples, recording every Real
    and Integer output by default.
    """
    slaves, mds, dirs = {}, {}, []
    vr: dict[str, dict[str, tuple[int, str]]] = {}
    try:
        for name, spec in instances.items():
            md = read_model_description(str(spec["fmu"]))
            d = extract(str(spec["fmu"]))
            dirs.append(d)
            s = FMU2Slave(guid=md.guid, unzipDirectory=d,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
            s.instantiate()
            s.setupExperiment(startTime=start)
            slaves[name], mds[name] = s, md
            vr[name] = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
            for var, value in (spec.get("parameters") or {}).items():
                ref, typ = vr[name][var]
                if typ == "Real":
                    s.setReal([ref], [float(value)])
                elif typ in ("Integer", "Enumeration"):
                    s.setInteger([ref], [int(value)])
                elif typ == "Boolean":
                    s.setBoolean([ref], [bool(value)])
                else:
                    s.setString([ref], [str(value)])

        def get(ref: str):
            inst, var = ref.split(".", 1)
            r, typ = vr[inst][var]
            if typ == "Real":
                return slaves[inst].getReal([r])[0]
            return slaves[inst].getInteger([r])[0]

        def transfer():
            values = [(dst, get(src)) for src, dst in connections]  # read all, then write all
            for dst, value in values:
                inst, var = dst.split(".", 1)
                r, typ = vr[inst][var]
                if typ == "Real":
                    slaves[inst].setReal([r], [value])
                else:
                    slaves[inst].setInteger([r], [value])

        for s in slaves.values():
            s.enterInitializationMode()
        transfer()
        for s in slaves.values():
            s.exitInitializationMode()
        transfer()

        if record is None:
            record = [f"{name}.{v.name}" for name, md in mds.items() for v in md.modelVariables
                      if v.causality == "output" and v.type in ("Real", "Integer")]
        out = {"time": start + step * np.arange(n + 1)}
        for ref in record:
            inst, var = ref.split(".", 1)
            out[ref] = np.empty(n + 1, dtype=float if vr[inst][var][1] == "Real" else np.int64)
            out[ref][0] = get(ref)
        for k in range(n):
            t = start + k * step
            for s in slaves.values():
                s.doStep(currentCommunicationPoint=t, communicationStepSize=step)
            transfer()
            for ref in record:
                out[ref][k + 1] = get(ref)
        for s in slaves.values():
            s.terminate()
        return out
    finally:
        for s in slaves.values():
            s.freeInstance()
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)
