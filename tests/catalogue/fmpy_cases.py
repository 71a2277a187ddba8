"""Driver of the catalogue's FMU cases: bad parameters and inputs set through fmpy, one fresh
instance per case, in this (separate) process. Prints one JSON object per case.

Usage: python fmpy_cases.py FMU CASES.json  (cases: [{"id", "kind", "name", "value"}])
"""
from __future__ import annotations

import json
import math
import sys


def main(fmu_path: str, cases_path: str) -> None:
    from fmpy import calloc, extract, free, read_model_description
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    logs: list = []
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: logs.append((status, msg.decode())))
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

    md = read_model_description(fmu_path)
    unzipped = extract(fmu_path)
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    for c in json.load(open(cases_path)):
        logs.clear()
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName="case")
        result = {"id": c["id"], "status": None, "logs": logs, "error": None, "outputs_finite": None}
        try:
            fmu.instantiate(loggingOn=True, callbacks=cb)
        except Exception as e:   # instantiation refused: a valid outcome for a bad case
            result["error"] = f"instantiate: {e}"
            result["logs"] = [m for s, m in logs if s >= 2]
            print(json.dumps(result), flush=True)
            continue
        try:
            fmu.setupExperiment(startTime=0.0)
            value = float(c["value"])
            if c["kind"] == "parameter":
                fmu.setReal([vrs[c["name"]]], [value])
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            if c["kind"] == "input":
                fmu.setReal([vrs[c["name"]]], [value])
            status = fmu.fmi2DoStep(fmu.component, 0.0, 1e-3, 1)
            result["status"] = int(status)
            result["outputs_finite"] = all(math.isfinite(v) for v in fmu.getReal(outputs))
        except Exception as e:
            result["error"] = f"{type(e).__name__}: {e}"
        finally:
            try:
                fmu.terminate()
                fmu.freeInstance()
            except Exception:
                pass
        result["logs"] = [m for s, m in logs if s >= 2]
        print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
    import os

    sys.stdout.flush()
    os._exit(0)
