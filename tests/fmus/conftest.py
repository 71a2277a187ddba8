"""Fixtures for the FMU tests: one build per session into a temporary folder, and a small
driver over fmpy's FMU2Slave that captures the FMU's log messages."""
from __future__ import annotations

import time
from pathlib import Path

import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from wmr_cosim.fmus.build import REGISTRY, build_all


@pytest.fixture(scope="session")
def built(tmp_path_factory) -> dict:
    """All FMUs built once: {"dir": Path, "paths": {name: Path}, "seconds": build time}."""
    out = tmp_path_factory.mktemp("fmus")
    t0 = time.perf_counter()
    paths = build_all(out)
    return {"dir": out, "paths": {p.stem: p for p in paths}, "seconds": time.perf_counter() - t0}


@pytest.fixture(scope="session")
def unpacked(built, tmp_path_factory) -> dict:
    """Each FMU extracted once: {name: (unzip dir, model description)}."""
    out = {}
    for name, path in built["paths"].items():
        d = tmp_path_factory.mktemp(f"unzip_{name}")
        out[name] = (extract(str(path), unzipdir=str(d)), read_model_description(str(path)))
    return out


class FmuRun:
    """One FMU instance driven through fmpy's raw FMI 2.0 co-simulation API.

    Log messages the FMU sends to the host land in ``self.logs`` as (status, message).
    """

    def __init__(self, unpacked: dict, name: str, instance: str = "inst", start_time: float = 0.0,
                 params: dict | None = None, initialize: bool = True):
        unzip, md = unpacked[name]
        self.md = md
        self.vars = {v.name: v for v in md.modelVariables}
        self.logs: list[tuple[int, str]] = []
        self._cb = fmi2CallbackFunctions()  # kept alive as long as the instance
        self._cb.logger = fmi2CallbackLoggerTYPE(self._log)
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance)
        # pythonfmu 0.7.0 forwards log messages only with logging on.
        self.fmu.instantiate(callbacks=self._cb, loggingOn=True)
        self.start_time = start_time
        self.time = start_time
        self.steps = 0
        if initialize:
            self.initialize(params or {})

    def _log(self, env, instance, status, category, message):
        self.logs.append((status, message.decode()))

    def initialize(self, params: dict) -> None:
        self.fmu.setupExperiment(startTime=self.start_time)
        self.fmu.enterInitializationMode()
        self.set(**params)
        self.fmu.exitInitializationMode()

    def set(self, **values) -> None:
        for name, value in values.items():
            v = self.vars[name]
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "Boolean": self.fmu.setBoolean, "String": self.fmu.setString}[v.type]
            setter([v.valueReference], [value])

    def get(self, names) -> list[float]:
        return self.fmu.getReal([self.vars[n].valueReference for n in names])

    def step(self, h: float) -> None:
        """One step of size h from the current time; time = start + n h, so it never drifts
        (assumes one step size per run)."""
        self.fmu.doStep(self.time, h)
        self.steps += 1
        self.time = self.start_time + self.steps * h

    def clock(self) -> tuple[int, float]:
        return self.steps, self.time

    def set_clock(self, clock: tuple[int, float]) -> None:
        """Rewind the host's clock, e.g. with a restored FMU state."""
        self.steps, self.time = clock

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.fixture
def run(unpacked):
    """Factory of FmuRun instances, all freed after the test."""
    runs = []

    def make(name, **kw) -> FmuRun:
        r = FmuRun(unpacked, name, **kw)
        runs.append(r)
        return r

    yield make
    for r in runs:
        r.close()


@pytest.fixture(scope="session")
def fmu_names() -> list[str]:
    return list(REGISTRY)
