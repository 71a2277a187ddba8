"""Table 1 against an independent reference: the plain loop of tests/reference/plain.py against
the shipped systems over the FMUs (the master) and ``wmr_cosim.paper`` (issue 18).

Tolerances, per row, relative to the shipped value, and why:

* AFC, F&L with disturbance, and RAC and DOB (the two other shipped controllers): 1e-10. The
  arithmetic is equivalent (the plain loop solves M_bar with LU where the plant multiplies by
  its inverse, builds S(q) u as a matrix product, ...), so the runs differ by rounding only:
  observed <= 5e-13.
* F&L without disturbance: 1e-6. Computed torque on the exact model leaves errors of ~3e-9 m
  (the sampling's residue), while positions near 1 m carry rounding of ~1e-14 m: observed 1e-8.
* IAFC (both): 1e-6. The plain fuzzy IN is the exact Mamdani centroid (to 7e-9 kg m^2 on its
  4801-point grid); the shipped one follows scikit-fuzzy's algorithm, which refines the output
  universe only where each set crosses its own firing level and so misses the kink where one
  clipped set meets its neighbour's edge: up to 2.6e-6 kg m^2 off, about 0.5 % of IN's
  excursion from 0.24 at small heading errors (test_shipped_fuzzy_is_near_the_exact_centroid).
  With the shipped estimator swapped into the plain loop the IAFC rows agree to 1e-13, so that
  is the whole difference (test_iafc_differs_by_the_fuzzy_centroid_only): observed 6e-8 (20 s),
  1e-7 (short run).

The committed CSVs hold 6 significant digits: against them the tolerance is half a unit in the
6th digit (plus the row's tolerance).
"""
from __future__ import annotations

import csv
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from . import plain

ROOT = Path(__file__).resolve().parents[2]
ROWS = [(c, k) for c in ("IAFC", "AFC", "F&L") for k in ("without", "with")]
#: The two other shipped controllers (the report's "beyond the paper" rows, not Table 1)
EXTRA_ROWS = [(c, k) for c in ("RAC", "DOB") for k in ("without", "with")]
SYSTEMS = {"IAFC": "iafc_circle", "AFC": "afc_circle", "F&L": "fl_circle", "RAC": "rac_circle", "DOB": "dob_circle"}
COLUMNS = ("x_pct", "y_pct", "phi_pct", "avg_pct")
REL_TOL = {("IAFC", "without"): 1e-6, ("IAFC", "with"): 1e-6, ("AFC", "without"): 1e-10,
           ("AFC", "with"): 1e-10, ("F&L", "without"): 1e-6, ("F&L", "with"): 1e-10,
           ("RAC", "without"): 1e-10, ("RAC", "with"): 1e-10, ("DOB", "without"): 1e-10, ("DOB", "with"): 1e-10}
#: Largest pose difference [m, rad] between the plain loop and the master along a run: rounding
#: (observed 2e-15) but for IAFC, where the fuzzy centroid's 2.6e-6 kg m^2 shows (observed 3e-9).
POSE_TOL = {"IAFC": 2e-8, "AFC": 1e-12, "F&L": 1e-12, "RAC": 1e-12, "DOB": 1e-12}
SHORT_STOP, SHORT_WINDOW = 1.0, 0.5   # the fast variant: 1 s, metric over [0.5, 1] s


def read_table(path: Path) -> dict:
    with path.open() as f:
        return {(r["controller"], r["condition"]): {k: float(r[k]) for k in COLUMNS} for r in csv.DictReader(f)}


def assert_row_agrees(got: dict, want: dict, rel: float, abs_: float = 0.0, what: str = "") -> None:
    for col in COLUMNS:
        assert got[col] == pytest.approx(want[col], rel=rel, abs=abs_), (what, col, got[col], want[col])


def csv_precision(v: float) -> float:
    """Half a unit in the 6th significant digit of v (the CSVs are written with %.6g)."""
    return 0.5 * 10.0 ** (math.floor(math.log10(abs(v))) - 5)


def max_rel_diff(got: dict, want: dict) -> float:
    return max(abs(got[c] - want[c]) / abs(want[c]) for c in COLUMNS)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> Path:
    from wmr_cosim.fmus.build import build_all

    out = tmp_path_factory.mktemp("table1ref_fmus")
    build_all(out)
    return out


