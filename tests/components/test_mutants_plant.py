"""Plant: the behaviour mutation testing found unchecked (docs/mutation.md).

Public interface only (params, model functions, step/outputs/get_state/set_state), so that a
rework of the integrator's internals does not touch these tests.
"""
import dataclasses
import math

import numpy as np
import pytest

from wmr_cosim.components.plant import WmrParams, WmrPlant, coriolis, kinetic_energy, mass_matrix

P = WmrParams()


def test_a_payload_at_pc_adds_to_the_platform_mass_in_the_coriolis_term():
    u = np.array([2.0, -1.0])
    heavier = dataclasses.replace(P, m=P.m + 5.0, m_c=P.m_c + 5.0)
    # tolerance: rounding of a product of five factors
    np.testing.assert_allclose(coriolis(P, u, extra_mass=5.0), coriolis(heavier, u), rtol=1e-14)
    assert abs(coriolis(P, u, 5.0)[0]) > abs(coriolis(P, u)[0]) > 0.0


def test_kinetic_energy_of_straight_and_spinning_motion_closed_form():
    w = 2.0
    # straight at v = r w: translation of the whole mass plus the spin of two wheels
    assert kinetic_energy(P, [w, w]) == pytest.approx(0.5 * P.m * (P.r * w) ** 2 + P.I_w * w ** 2, rel=1e-12)
    # on the spot: yaw at omega = 2 c w about P_o plus the two wheels' spin
    omega = 2.0 * P.c * w
    I_o = P.I_c + P.m_c * P.d ** 2 + 2.0 * P.m_w * P.b ** 2 + 2.0 * P.I_m
    assert kinetic_energy(P, [w, -w]) == pytest.approx(0.5 * I_o * omega ** 2 + P.I_w * w ** 2, rel=1e-12)
    assert kinetic_energy(P, [1, 0]) == pytest.approx(0.5 * mass_matrix(P)[0, 0], rel=1e-12)


def test_restored_state_reads_the_same_before_any_step():
    # payload carried from t = 2 ms and a late accelerometer: the readings depend on the
    # plant's time (payload phase) and on the delayed reading, both part of the saved state
    p = WmrParams(payload_mass=8.0, payload_inertia=1.0, payload_time=2e-3, accel_delay_steps=2)
    plant = WmrPlant(p)
    for k in range(4):
        plant.step(k * 1e-3, 1e-3, 3.0 + k, -1.0)
    saved, before = plant.get_state(), plant.outputs()
    for k in range(4, 8):
        plant.step(k * 1e-3, 1e-3, -2.0, 5.0)
    other = WmrPlant(p)
    other.set_state(saved)
    assert other.t == pytest.approx(4e-3, abs=1e-15)
    assert other.outputs() == before
    assert other.get_state() == saved


def test_payload_phase_decides_the_wheel_acceleration_reading():
    p = WmrParams(payload_mass=20.0, payload_time=1e-3)
    plant = WmrPlant(p)
    assert plant.outputs().ddtheta_r == 0.0   # at rest, no torque held yet
    plant.step(0.0, 1e-3, 2.0, 2.0)
    # now t = 1 ms: the payload is on, and the reading (the acceleration under the held torque)
    # is the heavier robot's; straight motion, so no Coriolis term (tolerance: rounding)
    o = plant.outputs()
    np.testing.assert_allclose([o.ddtheta_r, o.ddtheta_l], np.linalg.solve(mass_matrix(P, 20.0), [2.0, 2.0]),
                               rtol=1e-12)
    assert o.ddtheta_r < np.linalg.solve(mass_matrix(P), [2.0, 2.0])[0]


@pytest.mark.parametrize("payload", [dict(payload_inertia=0.5), dict(payload_mass=0.5)],
                         ids=["inertia only", "light mass only"])
def test_any_payload_switches_the_dynamics_at_its_time(payload):
    # opposite torques spin the robot: a payload's extra yaw inertia (or mass at P_c, d > 0)
    # lowers the wheel accelerations from payload_time on
    p = WmrParams(payload_time=1e-3, **payload)
    plant, bare = WmrPlant(p), WmrPlant(WmrParams())
    plant.step(0.0, 1e-3, 3.0, -3.0)
    bare.step(0.0, 1e-3, 3.0, -3.0)
    assert plant.state == bare.state   # the step before the payload: the same robot
    # at t = 1 ms the payload is on: the reading under the held torque is the loaded robot's
    extra = (payload.get("payload_mass", 0.0), payload.get("payload_inertia", 0.0))
    want = np.linalg.solve(mass_matrix(P, *extra), [3.0, -3.0] - coriolis(P, np.array(plant.state[5:]), extra[0]))
    o = plant.outputs()
    np.testing.assert_allclose([o.ddtheta_r, o.ddtheta_l], want, rtol=1e-12)   # tolerance: rounding
    assert abs(o.ddtheta_r) < abs(bare.outputs().ddtheta_r)


def test_massless_wheels_are_allowed():
    p = WmrParams(m=30.0, m_c=30.0)
    assert p.m_w == 0.0 and np.all(np.linalg.eigvalsh(mass_matrix(p)) > 0.0)


