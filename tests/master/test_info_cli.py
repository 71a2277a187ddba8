"""``wmr-cosim info FMU_OR_SYSTEM``: an FMU's variables with causality, unit, range and start
value; a system's instances with the values set, the inputs' sources and what is recorded."""
from __future__ import annotations

import pytest

from wmr_cosim.cli import main


def _cells(line: str) -> list[str]:
    return line.split()


def test_info_of_an_fmu_lists_every_variable_with_unit_range_and_start(fmu_dir, capsys):
    assert main(["info", str(fmu_dir / "MsTestMass.fmu")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == str(fmu_dir / "MsTestMass.fmu")
    assert out[1].split() == ["FMI", "version", "2.0"] and "Co-Simulation" in out[2]
    assert out[7] == "variables:" and out[8].split() == ["name", "causality", "variability", "type", "unit", "start", "min", "max",
                              "description"]
    rows = {_cells(line)[0]: _cells(line) for line in out[9:]}
    assert rows["x"][:3] == ["x", "output", "continuous"] and rows["x"][4] == "m"
    assert rows["F"][1] == "input"
    assert rows["m"][1] == "parameter"


def test_info_of_a_system_marks_values_sources_and_recorded(mass_spring, capsys):
    path = mass_spring(m=3.0)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith(f"{path}: 2 instances, 0 to 2 s, step 0.01 s, gauss-seidel")
    assert "instance mass: " in out and "instance spring: " in out
    line = next(ln for ln in out.splitlines() if ln.split()[:2] == ["m", "parameter"])
    assert "= 3.0" in line
    line = next(ln for ln in out.splitlines() if ln.split()[:2] == ["F", "input"])
    assert "<- spring.F" in line
    assert out.rstrip().endswith("'*' recorded")


@pytest.mark.parametrize("name, message", [
    ("missing.fmu", "missing.fmu: FMU file not found"),
    ("notes.txt", "notes.txt: give an .fmu file or a system file (.toml)"),
    ("missing.toml", "missing.toml: system file not found"),
])
def test_info_errors_are_one_line(tmp_path, capsys, name, message):
    assert main(["info", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and message in err, err
