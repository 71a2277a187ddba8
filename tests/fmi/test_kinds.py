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


def test_the_table_holds_fmi_2_0_and_3_0_co_simulation_and_model_exchange():
    assert [(k.fmi_version, k.interface) for k in KINDS] == [
        ("2.0", "CoSimulation"), ("3.0", "CoSimulation"), ("2.0", "ModelExchange"),
        ("3.0", "ModelExchange")]
    assert SUPPORTED == "FMI 2.0 or 3.0, co-simulation or Model Exchange"
    from fmpy.fmi2 import FMU2Model, FMU2Slave
    from fmpy.fmi3 import FMU3Model, FMU3Slave

    assert [k.slave_class() for k in KINDS] == [FMU2Slave, FMU3Slave, FMU2Model, FMU3Model]
    # Only FMI 2.0 co-simulation runs through the master's fast ctypes adapter.
    assert [k.adapter for k in KINDS] == ["fmi2-cs", "generic", "generic", "generic"]
    assert [k.platform for k in KINDS] == ["platform", "platform_tuple", "platform", "platform_tuple"]


def test_identify_a_co_simulation_fmu():
    kind = identify(_root('<fmiModelDescription fmiVersion="2.0"><CoSimulation modelIdentifier="m"/>'
                          '</fmiModelDescription>'), "m.fmu")
    assert kind is KINDS[0]


BOTH = '<fmiModelDescription fmiVersion="{v}"><ModelExchange/><CoSimulation/></fmiModelDescription>'


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_co_simulation_is_preferred_and_model_exchange_can_be_asked_for(version):
    root = _root(BOTH.format(v=version))
    assert identify(root, "m.fmu").label == f"FMI {version} co-simulation"
    assert identify(root, "m.fmu", interface="ModelExchange").label == f"FMI {version} Model Exchange"
    me_only = _root(f'<fmiModelDescription fmiVersion="{version}"><ModelExchange/></fmiModelDescription>')
    assert identify(me_only, "m.fmu").model_exchange
    with pytest.raises(UnsupportedFmu) as e:
        identify(me_only, "m.fmu", "where", interface="CoSimulation")
    assert str(e.value) == ('where: m.fmu has no CoSimulation interface (it has ModelExchange); '
                            'remove interface = "CoSimulation" or export the FMU with it')


@pytest.mark.parametrize("xml, problem, message", [
    ('<fmiModelDescription fmiVersion="1.0"/>', "version",
     "where: m.fmu is an FMI 1.0 FMU; this master runs FMI 2.0 or 3.0, co-simulation or Model "
     "Exchange FMUs only; export it as FMI 2.0 or 3.0, co-simulation or Model Exchange"),
    ('<fmiModelDescription/>', "version", "where: m.fmu is an FMI None FMU;"),
    ('<fmiModelDescription fmiVersion="3.0"><ScheduledExecution/></fmiModelDescription>', "interface",
     "where: m.fmu has only the Scheduled Execution interface, which is not supported; export it as "
     "an FMI 2.0 or 3.0, co-simulation or Model Exchange FMU"),
    ('<fmiModelDescription fmiVersion="2.0"/>', "interface",
     "where: m.fmu supports no FMI kind but not co-simulation or Model Exchange;"),
])
def test_other_kinds_are_refused_in_one_line_naming_the_file(xml, problem, message):
    with pytest.raises(UnsupportedFmu) as e:
        identify(_root(xml), "m.fmu", "where")
    assert isinstance(e.value, UserError)
    assert e.value.problem == problem
    assert str(e.value).startswith(message) and "\n" not in str(e.value)
    assert SUPPORTED in str(e.value)


@pytest.mark.parametrize("variables, fragment", [
    ('<Clock name="c" valueReference="1"/>', "it has clocks (variable 'c'); FMI 3.0 clocks and "
                                             "Scheduled Execution are not supported"),
    ('<Float64 name="y" valueReference="1" clocks="5"/>', "it has clocks (variable 'y')"),
])
def test_fmi3_features_the_master_does_not_run_are_named(variables, fragment):
    root = _root(f'<fmiModelDescription fmiVersion="3.0"><CoSimulation/><ModelVariables>'
                 f'<Float64 name="ok" valueReference="0"/>{variables}</ModelVariables>'
                 f'</fmiModelDescription>')
    assert fmi.refused_feature(root) == fragment or fragment in fmi.refused_feature(root)
    # Arrays are run (flattened by the reader, tests/peers: StateSpace), not refused.
    plain = _root('<fmiModelDescription fmiVersion="3.0"><CoSimulation/><ModelVariables>'
                  '<Float64 name="ok" valueReference="0"/><Float64 name="A" valueReference="1">'
                  '<Dimension start="2"/></Float64></ModelVariables></fmiModelDescription>')
    assert fmi.refused_feature(plain) is None


def test_the_brief_message_for_an_fmu_inside_an_archive():
    version = UnsupportedFmu("x.fmu", "1.0", [])
    assert version.brief("resources/x.fmu") == ("resources/x.fmu is an FMI 1.0 FMU; wmr-cosim runs "
                                                 "FMI 2.0 or 3.0, co-simulation or Model Exchange FMUs")
    interface = UnsupportedFmu("x.fmu", "2.0", [])
    assert interface.brief("resources/x.fmu") == (
        "resources/x.fmu has no co-simulation or Model Exchange interface (none); wmr-cosim runs "
        "FMI 2.0 or 3.0, co-simulation or Model Exchange FMUs")
    assert str(version) == version.advice("x.fmu")


def test_kind_of_an_fmpy_model_description(built_fmu):
    import fmpy

    md = fmpy.read_model_description(str(built_fmu), validate=False)
    assert kind_of(md) is KINDS[0]
    md.coSimulation, md.modelExchange = None, md.coSimulation
    assert kind_of(md, "T.fmu") is KINDS[2]
    with pytest.raises(UnsupportedFmu, match="T.fmu has no CoSimulation interface"):
        kind_of(md, "T.fmu", interface="CoSimulation")
    md.fmiVersion = "1.0"
    with pytest.raises(UnsupportedFmu, match="T.fmu is an FMI 1.0 FMU"):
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
