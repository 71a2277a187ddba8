"""Every Reference FMU model, FMI 2.0 and 3.0, co-simulation and Model Exchange, through our master,
through fmpy.simulate_fmu and through fmusim (the reference simulator), on each model's
DefaultExperiment (tests/peers/peers.py: the output grid), every recorded output compared at every
grid point with a tolerance per model and interface (TOLERANCES: absolute in the outputs' units
for values up to 1, relative above).

Co-simulation: the three drive the same FMU with the same steps, so they agree to rounding.
Model Exchange: we and fmpy integrate with fmpy's CVode (relative tolerance 1e-5), fmusim with
its own build of CVODE and its own settings; the differences are the integrators' errors.
BouncingBall is checked by its bounce times, Dahlquist against its closed form.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from .peers import experiment, grid, run_fmpy, run_fmusim, run_master

pytestmark = pytest.mark.slow   # the first use builds the Reference FMUs and fmusim (about 1 min)

MODELS = ("BouncingBall", "Dahlquist", "Feedthrough", "Resource", "Stair", "VanDerPol")
INTERFACES = ("CoSimulation", "ModelExchange")
CS_EXACT = 1e-12
#: (model, interface) -> (ours vs fmpy, ours vs fmusim), absolute
TOLERANCES = {
    ("BouncingBall", "ModelExchange"): (1e-3, None),   # vs fmusim: bounce times and t <= 2 s only
    ("Dahlquist", "ModelExchange"): (1e-4, 1e-3),
    ("VanDerPol", "ModelExchange"): (1e-9, 2e-2),
    ("StateSpace", "ModelExchange"): (1e-4, 3e-3),
}
#: BouncingBall against fmusim (Model Exchange) up to this time; later the bounces are small and
#: each integrator's error in the bounce times grows (about 1 mm at 2.38 s).
BOUNCE_COMPARE_UNTIL = 2.0


def _cases():
    # StateSpace has array variables (flattened by our master to y[1], y[2], ...): FMI 3.0 only.
    return [(v, m, i) for v in (2, 3) for m in MODELS + (("StateSpace",) if v == 3 else ())
            for i in INTERFACES]


def _max_difference(a: dict, b: dict, names, n: int) -> tuple[float, str]:
    """The largest difference over ``names`` and the first ``n`` points, absolute for values up
    to 1 and relative above (StateSpace's outputs grow as e^t, to 6.6e4 at 10 s)."""
    return max(((float(np.max(np.abs(a[k][:n] - b[k][:n]) / np.maximum(1.0, np.abs(b[k][:n])),
                               initial=0.0)), k) for k in names), default=(0.0, ""))


@pytest.mark.parametrize("version, model, interface", _cases())
def test_master_fmpy_and_fmusim_agree(reference, fmusim, tmp_path, version, model, interface):
    fmu = reference.fmu(version, model)
    e = experiment(fmu)
    ours = run_master(fmu, interface, e, tmp_path)
    names = [k for k in ours if k != "time"]
    assert names, f"{model}: nothing recorded"
    theirs = run_fmpy(fmu, interface, e, names)
    sim = run_fmusim(fmusim, fmu, interface, e, names, tmp_path)
    # Only an FMI 3.0 Alias (a second name of a variable) may be missing from fmusim's CSV.
    assert set(names) - set(sim) <= {"h_ft"}
    tol_fmpy, tol_sim = TOLERANCES.get((model, interface), (CS_EXACT, CS_EXACT))
    n_full = len(grid(e))
    n = min(len(ours["time"]), len(theirs["time"]), len(sim["time"]))
    if model == "Stair":   # it asks to terminate at t = 9 s: every simulator ends there
        # FMI 2.0 co-simulation: the step to 9 s returns fmi2Discard with fmi2Terminated, a step
        # not completed, so the run's last row is at 8.8 s; FMI 3.0's doStep completes it.
        last = 8.8 if (version, interface) == (2, "CoSimulation") else 9.0
        assert abs(ours["time"][-1] - last) <= 1e-9
        assert abs(theirs["time"][-1] - 9.0) <= 1e-9 and abs(sim["time"][-1] - 9.0) <= 1e-9
        if interface == "ModelExchange":
            n -= 1   # fmpy records the last point before the event that ends the run, we after
    else:
        assert len(ours["time"]) == len(theirs["time"]) == len(sim["time"]) == n_full
    d, worst = _max_difference(ours, theirs, names, n)
    assert d <= tol_fmpy, f"ours vs fmpy: {worst} differs by {d:.3g} > {tol_fmpy:g}"
    if model == "BouncingBall" and interface == "ModelExchange":
        n = int(np.sum(ours["time"] <= BOUNCE_COMPARE_UNTIL + 1e-9))
        tol_sim = 1e-2
    d, worst = _max_difference(ours, sim, [k for k in names if k in sim], n)
    assert d <= tol_sim, f"ours vs fmusim: {worst} differs by {d:.3g} > {tol_sim:g}"


def _bounces(result) -> np.ndarray:
    """The first grid time after each bounce (v jumps from negative to positive)."""
    v = result["v"]
    return result["time"][np.nonzero((v[:-1] < 0) & (v[1:] > 0))[0] + 1]


def _analytic_bounces(n: int, h0=1.0, g=9.81, e=0.7) -> np.ndarray:
    t = [math.sqrt(2 * h0 / g)]
    v = math.sqrt(2 * g * h0) * e
    for _ in range(n - 1):
        t.append(t[-1] + 2 * v / g)
        v *= e
    return np.array(t)


@pytest.mark.parametrize("version", [2, 3])
def test_bouncing_ball_bounces_at_the_right_times(reference, fmusim, tmp_path, version):
    fmu = reference.fmu(version, "BouncingBall")
    e = experiment(fmu)
    exact = _analytic_bounces(7)
    # The first grid point after each bounce: Model Exchange locates each bounce (CVODE's root
    # finding), so all seven of the first bounces fall in the right output interval.
    want = np.ceil(exact / e.step - 1e-9) * e.step
    ours = run_master(fmu, "ModelExchange", e, tmp_path)
    np.testing.assert_allclose(_bounces(ours)[:7], want, atol=1e-9)
    np.testing.assert_allclose(_bounces(run_fmpy(fmu, "ModelExchange", e, ["h", "v"]))[:7], want,
                               atol=1e-9)
    # fmusim's CVODE settings put the 7th bounce (exact: 2.3107 s) before 2.31 s: 6 exact.
    sim = _bounces(run_fmusim(fmusim, fmu, "ModelExchange", e, ["h", "v"], tmp_path))
    np.testing.assert_allclose(sim[:6], want[:6], atol=1e-9)
    assert abs(sim[6] - want[6]) <= e.step + 1e-9
    # Co-simulation: the FMU's own fixed-step Euler; the first four within 3 output intervals.
    cs = _bounces(run_master(fmu, "CoSimulation", e, tmp_path))[:4]
    np.testing.assert_allclose(cs, want[:4], atol=3 * e.step + 1e-9)


@pytest.mark.parametrize("version", [2, 3])
def test_dahlquist_against_its_closed_form(reference, tmp_path, version):
    fmu = reference.fmu(version, "Dahlquist")
    e = experiment(fmu)
    me = run_master(fmu, "ModelExchange", e, tmp_path)
    t = me["time"]
    assert np.max(np.abs(me["x"] - np.exp(-t))) <= 1e-4   # x' = -k x, x(0) = 1, k = 1
    # Co-simulation: the FMU integrates with explicit Euler at the communication step.
    cs = run_master(fmu, "CoSimulation", e, tmp_path)
    np.testing.assert_allclose(cs["x"], (1 - e.step) ** np.arange(len(t)), rtol=0, atol=1e-12)


@pytest.mark.parametrize("method, step, tol", [("rk4", 1e-3, 5e-3), ("euler", 1e-4, 5e-2)])
def test_fixed_step_solvers_against_cvode(reference, tmp_path, method, step, tol):
    fmu = reference.fmu(3, "VanDerPol")
    e = experiment(fmu)
    cvode = run_master(fmu, "ModelExchange", e, tmp_path)
    fixed = run_master(fmu, "ModelExchange", e, tmp_path,
                       solver=f'[instances.m.solver]\nmethod = "{method}"\nstep = {step}\n')
    for k in ("x0", "x1"):
        assert np.max(np.abs(fixed[k] - cvode[k])) <= tol


@pytest.mark.parametrize("version", [2, 3])
def test_fixed_step_solvers_locate_state_events(reference, tmp_path, version):
    """RK4 at the output interval, the bounces located by bisection to 1e-10 s."""
    fmu = reference.fmu(version, "BouncingBall")
    e = experiment(fmu)
    ours = run_master(fmu, "ModelExchange", e, tmp_path,
                      solver='[instances.m.solver]\nmethod = "rk4"\nevent_tolerance = 1e-10\n')
    want = np.ceil(_analytic_bounces(7) / e.step - 1e-9) * e.step
    np.testing.assert_allclose(_bounces(ours)[:7], want, atol=1e-9)
