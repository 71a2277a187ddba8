"""Controllers: the behaviour mutation testing found unchecked (docs/mutation.md).

Mostly the paper's Fig. 2 split blocks (RAC, IN estimator, AFC as blocks of their own, used by
the split FMUs): in the loop they must give exactly what the one-block controller gives.
"""
import math

import numpy as np
import pytest

from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate, table1_metrics
from wmr_cosim.components.controllers import (
    CONTROLLERS, AfcBlock, AfcBlockParams, AfcController, AfcLoop, AfcParams, DobController, FlController,
    IafcController, IafcParams, InertiaEstimatorBlock, InertiaEstimatorParams, RacBlock, RacController,
    RacParams,
)
from wmr_cosim.components.disturbances import paper_disturbance
from wmr_cosim.components.metrics import max_position_error
from wmr_cosim.components.plant import PlantOutputs, WmrPlant
from wmr_cosim.components.trajectories import Circle, TrajectoryParams

H = 1e-3
TRAJ = Circle()
DIST = paper_disturbance()


def _loop(step, n):
    """n samples of the sampled loop (closed_loop.simulate's timing) under the paper's
    disturbance; step(ref, meas) -> (tau_r, tau_l, rest...). Returns every step's output."""
    plant = WmrPlant(plant_params_on_reference(TRAJ))
    out = []
    for k in range(n):
        t = k * H
        u = step(TRAJ(t), plant.outputs())
        d = DIST(t)
        plant.step(t, H, u[0], u[1], d[0], d[1])
        out.append(tuple(u))
    return out


def _split(rac, est, afc):
    """The Fig. 2 chain: RAC -> IN estimator (from e_phi) -> AFC with the actuator limit."""
    def step(ref, meas):
        ar, al, ex, ey, ephi = rac.step(ref, meas)
        IN_r, IN_l = est.step(ephi)
        tr, tl, ds_r, ds_l, sat, tsat = afc.step(H, ar, al, IN_r, IN_l, meas.tau_meas_r, meas.tau_meas_l,
                                                 meas.ddtheta_r, meas.ddtheta_l)
        return tr, tl, IN_r, IN_l, ds_r, ds_l, ex, ey, ephi, sat, tsat
    return step


def _whole(ctrl):
    return lambda ref, meas: ctrl.step(ref, meas, H)


# A torque limit the disturbed start reaches (so saturation and its clock are exercised), a
# filter on tau_d*, and non-default RAC gains and fuzzy band: each must reach the blocks.
RAC = dict(Kpx=12.0, Kdy=8.0, Kpphi=9.0)
FILTER, TAU_MAX = 0.004, 9.0


def test_split_blocks_equal_the_iafc_controller_step_by_step():
    fuzzy = dict(IN_min=0.14, IN_max=0.33, input_scale=1.5)
    whole = _loop(_whole(IafcController(IafcParams(**RAC, **fuzzy, afc_filter_tc=FILTER, tau_max=TAU_MAX))), 400)
    split = _loop(_split(RacBlock(RacParams(**RAC)), InertiaEstimatorBlock(InertiaEstimatorParams(**fuzzy)),
                         AfcBlock(AfcBlockParams(afc_filter_tc=FILTER, tau_max=TAU_MAX))), 400)
    # the same arithmetic in the same order: equal to the bit
    assert split == whole
    assert any(u[9] == 1.0 for u in whole) and whole[-1][10] > 0.0   # the limit was reached
    assert len({u[2] for u in whole}) > 10                           # and IN moved


def test_split_blocks_with_a_fixed_in_equal_the_afc_controller():
    whole = _loop(_whole(AfcController(AfcParams(IN_fixed=0.2, afc_filter_tc=FILTER, tau_max=TAU_MAX))), 300)
    split = _loop(_split(RacBlock(), InertiaEstimatorBlock(InertiaEstimatorParams(source="fixed", IN_fixed=0.2)),
                         AfcBlock(AfcBlockParams(afc_filter_tc=FILTER, tau_max=TAU_MAX))), 300)
    assert split == whole
    assert {(u[2], u[3]) for u in split} == {(0.2, 0.2)}


def test_default_blocks_are_the_papers_iafc():
    whole = _loop(_whole(IafcController()), 200)
    split = _loop(_split(RacBlock(), InertiaEstimatorBlock(), AfcBlock()), 200)
    assert split == whole


