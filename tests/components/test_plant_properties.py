"""Every plant output agrees with the plant's own parameters, for parameters drawn from their
valid (FMI) ranges: rolling without slip, the kinematics of P_c and the reduced dynamics of
eq. (11), each written out here from r, b, d and the masses alone (not from plant.py's helpers).

The default-parameter tests cannot see a formula that uses a default instead of the parameter
(``v`` from the default radius 0.15 instead of ``params.r``): here r, b, d, the masses and the
inertias all vary.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wmr_cosim.components.plant import WmrParams, WmrPlant

H = 1e-3


def _positive(low: float, high: float):
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


@st.composite
def plant_params(draw) -> WmrParams:
    """Parameters inside WmrParams' declared ranges (the FMU's min/max), none at its default."""
    m_c = draw(_positive(1.0, 200.0))
    return WmrParams(
        r=draw(_positive(0.02, 0.6)), b=draw(_positive(0.05, 2.0)), d=draw(_positive(0.0, 0.5)),
        m_c=m_c, m=m_c + 2.0 * draw(_positive(0.0, 10.0)),
        I_c=draw(_positive(0.05, 80.0)), I_w=draw(_positive(1e-4, 0.1)), I_m=draw(_positive(0.0, 0.05)),
        x0=draw(_positive(-5.0, 5.0)), y0=draw(_positive(-5.0, 5.0)), phi0=draw(_positive(-math.pi, math.pi)),
        dtheta_r0=draw(_positive(-5.0, 5.0)), dtheta_l0=draw(_positive(-5.0, 5.0)),
        friction_viscous=draw(st.sampled_from([0.0, 0.05, 0.3])))


torques = st.lists(st.tuples(_positive(-20.0, 20.0), _positive(-20.0, 20.0),
                             _positive(-5.0, 5.0), _positive(-5.0, 5.0)), min_size=3, max_size=12)


def _mass_matrix(p: WmrParams) -> np.ndarray:
    """M_bar of eq. (11) (module docstring of plant.py), from the parameters."""
    c = p.r / (2.0 * p.b)
    m_w = 0.5 * (p.m - p.m_c)
    inertia = p.I_c + p.m_c * p.d ** 2 + 2.0 * m_w * p.b ** 2 + 2.0 * p.I_m
    diag = c ** 2 * (p.m * p.b ** 2 + inertia) + p.I_w
    off = c ** 2 * (p.m * p.b ** 2 - inertia)
    return np.array([[diag, off], [off, diag]])


def _check_kinematics(p: WmrParams, o) -> None:
    r, b, d = p.r, p.b, p.d
    wheel_speed = max(1.0, abs(o.dtheta_r), abs(o.dtheta_l))
    tol = 1e-12 * wheel_speed * max(r, 1.0) * max(1.0, r / b)
    assert o.v == pytest.approx(0.5 * r * (o.dtheta_r + o.dtheta_l), abs=tol)
    assert o.omega == pytest.approx(r / (2.0 * b) * (o.dtheta_r - o.dtheta_l), abs=tol)
    assert o.dphi == pytest.approx(o.omega, abs=tol)
    heading = np.array([math.cos(o.phi), math.sin(o.phi)])
    lateral = np.array([-math.sin(o.phi), math.cos(o.phi)])
    v_po = np.array([o.dx, o.dy]) - d * o.dphi * lateral          # P_o is d behind P_c
    assert abs(v_po @ lateral) <= tol * (1.0 + d)                  # the axle does not skid
    assert v_po @ heading + b * o.dphi == pytest.approx(r * o.dtheta_r, abs=tol * (1 + b))
    assert v_po @ heading - b * o.dphi == pytest.approx(r * o.dtheta_l, abs=tol * (1 + b))


def _check_dynamics(p: WmrParams, o, tau) -> None:
    """The acceleration reading solves eq. (11) under the inputs held in the last step, and the
    torque reading is the motor torque (no noise)."""
    tau_r, tau_l, td_r, td_l = tau
    kv = p.r ** 2 / (2.0 * p.b) * p.m_c * p.d * o.dphi
    coriolis = kv * np.array([o.dtheta_l, -o.dtheta_r])
    friction = p.friction_viscous * np.array([o.dtheta_r, o.dtheta_l])
    lhs = _mass_matrix(p) @ np.array([o.ddtheta_r, o.ddtheta_l]) + coriolis + friction
    rhs = np.array([tau_r - td_r, tau_l - td_l])
    scale = 1.0 + np.abs(rhs).max() + np.abs(coriolis).max() + np.abs(friction).max()
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-9 * scale)
    assert (o.tau_meas_r, o.tau_meas_l) == (tau_r, tau_l)


@settings(max_examples=40, deadline=None)
@given(p=plant_params(), seq=torques)
def test_every_output_follows_the_plants_own_parameters(p, seq):
    plant = WmrPlant(p)
    _check_kinematics(p, plant.outputs())
    for k, tau in enumerate(seq):
        plant.step(k * H, H, *tau)
        o = plant.outputs()
        _check_kinematics(p, o)
        _check_dynamics(p, o, tau)


@settings(max_examples=25, deadline=None)
@given(p=plant_params(), seq=torques)
def test_the_pose_and_wheel_angles_integrate_the_speeds_the_plant_reports(p, seq):
    # Rolling without slip over a step, not only at an instant: the change of pose and wheel
    # angles is the integral of the reported speeds (Simpson's rule with the mid-step speeds
    # from a half-step twin; RK4's own error is far below the tolerance at h = 1 ms).
    plant = WmrPlant(p)
    for k, tau in enumerate(seq):
        before = plant.outputs()
        twin = WmrPlant(p)
        twin.set_state(plant.get_state())
        twin.step(k * H, H / 2, *tau)
        mid = twin.outputs()
        plant.step(k * H, H, *tau)
        after = plant.outputs()
        for pos, speed in (("x", "dx"), ("y", "dy"), ("phi", "dphi"), ("theta_r", "dtheta_r"),
                           ("theta_l", "dtheta_l")):
            rates = (getattr(before, speed), getattr(mid, speed), getattr(after, speed))
            integral = H / 6.0 * (rates[0] + 4.0 * rates[1] + rates[2])
            change = getattr(after, pos) - getattr(before, pos)
            assert change == pytest.approx(integral, abs=1e-9 * (1.0 + max(map(abs, rates)))), (pos, k)
