"""The project's FMUs (fmus/build.py) in libcosimpy and ecospy, against fmpy (1e-9).

Each FMU alone with its default parameters and its inputs at their start values, and the
paper's closed loop (trajectory -> controller -> plant <- disturbance) exported as SSP.
Both hosts run a Jacobi scheme; the reference is the fmpy Jacobi loop of fmpy_reference.py.
"""
from __future__ import annotations

import subprocess
import sys
import zipfile

import numpy as np
import pytest

from wmr_cosim.hosts.drivers import run_fmu, run_ssp
from wmr_cosim.master.ssp import export_ssp, read_model_variables
from tests.interop.fmpy_reference import run_jacobi

build = pytest.importorskip("wmr_cosim.fmus.build")

TOL = 1e-9
STEP = 1e-3


@pytest.fixture(scope="session")
def project_fmus(tmp_path_factory) -> dict:
    # Built in a subprocess: this process has loaded FMUs, whose bundled pythonfmu copies
    # must not be what the builder uses (see conftest.py).
    out = tmp_path_factory.mktemp("project_fmus")
    proc = subprocess.run([sys.executable, "-m", "wmr_cosim.fmus.build", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"wmr_cosim.fmus.build failed:\n{proc.stdout}\n{proc.stderr}"
    fmus = {name: out / f"{name}.fmu" for name in build.REGISTRY}
    for name, fmu in fmus.items():
        with zipfile.ZipFile(fmu) as z:
            assert f"binaries/linux64/{name}.so" in z.namelist(), f"{fmu} has no linux64 binary"
    return fmus


def _max_diff(res: dict, ref: dict) -> float:
    assert sorted(res) == sorted(ref)
    assert len(res["time"]) == len(ref["time"])
    worst = 0.0
    for key in ref:
        a, b = np.asarray(res[key], float), np.asarray(ref[key], float)
        assert np.all(np.isfinite(a)), key
        worst = max(worst, float(np.max(np.abs(a - b))))
    return worst


# RemotePlant needs a hardware endpoint to step (tests/hil runs it against the emulator).
@pytest.mark.parametrize("name", [n for n in build.REGISTRY if n != "RemotePlant"])
def test_each_project_fmu_equals_fmpy(host, project_fmus, name):
    n = 100
    res = run_fmu(host, project_fmus[name], step=STEP, stop=n * STEP, instance="m")
    ref = run_jacobi({"m": {"fmu": project_fmus[name]}}, [], start=0.0, step=STEP, n=n)
    worst = _max_diff(res, ref)
    print(f"{host} {name}: max |host - fmpy| = {worst:.3e}")
    assert worst <= TOL


def _closed_loop(fmus: dict, controller: str) -> dict:
    inst = {"trajectory": "Trajectory", "controller": controller, "plant": "WmrPlant",
            "disturbance": "Disturbance"}
    variables = {i: read_model_variables(fmus[f]) for i, f in inst.items()}
    conns = []
    # same-named outputs -> inputs: trajectory/plant -> controller, controller/disturbance -> plant
    for src, dst in (("trajectory", "controller"), ("plant", "controller"),
                     ("controller", "plant"), ("disturbance", "plant")):
        for var, info in variables[src].items():
            if info["causality"] == "output" and variables[dst].get(var, {}).get("causality") == "input":
                conns.append((f"{src}.{var}", f"{dst}.{var}"))
    fed = [d for _, d in conns]
    assert len(fed) == len(set(fed)), "an input fed twice"
    return {"instances": {i: {"fmu": str(fmus[f]), "parameters": {}} for i, f in inst.items()},
            "connections": conns, "start": 0.0, "stop": 0.5, "step": STEP}


@pytest.mark.parametrize("controller", ["IafcController", "FlController"])
def test_closed_loop_ssp_equals_fmpy(host, project_fmus, tmp_path, controller):
    system = _closed_loop(project_fmus, controller)
    ssp = export_ssp(system, tmp_path / "loop.ssp", name="closed_loop")
    res = run_ssp(host, ssp)
    n = round(system["stop"] / system["step"])
    ref = run_jacobi(system["instances"], system["connections"], start=0.0, step=STEP, n=n)
    worst = _max_diff(res, ref)
    print(f"{host} closed loop {controller}: max |host - fmpy| = {worst:.3e}")
    assert worst <= TOL
    # the loop is closed: the robot moved and the controller produced torques
    assert np.ptp(res["plant.x"]) > 0 and np.any(res["controller.tau_r"] != 0)


def test_shipped_system_as_ssp_equals_our_master(host, project_fmus, tmp_path):
    """systems/iafc_circle.toml run by our master (Jacobi, the hosts' scheme) and, exported as
    SSP, by the host: every recorded output equal bit for bit (the FMUs snap the hosts' times to
    their grid, fmus/base.py; before, ecos' accumulated time left 1.7e-11 and libcosim's
    nanosecond steps 2.9e-9); the SSP imports back equal."""
    from pathlib import Path

    from wmr_cosim.master import load_system
    from wmr_cosim.master.ssp import import_ssp
    from wmr_cosim.master.system import system_to_dict

    root = Path(__file__).resolve().parents[2]
    text = (root / "systems" / "iafc_circle.toml").read_text()
    fmu_dir = next(iter(project_fmus.values())).parent.as_posix()
    text = text.replace('"../build/fmus/', f'"{fmu_dir}/').replace('algorithm = "gauss-seidel"', 'algorithm = "jacobi"\nsampling = "newest"')
    text = text.replace("stop = 20.0", "stop = 0.5").replace('output = "../results/', f'output = "{tmp_path.as_posix()}/')
    (tmp_path / "iafc_jacobi.toml").write_text(text)
    system = load_system(tmp_path / "iafc_jacobi.toml")
    ours = system.run(progress=False)
    spec = system_to_dict(system)
    ssp = export_ssp(spec, tmp_path / "iafc.ssp", name="iafc_circle")
    res = run_ssp(host, ssp)
    compared = 0
    for key in res:
        if key == "time" or key not in ours.dtype.names:
            continue
        np.testing.assert_array_equal(res[key], ours[key], err_msg=key)
        compared += 1
    assert compared >= 30
    back = import_ssp(ssp, tmp_path / "imported")
    assert sorted(back["instances"]) == sorted(spec["instances"])
    assert sorted(map(tuple, back["connections"])) == sorted(map(tuple, spec["connections"]))
    for name, inst in spec["instances"].items():
        assert back["instances"][name]["parameters"] == pytest.approx(inst["parameters"])