def test_afc_block_state_save_restore_and_reset():
    blk = AfcBlock(AfcBlockParams(afc_filter_tc=FILTER, tau_max=2.0))

    def run(k0, k1):
        return [blk.step(H, 30.0 * math.sin(k), -20.0, 0.25, 0.22, 5.0 + k, -3.0, 1.0, -0.5) for k in range(k0, k1)]

    first = run(0, 20)
    saved = blk.get_state()
    rest = run(20, 40)
    assert rest[-1][5] > 0.0 and saved["sat_time"] > 0.0      # saturated: the clock runs
    blk.set_state(saved)
    assert run(20, 40) == rest
    blk.reset()
    assert blk.sat.time == 0.0 and blk.afc.est == [0.0, 0.0]
    assert run(0, 20) == first


def test_inertia_estimator_parameters_are_checked():
    with pytest.raises(ValueError, match="source: must be 'fuzzy' or 'fixed', got 'table'"):
        InertiaEstimatorParams(source="table")
    with pytest.raises(ValueError, match="IN_max"):   # the fuzzy band is checked even for 'fixed'
        InertiaEstimatorParams(source="fixed", IN_min=0.3, IN_max=0.2)
    InertiaEstimatorParams(source="fixed", IN_fixed=0.5)
    assert InertiaEstimatorBlock(InertiaEstimatorParams(source="fixed")).fuzzy is None


def test_blocks_reject_non_finite_inputs_naming_them():
    ref = TRAJ(0.0)
    meas = PlantOutputs(*([0.0] * len(PlantOutputs._fields)))._replace(dphi=math.inf)
    with pytest.raises(ValueError, match="controller input dphi must be finite"):
        RacBlock().step(ref, meas)
    with pytest.raises(ValueError, match="controller input y_r must be finite"):
        RacBlock().step(ref._replace(y_r=math.nan), meas._replace(dphi=0.0))
    for est in (InertiaEstimatorBlock(), InertiaEstimatorBlock(InertiaEstimatorParams(source="fixed"))):
        with pytest.raises(ValueError, match="input e_phi must be finite, got nan"):
            est.step(math.nan)


# -- the paper's claims on short runs --------------------------------------------------------
# test_controllers.py checks them on 20 s runs of every controller (one module fixture); the
# mutation runs leave those out for time (tools/mutation.py, SKIP_FIXTURES) and rely on these:
# 5 s from the reference posture, judged from 3 s on (the RAC-based loops settle to about 5 mm
# by then, F&L to microns).

def _simulate(traj, name, disturbed):
    plant = WmrPlant(plant_params_on_reference(traj))
    return simulate(traj, CONTROLLERS[name](), plant, paper_disturbance() if disturbed else None,
                    h=H, stop_time=5.0)


# Not cached across tests: mutmut runs, for each mutant, only the tests that called the mutated
# function in its first pass, so a test that reused another test's result would never be run
# for it. A run is 0.1 s.
@pytest.fixture
def short_run():
    return lambda name, disturbed: _simulate(TrajectoryParams().build(), name, disturbed)


def _err(r):
    return max_position_error(r.time, r.x, r.y, r.x_r, r.y_r, t_start=3.0)


def _avg(r):
    return table1_metrics(r, t_start=3.0)["avg_pct"]


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_short_run_tracks_the_circle_below_1cm_without_disturbance(name, short_run):
    r = short_run(name, False)
    assert _err(r) < 0.01
    assert r.time_saturated[-1] == 0.0 and not r.saturated.any()   # no limit by default


@pytest.mark.parametrize("name", ["AFC", "IAFC", "DOB"])
def test_short_run_compensated_controllers_keep_their_error(name, short_run):
    # the disturbance (6 N m constant + 3 N m harmonic) adds under 10 % to the error (AFC, IAFC
    # about 0.6 %, DOB 4.4 %), where it multiplies the uncompensated RAC's by over 100
    assert _avg(short_run(name, True)) <= 1.1 * _avg(short_run(name, False))
    assert _err(short_run(name, True)) < 0.01


def test_short_run_uncompensated_controllers_are_pushed_off(short_run):
    assert _avg(short_run("F&L", True)) >= 100 * _avg(short_run("F&L", False))
    assert _avg(short_run("RAC", True)) > 10.0 and _err(short_run("RAC", True)) > 0.2


@pytest.mark.parametrize("name", ["AFC", "IAFC"])
def test_short_run_afc_estimate_follows_the_disturbance(name, short_run):
    r = short_run(name, True)
    w = r.time > 3.0
    for side in ("r", "l"):
        assert np.corrcoef(r[f"tau_dstar_{side}"][w], r[f"tau_d_{side}"][w])[0, 1] > 0.99