# -- The parameters: written out in plain.py, they must be the shipped ones --------------------

def test_plain_parameters_are_the_shipped_defaults():
    from wmr_cosim.components.controllers import AfcParams, FlParams, IafcParams
    from wmr_cosim.components.plant import WmrParams
    from wmr_cosim.components.trajectories import TrajectoryParams

    plant = WmrParams()
    for name in ("r", "b", "d", "m", "m_c", "I_c", "I_w", "I_m"):
        assert getattr(plain.ROBOT, name) == getattr(plant, name), name
        assert getattr(plain.ROBOT, name) == getattr(AfcParams(), name), name   # nominal model
    afc, iafc, fl = AfcParams(), IafcParams(), FlParams()
    for gain in ("Kpx", "Kpy", "Kpphi", "Kdx", "Kdy", "Kdphi"):
        assert getattr(afc, gain) == getattr(iafc, gain) == plain.RAC_GAIN, gain
    assert afc.alpha == iafc.alpha == plain.ALPHA and not afc.alpha_on_feedforward and not iafc.alpha_on_feedforward
    assert afc.afc_filter_tc == iafc.afc_filter_tc == 0.0 and afc.tau_max == iafc.tau_max == fl.tau_max == 0.0
    assert afc.IN_fixed == plain.IN_FIXED and (iafc.IN_min, iafc.IN_max) == plain.IN_BAND and iafc.input_scale == 1.0
    assert (fl.k1, fl.k2, fl.k3, fl.k4) == plain.FL_GAINS
    traj = TrajectoryParams()
    assert (traj.shape, traj.heading_mode, traj.radius, traj.rate, traj.phase, traj.cx, traj.cy, traj.d) == \
        ("circle", "constraint", plain.CIRCLE_RADIUS, plain.CIRCLE_RATE, 0.0, 0.0, 0.0, plain.ROBOT.d)
    assert (plant.substeps, plant.friction_viscous, plant.friction_coulomb, plant.noise_accel_std,
            plant.noise_torque_std, plant.accel_delay_steps, plant.payload_mass, plant.payload_inertia) == \
        (1, 0.0, 0.0, 0.0, 0.0, 0, 0.0, 0.0)


@pytest.mark.parametrize("name", sorted(SYSTEMS.values()))
def test_shipped_systems_are_the_plain_loop(name):
    from wmr_cosim.master.examples import shipped_system

    text = shipped_system(name).read_text()
    spec = tomllib.loads(text)
    assert spec["connections"] == ["trajectory -> controller", "plant -> controller", "controller => plant",
                                   "disturbance -> plant"]
    assert (spec["system"]["start"], spec["system"]["stop"], spec["system"]["step"]) == (0.0, plain.STOP, plain.STEP)
    assert spec["system"].get("sampling", "sampled") == "sampled"
    start = plain.reference(0.0)
    assert spec["instances"]["plant"]["parameters"] == pytest.approx(
        {"x0": start.pos[0], "y0": start.pos[1], "phi0": start.phi}, rel=0, abs=1e-15)
    amplitude, frequency, phase_r, phase_l, offset = plain.HARMONIC
    assert spec["instances"]["disturbance"]["parameters"] == {
        "constant_r": plain.CONSTANT_TORQUE, "constant_l": plain.CONSTANT_TORQUE,
        "harmonic_amplitude": amplitude, "harmonic_frequency": frequency, "harmonic_phase_r": phase_r,
        "harmonic_phase_l": phase_l, "harmonic_offset": offset}
    assert set(spec["instances"]) == {"trajectory", "controller", "plant", "disturbance"}
    assert "parameters" not in spec["instances"]["trajectory"] and "parameters" not in spec["instances"]["controller"]


# -- The plain model against the other forms model-notes §1-2 give -----------------------------

