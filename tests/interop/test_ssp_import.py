"""SSP import of what other tools write: one archive per feature, written here from the SSP
1.0/2.0 standard, each checked against a result computed by hand; what cannot be honoured is
refused with one line naming the archive, the element and the feature.

The FMU is SspTestBlock (tests/interop/fmus_src/ssptest_block.py): ``y = k u + c`` and
``y_mm = 1000 y`` feed through, ``x`` integrates ``u`` (``x_{n+1} = x_n + h u``), ``j = i + n0``,
``f = e``, and ``pk``, ``pc``, ``pn``, ``pmode``, ``b`` echo the parameters.
"""
from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from hypothesis import given, strategies as st

from wmr_cosim.hosts.drivers import run_ssp
from wmr_cosim.master import load_system
from wmr_cosim.cli import main
from wmr_cosim.master.errors import SystemWarning, UserError
from wmr_cosim.master.results import read_results
from wmr_cosim.master.ssp import (DEFAULT_STOP_TIME, LINEAR_TRANSFORMATION_FMU, SspError,
                                  export_ssp, import_ssp, safe_name, ssp_name)
from wmr_cosim.master.system import write_system_toml
from tests.interop.ssp.builders import (block, build_block, connection,
                                        inline_binding, oms_step, osp_step, params, ssd, ssv_file,
                                        system, write_ssp)

H = 0.1       # the archives' step
N = 5         # steps to the stop time 0.5


@pytest.fixture(scope="session")
def block_fmu(tmp_path_factory):
    return build_block(tmp_path_factory.mktemp("ssptest_fmu"))


@pytest.fixture
def archive(tmp_path, block_fmu):
    """archive(ssd_text, files={...}) -> path of a new .ssp holding the block FMU."""
    count = [0]

    def make(text: str, files: dict | None = None, **kw):
        count[0] += 1
        return write_ssp(tmp_path / f"a{count[0]}.ssp", text, block_fmu, files=files, **kw)

    return make


def imported(path, out, **kw):
    notes: list[str] = []
    spec = import_ssp(path, out, notes=notes, **kw)
    return spec, notes


def load(toml):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SystemWarning)   # inputs left at their start values
        return load_system(toml)


def run(spec, tmp_path, name="imported"):
    """Write the imported system file, load it as the CLI would and run it (in memory)."""
    toml = write_system_toml(spec, tmp_path / f"{name}.toml", name=name)
    return load(toml).run(out=False, progress=False)


def flat_ssd(elements: str, connections: str = "", bindings: str = "", **kw) -> str:
    return ssd(system("root", elements, connections, bindings=bindings), experiment=osp_step(H),
               **kw)


# --------------------------------------------------------------------------- step and stop time

def test_step_from_argument_then_libcosim_then_omsimulator(archive, tmp_path):
    body = block("a", "u", "y")
    both = archive(ssd(system("root", body, annotations=oms_step(0.02)), experiment=osp_step(0.01)))
    assert imported(both, tmp_path / "o1")[0]["step"] == 0.01          # libcosim's first
    assert imported(both, tmp_path / "o2", step=0.05)[0]["step"] == 0.05   # --step wins
    for wrapper in (True, False):                                      # both OMSimulator forms
        oms = archive(ssd(system("root", body, annotations=oms_step(0.02, wrapper)),
                          experiment='<ssd:DefaultExperiment startTime="0" stopTime="1"/>'))
        spec, _ = imported(oms, tmp_path / f"o3{wrapper}")
        assert spec["step"] == 0.02 and spec["stop"] == 1.0


