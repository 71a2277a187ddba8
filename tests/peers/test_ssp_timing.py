"""The master's timing through SSP (issue 25, item 6): export keeps ``=>``, the sampling, the
algorithm, an explicit order and Model Exchange solver settings in our ``org.wmr-cosim``
annotation and import reads them back (the same system); export writes OMSimulator's
fixed-step master beside libcosim's step; export, import and ``validate`` say in one line what
other hosts do with it; a cycle of values passed within the step that comes from the FMUs'
declared feedthrough says so, and ``--sampling newest`` is applied before that check."""
from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from wmr_cosim.cli import main
from wmr_cosim.master import SystemWarning, UserError, load_system
from wmr_cosim.master.ssp import NS
from wmr_cosim.master.system import system_to_dict

pytestmark = pytest.mark.slow   # they need the Reference FMUs built (tests/peers/conftest.py)

SYSTEM = """\
connections = [
    "src.Float64_continuous_output => m.Float64_continuous_input",
    "m.Float64_continuous_output -> probe.Float64_continuous_input",
]

[system]
name = "timing"
stop = 1.0
step = 0.01
{system}

[instances.src]
fmu = "{fmi2}"

[instances.src.parameters]
Float64_continuous_input = 2.0

[instances.m]
fmu = "{fmi3}"
interface = "ModelExchange"

[instances.m.solver]
method = "rk4"
step = 0.001

[instances.probe]
fmu = "{fmi2}"
"""


def write(tmp_path: Path, reference, system: str = "", name: str = "timing.toml") -> Path:
    toml = tmp_path / name
    toml.write_text(SYSTEM.format(system=system, fmi2=reference.fmu(2, "Feedthrough"),
                                  fmi3=reference.fmu(3, "Feedthrough")))
    return toml


def load(toml: Path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SystemWarning)   # the Feedthroughs' other inputs
        return load_system(toml, **kw)


def without_paths(spec: dict) -> dict:
    return {**spec, "instances": {n: {**i, "fmu": Path(i["fmu"]).read_bytes()}
                                  for n, i in spec["instances"].items()}}


@pytest.mark.parametrize("system", ['order = ["src", "m", "probe"]',
                                    'sampling = "newest"\nalgorithm = "jacobi"'])
def test_export_then_import_gives_the_same_system(tmp_path, reference, capsys, system):
    toml = write(tmp_path, reference, system)
    assert main(["export-ssp", str(toml), str(tmp_path / "t.ssp")]) == 0
    back = tmp_path / "imported" / "timing.toml"
    assert main(["import-ssp", str(tmp_path / "t.ssp"), str(back)]) == 0
    assert "src.Float64_continuous_output => m.Float64_continuous_input" in back.read_text()
    assert without_paths(system_to_dict(load(back))) == without_paths(system_to_dict(load(toml)))


def test_the_archive_carries_omsimulators_and_libcosims_step(tmp_path, reference):
    toml = write(tmp_path, reference)
    assert main(["export-ssp", str(toml), str(tmp_path / "t.ssp")]) == 0
    with zipfile.ZipFile(tmp_path / "t.ssp") as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    ns = {k: v for k, v in NS.items()}
    master = root.find("ssd:System/ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/"
                       "oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", ns)
    assert master is not None and float(master.get("stepSize")) == 0.01
    osp = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/"
                    "osp:FixedStepAlgorithm", ns)
    assert float(osp.get("baseStepSize")) == 0.01
    ours = root.find("ssd:System/ssd:Annotations/ssc:Annotation[@type='org.wmr-cosim']", ns)
    same = ours.find("wmr:SameStep", ns)
    assert (same.get("startElement"), same.get("endElement")) == ("src", "m")
    assert ours.find("wmr:Solver", ns).attrib == {"element": "m", "method": "rk4", "step": "0.001"}


def test_export_import_and_validate_say_what_other_hosts_do(tmp_path, reference, capsys):
    toml = write(tmp_path, reference)
    ssp, back = tmp_path / "t.ssp", tmp_path / "imported" / "timing.toml"
    said = []
    for argv in (["export-ssp", str(toml), str(ssp)], ["import-ssp", str(ssp), str(back)],
                 ["validate", str(ssp)]):
        capsys.readouterr()
        assert main(argv) == 0
        notes = [line for line in capsys.readouterr().err.splitlines() if "org.wmr-cosim" in line]
        assert len(notes) == 1, argv
        said.append(notes[0])
    assert main(["validate", str(back)]) == 0      # a system file: no note (nothing exported)
    assert "org.wmr-cosim" not in capsys.readouterr().err
    for note in said:
        assert "libcosim, ecos and OMSimulator step every FMU from the values at t_k" in note
        assert ("1 '=>' connection (src.Float64_continuous_output => m.Float64_continuous_input) "
                "arrives one macro step late there") in note
    # A system stepped as other hosts step it gets no note.
    plain = tmp_path / "plain.toml"
    plain.write_text(toml.read_text().replace(" => ", " -> "))
    capsys.readouterr()
    assert main(["export-ssp", str(plain), str(tmp_path / "p.ssp")]) == 0
    assert "org.wmr-cosim" not in capsys.readouterr().err


CYCLE = """\
# Each Feedthrough output depends on its own input only: no algebraic loop, but with
# sampling = "sampled" both connections pass their value within the step (a cycle of instances).
connections = [
    "a.Float64_continuous_output -> b.Float64_continuous_input",
    "b.Float64_discrete_output -> a.Float64_discrete_input",
]

[system]
name = "cycle"
stop = 0.1
step = 0.01

[instances.a]
fmu = "{fmu}"

[instances.b]
fmu = "{fmu}"
"""


def test_a_feedthrough_cycle_names_its_cause_and_sampling_newest_runs_it(tmp_path, reference,
                                                                          capsys):
    toml = tmp_path / "cycle.toml"
    toml.write_text(CYCLE.format(fmu=reference.fmu(2, "Feedthrough")))
    with pytest.raises(UserError) as e:
        load(toml)
    msg = str(e.value)
    assert "\n" not in msg and str(toml) in msg
    assert ("a.Float64_continuous_output -> b.Float64_continuous_input ('Float64_continuous_output'"
            " depends on a's input Float64_continuous_input at the same instant: the FMU's "
            "ModelStructure)") in msg
    assert "b.Float64_discrete_output -> a.Float64_discrete_input" in msg
    assert "write '->'" not in msg          # they are '->' already
    assert "--sampling newest" in msg
    assert load(toml, sampling="newest").sampling == "newest"
    capsys.readouterr()
    assert main(["validate", str(toml)]) == 2
    assert main(["validate", str(toml), "--sampling", "newest"]) == 0
    assert main(["run", str(toml), "--sampling", "newest", "--quiet",
                 "--out", str(tmp_path / "cycle.csv")]) == 0


def test_a_written_arrow_in_a_cycle_is_named_as_such(tmp_path, reference):
    toml = tmp_path / "cycle.toml"
    toml.write_text(CYCLE.format(fmu=reference.fmu(2, "Feedthrough")).replace(
        "b.Float64_discrete_output -> a", "b.Float64_discrete_output => a"))
    with pytest.raises(UserError, match=r"b\.Float64_discrete_output => a\.Float64_discrete_input "
                                        r"\(written '=>'\).*write '->' \(the value at t_k\) on a "
                                        r"'=>' of it, or use --sampling newest"):
        load(toml)
