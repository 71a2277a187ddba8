"""OMSimulator's own test-suite archives in our master: ``dcmotor`` and ``pwmtest`` (Model
Exchange FMUs of Dymola and OpenModelica) and ``oms_fmi3`` (an FMI 2.0 block feeding an FMI 3.0
one whose ``ssc:Binary`` connectors are unconnected); and ``oms_dualmass`` (two CS FMUs whose
declared feedthrough makes a cycle of values passed within the step: the error says so, and
``--sampling newest`` runs it).

OMSimulator is AGPL-3/OSMC-PL and its test FMUs carry no licence of their own, so none of its
files is copied here (this project is MIT): ``dcmotor`` and ``pwmtest`` are zipped at test time
from a checkout of github.com/OpenModelica/OMSimulator named by ``$WMR_COSIM_OMSIMULATOR``
(``testsuite/tests/resources/{dcmotor,pwmtest,DualMassOscillator.System*}``) and skip
without it. ``oms_fmi3`` is
regenerated from the Reference FMUs (BSD-2-Clause), as OMSimulator's
``CompositeModels/connectFmi2AndFmi3.py`` builds it (its Gain replaced by Feedthrough 2.0).

The reference results: OMSimulator's Python package cannot be installed here (its PyPI sdist
downloads binaries from build.openmodelica.org at build time), and its test scripts print no
values. OMSimulator solves the ME FMUs of a system in one CVODE (tolerance 1e-4), so its
results are the monolithic model's; both systems are linear and piecewise constant in their
inputs, so that solution is known in closed form and is what we compare with. Our master
couples the FMUs at the macro step (inputs held), which departs from it by O(h): the tolerances
below are stated per step and shrink tenfold with the step.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from wmr_cosim.cli import main
from wmr_cosim.master.results import read_results

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def oms_resources() -> Path:
    root = os.environ.get("WMR_COSIM_OMSIMULATOR")
    folder = Path(root or "/nonexistent") / "testsuite" / "tests" / "resources"
    if not (folder / "dcmotor" / "SystemStructure.ssd").is_file():
        pytest.skip("needs a checkout of github.com/OpenModelica/OMSimulator: set "
                    "WMR_COSIM_OMSIMULATOR to it (its testsuite/tests/resources/dcmotor and "
                    "pwmtest are zipped at test time; OMSimulator's licence keeps them out of "
                    "this repository)")
    return folder


def zip_folder(folder: Path, out: Path) -> Path:
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for f in sorted(folder.rglob("*")):
            if f.is_file():
                z.write(f, f.relative_to(folder).as_posix())
    return out


def import_and_run(ssp: Path, tmp_path: Path, *args: str, step: str = "1e-3",
                   edit=None, out: str = "run.csv"):
    toml = tmp_path / "imported" / "system.toml"
    assert main(["import-ssp", str(ssp), str(toml), "--step", step]) == 0
    if edit is not None:
        toml.write_text(edit(toml.read_text()))
    csv = tmp_path / out
    assert main(["run", str(toml), "--quiet", "--out", str(csv), "--step", step, *args]) == 0
    return read_results(csv)


# -- dcmotor: three Dymola FMUs, all implementation="ModelExchange" -------------------------

def test_dcmotor_has_no_step_and_validate_says_which_option_gives_it(oms_resources, tmp_path,
                                                                     capsys):
    ssp = zip_folder(oms_resources / "dcmotor", tmp_path / "dcmotor.ssp")
    assert main(["validate", str(ssp)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"wmr-cosim: error: {ssp}: no step size in the archive")
    assert "pass --step H" in err


def dc_motor_closed_form(t: np.ndarray) -> np.ndarray:
    """[i, w] of the monolithic motor: L di/dt = U - R i - k w, J dw/dt = k i - d w + M_load,
    with the archive's values (U = 12 V from t = 0, M_load = -0.5 N.m)."""
    R, L, k, J, d, U, m_load = 0.5, 1e-3, 0.1, 0.002, 0.001, 12.0, -0.5
    A = np.array([[-R / L, -k / L], [k / J, -d / J]])
    steady = -np.linalg.solve(A, np.array([U / L, m_load / J]))
    return np.array([scipy.linalg.expm(A * tk) @ -steady + steady for tk in t])