def test_a_fresh_or_reset_plant_starts_at_time_zero_with_zero_wheel_angles():
    plant = WmrPlant(WmrParams(dtheta_r0=2.0, dtheta_l0=1.0))
    o = plant.outputs()
    assert (plant.t, o.theta_r, o.theta_l) == (0.0, 0.0, 0.0)
    for k in range(3):
        plant.step(k * 1e-3, 1e-3, 1.0, 1.0)
    plant.reset()
    o = plant.outputs()
    assert (plant.t, o.theta_r, o.theta_l, o.dtheta_r) == (0.0, 0.0, 0.0, 2.0)


def test_wheel_angles_are_the_integral_of_the_wheel_speeds():
    # no torque, no friction and d = 0 (no Coriolis coupling): the wheel speeds stay
    plant = WmrPlant(WmrParams(d=0.0, dtheta_r0=2.0, dtheta_l0=-1.0))
    for k in range(100):
        plant.step(k * 1e-2, 1e-2, 0.0, 0.0)
    o = plant.outputs()
    assert (o.dtheta_r, o.dtheta_l) == (2.0, -1.0)
    # tolerance: rounding of 100 RK4 sums
    assert (o.theta_r, o.theta_l) == (pytest.approx(2.0, rel=1e-12), pytest.approx(-1.0, rel=1e-12))


def test_an_infinite_step_is_rejected():
    with pytest.raises(ValueError, match="step size h must be > 0 and finite, got inf"):
        WmrPlant().step(0.0, math.inf, 0.0, 0.0)


@pytest.mark.parametrize("wr, wl", [(0.02, -0.03), (1.5, 0.4), (-2.0, 0.01)])
def test_friction_in_the_readings_and_in_the_motion_is_viscous_plus_smoothed_coulomb(wr, wl):
    fv, fc, eps = 0.3, 0.8, 0.05
    p = WmrParams(friction_viscous=fv, friction_coulomb=fc, friction_eps=eps, dtheta_r0=wr, dtheta_l0=wl)
    plant = WmrPlant(p)
    u = np.array([wr, wl])
    friction = fv * u + fc * np.tanh(u / eps)
    want = np.linalg.solve(mass_matrix(P), np.array([1.0, -0.5]) - coriolis(P, u) - friction)
    # the reading under the held torque (before any step: torque 0)
    got0 = plant.outputs()
    want0 = np.linalg.solve(mass_matrix(P), -coriolis(P, u) - friction)
    np.testing.assert_allclose([got0.ddtheta_r, got0.ddtheta_l], want0, rtol=1e-12)
    # the motion: a step of 1 us changes the speeds by h times the same acceleration
    h = 1e-6
    plant.step(0.0, h, 1.0, -0.5)
    # tolerance: the change of the acceleration over 1 us (relative ~1e-5 near the tanh knee)
    np.testing.assert_allclose((np.array(plant.state[5:]) - u) / h, want, rtol=2e-4)


def _noise_deviations(p: WmrParams, n: int = 4000) -> np.ndarray:
    """(n, 4): the noisy plant's ddtheta_r, ddtheta_l, tau_meas_r, tau_meas_l minus a clean plant's."""
    noisy, clean = WmrPlant(p), WmrPlant(WmrParams())
    dev = []
    for k in range(n):
        noisy.step(k * 1e-3, 1e-3, 0.5, 0.5)
        clean.step(k * 1e-3, 1e-3, 0.5, 0.5)
        a, b = noisy.outputs(), clean.outputs()
        dev.append((a.ddtheta_r - b.ddtheta_r, a.ddtheta_l - b.ddtheta_l,
                    a.tau_meas_r - b.tau_meas_r, a.tau_meas_l - b.tau_meas_l))
    return np.array(dev)


@pytest.mark.parametrize("channel", ["accel", "torque"])
def test_each_noise_channel_alone_is_white_with_its_standard_deviation(channel):
    std = 0.4   # below 1: any positive std turns noise on
    p = WmrParams(**{f"noise_{channel}_std": std}, noise_seed=3)
    dev = _noise_deviations(p)
    on = slice(0, 2) if channel == "accel" else slice(2, 4)
    off = slice(2, 4) if channel == "accel" else slice(0, 2)
    assert not dev[:, off].any()
    # tolerances: 4000 samples: the sample std is within 3 % of std, means and the correlation
    # of the two wheels within 0.06 (over 3 standard errors)
    np.testing.assert_allclose(dev[:, on].std(axis=0), std, rtol=0.03)
    assert np.all(np.abs(dev[:, on].mean(axis=0)) < 0.06 * std)
    assert abs(np.corrcoef(dev[:, on].T)[0, 1]) < 0.06


def test_the_four_noise_channels_are_independent():
    p = WmrParams(noise_accel_std=0.4, noise_torque_std=0.3, noise_seed=5)
    dev = _noise_deviations(p)
    np.testing.assert_allclose(dev.std(axis=0), [0.4, 0.4, 0.3, 0.3], rtol=0.03)   # as above
    corr = np.corrcoef(dev.T)
    # tolerance: over 3 standard errors of a correlation estimated from 4000 samples
    assert np.max(np.abs(corr - np.eye(4))) < 0.06
