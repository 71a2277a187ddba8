"""Fixtures for the master's tests: small pythonfmu FMUs built once per session.

The slave scripts live in ``fmus_src/`` with unique ``mstest_`` module names (pythonfmu
imports every FMU's script by module name into the one interpreter).
"""
from __future__ import annotations

import shutil
import textwrap
import zipfile
from pathlib import Path

import pytest

SRC = Path(__file__).parent / "fmus_src"
MODELS = ("dahlquist", "mass", "spring", "gain", "faulty", "counter", "sum")


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    from pythonfmu.builder import FmuBuilder

    out = tmp_path_factory.mktemp("mstest_fmus")
    for m in MODELS:
        FmuBuilder.build_FMU(SRC / f"mstest_{m}.py", dest=out,
                             project_files=[SRC / "mstest_common.py"])
    # Broken variants for the validation tests.
    _rewrite(out / "MsTestDahlquist.fmu", out / "Fmi1.fmu",
             lambda xml: xml.replace('fmiVersion="2.0"', 'fmiVersion="1.0"'))
    _rewrite(out / "MsTestDahlquist.fmu", out / "NoInterface.fmu",
             lambda xml: xml.replace("<CoSimulation", "<OtherInterface"))
    (out / "NotAZip.fmu").write_text("this is not an FMU\n")
    with zipfile.ZipFile(out / "NoDescription.fmu", "w") as z:
        z.writestr("resources/readme.txt", "no modelDescription.xml here")
    return out


def _rewrite(src: Path, dst: Path, edit) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)


@pytest.fixture
def make_system(tmp_path, fmu_dir):
    """Write a system file into tmp_path; ``{fmus}`` in the text is the FMU folder."""

    def make(text: str, name: str = "system.toml") -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text).replace("{fmus}", fmu_dir.as_posix()))
        return path

    return make


MASS_SPRING = """
    connections = ["mass.x -> spring.x", "spring -> mass"]
    [system]
    stop = {stop}
    step = {step}
    algorithm = "{algorithm}"
    {sampling}
    output = "out.csv"
    [instances.{first}]
    fmu = "{fmus}/{first_fmu}"
    {first_params}
    [instances.{second}]
    fmu = "{fmus}/{second_fmu}"
    {second_params}
"""


@pytest.fixture
def mass_spring(make_system):
    """A mass-spring pair split across two FMUs; returns the system file path."""

    def make(*, stop=2.0, step=0.01, algorithm="gauss-seidel", mass_first=True,
             m=2.0, c=8.0, x0=0.5, sampling=None):
        mass = ("mass", "MsTestMass.fmu", f"parameters = {{ m = {m!r}, x0 = {x0!r} }}")
        spring = ("spring", "MsTestSpring.fmu", f"parameters = {{ c = {c!r} }}")
        a, b = (mass, spring) if mass_first else (spring, mass)
        text = MASS_SPRING.format(stop=stop, step=step, algorithm=algorithm, first=a[0],
                                  sampling=f'sampling = "{sampling}"' if sampling else "",
                                  first_fmu=a[1], first_params=a[2], second=b[0],
                                  second_fmu=b[1], second_params=b[2], fmus="{fmus}")
        return make_system(text)

    return make
