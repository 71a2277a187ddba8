"""Controllers: tracking, the paper's qualitative claims, AFC stability band, state, saturation."""
import math

import numpy as np
import pytest

from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate, table1_metrics
from wmr_cosim.components.controllers import (
    CONTROLLERS, AfcController, AfcLoop, AfcParams, DobController, FlController, IafcController,
    IafcParams, RacController, RacParams, rac_wheel_accelerations,
)
from wmr_cosim.components.disturbances import paper_disturbance
from wmr_cosim.components.metrics import max_position_error
from wmr_cosim.components.plant import PlantOutputs, WmrParams, WmrPlant
from wmr_cosim.components.trajectories import Circle, TrajectoryParams

TRAJ = TrajectoryParams().build()   # the default circle, constraint heading


def run(name, disturbance=None, params=None, stop=20.0, traj=TRAJ, plant_params=None):
    ctrl = CONTROLLERS[name](params) if params is not None else CONTROLLERS[name]()
    plant = WmrPlant(plant_params_on_reference(traj, plant_params))
    return simulate(traj, ctrl, plant, disturbance, h=1e-3, stop_time=stop)


@pytest.fixture(scope="module")
def runs():
    return {(n, c): run(n, paper_disturbance() if c == "with" else None)
            for n in CONTROLLERS for c in ("without", "with")}


#: Largest position error after 5 s on the default circle without disturbance [m]. RAC, AFC,
#: IAFC and DOB share the RAC outer loop, whose sampled command leaves a standing error of
#: 1.79-1.86 mm; F&L's computed torque on the exact model leaves about 1e-7 m. The bands are
#: +-3 %: wide enough for rounding and numpy versions (the runs are deterministic), narrow enough
#: that a gain, a sign or a one-step timing change moves a value out (a 1 % gain change moves
#: it by about 1 %).
MAX_ERROR_WITHOUT = {"IAFC": 1.857e-3, "AFC": 1.857e-3, "RAC": 1.858e-3, "DOB": 1.793e-3}


@pytest.mark.parametrize("name", list(MAX_ERROR_WITHOUT))
def test_rac_family_tracks_default_circle_to_its_known_error(runs, name):
    r = runs[(name, "without")]
    err = max_position_error(r.time, r.x, r.y, r.x_r, r.y_r, t_start=5.0)
    assert err == pytest.approx(MAX_ERROR_WITHOUT[name], rel=0.03)


def test_fierro_lewis_tracks_default_circle_below_a_micrometre(runs):
    # Observed 9.5e-8 m: the exact nominal model leaves only the sampling of the command.
    r = runs[("F&L", "without")]
    assert max_position_error(r.time, r.x, r.y, r.x_r, r.y_r, t_start=5.0) < 1e-6


def test_fierro_lewis_degrades_by_orders_of_magnitude_with_disturbance(runs):
    # 3.0e-7 % -> 2.06 %: the backstepping law has no disturbance rejection. The bounds leave a
    # factor of about 3 either way around the values (a change in the disturbance or the gains
    # would move them further).
    a = table1_metrics(runs[("F&L", "without")])["avg_pct"]
    b = table1_metrics(runs[("F&L", "with")])["avg_pct"]
    assert a < 1e-6 and 1.0 < b < 4.0


#: with / without disturbance, average %: AFC and IAFC 1.0042, DOB 1.078 (it estimates the
#: disturbance from the wheel speed through a 100 rad/s filter, so it lags the harmonic part).
@pytest.mark.parametrize("name, ratio", [("AFC", 1.0042), ("IAFC", 1.0042), ("DOB", 1.078)])
def test_compensated_controllers_keep_their_error_with_disturbance(runs, name, ratio):
    a = table1_metrics(runs[(name, "without")])["avg_pct"]
    b = table1_metrics(runs[(name, "with")])["avg_pct"]
    # 0.2 % on the ratio: the undisturbed error is the same run without the 6 N m and harmonic
    # torques, so only an imperfect cancellation moves the ratio (uncompensated RAC: x 480).
    assert b / a == pytest.approx(ratio, rel=2e-3)


def test_uncompensated_rac_is_pushed_off_by_the_disturbance(runs):
    # 19.5 %: the 6 N m constant torque alone pushes it about half a metre off the circle.
    b = table1_metrics(runs[("RAC", "with")])["avg_pct"]
    assert b == pytest.approx(19.48, rel=0.01)