def test_plain_dynamics_are_the_v_omega_form_of_the_notes():
    # (m + 2 I_w / r^2) dv - m_c d omega^2 = (tau_r + tau_l) / r and
    # (I + 2 I_w b^2 / r^2) domega + m_c d omega v = b (tau_r - tau_l) / r, with v, omega of P_o.
    p = plain.ROBOT
    I = p.I_c + p.m_c * p.d ** 2 + (p.m - p.m_c) * p.b ** 2 + 2 * p.I_m
    rng = np.random.default_rng(18)
    for _ in range(20):
        z = np.concatenate([rng.uniform(-3, 3, 5), rng.uniform(-10, 10, 2)])
        tau = rng.uniform(-20, 20, 2)
        du = plain.derivative(z, tau)[5:]
        v, om = p.r * (z[5] + z[6]) / 2, p.r / (2 * p.b) * (z[5] - z[6])
        dv, dom = p.r * (du[0] + du[1]) / 2, p.r / (2 * p.b) * (du[0] - du[1])
        assert (p.m + 2 * p.I_w / p.r ** 2) * dv - p.m_c * p.d * om ** 2 == \
            pytest.approx((tau[0] + tau[1]) / p.r, abs=1e-10)
        assert (I + 2 * p.I_w * p.b ** 2 / p.r ** 2) * dom + p.m_c * p.d * om * v == \
            pytest.approx(p.b * (tau[0] - tau[1]) / p.r, abs=1e-10)


def test_plain_motion_satisfies_the_constraints_and_keeps_its_energy():
    # A(q) S(q) = 0 for the three no-slip rows (P_o moves along the heading, each wheel rolls),
    # and with no torque the kinetic energy 1/2 u^T M u stays constant along an RK4 run.
    p = plain.ROBOT
    z = np.array([0.3, -0.2, 0.7, 0.0, 0.0, 4.0, -1.0])
    energy = 0.5 * z[5:] @ plain.M_BAR @ z[5:]
    for _ in range(2000):
        phi = z[2]
        A = np.array([[-math.sin(phi), math.cos(phi), -p.d, 0, 0],
                      [-math.cos(phi), -math.sin(phi), -p.b, p.r, 0],
                      [-math.cos(phi), -math.sin(phi), p.b, 0, p.r]])
        np.testing.assert_allclose(A @ plain.null_space(phi), 0.0, rtol=0, atol=1e-15)
        z = plain.rk4(z, np.zeros(2), 1e-3)
    assert 0.5 * z[5:] @ plain.M_BAR @ z[5:] == pytest.approx(energy, rel=1e-9)


# -- The fuzzy IN against scikit-fuzzy, and the shipped estimator against the exact centroid ---

S_VALUES = (-1.0, -0.73, -0.5, -0.2, -1e-3, 0.0, 1e-4, 5e-4, 3e-3, 0.01, 0.3, 0.45, 0.5, 0.7, 0.996, 1.0)


def test_plain_fuzzy_equals_scikit_fuzzy_on_a_fine_universe():
    # A third implementation: scikit-fuzzy's control API on universes 100 times finer than the
    # shipped ones (its missed kink then costs ~3e-10 kg m^2), our sets and rules. Tolerance:
    # the plain grid's 7e-9 kg m^2 (FuzzyIN) with margin.
    import skfuzzy
    from skfuzzy import control as ctrl

    x, y = np.linspace(-1.0, 1.0, 20001), np.linspace(*plain.IN_BAND, 24001)
    e = ctrl.Antecedent(x, "s")
    outs = [ctrl.Consequent(y, name, defuzzify_method="centroid") for name in ("IN_R", "IN_L")]
    names_in, names_out = ("NB", "NS", "ZE", "PS", "PB"), ("VS", "S", "M", "L", "VL")
    centres_in, centres_out = np.linspace(-1.0, 1.0, 5), np.linspace(*plain.IN_BAND, 5)
    for k in range(5):
        w = 0.5
        e[names_in[k]] = skfuzzy.trimf(x, [max(-1.0, centres_in[k] - w), centres_in[k], min(1.0, centres_in[k] + w)])
        w = 0.06
        for out in outs:
            out[names_out[k]] = skfuzzy.trimf(y, [max(0.12, centres_out[k] - w), centres_out[k],
                                                  min(0.36, centres_out[k] + w)])
    rules = [ctrl.Rule(e[names_in[k]], (outs[0][names_out[k]], outs[1][names_out[4 - k]])) for k in range(5)]
    sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))
    fuzzy = plain.FuzzyIN()
    for s in S_VALUES:
        sim.input["s"] = s
        sim.compute()
        got = fuzzy(math.asin(s))
        assert got[0] == pytest.approx(sim.output["IN_R"], abs=2e-8), s
        assert got[1] == pytest.approx(sim.output["IN_L"], abs=2e-8), s