def test_short_run_fuzzy_in_moves_inside_its_band_and_opposite_on_the_two_wheels(short_run):
    r = short_run("IAFC", True)
    IN_r, IN_l = r.IN_r[1:], r.IN_l[1:]
    assert np.all((IN_r >= 0.12) & (IN_r <= 0.36) & (IN_l >= 0.12) & (IN_l <= 0.36))
    assert np.ptp(IN_r) > 1e-3
    # rule k maps to IN_R's k-th set and IN_L's (6-k)-th: symmetric about the mid band 0.24
    # (tolerance: the table's linear interpolation, well below the spread checked above)
    np.testing.assert_allclose(IN_r + IN_l, 0.48, rtol=0, atol=1e-9)


@pytest.fixture
def figure8_run():
    # the speed varies along the figure-eight
    return lambda name: _simulate(TrajectoryParams(shape="figure8", horizon=10.0).build(), name, False)


def test_fierro_lewis_converges_to_microns_on_the_nominal_model(short_run, figure8_run):
    # computed torque on the exact model without disturbance: the error decays exponentially
    # (3.8 um on the circle, 39 um on the figure-eight at 3-5 s); the bounds leave a margin of
    # 5 to 25 for numerics, while a wrong term in the law or its derivative leaves millimetres
    assert _err(short_run("F&L", False)) < 1e-4
    assert _err(figure8_run("F&L")) < 2e-4


def test_controllers_without_afc_report_no_in_and_no_disturbance_estimate(short_run):
    for name in ("RAC", "F&L"):
        r = short_run(name, True)
        for col in ("IN_r", "IN_l", "tau_dstar_r", "tau_dstar_l"):
            assert not r[col].any(), (name, col)


def test_computed_torque_is_the_nominal_models_inverse_dynamics():
    from wmr_cosim.components.controllers import rac_wheel_accelerations
    from wmr_cosim.components.plant import WmrParams, coriolis, mass_matrix

    nominal = WmrParams(r=0.2, b=0.6, d=0.05, m=40.0, m_c=36.0, I_c=12.0)
    p = RacParams(r=0.2, b=0.6, d=0.05, m=40.0, m_c=36.0, I_c=12.0)
    ctrl = RacController(p)
    ref = TRAJ(1.3)
    # off the reference and turning (dtheta_r != dtheta_l): every term of M a + V(u) counts
    meas = _meas_near(ref, dtheta_r=4.0, dtheta_l=1.5)
    acc = np.array(rac_wheel_accelerations(p, ref, meas))
    want = mass_matrix(nominal) @ acc + coriolis(nominal, np.array([4.0, 1.5]))
    u = ctrl.step(ref, meas, H)
    np.testing.assert_allclose([u.tau_r, u.tau_l], want, rtol=1e-13)   # tolerance: rounding
    assert abs(coriolis(nominal, np.array([4.0, 1.5]))[0]) > 1e-3 * abs(want[0])


def _meas_near(ref, **changes):
    base = dict(x=ref.x_r + 0.02, y=ref.y_r - 0.01, phi=ref.phi_r + 0.05, dx=ref.dx_r, dy=ref.dy_r + 0.03,
                dphi=ref.dphi_r - 0.1, v=ref.v_r, omega=ref.omega_r, theta_r=0.0, theta_l=0.0, dtheta_r=0.0,
                dtheta_l=0.0, ddtheta_r=0.0, ddtheta_l=0.0, tau_meas_r=0.0, tau_meas_l=0.0)
    base.update(changes)
    return PlantOutputs(**base)


def test_dob_reports_its_nominal_wheel_inertia_and_starts_from_a_zero_estimate(short_run):
    from wmr_cosim.components.plant import mass_matrix

    r = short_run("DOB", True)
    Jn = mass_matrix(RacParams().nominal_model())[0, 0]
    assert np.all(r.IN_r[1:] == Jn) and np.all(r.IN_l[1:] == Jn)
    ctrl = DobController()
    ref = TRAJ(0.0)
    # started on a moving robot: the observer starts at rest on the current speed
    u = ctrl.step(ref, _meas_near(ref, dtheta_r=3.0, dtheta_l=2.0), H)
    assert (u.tau_dstar_r, u.tau_dstar_l) == (0.0, 0.0)
    u2 = ctrl.step(ref, _meas_near(ref, dtheta_r=3.0, dtheta_l=2.0), H)
    assert u2.tau_dstar_r != 0.0 and u2.tau_dstar_l != 0.0
    # and after reset it starts again from zero
    ctrl.reset()
    assert ctrl.step(ref, _meas_near(ref, dtheta_r=-1.0, dtheta_l=5.0), H)[4:6] == (0.0, 0.0)