def test_afc_estimates_the_disturbance(runs):
    r = runs[("AFC", "with")]
    w = r.time > 5
    # tau_d* estimates what the motor must cover beyond IN * accel: the disturbance torque plus
    # the part of the dynamics IN does not model. Check it follows the harmonic disturbance.
    corr = np.corrcoef(r.tau_dstar_r[w], r.tau_d_r[w])[0, 1]
    assert corr > 0.99


def _scalar_afc(IN, J=0.34, steps=400, h=1e-3):
    """One wheel J dw = tau - tau_d under the discrete AFC loop; returns |tau_d* - tau_d| at the end."""
    loop = AfcLoop()
    w = acc = tau_applied = 0.0
    td = 2.0
    for _ in range(steps):
        (tau, _), _ = loop.step(h, (0.0, 0.0), (IN, IN), (tau_applied, 0.0), (acc, 0.0))
        tau_applied = tau
        acc = (tau - td) / J
        w += h * acc
        if not math.isfinite(tau) or abs(tau) > 1e12:
            return math.inf
    return abs(loop.est[0] - td)


@pytest.mark.parametrize("ratio", [0.05, 0.5, 1.0, 1.5, 1.9])
def test_scalar_afc_stable_inside_zero_to_2J(ratio):
    assert _scalar_afc(ratio * 0.34) < 1e-6


@pytest.mark.parametrize("ratio", [2.1, 3.0])
def test_scalar_afc_unstable_above_2J(ratio):
    assert _scalar_afc(ratio * 0.34) > 1.0


def test_afc_filter_slows_but_converges():
    loop = AfcLoop(filter_tc=0.01)
    (tau, _), est = loop.step(1e-3, (0.0, 0.0), (0.2, 0.2), (1.0, 1.0), (0.0, 0.0))
    assert est[0] == pytest.approx(1.0 - math.exp(-0.1))


