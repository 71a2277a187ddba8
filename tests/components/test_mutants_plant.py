"""Plant: the behaviour mutation testing found unchecked (docs/mutation.md).

Public interface only (params, model functions, step/outputs/get_state/set_state), so that a
rework of the integrator's internals does not touch these tests.
"""
import dataclasses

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
