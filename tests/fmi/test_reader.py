"""wmr_cosim.fmi.reader: one reading of an FMU, the same view as fmpy's, one-line refusals."""
from __future__ import annotations

import pytest

from wmr_cosim.errors import UserError
from wmr_cosim.fmi import (KINDS, FmuError, UnsupportedFmu, describe_fmu, feedthrough, new_slave,
                           read_fmu, variable_unit)


def test_the_reader_sees_what_fmpy_sees(built_fmu):
    import fmpy

    fmu = read_fmu(built_fmu, "w")
    md = fmpy.read_model_description(str(built_fmu), validate=False)
    assert fmu.kind is KINDS[0] and fmu.unsupported is None
    assert (fmu.fmi_version, fmu.model_name, fmu.description) == (md.fmiVersion, md.modelName,
                                                                  md.description or "")
    assert fmu.model_description.guid == md.guid
    ours = fmu.interface.variables
    assert list(ours) == [v.name for v in md.modelVariables]
    for v in md.modelVariables:
        assert ours[v.name] == {"causality": v.causality, "variability": v.variability,
                                "type": v.type, "start": v.start, "unit": variable_unit(v),
                                "declaredType": v.declaredType.name if v.declaredType else None}
    assert fmu.interface.units == {
        u.name: (tuple(getattr(u.baseUnit, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")),
                 u.baseUnit.factor, u.baseUnit.offset) for u in md.unitDefinitions}
    assert feedthrough(fmu.model_description) == feedthrough(md)
    assert any(n.startswith("binaries/") for n in fmu.names)


def test_describe_reads_the_same_interface_without_fmpy(built_fmu):
    read, described = read_fmu(built_fmu, "w"), describe_fmu(built_fmu)
    assert described.interface == read.interface and described.kind is KINDS[0]
    assert described._model_description is None   # fmpy only parses when asked
    assert described.model_description.guid == read.model_description.guid


def test_new_slave_is_fmpys_slave_of_the_kind(built_fmu, tmp_path):
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    md = read_fmu(built_fmu, "w").model_description
    slave = new_slave(md, fmpy.extract(str(built_fmu), str(tmp_path / "unzipped")), "traj")
    try:
        assert type(slave) is FMU2Slave and slave.instanceName == "traj"
        assert slave.modelIdentifier == md.coSimulation.modelIdentifier and slave.guid == md.guid
    finally:
        slave.freeLibrary()


@pytest.mark.parametrize("name, edit, problem, message", [
    ("Fmi1.fmu", lambda x: x.replace('fmiVersion="2.0"', 'fmiVersion="1.0"'), "version",
     "is an FMI 1.0 FMU; this master runs FMI 2.0 or 3.0, co-simulation or Model Exchange FMUs only"),
    ("SeOnly.fmu", lambda x: x.replace("<CoSimulation", "<ScheduledExecution"), "interface",
     "has only the Scheduled Execution interface, which is not supported"),
])
def test_fmus_of_other_kinds_are_refused_naming_the_file(edited, name, edit, problem, message):
    fmu = edited(name, edit)
    with pytest.raises(UnsupportedFmu) as e:
        read_fmu(fmu, "system.toml: instance 'x'")
    text = str(e.value)
    assert isinstance(e.value, UserError) and e.value.problem == problem
    assert text.startswith(f"system.toml: instance 'x': {fmu} ") and message in text
    assert "\n" not in text
    described = describe_fmu(fmu)   # the interface is still readable; the kind is not run
    assert described.kind is None and described.unsupported.problem == problem
    with pytest.raises(UnsupportedFmu):
        described.require_kind()


def test_archive_problems_are_one_line_errors_naming_the_file(edited, tmp_path):
    text = tmp_path / "Text.fmu"
    text.write_text("not an FMU\n")
    cases = [
        (tmp_path / "Missing.fmu", "missing", "not found"),
        (text, "not-zip", "is not an FMU (not a zip archive)"),
        (edited("NoMd.fmu", drop=lambda n: n == "modelDescription.xml"), "no-description",
         "no modelDescription.xml inside"),
        (edited("Bad.fmu", lambda x: x[: len(x) // 2]), "malformed", "malformed modelDescription.xml"),
        (edited("NoBin.fmu", drop=lambda n: n.startswith("binaries/")), "no-binary",
         "has no binary for this platform"),
        (tmp_path, "unreadable", "cannot read"),
    ]
    for path, problem, message in cases:
        with pytest.raises(FmuError) as e:
            read_fmu(path, "w")
        assert e.value.problem == problem and message in str(e.value), (path, str(e.value))
        assert str(e.value).startswith("w: ") and str(path) in str(e.value)
        assert "\n" not in str(e.value)


def test_a_damaged_member_fails_the_read_not_the_run(built_fmu, tmp_path):
    import zipfile

    data = bytearray(built_fmu.read_bytes())
    with zipfile.ZipFile(built_fmu) as z:
        info = next(i for i in z.infolist() if i.filename.endswith(".py") and i.compress_size > 200)
    data[info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size // 2] ^= 0xFF
    damaged = tmp_path / "Damaged.fmu"
    damaged.write_bytes(bytes(data))
    with pytest.raises(FmuError) as e:
        read_fmu(damaged, "w")
    assert e.value.problem == "damaged" and info.filename in str(e.value)
    assert describe_fmu(damaged).kind is KINDS[0]   # the interface read does not test CRCs


def test_describe_phrases_its_errors_for_the_file(edited, tmp_path):
    with pytest.raises(FmuError, match=r"Missing\.fmu: FMU file not found; build the FMUs first"):
        describe_fmu(tmp_path / "Missing.fmu")
    with pytest.raises(FmuError, match=r"NoMd\.fmu: not an FMU \(no modelDescription\.xml in a zip\)"):
        describe_fmu(edited("NoMd.fmu", drop=lambda n: n == "modelDescription.xml"))
    with pytest.raises(FmuError, match=r"Bad\.fmu: malformed modelDescription\.xml \("):
        describe_fmu(edited("Bad.fmu", lambda x: x[: len(x) // 2]))
    assert describe_fmu(edited("NoBin.fmu", drop=lambda n: n.startswith("binaries/"))).kind is KINDS[0]