def test_dob_estimate_follows_the_disturbance(short_run):
    r = short_run("DOB", True)
    w = r.time > 3.0
    for side in ("r", "l"):
        assert np.corrcoef(r[f"tau_dstar_{side}"][w], r[f"tau_d_{side}"][w])[0, 1] > 0.99


def test_dob_observer_is_a_first_order_lag_of_the_disturbance():
    # One wheel of exactly the nominal inertia under a constant torque disturbance, no coupling:
    # the estimate rises monotonically like a first-order lag of cutoff g (about 63 % of d at
    # t = 1/g: 60 % in discrete time, one sample late) and settles on d.
    from wmr_cosim.components.controllers import DobParams
    from wmr_cosim.components.plant import mass_matrix

    g = 200.0
    ctrl = DobController(DobParams(dob_cutoff=g))
    Jn = mass_matrix(RacParams().nominal_model())[0, 0]
    ref = TRAJ(0.0)
    d, w, est = 4.0, 0.0, []
    for k in range(50):
        u = ctrl.step(ref, _meas_near(ref, dtheta_r=w, dtheta_l=w), H)
        est.append(u.tau_dstar_r)
        w += H * (u.tau_r - d) / Jn
    assert est[0] == 0.0 and np.all(np.diff(est) > 0.0)
    assert 0.5 * d < est[5] < 0.7 * d                      # t = 5 ms = 1/g
    # 10 time constants: settled, to the discrete observer's bias at g h = 0.2 (2 % here)
    assert est[-1] == pytest.approx(d, rel=0.05) and abs(est[-1] - est[-2]) < 1e-3 * d


def test_dob_state_of_a_fresh_controller_restores():
    a, b = DobController(), DobController()
    b.set_state(a.get_state())
    ref = TRAJ(0.2)
    for k in range(5):
        m = _meas_near(ref, dtheta_r=1.0 + k, dtheta_l=0.5)
        assert a.step(ref, m, H) == b.step(ref, m, H)


def test_iafc_needs_its_own_parameters():
    with pytest.raises(TypeError, match="IafcController needs IafcParams, got AfcParams"):
        IafcController(AfcParams())


def test_the_nominal_model_defaults_to_the_plant():
    from wmr_cosim.components.controllers import ControllerParams
    from wmr_cosim.components.plant import WmrParams

    nominal, plant = ControllerParams().nominal_model(), WmrParams()
    for name in ("r", "b", "d", "m", "m_c", "I_c", "I_w", "I_m"):
        assert getattr(nominal, name) == getattr(plant, name)
        assert getattr(ControllerParams(), name) == getattr(plant, name)


def test_fierro_lewis_command_derivative_is_the_time_derivative_of_its_command():
    # The backstepping law is tau = M (du_c + k4 (u_c - u)) + V(u): with k4 = 0 and k4 = 1 the
    # torques give u_c and du_c, and du_c must be d/dt u_c along a smooth motion (with exact
    # derivatives in the measurements) off a reference of varying speed. Closed-loop tracking
    # hides errors here (the k4 loop absorbs them), so the law is checked directly.
    # Tangent heading: there v_r = |velocity of P_c|, whose derivative the law uses for dv_r.
    from wmr_cosim.components.controllers import FlParams
    from wmr_cosim.components.plant import coriolis, mass_matrix

    traj = TrajectoryParams(shape="figure8", heading_mode="tangent", horizon=10.0).build()
    nominal = FlParams().nominal_model()
    Minv = np.linalg.inv(mass_matrix(nominal))
    u = np.array([3.0, 2.5])

    def meas(t):
        r = traj(t)
        x, dx = r.x_r + 0.05 * math.sin(3 * t), r.dx_r + 0.15 * math.cos(3 * t)
        y, dy = r.y_r + 0.04 * math.cos(2 * t), r.dy_r - 0.08 * math.sin(2 * t)
        ph, dph = r.phi_r + 0.1 * math.sin(t), r.dphi_r + 0.1 * math.cos(t)
        return PlantOutputs(x, y, ph, dx, dy, dph, 0.0, dph, 0.0, 0.0, u[0], u[1], 0.0, 0.0, 0.0, 0.0)

    def command(t):
        tau0 = np.array(FlController(FlParams(k4=0.0)).step(traj(t), meas(t), H)[:2])
        tau1 = np.array(FlController(FlParams(k4=1.0)).step(traj(t), meas(t), H)[:2])
        return u + Minv @ (tau1 - tau0), Minv @ (tau0 - coriolis(nominal, u))

    dt = 1e-4
    for t in np.linspace(0.5, 9.5, 10):
        duc = command(t)[1]
        fd = (command(t + dt)[0] - command(t - dt)[0]) / (2 * dt)
        # tolerance: the central difference's error, (dt)^2 of the third derivative: 7e-8 of
        # |du_c| measured; a wrong sign or factor in any derivative term gives 1e-3 and more
        np.testing.assert_allclose(fd, duc, rtol=0, atol=1e-6 * np.max(np.abs(duc)))