@pytest.mark.parametrize("step, tol_w, tol_i", [("1e-3", 0.65, 0.23), ("1e-4", 0.065, 0.023)])
def test_dcmotor_matches_the_monolithic_solution(oms_resources, tmp_path, step, tol_w, tol_i):
    ssp = zip_folder(oms_resources / "dcmotor", tmp_path / "dcmotor.ssp")
    assert main(["validate", str(ssp), "--step", step]) == 0      # the archive, checked as is
    r = import_and_run(ssp, tmp_path, step=step)
    exact = dc_motor_closed_form(r["time"])
    # The electrical time constant L/R is 2 ms: coupling at 1 ms holds the motor's speed one
    # step (w rises to 90.5 rad/s: 0.65 rad/s is 0.7 %); at 0.1 ms the error is ten times less.
    assert np.max(np.abs(r["SuT__emachine_model.I"] - exact[:, 0])) < tol_i
    assert np.max(np.abs(r["SuT__edrive_mass.wA"] - exact[:, 1])) < tol_w
    assert r["SuT__edrive_mass.wA"][-1] == pytest.approx(exact[-1, 1], abs=1e-3)   # 90.474 rad/s


# -- pwmtest: OpenModelica FMUs with win64 binaries and C sources ---------------------------

def build_linux_binaries(fmu: Path, work: Path) -> None:
    """Compile an OpenModelica source FMU for this platform with its own CMakeLists.txt (the
    FMI headers from fmpy) and put the binary into the FMU."""
    import fmpy

    unzipped = work / fmu.stem
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzipped)
    headers = Path(fmpy.__file__).parent / "c-code"
    build = work / (fmu.stem + "-build")
    for cmd in (["cmake", "-S", str(unzipped / "sources"), "-B", str(build),
                 f"-DFMI_INTERFACE_HEADER_FILES_DIRECTORY={headers}",
                 "-DRUNTIME_DEPENDENCIES_LEVEL=none", "-DCMAKE_BUILD_TYPE=Release"],
                ["cmake", "--build", str(build), "-j2"], ["cmake", "--install", str(build)]):
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    zip_folder(unzipped, fmu)


def rl_closed_form(t: np.ndarray, delay: float = 0.0) -> np.ndarray:
    """The inductor current of the RL circuit (R = 100 Ohm, L = 1/pi H) driven by the pulse
    (220 V, period 20 ms, width 50 %), each switching ``delay`` late."""
    L, R = 0.3183098861837907, 100.0
    out = []
    for tk in t:
        x, a = 0.0, 0.0
        for k in range(int(tk / 0.01) + 2):
            e = (k + 1) * 0.01 + delay
            u = 220.0 if k % 2 == 0 else 0.0
            b = min(e, tk)
            if b > a:
                x = u / R + (x - u / R) * np.exp(-(b - a) * R / L)
            a = e
        out.append(x)
    return np.array(out)


@pytest.fixture(scope="module")
def pwmtest_ssp(oms_resources, tmp_path_factory) -> Path:
    if shutil.which("cmake") is None:
        pytest.skip("pwmtest's FMUs have win64 binaries only: needs cmake and a C compiler to "
                    "build them from their sources")
    work = tmp_path_factory.mktemp("pwmtest")
    shutil.copytree(oms_resources / "pwmtest", work / "pwmtest")
    for fmu in (work / "pwmtest" / "resources").glob("*.fmu"):
        build_linux_binaries(fmu, work)
    return zip_folder(work / "pwmtest", work / "pwmtest.ssp")


