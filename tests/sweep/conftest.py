"""Fixtures for the study tests: the FMUs built into a tmp folder, system files that use
them, and a writer of study files."""
from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FMUS = ["Trajectory", "WmrPlant", "Disturbance", "IafcController", "AfcController", "FlController"]
SYSTEMS = ["iafc_circle", "afc_circle", "fl_circle"]


@pytest.fixture(scope="session")
def sweep_dirs(tmp_path_factory) -> tuple[Path, Path]:
    """(FMU folder, folder of the shipped circle systems pointing at those FMUs)."""
    from wmr_cosim.fmus.build import build_all

    base = tmp_path_factory.mktemp("sweep_env")
    fmus = base / "fmus"
    build_all(fmus, names=FMUS)
    systems = base / "systems"
    systems.mkdir()
    for name in SYSTEMS:
        text = (ROOT / "systems" / f"{name}.toml").read_text()
        text = text.replace("../build/fmus/", fmus.as_posix() + "/")
        (systems / f"{name}.toml").write_text(text)
    return fmus, systems


@pytest.fixture
def write_study(tmp_path, sweep_dirs):
    """Write a study file into tmp_path; ``{systems}`` and ``{fmus}`` are replaced by the
    folders of ``sweep_dirs``, ``{out}`` by tmp_path."""
    fmus, systems = sweep_dirs

    def write(text: str, name: str = "study.toml") -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text).replace("{systems}", systems.as_posix())
                        .replace("{fmus}", fmus.as_posix()).replace("{out}", tmp_path.as_posix()))
        return path

    return write


#: 2 controllers x 5 constant amplitudes x 2 frequencies = 20 runs of 1 s.
STUDY_20 = """
    [study]
    stop = 1.0
    metrics_from = 0.5
    output = "{out}/%s"

    [systems]
    IAFC = "{systems}/iafc_circle.toml"
    "F&L" = "{systems}/fl_circle.toml"

    [parameters.constant]
    set = ["disturbance.constant_r", "disturbance.constant_l"]
    linspace = [0.0, 12.0, 5]

    [parameters.frequency]
    set = "disturbance.harmonic_frequency"
    values = [0.5, 2.0]
"""
