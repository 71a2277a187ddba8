"""System files: loading, the derived order, and one test per validation error."""
from __future__ import annotations

import re

import pytest

from wmr_cosim.master import SystemWarning, UserError, load_system
from wmr_cosim.master.system import derived_order, Connection, system_to_dict, write_system_toml

BASE = """
    [system]
    stop = 1.0
    step = 0.1
"""


def _error(path, fragment_re: str) -> str:
    with pytest.raises(UserError) as info:
        load_system(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert str(path) in msg, "the message names the system file"
    assert re.search(fragment_re, msg), msg
    return msg


def test_mass_spring_loads_with_shorthand_and_default_record(mass_spring):
    s = load_system(mass_spring())
    assert [str(c) for c in s.connections] == ["mass.x -> spring.x", "spring.F -> mass.F"]
    assert s.instances["mass"].record == ["x", "v"]
    assert s.instances["mass"].parameters == {"m": 2.0, "x0": 0.5}
    assert s.instances["mass"].unit("v") == "m/s"
    assert s.n_steps == 200 and s.warnings == []
    assert s.output.name == "out.csv" and s.output.parent == s.path.parent


def test_derived_order_producers_first_loops_by_declaration():
    conns = [Connection("plant", "x", "controller", "x"), Connection("controller", "tau", "plant", "tau"),
             Connection("trajectory", "x_r", "controller", "x_r"),
             Connection("disturbance", "d", "plant", "d")]
    # Loop controller<->plant: declaration order inside it; sources first.
    assert derived_order(["controller", "plant", "trajectory", "disturbance"], conns) == \
        ["trajectory", "disturbance", "controller", "plant"]
    assert derived_order(["plant", "controller", "trajectory", "disturbance"], conns) == \
        ["trajectory", "disturbance", "plant", "controller"]
    # A chain declared backwards is still ordered producer first.
    chain = [Connection("a", "y", "b", "u"), Connection("b", "y", "c", "u")]
    assert derived_order(["c", "b", "a"], chain) == ["a", "b", "c"]


def test_explicit_order_overrides(make_system):
    p = make_system('connections = ["d1.x -> d2.u"]\n' + BASE + """
        order = ["d2", "d1"]
        [instances.d1]
        fmu = "{fmus}/MsTestDahlquist.fmu"
        parameters = { u = 0.0 }
        [instances.d2]
        fmu = "{fmus}/MsTestDahlquist.fmu"
    """)
    s = load_system(p)
    assert s.order == ["d2", "d1"] and s.execution_order() == ["d2", "d1"]


def test_missing_fmu_file(make_system, monkeypatch):
    monkeypatch.delenv("WMR_COSIM_FMU_PATH", raising=False)
    p = make_system(BASE + '[instances.a]\nfmu = "nowhere/Missing.fmu"\n')
    msg = _error(p, r"instance 'a': FMU file nowhere/Missing\.fmu not found \(looked in .*nowhere/Missing\.fmu\); "
                    r"build the FMUs .* --fmus DIR")
    assert str(p.parent / "nowhere" / "Missing.fmu") in msg


def test_fmu_dirs_come_first_then_the_path_then_the_environment(make_system, fmu_dir, tmp_path, monkeypatch):
    import shutil

    monkeypatch.delenv("WMR_COSIM_FMU_PATH", raising=False)
    text = BASE + '[instances.a]\nfmu = "build/MsTestDahlquist.fmu"\nparameters = { u = 0.0 }\n'
    p = make_system(text)
    local = tmp_path / "build"
    local.mkdir()
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(fmu_dir / "MsTestDahlquist.fmu", local)
    shutil.copy(fmu_dir / "MsTestDahlquist.fmu", other)
    assert load_system(p).instances["a"].fmu == (local / "MsTestDahlquist.fmu").resolve()
    # --fmus DIR wins over the system file's path, by file name.
    assert load_system(p, fmu_dirs=[other]).instances["a"].fmu == (other / "MsTestDahlquist.fmu").resolve()
    # The environment is a fallback only: the file's own path still wins ...
    monkeypatch.setenv("WMR_COSIM_FMU_PATH", f"{tmp_path / 'nothing'}:{other}")
    assert load_system(p).instances["a"].fmu == (local / "MsTestDahlquist.fmu").resolve()
    # ... and is used when the system file was moved away from its FMUs.
    (local / "MsTestDahlquist.fmu").unlink()
    assert load_system(p).instances["a"].fmu == (other / "MsTestDahlquist.fmu").resolve()


@pytest.mark.parametrize("fmu, fragment", [
    ("NotAZip.fmu", r"is not an FMU \(not a zip archive\)"),
    ("NoDescription.fmu", r"is not an FMU \(no modelDescription\.xml inside\)"),
    ("Fmi1.fmu", r"is an FMI 1\.0 FMU; this master runs FMI 2\.0 or 3\.0, co-simulation or "
                 r"Model Exchange FMUs only"),
    ("NoInterface.fmu", r"supports no FMI kind but not co-simulation or Model Exchange; export it "
                        r"as an FMI 2\.0 or 3\.0, co-simulation or Model Exchange FMU"),
])
def test_not_a_usable_fmu(make_system, fmu, fragment):
    p = make_system(BASE + f'[instances.a]\nfmu = "{{fmus}}/{fmu}"\n')
    _error(p, r"instance 'a': .*" + fragment)


def test_unknown_instance(make_system):
    p = make_system('connections = ["nobody.x -> d.u"]\n' + BASE +
                    '[instances.d]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n')
    _error(p, r"connection nobody\.x -> d\.u: unknown instance 'nobody'; the instances are d")


def test_unknown_variable(make_system):
    p = make_system('connections = ["a.xx -> b.u"]\n' + BASE +
                    '[instances.a]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n'
                    '[instances.b]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n')
    _error(p, r"instance 'a', variable 'xx' in connection a\.xx -> b\.u but "
              r"MsTestDahlquist\.fmu has no such variable; did you mean 'x'\? "
              r"\(`wmr-cosim info MsTestDahlquist\.fmu` lists its variables\)$")


@pytest.mark.parametrize("connection, message", [
    # A source is an output: the input u is not suggested for 'uu' as a source.
    ("a.uu -> b.u", r"variable 'uu' in connection a\.uu -> b\.u but MsTestDahlquist\.fmu has no such "
                    r"variable; its inputs are u and its outputs x "),
    ("a.x -> b.uu", r"variable 'uu' in connection a\.x -> b\.uu but MsTestDahlquist\.fmu has no such "
                    r"variable; did you mean 'u'\? "),
])
def test_unknown_variable_suggests_names_of_its_role(make_system, connection, message):
    p = make_system(f'connections = ["{connection}"]\n' + BASE +
                    '[instances.a]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n'
                    '[instances.b]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n')
    _error(p, message)


def test_unknown_record_and_value_names_say_what_the_fmu_has(make_system):
    p = make_system(BASE + '[instances.a]\nfmu = "{fmus}/MsTestDahlquist.fmu"\nrecord = ["xs"]\n')
    _error(p, r"instance 'a', variable 'xs' is listed in record but MsTestDahlquist\.fmu has no such "
              r"variable; did you mean 'x'\?")
    p = make_system(BASE + '[instances.a]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n'
                    'parameters = { zzz = 1.0 }\n')
    _error(p, r"variable 'zzz' is given a value but MsTestDahlquist\.fmu has no such variable; its inputs "
              r"are u and its outputs x \(parameters: k, x0\) \(`wmr-cosim info")


def test_unknown_variable_suggests_case(make_system):
    p = make_system(BASE + '[instances.a]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n'
                    'parameters = { K = 1.0, u = 0.0 }\n')
    _error(p, r"instance 'a', variable 'K' is given a value .* did you mean 'k'\?")


@pytest.mark.parametrize("conn, fragment", [
    ("a.u -> b.u", r"instance 'a', variable 'u': connection a\.u -> b\.u starts at a variable of "
                   r"causality input; a connection must start at an output"),
    ("a.x -> b.x", r"instance 'b', variable 'x': connection a\.x -> b\.x ends at a variable of "
                   r"causality output; a connection must end at an input"),
])
def test_wrong_causality_in_connection(make_system, conn, fragment):
    p = make_system(f'connections = ["{conn}"]\n' + BASE +
                    '[instances.a]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n'
                    '[instances.b]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n')
    _error(p, fragment)


def test_value_on_an_output_is_refused(make_system):
    p = make_system(BASE + '[instances.a]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n'
                    'parameters = { x = 1.0, u = 0.0 }\n')
    _error(p, r"instance 'a', variable 'x': has causality output .*only parameters and inputs "
              r"can be given a value")


def test_value_of_wrong_type(make_system):
    p = make_system(BASE + '[instances.f]\nfmu = "{fmus}/MsTestFaulty.fmu"\n'
                    'parameters = { mode = 1.5 }\n')
    _error(p, r"instance 'f', variable 'mode': value 1\.5 is not a valid Integer; give a whole number")


def test_type_mismatch(make_system):
    p = make_system('connections = ["g.n -> s.x", "g.y -> g2.u"]\n' + BASE +
                    '[instances.g]\nfmu = "{fmus}/MsTestGain.fmu"\nparameters = { u = 1.0 }\n'
                    '[instances.g2]\nfmu = "{fmus}/MsTestGain.fmu"\n'
                    '[instances.s]\nfmu = "{fmus}/MsTestSpring.fmu"\n')
    _error(p, r"connection g\.n -> s\.x: type mismatch, g\.n is Integer but s\.x is Real; "
              r"connect variables of the same type")


def test_unit_mismatch(make_system):
    p = make_system('connections = ["m.v -> s.x", "s.F -> m.F"]\n' + BASE +
                    '[instances.m]\nfmu = "{fmus}/MsTestMass.fmu"\n'
                    '[instances.s]\nfmu = "{fmus}/MsTestSpring.fmu"\n')
    _error(p, r"connection m\.v -> s\.x: unit mismatch, m\.v is in \[m/s\] but s\.x expects \[m\]; "
              r"connect matching quantities or insert a conversion block")


def test_input_fed_twice(make_system):
    p = make_system('connections = ["a.x -> c.u", "b.x -> c.u"]\n' + BASE +
                    '[instances.a]\nfmu = "{fmus}/MsTestDahlquist.fmu"\nparameters = { u = 0.0 }\n'
                    '[instances.b]\nfmu = "{fmus}/MsTestDahlquist.fmu"\nparameters = { u = 0.0 }\n'
                    '[instances.c]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n')
    _error(p, r"instance 'c', variable 'u': input fed twice, by a\.x and b\.x; remove one connection")


def test_input_connected_and_set(make_system):
    p = make_system('connections = ["a.x -> b.u"]\n' + BASE +
                    '[instances.a]\nfmu = "{fmus}/MsTestDahlquist.fmu"\nparameters = { u = 0.0 }\n'
                    '[instances.b]\nfmu = "{fmus}/MsTestDahlquist.fmu"\nparameters = { u = 1.0 }\n')
    _error(p, r"instance 'b', variable 'u': the input is connected and also given a value; remove "
              r"the value or the connection")


def test_unconnected_input_is_a_warning(make_system):
    p = make_system(BASE + '[instances.d]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n')
    with pytest.warns(SystemWarning, match=r"instance 'd', variable 'u': input not connected, its "
                                           r"start value 0 is used; connect it or set it"):
        s = load_system(p)
    assert len(s.warnings) == 1 and str(p) in s.warnings[0]


def test_algebraic_loop_is_listed(make_system):
    p = make_system('connections = ["a.y -> b.u", "b.y -> a.u"]\n' + BASE +
                    '[instances.a]\nfmu = "{fmus}/MsTestGain.fmu"\n'
                    '[instances.b]\nfmu = "{fmus}/MsTestGain.fmu"\n')
    _error(p, r"algebraic loop a\.y -> b\.u -> b\.y -> a\.u -> a\.y: each output in it depends on "
              r"an input at the same instant; break the loop with a block that has state")


def test_feedback_through_a_state_is_not_an_algebraic_loop(mass_spring):
    # spring.F depends on spring.x, but mass.x does not depend on mass.F (dependencies="").
    load_system(mass_spring())


def test_undeclared_dependencies_count_as_feedthrough(make_system, fmu_dir, tmp_path):
    # Remove the dependencies attributes: FMI 2.0 then means "depends on every input".
    from tests.master.conftest import _rewrite

    _rewrite(fmu_dir / "MsTestMass.fmu", tmp_path / "MassNoDeps.fmu",
             lambda xml: re.sub(r' dependencies="[^"]*"', "", xml))
    p = make_system('connections = ["m.x -> s.x", "s.F -> m.F"]\n' + BASE +
                    f'[instances.m]\nfmu = "{(tmp_path / "MassNoDeps.fmu").as_posix()}"\n'
                    '[instances.s]\nfmu = "{fmus}/MsTestSpring.fmu"\n')
    _error(p, r"algebraic loop .*m\.x.*declare no ModelStructure dependencies.*"
              r"declare dependencies=\"\" on outputs that do not feed through")


@pytest.mark.parametrize("system_text, fragment", [
    ("[system]\nstop = 1.0\nstep = 0.3\n", r"stop - start = 1\.0 s is not a whole number of steps"),
    ("[system]\nstop = 1.0\nstep = -0.1\n", r"step = -0\.1 s must be > 0"),
    ("[system]\nstop = 1.0\n", r"\[system\] needs 'stop' and 'step'"),
    ("[system]\nstop = 1.0\nstep = 0.1\nalgoritm = 'jacobi'\n", r"unknown key 'algoritm' in \[system\]"),
    ("[system]\nstop = 1.0\nstep = 0.1\nalgorithm = 'newton'\n", r"algorithm = 'newton' is unknown"),
    ("[system]\nstop = 1.0\nstep = 0.1\norder = ['d', 'd']\n", r"order lists d more than once"),
])
def test_system_table_errors(make_system, system_text, fragment):
    p = make_system(system_text + '[instances.d]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n'
                    'parameters = { u = 0.0 }\n')
    _error(p, fragment)


def test_bad_toml_and_missing_file(make_system, tmp_path):
    p = make_system("[system\nstop = 1")
    _error(p, r"not valid TOML .*fix the syntax")
    with pytest.raises(UserError, match=r"system file not found"):
        load_system(tmp_path / "none.toml")


def test_with_values_converts_text(mass_spring):
    s = load_system(mass_spring()).with_values({"mass.m": "3.5", "spring.c": 2})
    assert s.instances["mass"].parameters["m"] == 3.5
    assert s.instances["spring"].parameters["c"] == 2.0
    with pytest.raises(UserError, match=r"instance 'mass', variable 'm': value 'heavy' is not a valid Real"):
        s.with_values({"mass.m": "heavy"})


def test_toml_round_trip(mass_spring, tmp_path):
    s = load_system(mass_spring())
    out = write_system_toml(system_to_dict(s), tmp_path / "again" / "copy.toml")
    s2 = load_system(out)
    assert system_to_dict(s2) == system_to_dict(s)


def test_parameter_ranges_are_fmi_min_max_and_checked_before_any_instance(tmp_path):
    """Every parameter range of components/ is in the FMUs' modelDescription.xml as min/max; a value
    outside it (or not finite) is refused at load time, naming instance, variable, value and range."""
    import zipfile

    from wmr_cosim.components.plant import WmrParams
    from wmr_cosim.fmus.build import build_all

    (plant,) = build_all(tmp_path / "fmus", names=["WmrPlant"])
    xml = zipfile.ZipFile(plant).read("modelDescription.xml").decode()
    for spec in WmrParams.specs():
        low = spec.ge if spec.ge is not None else spec.gt
        if low is not None and spec.kind is float:
            assert re.search(rf'name="{spec.name}".*?\n.*?min="{re.escape(repr(low))}"', xml), spec.name
    system = tmp_path / "s.toml"
    system.write_text(f'[system]\nstop = 0.01\nstep = 0.001\n[instances.plant]\nfmu = "{plant.as_posix()}"\n'
                      '[instances.plant.parameters]\ntau_r = 0.0\ntau_l = 0.0\ntau_d_r = 0.0\ntau_d_l = 0.0\n')
    load_system(system)
    for var, value, fragment in [("friction_viscous", -1.0, r"value -1\.0 is out of its range >= 0\.0 N\.m\.s/rad"),
                                 ("substeps", 0, r"value 0 is out of its range >= 1"),
                                 ("m", float("nan"), r"value nan is not finite")]:
        with pytest.raises(UserError, match=rf"instance 'plant', variable '{var}': {fragment}"):
            load_system(system, values={f"plant.{var}": value})