def test_fuzzy_in_during_a_run_is_the_fuzzy_map_of_the_measured_heading_error(runs):
    # In step k the controller sees ref(t_k) and y(t_k), which the run records in row k; its IN
    # is recorded in row k + 1. So IN must be the fuzzy map of sin(phi_r - phi) of the row
    # before, to rounding (the same table look-up): not the band's middle, not a stale error.
    from wmr_cosim.components.fuzzy import FuzzyInertia
    from wmr_cosim.components.metrics import wrap

    r = runs[("IAFC", "with")]
    fuzzy = FuzzyInertia()
    e = wrap(r.phi_r[:-1] - r.phi[:-1])
    want = np.array([fuzzy.estimate(v) for v in e])
    np.testing.assert_allclose(r.IN_r[1:], want[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.IN_l[1:], want[:, 1], rtol=0, atol=1e-12)
    # and it moves: the start transient's heading error takes IN well off 0.24 kg m^2
    assert np.ptp(r.IN_r[1:]) > 1e-3 and np.ptp(r.IN_l[1:]) > 1e-3


def meas_at(ref, **changes):
    base = dict(x=ref.x_r, y=ref.y_r, phi=ref.phi_r, dx=ref.dx_r, dy=ref.dy_r, dphi=ref.dphi_r, v=ref.v_r,
                omega=ref.omega_r, theta_r=0.0, theta_l=0.0, dtheta_r=0.0, dtheta_l=0.0, ddtheta_r=0.0,
                ddtheta_l=0.0, tau_meas_r=0.0, tau_meas_l=0.0)
    base.update(changes)
    return PlantOutputs(**base)


def test_rac_zero_error_gives_feedforward_only():
    ref = Circle()(0.3)
    p = RacParams()
    ar, al = rac_wheel_accelerations(p, ref, meas_at(ref))
    # on the reference with alpha on feedback only: local x acceleration 0, yaw acceleration 0
    assert ar == pytest.approx(0.0, abs=1e-12) and al == pytest.approx(0.0, abs=1e-12)
    ar2, al2 = rac_wheel_accelerations(RacParams(alpha_on_feedforward=True), ref, meas_at(ref))
    # printed eq. 13: the centripetal 0.25 m/s^2 enters the yaw channel
    assert (ar2 - al2) * p.r / (2 * p.b) == pytest.approx(0.25, rel=1e-9)


def test_printed_eq13_leaves_a_standing_error():
    r = run("AFC", params=AfcParams(alpha_on_feedforward=True), traj=TRAJ)
    err = max_position_error(r.time, r.x, r.y, r.x_r, r.y_r)
    assert 0.01 < err < 0.05


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_state_save_restore_reproduces(name):
    ctrl = CONTROLLERS[name]()
    traj = Circle()
    plant = WmrPlant(plant_params_on_reference(traj))
    y = plant.outputs()
    outs = []
    for k in range(60):
        if k == 30:
            saved, psaved = ctrl.get_state(), plant.get_state()
        u = ctrl.step(traj((k + 1) * 1e-3), y, 1e-3)
        plant.step(k * 1e-3, 1e-3, u.tau_r, u.tau_l, 6.0, 6.0)
        y = plant.outputs()
        outs.append(u)
    ctrl.set_state(saved)
    plant.set_state(psaved)
    y = plant.outputs()
    for k in range(30, 60):
        u = ctrl.step(traj((k + 1) * 1e-3), y, 1e-3)
        plant.step(k * 1e-3, 1e-3, u.tau_r, u.tau_l, 6.0, 6.0)
        y = plant.outputs()
        assert u == outs[k]


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_saturation_limits_torque_and_counts_time(name):
    p = CONTROLLERS[name].params_class(tau_max=5.0)
    r = run(name, paper_disturbance(), params=p, stop=3.0)
    assert np.max(np.abs(r.tau_r)) <= 5.0 + 1e-12 and np.max(np.abs(r.tau_l)) <= 5.0 + 1e-12
    assert r.time_saturated[-1] > 0.0
    assert r.time_saturated[-1] == pytest.approx(np.sum(r.saturated) * 1e-3, abs=1e-9)


def test_no_saturation_by_default(runs):
    assert runs[("AFC", "with")].time_saturated[-1] == 0.0


def test_bad_inputs_rejected():
    ctrl = AfcController()
    ref = Circle()(0.0)
    with pytest.raises(ValueError, match="ddtheta_r"):
        ctrl.step(ref, meas_at(ref, ddtheta_r=float("nan")), 1e-3)
    with pytest.raises(ValueError, match="step size"):
        ctrl.step(ref, meas_at(ref), 0.0)
    with pytest.raises(ValueError, match="IN_fixed"):
        AfcParams(IN_fixed=0.0)
    with pytest.raises(TypeError, match="AfcParams"):
        AfcController(IafcParams())


def test_jacobi_scheme_adds_one_sample_delay_but_tracks():
    # sampling="newest": Jacobi gives the plant u_k-1 (with the default sampled timing Jacobi
    # and Gauss-Seidel are the same loop, tested below).
    ctrl = AfcController()
    r = simulate(TRAJ, ctrl, WmrPlant(plant_params_on_reference(TRAJ)), paper_disturbance(), scheme="jacobi",
                 sampling="newest")
    assert max_position_error(r.time, r.x, r.y, r.x_r, r.y_r) < 0.01


def test_sampled_timing_is_the_same_loop_under_both_schemes():
    a = simulate(TRAJ, AfcController(), WmrPlant(plant_params_on_reference(TRAJ)), paper_disturbance(),
                 stop_time=1.0)
    b = simulate(TRAJ, AfcController(), WmrPlant(plant_params_on_reference(TRAJ)), paper_disturbance(),
                 stop_time=1.0, scheme="jacobi")
    np.testing.assert_array_equal(a.x, b.x)
    # the controller's error at t_1 compares y_r(t_0) with y(t_0): no preview of the reference
    assert a.e_y[1] == 0.0
    c = simulate(TRAJ, AfcController(), WmrPlant(plant_params_on_reference(TRAJ)), paper_disturbance(),
                 stop_time=1.0, sampling="newest")
    assert c.e_y[1] == pytest.approx(c.y_r[1] - c.y[0], abs=1e-15) and c.e_y[1] > 4e-4


def test_afc_bound_is_twice_the_smallest_eigenvalue_of_m_bar():
    from wmr_cosim.components.controllers import afc_in_bound
    from wmr_cosim.components.plant import mass_matrix

    M = mass_matrix(WmrParams())
    assert afc_in_bound() == pytest.approx(2 * (M[0, 0] - M[0, 1]), rel=1e-12)
    assert afc_in_bound() == pytest.approx(0.659, abs=5e-4) and 2 * M[0, 0] == pytest.approx(0.683, abs=5e-4)


def _coupled_afc(IN, steps=600):
    """Both wheels under the discrete AFC loop, the plant M_bar dw = tau - tau_d (ideal sensors)."""
    from wmr_cosim.components.plant import mass_matrix

    Minv = np.linalg.inv(mass_matrix(WmrParams()))
    loop = AfcLoop()
    acc, tau_applied, td = np.zeros(2), np.zeros(2), np.array([2.0, -1.0])
    for _ in range(steps):
        (tr, tl), _ = loop.step(1e-3, (0.0, 0.0), (IN, IN), tuple(tau_applied), tuple(acc))
        tau_applied = np.array([tr, tl])
        acc = Minv @ (tau_applied - td)
        if not np.all(np.isfinite(tau_applied)) or np.max(np.abs(tau_applied)) > 1e12:
            return math.inf
    return float(np.max(np.abs(np.array(loop.est) - td)))


@pytest.mark.parametrize("ratio, converges", [(0.5, True), (0.98, True), (1.02, False),
                                              (1.03, False)])   # 1.03 * 0.659 = 0.679 < 2 M_bar_11
def test_coupled_afc_bound_on_both_sides(ratio, converges):
    from wmr_cosim.components.controllers import afc_in_bound

    err = _coupled_afc(ratio * afc_in_bound())
    assert (err < 1e-6) if converges else (err > 1.0)


@pytest.mark.parametrize("IN, tracks", [(0.65, True), (0.66, False)])
def test_robot_afc_tracks_below_2_lambda_min_and_diverges_above(IN, tracks):
    plant = WmrPlant(plant_params_on_reference(TRAJ))
    try:
        r = simulate(TRAJ, AfcController(AfcParams(IN_fixed=IN)), plant, paper_disturbance(), stop_time=6.0)
        err = max_position_error(r.time, r.x, r.y, r.x_r, r.y_r, t_start=2.0) if np.all(np.isfinite(r.x)) else math.inf
    except (ValueError, OverflowError):
        err = math.inf
    assert (err < 0.01) if tracks else (err == math.inf or err > 0.1)


def _afc_with_late_accel(IN, delay, stop=4.0):
    traj = TRAJ
    plant = WmrPlant(plant_params_on_reference(traj, WmrParams(accel_delay_steps=delay)))
    try:
        r = simulate(traj, AfcController(AfcParams(IN_fixed=IN)), plant, paper_disturbance(), stop_time=stop)
    except (ValueError, OverflowError):
        return math.inf
    return max_position_error(r.time, r.x, r.y, r.x_r, r.y_r, t_start=2.0) if np.all(np.isfinite(r.x)) else math.inf


def test_accel_latency_shrinks_the_stable_in_range():
    # Two samples of accelerometer latency: the paper's mid-band IN diverges, half of it still tracks.
    assert _afc_with_late_accel(0.24, 2) == math.inf
    assert _afc_with_late_accel(0.12, 2) < 0.01
    assert _afc_with_late_accel(0.24, 0) < 0.01


@pytest.mark.parametrize("shape, heading", [("figure8", "constraint"), ("figure8", "tangent"), ("circle", "constraint")])
def test_fl_feedforward_is_the_derivative_of_the_reference_speed(shape, heading):
    # F&L's dv_r: before, (dx ddx + dy ddy) / v_r, the rate of |v_Pc|, which is not the rate of
    # v_r (P_o's speed) when P_c moves sideways (constraint heading off a circle): 0.005 m/s^2 off.
    from wmr_cosim.components.controllers import reference_speed_rate

    traj = TrajectoryParams(shape=shape, heading_mode=heading).build()
    eps = 1e-5
    worst = 0.0
    for t in np.linspace(0.5, 15.0, 59):
        fd = (traj(t + eps).v_r - traj(t - eps).v_r) / (2 * eps)
        worst = max(worst, abs(reference_speed_rate(traj(t)) - fd))
    # central difference error eps^2 |v'''| / 6 plus rounding 1e-16 / eps: below 1e-8
    assert worst < 1e-8