def test_plain_fuzzy_follows_the_rules():
    fuzzy = plain.FuzzyIN()
    assert fuzzy(0.0) == pytest.approx((0.24, 0.24), abs=1e-12)          # ZE -> M, M
    r, l = fuzzy(math.pi / 2)                                          # PB -> VL, VS
    assert r == pytest.approx(0.36 - 0.02, abs=1e-6) and l == pytest.approx(0.12 + 0.02, abs=1e-6)  # shoulder centroids
    r, l = fuzzy(0.2)                                                  # phi_r ahead of phi: IN_R above M, IN_L below
    assert r > 0.24 > l and r - 0.24 == pytest.approx(0.24 - l, abs=1e-12)


def test_shipped_fuzzy_is_near_the_exact_centroid():
    # The one known difference between the two implementations (module docstring).
    from wmr_cosim.components.fuzzy import FuzzyInertia

    shipped, exact = FuzzyInertia(), plain.FuzzyIN(points=48001)
    worst = max(max(abs(a - b) for a, b in zip(shipped.estimate(math.asin(s)), exact(math.asin(s))))
                for s in np.linspace(-1.0, 1.0, 401))
    assert worst < 3e-6


# -- Table 1, short run (fast) ------------------------------------------------------------------

def shipped_run(fmus: Path, ctrl: str, cond: str, stop: float) -> np.ndarray:
    """One Table 1 run as ``wmr_cosim.paper.reproduction.run_table1`` makes it."""
    from wmr_cosim.master import load_system
    from wmr_cosim.master.examples import shipped_system
    from wmr_cosim.paper.reproduction import NO_DISTURBANCE, SYSTEM_OF

    assert SYSTEM_OF.items() <= SYSTEMS.items()
    values = {} if cond == "with" else dict(NO_DISTURBANCE)
    system = load_system(shipped_system(SYSTEMS[ctrl]), values=values, fmu_dirs=[fmus])
    return system.run(stop_time=stop, out=False, progress=False)


def shipped_metrics(res: np.ndarray, window: float) -> dict[str, float]:
    from wmr_cosim.components.metrics import table1_row

    return table1_row(res["time"], res["plant.x"], res["plant.y"], res["plant.phi"],
                      res["trajectory.x_r"], res["trajectory.y_r"], res["trajectory.phi_r"], t_start=window)


def assert_runs_agree(rec: dict, res: np.ndarray, ctrl: str) -> None:
    assert len(res) == len(rec["time"])
    np.testing.assert_allclose(res["time"], rec["time"], rtol=0, atol=1e-12)
    for var in ("x_r", "y_r"):
        np.testing.assert_allclose(res[f"trajectory.{var}"], rec[var], rtol=0, atol=1e-13, err_msg=var)
    np.testing.assert_allclose(plain.wrap(res["trajectory.phi_r"] - rec["phi_r"]), 0.0, rtol=0, atol=1e-13)
    for var in ("x", "y", "phi"):
        np.testing.assert_allclose(res[f"plant.{var}"], rec[var], rtol=0, atol=POSE_TOL[ctrl], err_msg=var)


@pytest.fixture(scope="module")
def short_runs(fmus):
    return {key: (shipped_run(fmus, *key, SHORT_STOP), plain.run(key[0], key[1] == "with", SHORT_STOP))
            for key in ROWS + EXTRA_ROWS}


@pytest.mark.parametrize("key", ROWS + EXTRA_ROWS, ids=[f"{c}-{k}" for c, k in ROWS + EXTRA_ROWS])
def test_short_run_agrees_with_the_master(short_runs, key):
    res, rec = short_runs[key]
    assert_runs_agree(rec, res, key[0])
    got = plain.table1_row(rec, window_start=SHORT_WINDOW)
    assert_row_agrees(got, shipped_metrics(res, SHORT_WINDOW), REL_TOL[key], what=key)


