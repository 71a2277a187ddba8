"""Fixtures for the FMU reader's tests: one project FMU built once, and edited copies of it."""
from __future__ import annotations

import zipfile
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def built_fmu(tmp_path_factory) -> Path:
    """The Trajectory FMU, built by the project's build (which reads it back itself)."""
    from wmr_cosim.fmus.build import build_all

    (fmu,) = build_all(tmp_path_factory.mktemp("fmi_fmus"), ["Trajectory"])
    return fmu


@pytest.fixture
def edited(built_fmu, tmp_path):
    """``edited(name, edit)``: a copy of the built FMU named ``name`` whose modelDescription.xml
    is ``edit(text)``, or whose member ``m`` is left out where ``edit(m, None)`` is True."""

    def make(name: str, edit=None, drop=None) -> Path:
        dst = tmp_path / name
        with zipfile.ZipFile(built_fmu) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                if drop is not None and drop(item.filename):
                    continue
                data = zin.read(item.filename)
                if edit is not None and item.filename == "modelDescription.xml":
                    data = edit(data.decode()).encode()
                zout.writestr(item, data)
        return dst

    return make
