"""The shipped systems/ files over the project's own FMUs: they validate, the paper's closed
loop through the master equals the in-process loop, and controllers swap without rewiring."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate
from wmr_cosim.components.controllers import CONTROLLERS
from wmr_cosim.components.disturbances import paper_disturbance
from wmr_cosim.components.plant import PLANT_OUTPUTS, WmrPlant
from wmr_cosim.components.trajectories import TrajectoryParams
from wmr_cosim.fmus.build import build_all
from wmr_cosim.master import load_system

ROOT = Path(__file__).resolve().parents[2]
SYSTEMS = {"IAFC": "iafc_circle", "AFC": "afc_circle", "F&L": "fl_circle", "RAC": "rac_circle", "DOB": "dob_circle"}


@pytest.fixture(scope="module")
def systems_dir(tmp_path_factory):
    """systems/*.toml copied beside a fresh build of every FMU, FMU paths pointed at it."""
    out = tmp_path_factory.mktemp("paper_systems")
    build_all(out / "fmus")
    for f in (ROOT / "systems").glob("*.toml"):
        text = f.read_text().replace('"../build/fmus/', f'"{(out / "fmus").as_posix()}/')
        text = text.replace('output = "../results/', f'output = "{out.as_posix()}/results/')
        (out / f.name).write_text(text)
    return out


@pytest.mark.parametrize("name", sorted(p.stem for p in (ROOT / "systems").glob("*.toml")))
def test_shipped_systems_validate(systems_dir, name):
    system = load_system(systems_dir / f"{name}.toml")
    order = system.execution_order()
    assert order[-1] in ("plant",) and order[0] == "trajectory"
    assert system.sampling == "sampled"


TIMINGS = [("sampled", "gauss-seidel"), ("sampled", "jacobi"), ("newest", "gauss-seidel"), ("newest", "jacobi")]


@pytest.mark.parametrize("sampling, algorithm", TIMINGS)
@pytest.mark.parametrize("controller", list(SYSTEMS))
def test_master_equals_in_process_loop(systems_dir, controller, sampling, algorithm):
    stop = 2.0 if (sampling, algorithm) == TIMINGS[0] else 0.5
    system = load_system(systems_dir / f"{SYSTEMS[controller]}.toml")
    assert system.sampling == "sampled" and system.algorithm == "gauss-seidel"
    res = system.with_timing(sampling=sampling, algorithm=algorithm).run(stop_time=stop, progress=False)
    traj = TrajectoryParams().build()
    ref = simulate(traj, CONTROLLERS[controller](), WmrPlant(plant_params_on_reference(traj)),
                   paper_disturbance(), h=1e-3, stop_time=stop, scheme=algorithm, sampling=sampling)
    assert len(res) == len(ref)
    for var in PLANT_OUTPUTS:
        np.testing.assert_allclose(res[f"plant.{var}"], getattr(ref, var), rtol=0, atol=1e-9, err_msg=var)
    np.testing.assert_allclose(res["controller.tau_r"], ref.tau_r, rtol=0, atol=1e-9)
    for var in ("e_x", "e_y", "e_phi"):
        np.testing.assert_allclose(res[f"controller.{var}"], getattr(ref, var), rtol=0, atol=1e-9, err_msg=var)
    if sampling == "sampled":   # no preview: the error at t_1 compares y_r(t_0) with y(t_0)
        assert res["controller.e_y"][1] == 0.0


def test_the_controller_command_is_the_only_in_step_connection(systems_dir):
    for controller, name in SYSTEMS.items():
        system = load_system(systems_dir / f"{name}.toml")
        assert {str(c).split(".")[0] + " => plant" for c in system.in_step_connections()} == {"controller => plant"}
        assert system.stages() == {"trajectory": 0, "disturbance": 0, "controller": 0, "plant": 1}


def test_swapping_the_controller_needs_no_rewiring():
    texts = {c: (ROOT / "systems" / f"{s}.toml").read_text() for c, s in SYSTEMS.items()}
    strip = [lambda t: "\n".join(l for l in t.splitlines()
                                 if not l.startswith(("#", "fmu = ", "name = ", "output = ")))]
    bodies = {c: strip[0](t) for c, t in texts.items()}
    assert len(set(bodies.values())) == 1


def test_fig2_split_equals_iafc_through_the_master(systems_dir):
    a = load_system(systems_dir / "iafc_split_circle.toml").run(stop_time=1.0, progress=False)
    b = load_system(systems_dir / "iafc_circle.toml").run(stop_time=1.0, progress=False)
    for var in ("x", "y", "phi", "dtheta_r", "dtheta_l"):
        np.testing.assert_allclose(a[f"plant.{var}"], b[f"plant.{var}"], rtol=0, atol=1e-12)


def test_agreeing_digits():
    from wmr_cosim.paper.reproduction import agreeing_digits

    assert agreeing_digits(0.040516, 0.040393) == 2
    assert agreeing_digits(0.040345, 0.040358) == 3
    assert agreeing_digits(0.02642, 0.006605) == 0
    assert agreeing_digits(2.0, 2.0) == 6


@pytest.mark.slow
def test_sampled_table1_settles_in_h_and_newest_does_not():
    """The report's convergence table on a shorter run (8 s; the 20 s table is in the report):
    with sampled timing 1 ms and 0.5 ms agree within 1.5 %; with newest timing the undisturbed
    F&L error halves with h."""
    from wmr_cosim.paper.reproduction import SYSTEM_OF, agreeing_digits, claims_at, convergence

    v = convergence(8.0, (1e-3, 5e-4))
    for ctrl in SYSTEM_OF:
        for cond in ("without", "with"):
            a, b = v[("sampled", ctrl, cond, 1e-3)], v[("sampled", ctrl, cond, 5e-4)]
            assert a == pytest.approx(b, rel=0.015) and agreeing_digits(a, b) >= 1
    assert v[("newest", "F&L", "without", 1e-3)] == pytest.approx(2 * v[("newest", "F&L", "without", 5e-4)], rel=0.02)
    for sampling in ("sampled", "newest"):
        c = claims_at(v, sampling, 1e-3)
        assert c["F&L ratio"] >= 10 and c["AFC ratio"] <= 2 and c["IAFC ratio"] <= 2