@pytest.mark.parametrize("cond", ["without", "with"])
def test_iafc_differs_by_the_fuzzy_centroid_only(short_runs, monkeypatch, cond):
    # A diagnostic, not part of the reference: the shipped estimator in the plain loop.
    from wmr_cosim.components.fuzzy import FuzzyInertia

    monkeypatch.setattr(plain, "FuzzyIN", lambda: FuzzyInertia().estimate)
    res, _ = short_runs[("IAFC", cond)]
    rec = plain.run("IAFC", cond == "with", SHORT_STOP)
    for var in ("x", "y", "phi"):   # rounding only, as for AFC
        np.testing.assert_allclose(res[f"plant.{var}"], rec[var], rtol=0, atol=POSE_TOL["AFC"], err_msg=var)
    assert_row_agrees(plain.table1_row(rec, window_start=SHORT_WINDOW), shipped_metrics(res, SHORT_WINDOW), 1e-10)


def test_disturbance_changes_the_short_runs(short_runs):
    # The comparison is not vacuous: each controller's rows differ with and without disturbance.
    for ctrl in SYSTEMS:
        without = plain.table1_row(short_runs[(ctrl, "without")][1], window_start=SHORT_WINDOW)
        with_ = plain.table1_row(short_runs[(ctrl, "with")][1], window_start=SHORT_WINDOW)
        assert max_rel_diff(with_, without) > 1e-3, ctrl


# -- Table 1, the full 20 s runs (slow) ---------------------------------------------------------

@pytest.fixture(scope="module")
def full_table(fmus, tmp_path_factory):
    """(shipped metrics and results of wmr_cosim.paper's run_table1, plain records), 20 s."""
    from wmr_cosim.paper.reproduction import run_table1

    metrics, results, _ = run_table1(tmp_path_factory.mktemp("table1ref_runs"), plain.STOP, fmus)
    records = {key: plain.run(key[0], key[1] == "with", plain.STOP) for key in ROWS}
    return metrics, results, records


@pytest.mark.slow
@pytest.mark.parametrize("key", ROWS, ids=[f"{c}-{k}" for c, k in ROWS])
def test_table1_agrees_with_wmr_cosim_paper(full_table, key):
    metrics, results, records = full_table
    assert_runs_agree(records[key], results[key], key[0])
    assert_row_agrees(plain.table1_row(records[key]), metrics[key], REL_TOL[key], what=key)


@pytest.mark.slow
@pytest.mark.parametrize("key", ROWS, ids=[f"{c}-{k}" for c, k in ROWS])
def test_table1_agrees_with_the_committed_references(full_table, key):
    records = full_table[2][key]
    full = read_table(ROOT / "tests" / "data" / "table1_reference.csv")[key]
    # `wmr-cosim paper --quick` stops at 8 s: the plain run's first 8 s are that run
    quick_rec = {k: v[records["time"] <= 8.0 + plain.STEP / 2] for k, v in records.items()}
    quick = read_table(ROOT / "tests" / "data" / "table1_quick_reference.csv")[key]
    for got, want, what in ((plain.table1_row(records), full, "20 s"), (plain.table1_row(quick_rec), quick, "8 s")):
        for col in COLUMNS:
            assert got[col] == pytest.approx(want[col], rel=REL_TOL[key], abs=csv_precision(want[col])), \
                (key, what, col, got[col], want[col])


@pytest.fixture(scope="module")
def full_extra_runs(fmus):
    return {key: (shipped_run(fmus, *key, plain.STOP), plain.run(key[0], key[1] == "with", plain.STOP))
            for key in EXTRA_ROWS}


@pytest.mark.slow
@pytest.mark.parametrize("key", EXTRA_ROWS, ids=[f"{c}-{k}" for c, k in EXTRA_ROWS])
def test_rac_and_dob_agree_with_the_master(full_extra_runs, key):
    res, rec = full_extra_runs[key]
    assert_runs_agree(rec, res, key[0])
    assert_row_agrees(plain.table1_row(rec), shipped_metrics(res, plain.WINDOW_START), REL_TOL[key], what=key)
