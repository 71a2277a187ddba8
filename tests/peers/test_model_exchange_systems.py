"""Model Exchange and FMI 3.0 instances in system files: a plant swapped by its fmu line only,
mixed with co-simulation blocks, terminateSimulation, the solver table and the refusals."""
from __future__ import annotations

import re
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from wmr_cosim.master import SystemWarning, UserError, load_system

from .peers import experiment, grid, run_fmpy

pytestmark = pytest.mark.slow   # they need the Reference FMUs built (tests/peers/conftest.py)


def only_interface(fmu: Path, keep: str, out: Path) -> Path:
    """A copy of ``fmu`` with only the ``keep`` interface element in its modelDescription.xml."""
    drop = "CoSimulation" if keep == "ModelExchange" else "ModelExchange"
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = re.sub(rf"<{drop}\b[^>]*?(/>|>.*?</{drop}>)", "", data.decode(), flags=re.S)
                assert f"<{drop}" not in text and f"<{keep}" in text
                data = text.encode()
            zout.writestr(item, data)
    return out


SYSTEM = """\
# VanDerPol's x0 feeds a Feedthrough block; swap the oscillator's `fmu` line only.
connections = ["oscillator.x0 -> probe.Float64_continuous_input"]

[system]
name = "swap"
stop = 20.0
step = 0.01

[instances.oscillator]
fmu = "{oscillator}"

[instances.probe]
fmu = "{probe}"
record = ["Float64_continuous_output"]
"""


def _run(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SystemWarning)   # the probe's other inputs: start values
        system = load_system(path)
    return system, system.run(out=False)


def test_a_model_exchange_plant_replaces_a_co_simulation_block_by_its_fmu_line(reference, tmp_path):
    cs = only_interface(reference.fmu(2, "VanDerPol"), "CoSimulation", tmp_path / "VdpCs.fmu")
    me = only_interface(reference.fmu(3, "VanDerPol"), "ModelExchange", tmp_path / "VdpMe.fmu")
    probe = reference.fmu(3, "Feedthrough")
    text = SYSTEM.format(oscillator=cs, probe=probe)
    (tmp_path / "cs.toml").write_text(text)
    (tmp_path / "me.toml").write_text(text.replace(str(cs), str(me)))
    assert sum(a != b for a, b in zip(text.splitlines(), (tmp_path / "me.toml").read_text().splitlines())) == 1
    cs_sys, cs_rows = _run(tmp_path / "cs.toml")
    me_sys, me_rows = _run(tmp_path / "me.toml")
    assert cs_sys.instances["oscillator"].kind.label == "FMI 2.0 co-simulation"
    assert me_sys.instances["oscillator"].kind.label == "FMI 3.0 Model Exchange"
    assert me_rows.dtype.names == cs_rows.dtype.names
    # The Model Exchange oscillator equals fmpy's integration of the same FMU.
    e = experiment(me)
    ref = run_fmpy(me, "ModelExchange", e, ["x0", "x1"])
    assert len(me_rows) == len(grid(e))
    assert np.max(np.abs(me_rows["oscillator.x0"] - ref["x0"])) <= 1e-9
    assert np.max(np.abs(me_rows["oscillator.x1"] - ref["x1"])) <= 1e-9
    # ... and its co-simulation twin (the FMU's own explicit Euler at the 10 ms step, which drifts
    # in phase: 0.35 at 20 s, 0.01 over the first 2 s) follows the same orbit.
    assert np.max(np.abs(me_rows["oscillator.x0"] - cs_rows["oscillator.x0"])) <= 0.5
    assert np.max(np.abs(me_rows["oscillator.x0"][:201] - cs_rows["oscillator.x0"][:201])) <= 0.02
    # The FMI 3.0 co-simulation probe passes x0 through, one step late (sampled inputs).
    np.testing.assert_array_equal(me_rows["probe.Float64_continuous_output"][1:],
                                  me_rows["oscillator.x0"][:-1])


