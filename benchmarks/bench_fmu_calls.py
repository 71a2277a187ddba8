"""Benchmark: the four FMUs of the paper's loop called directly, in sequence, without the master.

Prints us per macro step (setReal where there are inputs, doStep, getReal for each FMU):
the floor under the master's loop set by pythonfmu's per-call cost and our slaves' Python.
Builds the FMUs into build/fmus/ first (idempotent).
"""
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference  # noqa: E402

from wmr_cosim.fmus.build import build_all  # noqa: E402


def load(path: Path):
    md = read_model_description(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=path.stem)
    s.instantiate(loggingOn=True)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    return (s, s.dll.fmi2DoStep, s.dll.fmi2GetReal, s.dll.fmi2SetReal,
            (fmi2ValueReference * len(outs))(*outs), len(outs), (fmi2Real * len(outs))(),
            (fmi2ValueReference * len(ins))(*ins), len(ins), (fmi2Real * max(1, len(ins)))())


def main(n: int = 20000) -> None:
    out = ROOT / "build" / "fmus"
    build_all(out)
    blocks = [load(out / f"{name}.fmu") for name in ("Trajectory", "Disturbance", "IafcController", "WmrPlant")]
    for _ in range(3):
        t0 = time.perf_counter()
        for k in range(n):
            t = k * 1e-3
            for s, do, gr, sr, oa, no, ov, ia, ni, iv in blocks:
                if ni:
                    sr(s.component, ia, ni, iv)
                do(s.component, t, 1e-3, 1)
                gr(s.component, oa, no, ov)
        print(f"4 FMUs called in sequence without the master: {1e6 * (time.perf_counter() - t0) / n:.1f} us/step")
    for s, *_ in blocks:
        s.terminate()
        s.freeInstance()


if __name__ == "__main__":
    main()
