"""The data of a loaded study: :class:`Study` and its :class:`Parameter` s.

:func:`wmr_cosim.sweep.study.load_study` builds them from a study file; they live in a module
of their own because the expansion (:mod:`wmr_cosim.sweep.expand`), which load_study calls,
reads them too.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .metrics import METRIC_COLUMNS


@dataclass
class Parameter:
    """One swept parameter: ``name`` (its column), ``targets`` ("inst.var"), and either
    grid ``values`` or a ``distribution`` with its ``args``."""

    name: str
    targets: list[str]
    values: list | None = None
    distribution: str | None = None
    args: dict = field(default_factory=dict)

    @property
    def is_fmu(self) -> bool:
        return self.targets[0].endswith(".fmu")


@dataclass
class Study:
    """A loaded, checked study (the schema: :mod:`wmr_cosim.sweep.study`, whose
    :func:`~wmr_cosim.sweep.study.load_study` builds it)."""

    path: Path
    name: str
    systems: dict[str, Path]
    parameters: list[Parameter]
    stop: float | None
    step: float | None
    metrics_from: float
    samples: int
    seed: int
    output: Path
    figure: Path
    metrics: list[str]
    roles: dict[str, str]
    runs: list[dict] = field(default_factory=list)
    fmu_dirs: list[Path] = field(default_factory=list)
    #: What the workers get: {sha256: (file name, bytes)} of every system file and FMU
    files: dict[str, tuple[str, bytes]] = field(default_factory=dict, repr=False)
    #: {sha256: the client's path} of the same files (serial runs use them in place)
    file_paths: dict[str, Path] = field(default_factory=dict, repr=False)

    @property
    def random(self) -> bool:
        return any(p.distribution for p in self.parameters)

    @property
    def columns(self) -> list[str]:
        """The table's columns in order."""
        cols = ["run_id", "system", "sample"] + [p.name for p in self.parameters]
        for m in self.metrics:
            cols.extend(METRIC_COLUMNS[m])
        return cols + ["status", "message", "wall_time", "setup_time", "loop_time", "worker"]