def test_fierro_lewis_holds_still_on_a_reference_at_rest():
    from wmr_cosim.components.trajectories import Reference

    rest = Reference(x_r=1.0, y_r=2.0, phi_r=0.3, dx_r=0.0, dy_r=0.0, dphi_r=0.0, ddx_r=0.0, ddy_r=0.0,
                     ddphi_r=0.0, v_r=0.0, omega_r=0.0)
    at = PlantOutputs(1.0, 2.0, 0.3, *([0.0] * 13))
    u = FlController().step(rest, at, H)
    assert (u.tau_r, u.tau_l) == (0.0, 0.0)


def test_saturation_clips_each_wheel_to_the_limit_with_its_sign_and_clocks_the_time():
    from wmr_cosim.components.controllers import Saturation

    sat = Saturation(5.0)
    assert sat.apply(H, -10.0, 3.0) == (-5.0, 3.0, 1.0)
    assert sat.apply(H, 4.0, -7.5) == (4.0, -5.0, 1.0)
    assert sat.apply(H, 5.0, -5.0) == (5.0, -5.0, 0.0)   # at the limit: not saturated
    assert sat.time == 2 * H
    small = Saturation(0.5)                                # a limit below 1 N m works too
    assert small.apply(H, 0.7, -0.2) == (0.5, -0.2, 1.0)
    assert Saturation(0.0).apply(H, 1e6, -1e6) == (1e6, -1e6, 0.0)   # 0: no limit


def test_afc_loop_is_eq17_per_wheel_with_each_wheels_own_inertia():
    loop = AfcLoop()
    (tr, tl), (dr, dl) = loop.step(H, (2.0, 3.0), (0.2, 0.3), (1.0, -1.0), (4.0, 5.0))
    # tau_d* = tau_meas - IN acc_meas; tau = IN acc_cmd + tau_d* (no filter)
    assert (dr, dl) == pytest.approx((1.0 - 0.8, -1.0 - 1.5), abs=1e-15)
    assert (tr, tl) == pytest.approx((0.4 + 0.2, 0.9 - 2.5), abs=1e-15)


def test_controllers_reject_minus_infinity_too():
    ctrl = RacController()
    ref = TRAJ(0.0)
    with pytest.raises(ValueError, match="controller input ddx_r must be finite, got -inf"):
        ctrl.step(ref._replace(ddx_r=-math.inf), _meas_near(ref), H)
    with pytest.raises(ValueError, match="controller input tau_meas_l must be finite, got -inf"):
        ctrl.step(ref, _meas_near(ref, tau_meas_l=-math.inf), H)


def test_controllers_report_the_tracking_errors_they_act_on():
    ref = TRAJ(0.7)._replace(phi_r=3.1)
    meas = _meas_near(ref, x=0.25, y=-0.5, phi=-3.1)
    for name in CONTROLLERS:
        u = CONTROLLERS[name]().step(ref, meas, H)
        assert (u.e_x, u.e_y) == (ref.x_r - 0.25, ref.y_r + 0.5)
        assert u.e_phi == pytest.approx(6.2 - 2 * math.pi, abs=1e-12)   # wrapped across the cut


def test_the_nominal_model_carries_the_wheel_inertias():
    from wmr_cosim.components.controllers import ControllerParams

    nominal = ControllerParams(I_w=0.02, I_m=0.004).nominal_model()
    assert (nominal.I_w, nominal.I_m) == (0.02, 0.004)