def test_no_step_names_the_command_line_option(archive, tmp_path, capsys):
    path = archive(ssd(system("root", block("a", "u", "y"))))
    with pytest.raises(SspError, match=r"no step size.*pass --step H") as info:
        import_ssp(path, tmp_path / "o")
    assert "default_step=" not in str(info.value)
    assert main(["import-ssp", str(path), str(tmp_path / "o" / "a.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err and "--step" in err
    assert main(["import-ssp", str(path), str(tmp_path / "o" / "a.toml"), "--step", "0.1"]) == 0
    assert load(tmp_path / "o" / "a.toml").step == 0.1


def test_variable_step_master_needs_a_step(archive, tmp_path):
    ann = ('<ssd:Annotations><ssc:Annotation type="org.openmodelica"><oms:Annotations>'
           '<oms:SimulationInformation><oms:VariableStepMaster description="oms-mav" '
           'initialStepSize="1e-6" minimumStepSize="0" maximumStepSize="0.001"/>'
           '</oms:SimulationInformation></oms:Annotations></ssc:Annotation></ssd:Annotations>')
    path = archive(ssd(system("root", block("a", "u", "y"), annotations=ann)))
    with pytest.raises(SspError, match=r"oms:VariableStepMaster.*--step"):
        import_ssp(path, tmp_path / "o")
    assert import_ssp(path, tmp_path / "o", step=0.001)["step"] == 0.001


def test_stop_time_from_argument_then_archive_then_default(archive, tmp_path):
    body = system("root", block("a", "u", "y"))
    spec, notes = imported(archive(ssd(body, experiment=osp_step(0.1, stop=None))), tmp_path / "o1")
    assert spec["stop"] == DEFAULT_STOP_TIME == 1.0
    assert any("no stopTime" in n and "--stop-time" in n for n in notes)
    spec, notes = imported(archive(ssd(body, experiment="")), tmp_path / "o2", step=0.1)
    assert spec["start"] == 0.0 and spec["stop"] == 1.0        # no DefaultExperiment at all
    spec, notes = imported(archive(ssd(body, experiment=osp_step(0.1, stop=2.0))), tmp_path / "o3")
    assert spec["stop"] == 2.0 and not notes
    assert imported(archive(ssd(body, experiment=osp_step(0.1, stop=2.0))), tmp_path / "o4",
                    stop_time=0.3)[0]["stop"] == 0.3
    with pytest.raises(SspError, match="not a whole number of steps.*--stop-time"):
        import_ssp(archive(ssd(body, experiment=osp_step(0.1, stop=0.25))), tmp_path / "o5")


def test_run_step_of_an_imported_system(archive, tmp_path, capsys):
    path = archive(flat_ssd(block("a", "u", "x", bindings=inline_binding({"u": 1.0}))))
    toml = tmp_path / "o" / "a.toml"
    assert main(["import-ssp", str(path), str(toml)]) == 0
    out = tmp_path / "r.csv"
    assert main(["run", str(toml), "--step", "0.05", "--out", str(out), "--quiet"]) == 0
    rows = read_results(out)
    assert len(rows) == 11 and rows["a.x"][-1] == pytest.approx(0.5, abs=1e-12)


# --------------------------------------------------------------------------- parameter values

def test_system_level_bindings_inline_and_ssv(archive, tmp_path):
    # A chain like the issue's Sine -> Gain -> Integrator: src integrates its constant input,
    # g scales it, integ integrates g. Every value is bound at system level except g.c,
    # bound on g and overridden by the system (higher levels win).
    ssv = ssv_file({"src.x0": 0.5, "g.k": 3.0})
    elements = (block("src", "u", "x", "x0")
                + block("g", "u", "y", "k", "c", bindings=inline_binding({"c": 9.0}))
                + block("integ", "u", "x", "x0"))
    conns = connection("src.x", "g.u") + connection("g.y", "integ.u")
    bindings = (inline_binding({"src.u": 2.0, "g.c": 0.25})
                + '<ssd:ParameterBinding source="resources/values.ssv"/>'
                + inline_binding({"x0": -1.0}, prefix="integ."))
    spec, _ = imported(archive(flat_ssd(elements, conns, bindings),
                               files={"resources/values.ssv": ssv}), tmp_path / "o")
    assert spec["instances"]["src"]["parameters"] == {"u": 2.0, "x0": 0.5}
    assert spec["instances"]["g"]["parameters"] == {"c": 0.25, "k": 3.0}
    assert spec["instances"]["integ"]["parameters"] == {"x0": -1.0}
    res = run(spec, tmp_path)
    # Sampled-data timing (the default; an SSP passes nothing within a macro step): over
    # [t_n, t_n+1] each input holds its producer's output at t_n.
    # src.x_n = 0.5 + 2 h n; g.y_0 = 3 src.x_0 + 0.25 (initialization), g.y_n = 3 src.x_n-1 + 0.25;
    # g's output feeds through (its FMU declares y depends on u), so it is passed within the step:
    # integ.x_N = -1 + h * sum_{m=1..N} g.y_m.
    n = np.arange(N + 1)
    src = 0.5 + 2 * H * n
    np.testing.assert_allclose(res["src.x"], src, rtol=0, atol=1e-12)
    g = 3 * np.concatenate([[src[0]], src[:-1]]) + 0.25
    np.testing.assert_allclose(res["g.y"], g, rtol=0, atol=1e-12)
    expected = -1 + H * np.concatenate([[0.0], np.cumsum(g[1:])])
    np.testing.assert_allclose(res["integ.x"], expected, rtol=0, atol=1e-12)
    assert res["integ.x"][-1] == pytest.approx(0.475, abs=1e-12)   # -1 + 0.1 (1.75 + 2.35 + 2.95 + 3.55 + 4.15)


def test_later_bindings_win_and_every_binding_is_applied(archive, tmp_path):
    bindings = inline_binding({"k": 1.0, "c": 2.0}) + inline_binding({"k": 5.0})
    spec, _ = imported(archive(flat_ssd(block("a", "u", "y", bindings=bindings))), tmp_path / "o")
    assert spec["instances"]["a"]["parameters"] == {"k": 5.0, "c": 2.0}


def test_parameter_mapping_with_transformations(archive, tmp_path):
    # One .ssv bound at system level through an .ssm: renames (one source to two targets),
    # the four SSP transformations, a unit conversion (mm -> m) and a name used as is.
    ssv = ssv_file({"gain": 2.0, "length": ("Real", "500", "mm"), "count": 1, "flag": False,
                  "speed": ("Enumeration", "slow"), "b.k": 4.0})
    ssm = ('<ssm:ParameterMapping xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping" '
           'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0">'
           '<ssm:MappingEntry source="gain" target="a.k">'
           '<ssc:LinearTransformation factor="3" offset="1"/></ssm:MappingEntry>'
           '<ssm:MappingEntry source="gain" target="b.c"/>'
           '<ssm:MappingEntry source="length" target="a.x0"/>'
           '<ssm:MappingEntry source="length" target="b.x0" suppressUnitConversion="true">'
           '<ssc:LinearTransformation factor="0.002"/></ssm:MappingEntry>'
           '<ssm:MappingEntry source="count" target="a.n0"><ssc:IntegerMappingTransformation>'
           '<ssc:MapEntry source="1" target="5"/></ssc:IntegerMappingTransformation></ssm:MappingEntry>'
           '<ssm:MappingEntry source="flag" target="a.on"><ssc:BooleanMappingTransformation>'
           '<ssc:MapEntry source="false" target="true"/></ssc:BooleanMappingTransformation></ssm:MappingEntry>'
           '<ssm:MappingEntry source="speed" target="a.mode"><ssc:EnumerationMappingTransformation>'
           '<ssc:MapEntry source="slow" target="fast"/></ssc:EnumerationMappingTransformation></ssm:MappingEntry>'
           '</ssm:ParameterMapping>')
    units = ('<ssd:Units><ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>'
             '<ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit></ssd:Units>')
    bindings = ('<ssd:ParameterBinding source="resources/p.ssv">'
                '<ssd:ParameterMapping source="resources/p.ssm"/></ssd:ParameterBinding>')
    elements = block("a", "u", "x") + block("b", "u", "x")
    path = archive(flat_ssd(elements, bindings=bindings, units=units),
                   files={"resources/p.ssv": ssv, "resources/p.ssm": ssm})
    spec, _ = imported(path, tmp_path / "o")
    assert spec["instances"]["a"]["parameters"] == {"k": 7.0, "x0": 0.5, "n0": 5, "on": True,
                                                    "mode": 2}
    assert spec["instances"]["b"]["parameters"] == {"c": 2.0, "x0": 1.0, "k": 4.0}
    res = run(spec, tmp_path)
    assert (res["a.pk"][0], res["a.x"][0], res["a.pn"][0], res["a.pmode"][0]) == (7.0, 0.5, 5, 2)
    assert res["a.b"][0] and (res["b.pk"][0], res["b.pc"][0], res["b.x"][0]) == (4.0, 2.0, 1.0)


def test_inline_mapping_and_enumeration_values(archive, tmp_path):
    binding = ('<ssd:ParameterBinding prefix="a."><ssd:ParameterValues>'
               + params({"gain_dB": 20.0, "m": ("Enumeration", "fast")})
               + '</ssd:ParameterValues><ssd:ParameterMapping><ssm:ParameterMapping version="1.0">'
               '<ssm:MappingEntry source="a.gain_dB" target="a.k">'
               '<ssc:LinearTransformation factor="0.5" offset="-8"/></ssm:MappingEntry>'
               '<ssm:MappingEntry source="a.m" target="a.mode"/>'
               '</ssm:ParameterMapping></ssd:ParameterMapping></ssd:ParameterBinding>')
    spec, _ = imported(archive(flat_ssd(block("a", "u", "y"), bindings=binding)), tmp_path / "o")
    assert spec["instances"]["a"]["parameters"] == {"k": 2.0, "mode": 2}


# --------------------------------------------------------------------------- connections

def test_linear_transformation_on_a_connection(archive, tmp_path):
    conns = connection("a.y", "b.u", '<ssc:LinearTransformation factor="2" offset="0.5"/>')
    elements = (block("a", "u", "y", bindings=inline_binding({"u": 1.5}))
                + block("b", "u", "y", "x", bindings=inline_binding({"k": -1.0, "c": 0.1})))
    spec, _ = imported(archive(flat_ssd(elements, conns)), tmp_path / "o")
    assert list(spec["instances"]) == ["a", "lt_b_u", "b"]
    lt = spec["instances"]["lt_b_u"]
    assert lt["parameters"] == {"factor": 2.0, "offset": 0.5}
    assert spec["connections"] == [("a.y", "lt_b_u.u"), ("lt_b_u.y", "b.u")]
    res = run(spec, tmp_path)
    # b.u = 2 * 1.5 + 0.5 = 3.5 from t0 on; b.y = -3.5 + 0.1; b.x_n = 3.5 h n
    np.testing.assert_allclose(res["b.y"], -3.4, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["b.x"], 3.5 * H * np.arange(N + 1), rtol=0, atol=1e-12)


def test_linear_transformation_in_a_feedback_loop_adds_no_delay(archive, tmp_path):
    # a integrates b.y, b.y = 2 b.u with b.u = -a.x through the transformation: the
    # transformation steps right after a and before b, so a.x_n = x0 (1 - 2h)^n exactly as
    # for a direct connection with the factor in b.k.
    elements = (block("a", "u", "x", bindings=inline_binding({"x0": 1.0}))
                + block("b", "u", "y", bindings=inline_binding({"k": 2.0})))
    conns = (connection("a.x", "b.u", '<ssc:LinearTransformation factor="-1"/>')
             + connection("b.y", "a.u"))
    res = run(imported(archive(flat_ssd(elements, conns)), tmp_path / "o")[0], tmp_path)
    np.testing.assert_allclose(res["a.x"], (1 - 2 * H) ** np.arange(N + 1), rtol=0, atol=1e-12)


@pytest.mark.parametrize("conn_inner, attrs, units, expect", [
    ("", "", "", 0.25),                                                     # FMUs' UnitDefinitions
    ("", "", '<ssd:Units><ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>'
             '<ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit></ssd:Units>', 0.25),
    ('<ssc:LinearTransformation factor="0.001"/>', ' suppressUnitConversion="true"', "", 0.25),
    ('<ssc:LinearTransformation factor="2" offset="1"/>', "", "", 1.5),   # convert, then 2 u + 1
    ("", ' suppressUnitConversion="true"', "", 250.0),                      # the raw mm value
])
def test_unit_conversion_on_a_connection(archive, tmp_path, conn_inner, attrs, units, expect):
    # a.y_mm is a.y = 0.25 m in mm; b.u is in m
    elements = (block("a", "u", "y_mm", bindings=inline_binding({"u": 0.25}),
                      units={"y_mm": "mm"}) + block("b", "u", "y", units={"u": "m"}))
    path = archive(flat_ssd(elements, connection("a.y_mm", "b.u", conn_inner, attrs), units=units))
    spec, _ = imported(path, tmp_path / "o")
    assert "lt_b_u" in spec["instances"]          # the master refuses a direct mm -> m connection
    res = run(spec, tmp_path)
    np.testing.assert_allclose(res["b.y"], expect, rtol=1e-12, atol=0)


def test_integer_and_enumeration_connections(archive, tmp_path):
    elements = (block("a", "i", "e", "j", "f", bindings=inline_binding({"i": 3, "n0": 4, "e": 2}))
                + block("b", "i", "e", "j", "f", bindings=inline_binding({"n0": 10})))
    conns = connection("a.j", "b.i") + connection("a.f", "b.e")
    spec, _ = imported(archive(flat_ssd(elements, conns)), tmp_path / "o")
    assert spec["connections"] == [("a.j", "b.i"), ("a.f", "b.e")]
    res = run(spec, tmp_path)
    assert list(res["b.j"]) == [17] * (N + 1) and list(res["b.f"]) == [2] * (N + 1)


# --------------------------------------------------------------------------- hierarchy

SUB = system(
    "sub", block("g", "u", "y", "k", "c"),
    connection(".in", "g.u") + connection("g.y", ".out") + connection(".gain", "g.k"),
    conns=('<ssd:Connectors><ssd:Connector name="in" kind="input"><ssc:Real/></ssd:Connector>'
           '<ssd:Connector name="out" kind="output"><ssc:Real/></ssd:Connector>'
           '<ssd:Connector name="gain" kind="parameter"><ssc:Real/></ssd:Connector></ssd:Connectors>'))


def test_nested_systems_are_flattened(archive, tmp_path):
    # src.y = 1 -> sub.in -> g.u; g.y = 3 * 1 + 0.5 -> sub.out -> (x 2) -> dst.u; dst.x = 7 h n.
    # sub.gain = 3 reaches g.k through the parameter connection; "sub.g.c" is hierarchical.
    elements = (block("src", "u", "y", bindings=inline_binding({"u": 1.0})) + SUB
                + block("dst", "u", "x"))
    conns = (connection("src.y", "sub.in")
             + connection("sub.out", "dst.u", '<ssc:LinearTransformation factor="2"/>'))
    bindings = inline_binding({"sub.gain": 3.0, "sub.g.c": 0.5})
    spec, notes = imported(archive(flat_ssd(elements, conns, bindings)), tmp_path / "o")
    assert list(spec["instances"]) == ["src", "sub__g", "lt_dst_u", "dst"]
    assert spec["instances"]["sub__g"]["parameters"] == {"k": 3.0, "c": 0.5}
    assert spec["connections"] == [("src.y", "sub__g.u"), ("sub__g.y", "lt_dst_u.u"),
                                   ("lt_dst_u.y", "dst.u")]
    res = run(spec, tmp_path)
    np.testing.assert_allclose(res["sub__g.y"], 3.5, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["dst.x"], 7 * H * np.arange(N + 1), rtol=0, atol=1e-12)


def test_referenced_ssd_is_a_nested_system(archive, tmp_path):
    sub_ssd = ssd(SUB, experiment="")
    comp = ('<ssd:Component name="sub" type="application/x-ssp-definition" source="sub.ssd">'
            '<ssd:ParameterBindings>' + inline_binding({"gain": 3.0, "g.c": 0.5})
            + '</ssd:ParameterBindings></ssd:Component>')
    elements = block("src", "u", "y", bindings=inline_binding({"u": 1.0})) + comp + block("dst", "u", "x")
    conns = connection("src.y", "sub.in") + connection("sub.out", "dst.u")
    path = archive(flat_ssd(elements, conns), files={"sub.ssd": sub_ssd})
    spec, _ = imported(path, tmp_path / "o")
    assert spec["instances"]["sub__g"]["parameters"] == {"k": 3.0, "c": 0.5}
    res = run(spec, tmp_path)
    np.testing.assert_allclose(res["dst.x"], 3.5 * H * np.arange(N + 1), rtol=0, atol=1e-12)


@pytest.mark.parametrize("sub_step, expect", [(0.2, 2), (0.1, None), (0.15, "not a whole multiple")])
def test_nested_fixed_step_is_a_decimation(archive, tmp_path, sub_step, expect):
    sub = system("sub", block("g", "u", "x"), annotations=oms_step(sub_step))
    path = archive(ssd(system("root", block("a", "u") + sub, annotations=oms_step(0.1)),
                       experiment='<ssd:DefaultExperiment startTime="0" stopTime="0.5"/>'))
    if isinstance(expect, str):
        with pytest.raises(SspError, match=r"ssd:System 'sub': its fixed step 0.15 s is not a whole"):
            import_ssp(path, tmp_path / "o")
        return
    spec, _ = imported(path, tmp_path / "o")
    assert spec["instances"]["sub__g"].get("decimation") == expect
    assert "decimation" not in spec["instances"]["a"]


def _with_model_description_edit(fmu, out, old: bytes, new: bytes):
    """A copy of ``fmu`` at ``out`` with ``old`` replaced by ``new`` in its modelDescription.xml."""
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(old, new)
            zout.writestr(item, data)
    return out


def test_fmi1_fmu_is_refused(archive, tmp_path, block_fmu):
    fmi1 = _with_model_description_edit(block_fmu, tmp_path / "Fmi1.fmu", b'fmiVersion="2.0"', b'fmiVersion="1.0"')
    path = write_ssp(tmp_path / "f1.ssp", ssd(system("root", block("a", "u")), experiment=osp_step(H)), fmi1)
    with pytest.raises(SspError, match=r"Component 'a'.*is an FMI 1.0 FMU"):
        import_ssp(path, tmp_path / "o")


def test_system_input_connector_values_reach_the_fmu(archive, tmp_path):
    # OMSimulator binds values to the root system's own connectors (".Input_1" style).
    conns_decl = ('<ssd:Connectors><ssd:Connector name="Input_1" kind="input"><ssc:Real/>'
                  '</ssd:Connector><ssd:Connector name="K" kind="parameter"><ssc:Real/>'
                  '</ssd:Connector><ssd:Connector name="unused" kind="parameter"><ssc:Real/>'
                  '</ssd:Connector></ssd:Connectors>')
    text = ssd(system("root", block("a", "u", "y", "k"),
                      connection(".Input_1", "a.u") + connection(".K", "a.k"), conns=conns_decl,
                      bindings=inline_binding({"Input_1": 2.0, "K": 4.0, "unused": 1.0})),
               experiment=osp_step(H))
    spec, notes = imported(archive(text), tmp_path / "o")
    assert spec["instances"]["a"]["parameters"] == {"u": 2.0, "k": 4.0}
    assert any("unused" in n and "reaches no FMU variable" in n for n in notes)


def test_start_value_of_a_connected_input_is_superseded_with_a_note(archive, tmp_path):
    elements = block("a", "y") + block("b", "u", "y", bindings=inline_binding({"u": 9.0}))
    spec, notes = imported(archive(flat_ssd(elements, connection("a.y", "b.u"))), tmp_path / "o")
    assert spec["instances"]["b"]["parameters"] == {}
    assert any("superseded by the connection from a.y" in n for n in notes)


def test_omsimulator_style_archive(archive, tmp_path, block_fmu):
    # What OMSimulator's exporter writes: version 2.0, its step annotation on the root
    # system, numbered resources, geometry, connections to the system's own connectors with
    # endElement="", a result-file annotation and a signal filter resource.
    comp = ('<ssd:Component name="Gain" type="application/x-fmu-sharedlibrary" '
            'source="resources/0001_Gain.fmu"><ssd:Connectors>'
            '<ssd:Connector name="u" kind="input"><ssc:Real unit="m"/>'
            '<ssd:ConnectorGeometry x="0.000000" y="0.500000"/></ssd:Connector>'
            '<ssd:Connector name="y" kind="output"><ssc:Real unit="m"/>'
            '<ssd:ConnectorGeometry x="1.000000" y="0.500000"/></ssd:Connector>'
            '<ssd:Connector name="k" kind="parameter"><ssc:Real/></ssd:Connector>'
            '</ssd:Connectors><ssd:ElementGeometry x1="10" y1="-10" x2="30" y2="10"/>'
            '<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
            + params({"k": 2.0}, name="parameters")
            + '</ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings></ssd:Component>')
    root = ('<ssd:System name="Root" description="">'
            + oms_step(0.1)
            + '<ssd:Connectors><ssd:Connector name="in" kind="input"><ssc:Real/></ssd:Connector>'
            '<ssd:Connector name="out" kind="output"><ssc:Real/></ssd:Connector></ssd:Connectors>'
            '<ssd:ParameterBindings>' + inline_binding({"in": 1.25}) + '</ssd:ParameterBindings>'
            '<ssd:Elements>' + comp + '</ssd:Elements><ssd:Connections>'
            '<ssd:Connection startElement="" startConnector="in" endElement="Gain" endConnector="u"/>'
            '<ssd:Connection startElement="Gain" startConnector="y" endElement="" endConnector="out"/>'
            '</ssd:Connections></ssd:System>')
    exp = ('<ssd:DefaultExperiment startTime="0.000000" stopTime="0.500000"><ssd:Annotations>'
           '<ssc:Annotation type="org.openmodelica"><oms:Annotations><oms:SimulationInformation '
           'resultFile="model_res.mat" loggingInterval="0.000000" bufferSize="10" '
           'signalFilter="resources/signalFilter.xml"/></oms:Annotations></ssc:Annotation>'
           '</ssd:Annotations></ssd:DefaultExperiment>')
    units = '<ssd:Units><ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit></ssd:Units>'
    path = archive(ssd(root, experiment=exp, units=units, version="2.0", name="model"),
                   files={"resources/signalFilter.xml": "<oms:SignalFilter version=\"2.0\"/>"},
                   fmu_name="resources/0001_Gain.fmu")
    spec, _ = imported(path, tmp_path / "o")
    assert spec["step"] == 0.1 and spec["stop"] == 0.5
    assert spec["instances"]["Gain"]["parameters"] == {"k": 2.0, "u": 1.25}
    res = run(spec, tmp_path)
    np.testing.assert_allclose(res["Gain.y"], 2.5, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- names and sources

def test_names_that_are_not_identifiers_and_back_on_export(archive, tmp_path):
    elements = (block("gain-1", "u", "y", bindings=inline_binding({"u": 2.0}))
                + block("sub.gain", "u", "x") + block("1st", "u"))
    conns = connection("gain-1.y", ("sub.gain", "u"))
    spec, _ = imported(archive(flat_ssd(elements, conns)), tmp_path / "o")
    assert list(spec["instances"]) == ["gain_x2d_1", "sub_x2e_gain", "_x31_st"]
    assert spec["connections"] == [("gain_x2d_1.y", "sub_x2e_gain.u")]
    res = run(spec, tmp_path)                       # validates: the names are identifiers
    assert res["sub_x2e_gain.x"][-1] == pytest.approx(2.0 * H * N, abs=1e-12)
    out = export_ssp(spec, tmp_path / "back.ssp")
    with zipfile.ZipFile(out) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    ns = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
    assert [c.get("name") for c in root.iter(f"{ns}Component")] == ["gain-1", "sub.gain", "1st"]
    c = next(root.iter(f"{ns}Connection"))
    assert (c.get("startElement"), c.get("endElement")) == ("gain-1", "sub.gain")


@given(st.text(min_size=1, max_size=12))
def test_safe_names_are_identifiers_and_reversible(name):
    safe = safe_name(name)
    assert safe.isidentifier() and safe.isascii() and ssp_name(safe) == name


@given(st.from_regex(r"[A-Za-z][A-Za-z0-9_]{0,10}", fullmatch=True))
def test_identifiers_stay_as_they_are(name):
    if "_x" not in name:
        assert safe_name(name) == name


def test_percent_encoded_source(archive, tmp_path):
    path = archive(flat_ssd(block("a", "u", "y", source="resources/my%20block%2B.fmu")),
                   fmu_name="resources/my block+.fmu")
    spec, _ = imported(path, tmp_path / "o")
    assert spec["instances"]["a"]["fmu"].endswith("my block+.fmu")


# --------------------------------------------------------------------------- round trip

def test_round_trip_export_import_export_is_equal(archive, tmp_path):
    elements = (block("gain-1", "u", "y", bindings=inline_binding({"u": 1.5, "k": 2.0}))
                + block("b", "u", "x", "i", attrs="")
                + block("c", "j"))
    conns = (connection("gain-1.y", "b.u", '<ssc:LinearTransformation factor="2" offset="0.5"/>')
             + connection("c.j", "b.i"))
    first, _ = imported(archive(flat_ssd(elements, conns)), tmp_path / "o1")
    first["instances"]["c"]["decimation"] = 2
    ssp1 = export_ssp(first, tmp_path / "one.ssp", name="rt")
    second, _ = imported(ssp1, tmp_path / "o2")
    ssp2 = export_ssp(second, tmp_path / "two.ssp", name="rt")
    with zipfile.ZipFile(ssp1) as z1, zipfile.ZipFile(ssp2) as z2:
        assert z1.namelist() == z2.namelist() == ["SystemStructure.ssd", "resources/SspTestBlock.fmu"]
        xml = z1.read("SystemStructure.ssd")
        assert xml == z2.read("SystemStructure.ssd")
        assert z1.read("resources/SspTestBlock.fmu") == z2.read("resources/SspTestBlock.fmu")
    assert b'<ssc:LinearTransformation factor="2.0" offset="0.5"' in xml
    assert b'name="gain-1"' in xml and LINEAR_TRANSFORMATION_FMU.encode() not in xml
    strip = lambda s: {**s, "instances": {k: {kk: vv for kk, vv in v.items() if kk != "fmu"}
                                          for k, v in s["instances"].items()}}
    assert strip(second) == strip(first)


def test_exported_linear_transformation_runs_in_host(host, archive, tmp_path):
    # The imported transformation instance is folded back into ssc:LinearTransformation on
    # export; libcosim and ecos apply it: b.u = 2 * 1.5 + 0.5 = 3.5, b.x_n = 3.5 h n.
    elements = (block("a", "u", "y", bindings=inline_binding({"u": 1.5}))
                + block("b", "u", "x", "y"))
    conns = connection("a.y", "b.u", '<ssc:LinearTransformation factor="2" offset="0.5"/>')
    spec, _ = imported(archive(flat_ssd(elements, conns)), tmp_path / "o")
    res = run_ssp(host, export_ssp(spec, tmp_path / "back.ssp"), outputs=["b.y", "b.x"])
    np.testing.assert_allclose(res["b.y"], 3.5, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["b.x"], 3.5 * H * np.arange(N + 1), rtol=0, atol=1e-12)


def test_enumeration_connectors_are_exported_with_their_definition(archive, tmp_path):
    elements = block("a", "e", "f", bindings=inline_binding({"e": 2})) + block("b", "e")
    spec, _ = imported(archive(flat_ssd(elements, connection("a.f", "b.e"))), tmp_path / "o")
    out = export_ssp(spec, tmp_path / "back.ssp")
    with zipfile.ZipFile(out) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    ssd_ns, ssc_ns = ("{http://ssp-standard.org/SSP1/SystemStructure%s}" % x
                      for x in ("Description", "Common"))
    enum_connectors = {(comp.get("name"), c.get("name"), c.find(f"{ssc_ns}Enumeration").get("name"))
                       for comp in root.iter(f"{ssd_ns}Component") for c in comp.iter(f"{ssd_ns}Connector")
                       if c.find(f"{ssc_ns}Enumeration") is not None}
    assert enum_connectors == {("a", "f", "SspMode"), ("b", "e", "SspMode")}   # only where connected
    items = {i.get("name"): i.get("value") for i in root.iter(f"{ssc_ns}Item")}
    assert items == {"slow": "1", "fast": "2"}
    again, _ = imported(out, tmp_path / "o2")
    assert again["connections"] == [("a.f", "b.e")] and again["instances"]["a"]["parameters"] == {"e": 2}


# --------------------------------------------------------------------------- refusals

REFUSALS = [
    # (name, SSD system body, message pattern)
    ("signal dictionary",
     system("root", block("a", "u")).replace("</ssd:System>", "<ssd:SignalDictionaries>"
                                             "<ssd:SignalDictionary name='d'/></ssd:SignalDictionaries></ssd:System>"),
     r"ssd:SignalDictionaries.*not supported"),
    ("signal dictionary reference",
     system("root", block("a", "u") + '<ssd:SignalDictionaryReference name="r" dictionary="d"/>'),
     r"SignalDictionaryReference 'r'.*not supported"),
    ("nested ssp",
     system("root", '<ssd:Component name="p" type="application/x-ssp-package" source="resources/p.ssp"/>'),
     r"Component 'p'.*application/x-ssp-package.*not supported"),
    ("other component type",
     system("root", '<ssd:Component name="m" type="application/x-modelica" source="resources/m.mo"/>'),
     r"Component 'm'.*type 'application/x-modelica' is not supported"),
    ("model exchange",
     system("root", block("a", "u", attrs=' implementation="ModelExchange"')),
     r"Component 'a'.*implementation='ModelExchange' but resources/\S+ has no ModelExchange interface"),
    ("no source",
     system("root", '<ssd:Component name="a"/>'), r"Component 'a'.*no source"),
    ("absolute source",
     system("root", block("a", "u", source="http://example.com/a.fmu")), r"absolute URI"),
    ("fragment source",
     system("root", block("a", "u", source="#other")), r"fragment"),
    ("source outside",
     system("root", block("a", "u", source="../a.fmu")), r"outside the archive"),
    ("array connector",
     system("root", block("a").replace("<ssd:Connectors></ssd:Connectors>",
                                       '<ssd:Connectors><ssd:Connector name="u" kind="input"><ssc:Real/>'
                                       '<ssc:Dimension size="3"/></ssd:Connector></ssd:Connectors>')),
     r"Connector 'u'.*array connectors"),
    ("inout connector",
     system("root", block("a").replace("<ssd:Connectors></ssd:Connectors>",
                                       '<ssd:Connectors><ssd:Connector name="u" kind="inout"/></ssd:Connectors>')),
     r"kind 'inout' is not supported"),
    ("indices",
     system("root", block("a", "y") + block("b", "u"),
            connection("a.y", "b.u", attrs=' startIndices="1"')), r"startIndices"),
    ("mapping on a connection",
     system("root", block("a", "j") + block("b", "i"),
            connection("a.j", "b.i", '<ssc:IntegerMappingTransformation><ssc:MapEntry source="1" target="2"/>'
                                     '</ssc:IntegerMappingTransformation>')),
     r"ssc:IntegerMappingTransformation on a connection"),
    ("linear transformation on integers",
     system("root", block("a", "j") + block("b", "i"),
            connection("a.j", "b.i", '<ssc:LinearTransformation factor="2"/>')),
     r"LinearTransformation on an Integer connection"),
    ("real to integer",
     system("root", block("a", "y") + block("b", "i"), connection("a.y", "b.i")),
     r"type mismatch: a\.y is Real but b\.i is Integer"),
    ("fed twice",
     system("root", block("a", "y", "x") + block("b", "u"),
            connection("a.y", "b.u") + connection("a.x", "b.u")), r"b\.u is fed twice"),
    ("two outputs",
     system("root", block("a", "y") + block("b", "y"), connection("a.y", "b.y")),
     r"both ends are sources"),
    ("missing element (was: no component '')",
     system("root", block("a", "y"), connection("a.y", "nobody.u")), r"system 'root' has no element 'nobody'"),
    ("missing system connector (was: no component None)",
     system("root", block("a", "y"), connection("a.y", ".out")),
     r"system 'root' has no connector 'out' \(an empty or missing start/endElement"),
    ("calculated parameter",
     system("root", block("a").replace("<ssd:Connectors></ssd:Connectors>",
                                       '<ssd:Connectors><ssd:Connector name="pk" kind="calculatedParameter"/>'
                                       '</ssd:Connectors>') + block("b", "k"), connection("a.pk", "b.k")),
     r"kind calculatedParameter but the FMU variable has causality output"),
    ("incompatible units",
     system("root", block("a", "t") + block("b", "u"), connection("a.t", "b.u")),
     r"units 's' and 'm' are of different dimensions"),
    ("unknown unit",     # a nested system's input connector in a unit nobody defines
     system("root", block("a", "y") + system(
         "sub", block("g", "u"), connection(".v", "g.u"),
         conns='<ssd:Connectors><ssd:Connector name="v" kind="input"><ssc:Real unit="furlong"/>'
               '</ssd:Connector></ssd:Connectors>'), connection("a.y", "sub.v")),
     r"unit 'furlong' has no definition"),
    ("unresolved parameter",
     system("root", block("a", "u"), bindings=inline_binding({"a.nope": 1.0})),
     r"parameter 'a.nope' matches no connector or variable of system 'root'"),
    ("value for an output",
     system("root", block("a", "u"), bindings=inline_binding({"a.y": 1.0})),
     r"variable 'y' has causality output.*parameters and inputs only"),
    ("wrong value type",
     system("root", block("a", "u"), bindings=inline_binding({"a.on": 1.5})),
     r"a Real value 1.5 for the Boolean variable 'on'"),
    ("unknown enumeration item",
     system("root", block("a", "u"), bindings=inline_binding({"a.mode": ("Enumeration", "medium")})),
     r"'medium' is not an item of 'mode'"),
    ("binding type",
     system("root", block("a", "u"), bindings='<ssd:ParameterBinding type="application/x-cdf" source="p.cdf"/>'),
     r"parameter source type 'application/x-cdf'"),
    ("source base",
     system("root", block("a", "u"), bindings='<ssd:ParameterBinding sourceBase="component" source="p.ssv"/>'),
     r"sourceBase='component'"),
    ("array value",
     system("root", block("a", "u"), bindings=inline_binding({"a.k": ("Real", "1 2")})),
     r"needs exactly one value \(arrays"),
    ("unknown element",
     system("root", block("a", "u")).replace("<ssd:Elements>", "<ssd:Extras/><ssd:Elements>"),
     r"<ssd:Extras> is not an element SSP defines here"),
    ("TLM",
     system("root", block("a", "u"), annotations=(
         '<ssd:Annotations><ssc:Annotation type="org.openmodelica"><oms:Annotations><oms:Connections>'
         '<oms:Connection startElement="a" startConnector="tlm" endElement="b" endConnector="tlm" '
         'delay="0.001" alpha="0.3" linearimpedance="100"/></oms:Connections></oms:Annotations>'
         '</ssc:Annotation></ssd:Annotations>')),
     r"TLM connections"),
    ("only systems and parameters",
     system("root", system("sub", "", conns='<ssd:Connectors><ssd:Connector name="p" kind="parameter">'
                                             '<ssc:Real/></ssd:Connector></ssd:Connectors>'),
            bindings=inline_binding({"sub.p": 1.0})),
     r"no FMU component anywhere in the system"),
]

@pytest.mark.parametrize("name, body, message", REFUSALS, ids=[r[0] for r in REFUSALS])
def test_refusals_name_the_archive_element_and_feature(archive, tmp_path, name, body, message):
    path = archive(ssd(body, experiment=osp_step(H)))
    with pytest.raises(SspError, match=message) as info:
        import_ssp(path, tmp_path / "o")
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg


def test_refusal_on_the_command_line_is_one_line(archive, tmp_path, capsys):
    path = archive(ssd(system("root", block("a", "y") + block("b", "i"), connection("a.y", "b.i")),
                       experiment=osp_step(H)))
    toml = tmp_path / "o" / "x.toml"
    assert main(["import-ssp", str(path), str(toml)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"wmr-cosim: error: {path}: ") and err.count("\n") == 1
    assert "ssd:Connection a.y -> b.i" in err and not toml.exists()


def test_draft_versions_are_refused(archive, tmp_path):
    text = ssd(system("root", block("a", "u")), experiment=osp_step(H)).replace(
        'name="test" version="1.0"', 'name="test" version="Draft20180219"')
    with pytest.raises(SspError, match=r"SSD version 'Draft20180219' is not SSP 1.x or 2.x"):
        import_ssp(archive(text), tmp_path / "o")


def test_ssv_that_is_not_a_parameter_set(archive, tmp_path):
    body = system("root", block("a", "u"), bindings='<ssd:ParameterBinding source="resources/x.ssv"/>')
    path = archive(ssd(body, experiment=osp_step(H)), files={"resources/x.ssv": "<nothing/>"})
    with pytest.raises(SspError, match=r"resources/x.ssv is not an ssv:ParameterSet"):
        import_ssp(path, tmp_path / "o")


def test_fmu_with_model_exchange_only_is_imported(archive, tmp_path, block_fmu):
    """Model Exchange FMUs run in the master (docs/fmi_kinds.md): imported like any other."""
    me = _with_model_description_edit(block_fmu, tmp_path / "Me.fmu", b"<CoSimulation", b"<ModelExchange")
    path = write_ssp(tmp_path / "me.ssp", ssd(system("root", block("a", "u")), experiment=osp_step(H)), me)
    spec = import_ssp(path, tmp_path / "o")
    assert "interface" not in spec["instances"]["a"]   # implementation "any": the FMU's own
    as_me = write_ssp(tmp_path / "me2.ssp", ssd(system("root", block(
        "a", "u", attrs=' implementation="ModelExchange"')), experiment=osp_step(H)), me)
    assert import_ssp(as_me, tmp_path / "o2")["instances"]["a"]["interface"] == "ModelExchange"


# --------------------------------------------------------------------------- validate: platform binaries

def test_validate_needs_a_binary_for_this_platform(tmp_path, block_fmu, capsys):
    from fmpy import platform, sharedLibraryExtension

    other = tmp_path / "SspTestBlock.fmu"
    with zipfile.ZipFile(block_fmu) as zin, zipfile.ZipFile(other, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith(f"binaries/{platform}/"):
                zout.writestr(item, zin.read(item.filename))
    toml = tmp_path / "s.toml"
    toml.write_text('[system]\nstop = 0.5\nstep = 0.1\n[instances.a]\nfmu = "SspTestBlock.fmu"\n'
                    '[instances.a.parameters]\nu = 1.0\ni = 0\ne = 1\n')
    binary = f"binaries/{platform}/SspTestBlock{sharedLibraryExtension}"
    with pytest.raises(UserError, match=rf"no binary for this platform \({binary} is missing\); "
                                        r"it has binaries for win64"):
        load_system(toml)
    assert main(["validate", str(toml)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "instance 'a'" in err and "win64" in err
