"""wmr_cosim.fmi.kinds: the one table of supported FMI kinds, and what an FMU is."""
from __future__ import annotations

import ast
import sys
from pathlib import Path
from xml.etree import ElementTree

import pytest

import wmr_cosim.fmi as fmi
from wmr_cosim.errors import UserError
from wmr_cosim.fmi.kinds import KINDS, SUPPORTED, UnsupportedFmu, identify, kind_of


def _root(text: str) -> ElementTree.Element:
    return ElementTree.fromstring(text)


def test_the_table_holds_fmi_2_0_co_simulation():
    assert [(k.fmi_version, k.interface) for k in KINDS] == [("2.0", "CoSimulation")]
    assert SUPPORTED == "FMI 2.0 co-simulation"
    from fmpy.fmi2 import FMU2Slave

    assert KINDS[0].slave_class() is FMU2Slave


def test_identify_a_co_simulation_fmu():
    kind = identify(_root('<fmiModelDescription fmiVersion="2.0"><CoSimulation modelIdentifier="m"/>'
                          '</fmiModelDescription>'), "m.fmu")
    assert kind is KINDS[0]


@pytest.mark.parametrize("xml, problem, message", [
    ('<fmiModelDescription fmiVersion="3.0"><CoSimulation/></fmiModelDescription>', "version",
     "where: m.fmu is an FMI 3.0 FMU; this master runs FMI 2.0 co-simulation FMUs only; export it "
     "as FMI 2.0 co-simulation"),
    ('<fmiModelDescription fmiVersion="1.0"/>', "version", "where: m.fmu is an FMI 1.0 FMU;"),
    ('<fmiModelDescription/>', "version", "where: m.fmu is an FMI None FMU;"),
    ('<fmiModelDescription fmiVersion="2.0"><ModelExchange/></fmiModelDescription>', "interface",
     "where: m.fmu supports ModelExchange but not co-simulation; export it as an FMI 2.0 "
     "co-simulation FMU"),
    ('<fmiModelDescription fmiVersion="2.0"/>', "interface",
     "where: m.fmu supports no FMI kind but not co-simulation;"),
])
def test_other_kinds_are_refused_in_one_line_naming_the_file(xml, problem, message):
    with pytest.raises(UnsupportedFmu) as e:
        identify(_root(xml), "m.fmu", "where")
    assert isinstance(e.value, UserError)
    assert e.value.problem == problem
    assert str(e.value).startswith(message) and "\n" not in str(e.value)
    assert "FMI 2.0 co-simulation" in str(e.value)


def test_the_brief_message_for_an_fmu_inside_an_archive():
    version = UnsupportedFmu("x.fmu", "3.0", [])
    assert version.brief("resources/x.fmu") == ("resources/x.fmu is an FMI 3.0 FMU; wmr-cosim runs "
                                                 "FMI 2.0 co-simulation FMUs")
    interface = UnsupportedFmu("x.fmu", "2.0", ["ModelExchange"])
    assert interface.brief("resources/x.fmu") == (
        "resources/x.fmu has no co-simulation interface (Model Exchange only); wmr-cosim runs "
        "FMI 2.0 co-simulation FMUs")
    assert str(version) == version.advice("x.fmu")


def test_kind_of_an_fmpy_model_description(built_fmu):
    import fmpy

    md = fmpy.read_model_description(str(built_fmu), validate=False)
    assert kind_of(md) is KINDS[0]
    md.coSimulation, md.modelExchange = None, md.coSimulation
    with pytest.raises(UnsupportedFmu, match="supports ModelExchange but not co-simulation"):
        kind_of(md, "T.fmu")
    md.fmiVersion = "3.0"
    with pytest.raises(UnsupportedFmu, match="T.fmu is an FMI 3.0 FMU"):
        kind_of(md, "T.fmu")


def test_the_version_is_only_known_in_wmr_cosim_fmi():
    """The FMI version string appears in the code only here (and in the FMU build's slave side)."""
    root = Path(fmi.__file__).resolve().parents[1]
    hits = []
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value == "2.0":
                hits.append(path.relative_to(root).as_posix())
    assert hits and all(h.startswith("fmi/") for h in hits), hits


def test_the_package_imports_only_the_layers_below_it():
    allowed = set(sys.stdlib_module_names) | {"fmpy", "numpy", "wmr_cosim"}
    for path in Path(fmi.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module]
            else:
                continue
            for name in names:
                assert name.split(".")[0] in allowed, f"{path.name} imports {name}"
                if name.startswith("wmr_cosim"):
                    assert name == "wmr_cosim.errors", f"{path.name} imports {name}"