def test_a_model_that_asks_to_terminate_ends_the_run_with_its_rows(reference, tmp_path):
    for version, interface in ((3, "CoSimulation"), (2, "ModelExchange"), (3, "ModelExchange")):
        path = tmp_path / f"stair{version}{interface}.toml"
        path.write_text(f'[system]\nstop = 10.0\nstep = 0.2\noutput = "stair.csv"\n[instances.m]\n'
                        f'fmu = "{reference.fmu(version, "Stair")}"\ninterface = "{interface}"\n')
        r = subprocess.run([sys.executable, "-m", "wmr_cosim.cli", "run", str(path)],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert "ended early: instance 'm': the FMU asked to terminate the simulation" in r.stderr
        assert "at t = 9 s" in r.stderr
        rows = (tmp_path / "stair.csv").read_text().splitlines()
        t, counter = (float(v) for v in rows[-1].split(","))
        assert t == 9.0 and counter == 10.0   # the row of the step that ended the run is kept


@pytest.mark.parametrize("model, fragment", [
    ("Clocks", "Clocks.fmu has only the Scheduled Execution interface, which is not supported"),
])
def test_what_the_master_does_not_run_is_refused_in_one_line(reference, tmp_path, model, fragment):
    path = tmp_path / "s.toml"
    path.write_text(f'[system]\nstop = 1.0\nstep = 0.1\n[instances.m]\nfmu = "{reference.fmu(3, model)}"\n')
    r = subprocess.run([sys.executable, "-m", "wmr_cosim.cli", "run", str(path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{path}: instance 'm': " in lines[0] and fragment in lines[0]


@pytest.mark.parametrize("extra, fragment", [
    ('interface = "Both"', "interface = 'Both' is unknown; use 'CoSimulation' or 'ModelExchange'"),
    ('[instances.m.solver]\nmethod = "rk4"',
     "a solver is given but VanDerPol.fmu runs as FMI 3.0 co-simulation; remove [instances.m.solver] "
     "or add interface = \"ModelExchange\""),
    ('interface = "ModelExchange"\n[instances.m.solver]\nmethod = "rk5"',
     "solver method = 'rk5' is unknown; use 'cvode', 'euler', 'rk4'"),
    ('interface = "ModelExchange"\n[instances.m.solver]\nrtol = 1e-6', "solver key 'rtol' is unknown"),
    ('interface = "ModelExchange"\n[instances.m.solver]\nrelative_tolerance = 0',
     "solver relative_tolerance = 0 must be a number in (0, 1)"),
    ('interface = "ModelExchange"\n[instances.m.solver]\nstep = -1', "solver step = -1 must be a number in [0, inf)"),
    ('interface = "ModelExchange"\n[instances.m.solver]\nmax_event_iterations = 0',
     "solver max_event_iterations = 0 must be an integer >= 1"),
])
def test_bad_interface_and_solver_settings_name_file_instance_and_key(reference, tmp_path, extra, fragment):
    path = tmp_path / "s.toml"
    path.write_text(f'[system]\nstop = 1.0\nstep = 0.1\n[instances.m]\n'
                    f'fmu = "{reference.fmu(3, "VanDerPol")}"\n{extra}\n')
    with pytest.raises(UserError) as e:
        load_system(path)
    assert str(e.value).startswith(f"{path}: instance 'm': ") and fragment in str(e.value)
    assert "\n" not in str(e.value)


def test_a_model_exchange_component_goes_through_ssp_export_and_import(reference, tmp_path):
    """export-ssp writes implementation="ModelExchange" for a Model Exchange instance, import-ssp
    reads it back as interface = "ModelExchange", and the imported system runs to the same rows."""
    from wmr_cosim.master.ssp import export_ssp, import_ssp
    from wmr_cosim.master.system import system_to_dict, write_system_toml

    path = tmp_path / "me.toml"
    path.write_text(SYSTEM.format(oscillator=reference.fmu(2, "VanDerPol"),
                                  probe=reference.fmu(2, "Feedthrough")).replace(
        "[instances.probe]", 'interface = "ModelExchange"\n\n[instances.probe]'))
    system, rows = _run(path)
    assert system.instances["oscillator"].kind.label == "FMI 2.0 Model Exchange"
    ssp = export_ssp(system_to_dict(system), tmp_path / "me.ssp", name="swap")
    with zipfile.ZipFile(ssp) as z:
        ssd = z.read("SystemStructure.ssd").decode()
    assert ssd.count('implementation="ModelExchange"') == 1
    spec = import_ssp(ssp, tmp_path / "imported")
    assert spec["instances"]["oscillator"]["interface"] == "ModelExchange"
    assert "interface" not in spec["instances"]["probe"]
    back = write_system_toml(spec, tmp_path / "imported" / "system.toml")
    again, rows_again = _run(back)
    assert again.instances["oscillator"].kind.label == "FMI 2.0 Model Exchange"
    for name in ("oscillator.x0", "oscillator.x1", "probe.Float64_continuous_output"):
        np.testing.assert_array_equal(rows_again[name], rows[name])


def test_the_shipped_mixed_example_runs_a_reference_fmu_beside_ours(reference, tmp_path):
    """examples/reference_fmus/iafc_circle_filtered.toml: the IAFC loop is untouched by the
    StateSpace filter beside it (bit for bit), and the filter (Model Exchange, CVODE at relative
    and absolute tolerance 1e-8, restarted at each of the 1000 input changes) is the exact
    first-order lag of its sampled input to 5e-6 (measured: 1.9e-6)."""
    from wmr_cosim.fmus.build import build_all

    root = Path(__file__).resolve().parents[2]
    fmus = tmp_path / "fmus"
    build_all(fmus, names=["Trajectory", "WmrPlant", "Disturbance", "IafcController"])
    text = (root / "examples" / "reference_fmus" / "iafc_circle_filtered.toml").read_text()
    text = text.replace("../../build/fmus", fmus.as_posix()).replace(
        "../../build/reference_fmus", reference.folder.as_posix())
    (tmp_path / "mixed.toml").write_text(text)
    plain = (root / "systems" / "iafc_circle.toml").read_text().replace("../build/fmus", fmus.as_posix())
    (tmp_path / "plain.toml").write_text(plain)
    mixed = load_system(tmp_path / "mixed.toml")
    assert mixed.instances["filter"].kind.label == "FMI 3.0 Model Exchange"
    rows = mixed.run(stop_time=1.0, out=False, progress=False)
    ref = load_system(tmp_path / "plain.toml").run(stop_time=1.0, out=False, progress=False)
    for name in ref.dtype.names:
        np.testing.assert_array_equal(rows[name], ref[name])
    h, decay = 1e-3, np.exp(-10 * 1e-3)
    for i, var in enumerate(("x", "y", "phi"), start=1):
        u, y = rows[f"plant.{var}"], rows[f"filter.y[{i}]"]
        # y' = 10 (u_k - y) over [t_k, t_k + h], u held at its value at t_k (sampled inputs)
        exact = np.empty_like(y)
        exact[0] = 0.0
        for k in range(len(y) - 1):
            exact[k + 1] = u[k] + (exact[k] - u[k]) * decay
        assert np.max(np.abs(y - exact)) <= 5e-6, var
    assert h == mixed.step


def test_a_discrete_input_of_a_model_exchange_instance_is_set_in_event_mode(reference, tmp_path):
    """Stair's counter (FMI 3.0 co-simulation) into Feedthrough's Int32 input, Feedthrough as
    Model Exchange: each change of the discrete input is set in event mode at the step's start
    (then the event iteration), so the output at t_k+1 is the counter at t_k."""
    path = tmp_path / "discrete.toml"
    path.write_text(f'connections = ["stair.counter -> probe.Int32_input"]\n[system]\nstop = 5.0\n'
                    f'step = 0.2\n[instances.stair]\nfmu = "{reference.fmu(3, "Stair")}"\n'
                    f'[instances.probe]\nfmu = "{reference.fmu(3, "Feedthrough")}"\n'
                    f'interface = "ModelExchange"\nrecord = ["Int32_output"]\n')
    system, rows = _run(path)
    counter, out = rows["stair.counter"], rows["probe.Int32_output"]
    assert list(counter[::5]) == [1, 2, 3, 4, 5, 6]      # one count per second
    np.testing.assert_array_equal(out[1:], counter[:-1])


def test_fmi3_components_go_through_ssp_export_and_import(reference, tmp_path):
    """An FMI 3.0 Model Exchange VanDerPol and an FMI 3.0 co-simulation Feedthrough: exported as
    SSP, imported back, run to the same rows."""
    from wmr_cosim.master.ssp import export_ssp, import_ssp
    from wmr_cosim.master.system import system_to_dict, write_system_toml

    path = tmp_path / "fmi3.toml"
    path.write_text(SYSTEM.format(oscillator=reference.fmu(3, "VanDerPol"),
                                  probe=reference.fmu(3, "Feedthrough")).replace(
        "[instances.probe]", 'interface = "ModelExchange"\n\n[instances.probe]'))
    system, rows = _run(path)
    ssp = export_ssp(system_to_dict(system), tmp_path / "fmi3.ssp", name="fmi3")
    spec = import_ssp(ssp, tmp_path / "imported")
    assert spec["instances"]["oscillator"]["interface"] == "ModelExchange"
    again, rows_again = _run(write_system_toml(spec, tmp_path / "imported" / "system.toml"))
    assert again.instances["probe"].kind.label == "FMI 3.0 co-simulation"
    for name in ("oscillator.x0", "oscillator.x1", "probe.Float64_continuous_output"):
        np.testing.assert_array_equal(rows_again[name], rows[name])


@pytest.mark.parametrize("version, interface", [(2, "ModelExchange"), (3, "ModelExchange"),
                                                (3, "CoSimulation")])
def test_a_session_resets_and_reuses_instances_of_the_new_kinds(reference, tmp_path, version, interface):
    """Studies keep instances across runs (master/session.py): a reset BouncingBall, ME or FMI 3.0
    CS, runs to the same rows as a fresh one."""
    from wmr_cosim.master.session import Session

    path = tmp_path / "bb.toml"
    path.write_text(f'[system]\nstop = 3.0\nstep = 0.01\n[instances.ball]\n'
                    f'fmu = "{reference.fmu(version, "BouncingBall")}"\ninterface = "{interface}"\n')
    system = load_system(path)
    fresh = system.run(out=False, progress=False)
    with Session() as session:
        first = system.run(out=False, progress=False, session=session)
        again = system.run(out=False, progress=False, session=session)
        assert (session.instantiated, session.reused) == (1, 1)
    for name in fresh.dtype.names:
        np.testing.assert_array_equal(first[name], fresh[name])
        np.testing.assert_array_equal(again[name], fresh[name])