def test_pwmtest_without_binaries_names_the_platform(oms_resources, tmp_path, capsys):
    ssp = zip_folder(oms_resources / "pwmtest", tmp_path / "pwmtest.ssp")
    toml = tmp_path / "imported" / "system.toml"
    assert main(["import-ssp", str(ssp), str(toml)]) == 0
    assert main(["run", str(toml), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "0004_circuit.fmu has no binary for this platform" in err and "win64" in err


@pytest.mark.parametrize("step, tol", [("1e-3", 0.61), ("1e-4", 0.07)])
def test_pwmtest_matches_the_monolithic_solution(pwmtest_ssp, tmp_path, step, tol):
    # The pulse as Model Exchange too (OMSimulator's pwmtest.py gives both FMUs its cvode).
    def pulse_me(text: str) -> str:
        return text.replace('fmu = "resources/0001_replacepulse.fmu"',
                            'fmu = "resources/0001_replacepulse.fmu"\ninterface = "ModelExchange"')

    r = import_and_run(pwmtest_ssp, tmp_path, "--output-variables",
                       "pulse.y,SCSystem__circuit.inductor.i", step=step, edit=pulse_me)
    current = -r["SCSystem__circuit.inductor.i"]   # the model's sign convention
    # Each switching reaches the circuit at the next macro step: at most one step of the
    # 3.2 ms rise (2.2 A * (1 - exp(-h / tau))), ten times less at a tenth of the step.
    assert np.max(np.abs(current - rl_closed_form(r["time"]))) < tol
    assert current.max() == pytest.approx(rl_closed_form(np.array([0.99]))[0], abs=tol / 20 + 0.03)


# -- oms_fmi3: FMI 2.0 -> FMI 3.0 with ssc:Binary connectors -------------------------------

OMS_FMI3_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
  xmlns:oms="https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
  name="oms_fmi3" version="1.0">
  <ssd:System name="default">
    <ssd:Elements>
      <ssd:Component name="Gain1" type="application/x-fmu-sharedlibrary" source="resources/Gain.fmu">
        <ssd:Connectors>
          <ssd:Connector name="Float64_continuous_input" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="Float64_continuous_output" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="Feedthrough1" type="application/x-fmu-sharedlibrary"
                     source="resources/Feedthrough3.fmu"{implementation}>
        <ssd:Connectors>
          <ssd:Connector name="Float64_continuous_input" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="Int32_input" kind="input"><ssc:Integer/></ssd:Connector>
          <ssd:Connector name="Binary_input" kind="input"><ssc:Binary/></ssd:Connector>
          <ssd:Connector name="Float64_continuous_output" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="Binary_output" kind="output"><ssc:Binary/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="Gain1" startConnector="Float64_continuous_output"
                      endElement="Feedthrough1" endConnector="Float64_continuous_input"/>{extra}
    </ssd:Connections>
    <ssd:Annotations><ssc:Annotation type="org.openmodelica"><oms:Annotations>
      <oms:SimulationInformation><oms:FixedStepMaster description="oms-ma" stepSize="0.001"/>
      </oms:SimulationInformation></oms:Annotations></ssc:Annotation></ssd:Annotations>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="10"/>
</ssd:SystemStructureDescription>
"""


def oms_fmi3(reference, out: Path, implementation: str = "", extra: str = "") -> Path:
    with zipfile.ZipFile(out, "w") as z:
        z.writestr("SystemStructure.ssd", OMS_FMI3_SSD.format(implementation=implementation,
                                                              extra=extra))
        z.write(reference.fmu(2, "Feedthrough"), "resources/Gain.fmu")
        z.write(reference.fmu(3, "Feedthrough"), "resources/Feedthrough3.fmu")
    return out


@pytest.mark.parametrize("implementation", ["", ' implementation="ModelExchange"'])
def test_oms_fmi3_runs_with_its_binary_connectors_skipped(reference, tmp_path, capsys,
                                                          implementation):
    ssp = oms_fmi3(reference, tmp_path / "oms_fmi3.ssp", implementation)
    toml = tmp_path / "imported" / "system.toml"
    assert main(["import-ssp", str(ssp), str(toml)]) == 0
    notes = capsys.readouterr().err
    assert "Feedthrough1'/ssd:Connector 'Binary_input': ssc:Binary connector skipped" in notes
    csv = tmp_path / "run.csv"
    assert main(["run", str(toml), "--quiet", "--out", str(csv), "--set",
                 "Gain1.Float64_continuous_input=15", "--output-variables",
                 "Gain1.Float64_continuous_output,Feedthrough1.Float64_continuous_output"]) == 0
    r = read_results(csv)
    # OMSimulator's connectFmi2AndFmi3.py: every value 15.0 at t = 10 s, CS and ME.
    assert r["time"][-1] == pytest.approx(10.0)
    assert r["Gain1.Float64_continuous_output"][-1] == 15.0
    assert r["Feedthrough1.Float64_continuous_output"][-1] == 15.0


def test_a_connected_binary_connector_is_refused_in_one_line(reference, tmp_path, capsys):
    extra = ('<ssd:Connection startElement="Feedthrough1" startConnector="Binary_output" '
             'endElement="Feedthrough1" endConnector="Binary_input"/>')
    ssp = oms_fmi3(reference, tmp_path / "oms_fmi3.ssp", extra=extra)
    assert main(["import-ssp", str(ssp), str(tmp_path / "x.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert str(ssp) in err[0] and "'Binary_output' of 'Feedthrough1'" in err[0]
    assert "ssc:Binary" in err[0] and "remove the connection" in err[0]


# -- oms_dualmass: two OpenModelica CS FMUs feeding each other values that feed through --------

DUALMASS_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" name="dualmass" version="1.0">
  <ssd:System name="default">
    <ssd:Elements>
      <ssd:Component name="system1" type="application/x-fmu-sharedlibrary" source="resources/system1.fmu">
        <ssd:Connectors>
          <ssd:Connector name="F" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="a1" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v1" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="x1" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="system2" type="application/x-fmu-sharedlibrary" source="resources/system2.fmu">
        <ssd:Connectors>
          <ssd:Connector name="a1" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v1" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="x1" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="F" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="system2" startConnector="F" endElement="system1" endConnector="F"/>
      <ssd:Connection startElement="system1" startConnector="x1" endElement="system2" endConnector="x1"/>
      <ssd:Connection startElement="system1" startConnector="v1" endElement="system2" endConnector="v1"/>
      <ssd:Connection startElement="system1" startConnector="a1" endElement="system2" endConnector="a1"/>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="10"/>
</ssd:SystemStructureDescription>
"""


def dualmass_closed_form(t: np.ndarray) -> np.ndarray:
    """x1 of DualMassOscillator.ReferenceSystemEq (OMSimulator's .mo), x2(0) = 0.5 m."""
    c1, c2, c3, k1, k2, k3 = 0.2, 0.5, 0.3, 10.0, 10.0, 20.0   # m1 = m2 = 1 kg
    A = np.array([[0, 1, 0, 0], [-(k1 + k2), -(c1 + c2), k2, c2], [0, 0, 0, 1],
                  [k2, c2, -(k2 + k3), -(c2 + c3)]])
    return np.array([(scipy.linalg.expm(A * tk) @ [0.0, 0.0, 0.5, 0.0])[0] for tk in t])


def test_oms_dualmass_cycle_is_explained_and_runs_with_sampling_newest(oms_resources, tmp_path,
                                                                       capsys):
    with zipfile.ZipFile(tmp_path / "dualmass.ssp", "w") as z:
        z.writestr("SystemStructure.ssd", DUALMASS_SSD)
        for i in (1, 2):
            fmu = zip_folder(oms_resources / f"DualMassOscillator.System{i}", tmp_path / f"s{i}.fmu")
            z.write(fmu, f"resources/system{i}.fmu")
    toml = tmp_path / "imported" / "dualmass.toml"
    assert main(["import-ssp", str(tmp_path / "dualmass.ssp"), str(toml), "--step", "1e-3"]) == 0
    capsys.readouterr()
    assert main(["validate", str(toml)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    # Both connections are '->': the cycle is the FMUs' declared feedthrough, and it says so.
    assert "system2.F -> system1.F ('F' depends on system2's inputs v1, x1 at the same" in err
    assert "system1.a1 -> system2.a1 ('a1' depends on system1's input F at the same" in err
    assert "write '->'" not in err and "--sampling newest" in err
    assert main(["validate", str(toml), "--sampling", "newest"]) == 0
    csv = tmp_path / "dualmass.csv"
    assert main(["run", str(toml), "--sampling", "newest", "--quiet", "--out", str(csv),
                 "--set", "system1.x1_start=0", "--set", "system2.x2_start=0.5"]) == 0
    r = read_results(csv)
    # x1 swings up to about 0.2 m; Gauss-Seidel at 1 ms keeps it within 7 mm of the closed form.
    assert np.max(np.abs(r["system1.x1"] - dualmass_closed_form(r["time"]))) < 0.007
