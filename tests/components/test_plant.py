"""Plant model: constraint consistency, reduced model, energy, closed forms, RK4 order, validation."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wmr_cosim.components.plant import (
    WmrParams, WmrPlant, constraint_matrix, coriolis, full_coriolis, full_mass_matrix,
    kinetic_energy, mass_matrix, null_space, null_space_dot, yaw_inertia,
)

P = WmrParams()
rng = np.random.default_rng(1)


def test_constraint_times_null_space_is_zero_for_random_q():
    for _ in range(200):
        q = rng.uniform(-10, 10, 5)
        assert np.max(np.abs(constraint_matrix(P, q) @ null_space(P, q))) < 1e-14


def test_wheels_roll_without_slipping_and_the_axle_does_not_skid():
    # The plant's own motion, checked against rolling without slip written out here from r, b
    # and d alone: P_o (a distance d behind P_c) moves along the heading only, and each wheel's
    # contact point (P_o -+ b sideways) moves at r * dtheta. This is where the paper's eq. 4
    # typo (c = r / (2h)) or c = r / b would show: the yaw rate would not match the wheels.
    plant = WmrPlant(WmrParams(x0=0.3, y0=-0.2, phi0=0.7))
    for k in range(400):
        plant.step(k * 1e-3, 1e-3, 3.0 + 2.0 * math.sin(7e-3 * k), -1.5)
    o = plant.outputs()
    r, b, d = P.r, P.b, P.d
    heading, lateral = np.array([math.cos(o.phi), math.sin(o.phi)]), np.array([-math.sin(o.phi), math.cos(o.phi)])
    v_po = np.array([o.dx, o.dy]) - d * o.dphi * lateral       # v_Pc = v_Po + dphi x (d heading)
    assert abs(v_po @ lateral) < 1e-12                             # no skid of the axle
    v_right, v_left = v_po @ heading + b * o.dphi, v_po @ heading - b * o.dphi
    assert v_right == pytest.approx(r * o.dtheta_r, rel=1e-12) and v_left == pytest.approx(r * o.dtheta_l, rel=1e-12)
    assert abs(o.dtheta_r - o.dtheta_l) > 1.0 and abs(o.dphi) > 0.1  # it turns: the test sees c


def test_reduced_mass_matrix_is_projection_of_full_model():
    for _ in range(50):
        q = rng.uniform(-10, 10, 5)
        S = null_space(P, q)
        np.testing.assert_allclose(S.T @ full_mass_matrix(P, q) @ S, mass_matrix(P), rtol=0, atol=1e-13)


def test_reduced_coriolis_is_projection_of_full_model():
    for _ in range(50):
        q = rng.uniform(-10, 10, 5)
        u = rng.uniform(-5, 5, 2)
        S = null_space(P, q)
        dq = S @ u
        Sd = null_space_dot(P, q, dq[2])
        V = S.T @ (full_mass_matrix(P, q) @ Sd @ u + full_coriolis(P, q, dq))
        np.testing.assert_allclose(V, coriolis(P, u), rtol=0, atol=1e-12)


def test_mass_matrix_symmetric_positive_definite_and_matches_notes():
    M = mass_matrix(P)
    np.testing.assert_array_equal(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    # model-notes §3: about [[0.3416, 0.0122], [0.0122, 0.3416]] kg m^2
    np.testing.assert_allclose(M, [[0.3416, 0.0122], [0.0122, 0.3416]], atol=5e-5)


def test_payload_increases_inertia():
    M0 = mass_matrix(P)
    M1 = mass_matrix(P, 10.0, 2.0)
    assert np.all(np.linalg.eigvalsh(M1 - M0) > 0)
    assert yaw_inertia(P, 10.0, 2.0) == pytest.approx(yaw_inertia(P) + 2.0 + 10.0 * P.d ** 2)


def run(plant, T, h, tau=(0.0, 0.0), td=(0.0, 0.0)):
    n = int(round(T / h))
    for k in range(n):
        plant.step(k * h, h, tau[0], tau[1], td[0], td[1])
    return plant


def test_kinetic_energy_constant_without_inputs_and_constraint_holds():
    p = WmrParams(dtheta_r0=4.0, dtheta_l0=1.5)
    plant = WmrPlant(p)
    e0 = kinetic_energy(p, [4.0, 1.5])
    h = 1e-3
    worst_e = worst_c = 0.0
    for k in range(10000):
        plant.step(k * h, h, 0.0, 0.0)
        if k % 100 == 0:
            s = plant.state
            e = kinetic_energy(p, s[5:7])
            worst_e = max(worst_e, abs(e - e0) / e0)
            o = plant.outputs()
            dq = np.array([o.dx, o.dy, o.dphi, o.dtheta_r, o.dtheta_l])
            worst_c = max(worst_c, np.max(np.abs(constraint_matrix(p, np.array(s[:5])) @ dq)))
    assert worst_e < 1e-9
    assert worst_c < 1e-12


def test_equal_torques_from_rest_closed_form():
    p = WmrParams()
    tau, td = 2.0, 0.5
    plant = run(WmrPlant(p), 2.0, 1e-3, (tau, tau), (td, td))
    # model-notes §2: (m + 2 I_w / r^2) dv = (tau_r + tau_l - tau_d_r - tau_d_l) / r, omega = 0
    a = 2 * (tau - td) / p.r / (p.m + 2 * p.I_w / p.r ** 2)
    o = plant.outputs()
    assert o.v == pytest.approx(a * 2.0, rel=1e-10)
    assert abs(o.omega) < 1e-14
    assert o.y - p.y0 == pytest.approx(0.5 * a * 4.0, rel=1e-10)  # heading pi/2: moves along +y


def test_opposite_torques_spin_in_place_closed_form():
    # With d = 0 the spin does not couple into v: P_o = P_c stays put. (With d > 0 the
    # centrifugal term m_c d omega^2 pushes P_o forward, as the (v, omega) form shows.)
    p = WmrParams(d=0.0)
    tau = 1.5
    plant = run(WmrPlant(p), 2.0, 1e-3, (tau, -tau))
    I = yaw_inertia(p)
    dom = 2 * p.b * tau / p.r / (I + 2 * p.I_w * p.b ** 2 / p.r ** 2)
    o = plant.outputs()
    assert o.omega == pytest.approx(dom * 2.0, rel=1e-10)
    assert o.phi - p.phi0 == pytest.approx(0.5 * dom * 4.0, rel=1e-10)
    assert abs(o.x - p.x0) < 1e-12 and abs(o.y - p.y0) < 1e-12 and abs(o.v) < 1e-12


def test_opposite_torques_with_offset_push_forward():
    p = WmrParams()
    plant = run(WmrPlant(p), 1.0, 1e-3, (1.5, -1.5))
    o = plant.outputs()
    # (m + 2 I_w / r^2) dv = m_c d omega^2 > 0
    assert o.v > 0


def _final_state(h, substeps=1):
    p = WmrParams(substeps=substeps, dtheta_r0=3.0, dtheta_l0=1.0)
    plant = WmrPlant(p)
    T = 2.0
    n = int(round(T / h))
    for k in range(n):
        t = k * h
        plant.step(t, h, 0.0, 0.0)
    return np.array(plant.state)


def test_rk4_fourth_order():
    ref = _final_state(0.1, substeps=64)
    e1 = np.max(np.abs(_final_state(0.1) - ref))
    e2 = np.max(np.abs(_final_state(0.05) - ref))
    assert 13.0 < e1 / e2 < 19.0


def test_substeps_equal_smaller_steps():
    a = WmrPlant(WmrParams(substeps=4, dtheta_r0=2.0))
    b = WmrPlant(WmrParams(substeps=1, dtheta_r0=2.0))
    a.step(0.0, 0.04, 1.0, 0.5)
    for k in range(4):
        b.step(k * 0.01, 0.01, 1.0, 0.5)
    np.testing.assert_allclose(a.state, b.state, rtol=0, atol=1e-14)


def test_payload_switches_at_its_time():
    p = WmrParams(payload_mass=20.0, payload_inertia=5.0, payload_time=0.5)
    plant = WmrPlant(p)
    h = 1e-3
    for k in range(1000):
        plant.step(k * h, h, 1.0, 1.0)
    a0 = 2 * 1.0 / p.r / (p.m + 2 * p.I_w / p.r ** 2)
    a1 = 2 * 1.0 / p.r / (p.m + 20.0 + 2 * p.I_w / p.r ** 2)
    assert plant.outputs().v == pytest.approx(0.5 * a0 + 0.5 * a1, rel=1e-9)


def test_viscous_friction_decays_speed():
    p = WmrParams(friction_viscous=0.2, dtheta_r0=2.0, dtheta_l0=2.0)
    plant = run(WmrPlant(p), 1.0, 1e-3)
    # Equal wheels: J_eff = M11 + M12, dw = -f/J_eff w.
    J = mass_matrix(p).sum(axis=1)[0]
    assert plant.outputs().dtheta_r == pytest.approx(2.0 * math.exp(-0.2 / J), rel=1e-9)


def test_coulomb_friction_opposes_motion():
    p = WmrParams(friction_coulomb=0.3, dtheta_r0=2.0, dtheta_l0=2.0)
    plant = run(WmrPlant(p), 0.5, 1e-3)
    o = plant.outputs()
    assert o.dtheta_r < 2.0 and o.ddtheta_r < 0


def test_sensor_outputs_without_noise_are_exact():
    plant = WmrPlant(WmrParams(dtheta_r0=1.0, dtheta_l0=0.5))
    plant.step(0.0, 1e-3, 0.7, -0.2, 0.1, 0.3)
    o = plant.outputs()
    assert (o.tau_meas_r, o.tau_meas_l) == (0.7, -0.2)
    u = np.array([o.dtheta_r, o.dtheta_l])
    acc = np.linalg.solve(mass_matrix(plant.params), np.array([0.6, -0.5]) - coriolis(plant.params, u))
    np.testing.assert_allclose([o.ddtheta_r, o.ddtheta_l], acc, rtol=1e-12)


@pytest.mark.parametrize("payload", [False, True])
def test_integrator_acceleration_is_mass_matrix_and_coriolis(payload):
    # The integrator's own derivative (not the sensor's) against mass_matrix() and coriolis(), the
    # functions the projection tests check: one step of h = 1e-7 gives (w1 - w0) / h = a + O(h a')
    # plus rounding ~1e-8 rad/s^2: 5e-9 relative observed, 1e-6 allowed. A doubled V_bar shifts a
    # by 7-9 % here.
    p = WmrParams(dtheta_r0=6.0, dtheta_l0=1.0, payload_mass=15.0 if payload else 0.0,
                  payload_inertia=4.0 if payload else 0.0, payload_time=0.5)
    t = 1.0 if payload else 0.0
    plant = WmrPlant(p)
    h = 1e-7
    plant.step(t, h, 1.2, -0.4, 0.1, 0.2)
    a = (np.array(plant.state[5:7]) - [6.0, 1.0]) / h
    extra = (15.0, 4.0) if payload else (0.0, 0.0)
    want = np.linalg.solve(mass_matrix(p, *extra), np.array([1.1, -0.6]) - coriolis(p, [6.0, 1.0], extra[0]))
    np.testing.assert_allclose(a, want, rtol=1e-6)


def test_noise_is_seeded_and_restorable():
    p = WmrParams(noise_accel_std=0.5, noise_torque_std=0.1, noise_seed=7)
    a, b = WmrPlant(p), WmrPlant(p)
    outs_a = []
    for k in range(20):
        a.step(k * 1e-3, 1e-3, 1.0, 1.0)
        outs_a.append(a.outputs())
        b.step(k * 1e-3, 1e-3, 1.0, 1.0)
        assert b.outputs() == outs_a[-1]
    assert np.std([o.ddtheta_r for o in outs_a]) > 0.1
    saved = a.get_state()
    later = []
    for k in range(20, 30):
        a.step(k * 1e-3, 1e-3, 1.0, 1.0)
        later.append(a.outputs())
    a.set_state(saved)
    for k in range(20, 30):
        a.step(k * 1e-3, 1e-3, 1.0, 1.0)
        assert a.outputs() == later[k - 20]


def test_reset_restores_initial_conditions():
    plant = WmrPlant(WmrParams(noise_accel_std=1.0))
    first = []
    for k in range(5):
        plant.step(k * 1e-3, 1e-3, 1.0, 0.0)
        first.append(plant.outputs())
    plant.reset()
    for k in range(5):
        plant.step(k * 1e-3, 1e-3, 1.0, 0.0)
        assert plant.outputs() == first[k]


@pytest.mark.parametrize("name,value", [
    ("m", -1.0), ("m_c", 0.0), ("b", 0.0), ("b", -0.5), ("r", 0.0), ("r", float("nan")),
    ("substeps", 0), ("I_w", -0.1), ("d", -0.01), ("noise_accel_std", -1.0), ("x0", float("inf")),
])
def test_bad_parameters_raise_naming_the_parameter(name, value):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        WmrParams(**{name: value})


def test_total_mass_below_platform_mass_is_rejected():
    with pytest.raises(ValueError, match=r"\bm\b"):
        WmrParams(m=20.0, m_c=30.0)


def test_bad_inputs_raise_naming_the_input():
    plant = WmrPlant()
    with pytest.raises(ValueError, match="tau_l"):
        plant.step(0.0, 1e-3, 0.0, float("nan"))
    with pytest.raises(ValueError, match="step size"):
        plant.step(0.0, 0.0, 0.0, 0.0)


finite = st.floats(-50, 50, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(tr=finite, tl=finite, dr=finite, dl=finite, wr=st.floats(-20, 20), wl=st.floats(-20, 20),
       phi=st.floats(-10, 10), h=st.floats(1e-4, 1e-2))
def test_property_step_is_finite_and_keeps_constraint(tr, tl, dr, dl, wr, wl, phi, h):
    p = WmrParams(phi0=phi, dtheta_r0=wr, dtheta_l0=wl)
    plant = WmrPlant(p)
    for k in range(5):
        plant.step(k * h, h, tr, tl, dr, dl)
    o = plant.outputs()
    assert all(math.isfinite(v) for v in o)
    dq = np.array([o.dx, o.dy, o.dphi, o.dtheta_r, o.dtheta_l])
    A = constraint_matrix(p, np.array(plant.state[:5]))
    assert np.max(np.abs(A @ dq)) <= 1e-12 * max(1.0, np.max(np.abs(dq)))


def test_accel_delay_shifts_the_reading_by_whole_steps():
    base, late = WmrPlant(WmrParams()), WmrPlant(WmrParams(accel_delay_steps=3))
    ideal = []
    for k in range(10):
        tau = 0.5 * k
        base.step(k * 1e-3, 1e-3, tau, -tau)
        late.step(k * 1e-3, 1e-3, tau, -tau)
        ideal.append((base.outputs().ddtheta_r, base.outputs().ddtheta_l))
        o = late.outputs()
        want = ideal[k - 3] if k >= 3 else (0.0, 0.0)
        assert (o.ddtheta_r, o.ddtheta_l) == (pytest.approx(want[0], abs=1e-12), pytest.approx(want[1], abs=1e-12))
        assert o.x == base.outputs().x  # only the reading is late, not the motion


def test_accel_delay_state_restores():
    plant = WmrPlant(WmrParams(accel_delay_steps=2))
    for k in range(5):
        plant.step(k * 1e-3, 1e-3, 1.0 + k, 0.0)
    saved = plant.get_state()
    later = []
    for k in range(5, 9):
        plant.step(k * 1e-3, 1e-3, 1.0 + k, 0.0)
        later.append(plant.outputs())
    plant.set_state(saved)
    for k in range(5, 9):
        plant.step(k * 1e-3, 1e-3, 1.0 + k, 0.0)
        assert plant.outputs() == later[k - 5]


def test_delayed_reading_is_primed_with_the_loaded_dynamics_when_the_payload_is_there_from_the_start():
    # The reading before any step is the same, delayed or not: with the payload carried from
    # t = 0, both come from the loaded M_bar (primed before with the unloaded one; mutation testing).
    kw = dict(payload_mass=20.0, payload_inertia=5.0, payload_time=0.0, dtheta_r0=4.0, dtheta_l0=1.0)
    now, late = WmrPlant(WmrParams(**kw)), WmrPlant(WmrParams(**kw, accel_delay_steps=2))
    unloaded = WmrPlant(WmrParams(dtheta_r0=4.0, dtheta_l0=1.0))
    assert late.outputs().ddtheta_r == now.outputs().ddtheta_r != unloaded.outputs().ddtheta_r
    assert late.outputs().ddtheta_l == now.outputs().ddtheta_l != unloaded.outputs().ddtheta_l
