"""WmrPlant's integrator against an independent constrained 5-DOF model (issue 18).

The reference is derived here from the bodies, not from ``wmr_cosim.components``: the kinetic
energy of the platform (mass m_c at P_c, a distance d ahead of the axle midpoint P_o, yaw
inertia I_c about P_c) and of the two wheels (mass m_w at P_o -/+ b across the heading, spin
inertia I_w, inertia about a diameter I_m) in q = (x, y, phi, theta_r, theta_l) gives M(q) and
V(q, dq) by sympy; the constraints (no lateral slip at P_o, each wheel rolling without slip)
give A(q). The motion is the index-1 DAE

    M qdd + V = Q + A^T lambda,    A qdd + (dA/dt) dq = 0

solved for (qdd, lambda) at each evaluation and integrated by scipy's DOP853 at rtol 1e-12 over
the zero-order-hold segments of a torque sequence. None of S(q), M_bar, V_bar or c = r / (2 b)
enters the reference: the reduction is what is being tested. WmrPlant.step is run on the same
sequence at h = 1 ms from the same initial state, and the states, velocities and sensor
readings are compared.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from wmr_cosim.components import plant as plant_module
from wmr_cosim.components.plant import WmrParams, WmrPlant

H = 1e-3

# Zero-order-hold inputs (start time [s], tau_r, tau_l, tau_d_r, tau_d_l) [N m]: accelerate,
# turn left hard (dphi up to about +1 rad/s), turn right (dphi down to about -1.3 rad/s), with
# disturbance torques on both wheels in some segments. Segment starts are whole steps.
SEGMENTS = [
    (0.0, 4.0, 0.0, 0.0, 0.0),
    (0.7, 1.5, 1.2, 0.3, 0.1),
    (1.0, -2.5, 4.5, 0.0, 0.4),
    (2.0, 2.0, 1.0, 0.2, 0.2),
    (2.4, 3.5, -1.5, 0.5, 0.0),
]
STOP = 3.0

# Tolerances. RK4's global error at h = 1 ms on these runs is below 3e-13 (m, rad, rad/s),
# measured against the same plant at 32 substeps; the reference at rtol = atol = 1e-12 carries
# about 1e-12 relative on the wheel angles (up to 40 rad): the observed differences are 6e-11
# (states) and 1.4e-11 rad/s^2 (readings), the reference's. 1e-9 leaves a factor 15 over them;
# a doubled Coriolis term in the integrator moves the states by 0.5 and the readings by 0.5 rad/s^2.
TOL_STATE = 1e-9        # m, rad, rad/s
TOL_ACCEL = 1e-9        # rad/s^2

CASES = {
    "frictionless": dict(),
    "payload+friction": dict(payload_mass=12.0, payload_inertia=3.0, payload_time=1.5,
                             friction_viscous=0.05, friction_coulomb=0.5),
}


def _derive():
    """Symbolic M(q), V(q, dq), A(q) and (dA/dt) dq from the bodies' kinetic energy; numeric
    functions of (q, dq, params)."""
    q = sp.symbols("x y phi theta_r theta_l")
    dq = sp.symbols("dx dy dphi dtheta_r dtheta_l")
    m_c, I_c, m_w, I_w, I_m, d, b, r = sp.symbols("m_c I_c m_w I_w I_m d b r", positive=True)
    x, y, phi, th_r, th_l = q
    Q, DQ = sp.Matrix(q), sp.Matrix(dq)
    e = sp.Matrix([sp.cos(phi), sp.sin(phi)])       # heading
    n = sp.Matrix([-sp.sin(phi), sp.cos(phi)])      # to the robot's left
    P_c = sp.Matrix([x, y])
    P_o = P_c - d * e
    W_r, W_l = P_o - b * n, P_o + b * n             # right wheel on the right

    def vel(P):
        return P.jacobian(Q) * DQ

    dphi = dq[2]
    T = (sp.Rational(1, 2) * m_c * vel(P_c).dot(vel(P_c)) + sp.Rational(1, 2) * I_c * dphi ** 2
         + sp.Rational(1, 2) * m_w * (vel(W_r).dot(vel(W_r)) + vel(W_l).dot(vel(W_l)))
         + I_m * dphi ** 2                          # both wheels yaw with the platform
         + sp.Rational(1, 2) * I_w * (dq[3] ** 2 + dq[4] ** 2))
    T = sp.expand(T)
    M = sp.hessian(T, dq)
    # Lagrange: d/dt dT/ddq - dT/dq = M qdd + (dM/dt) dq - dT/dq
    V = (M * DQ).jacobian(Q) * DQ - sp.Matrix([sp.diff(T, s) for s in q])
    # Constraint velocities: lateral speed of P_o, and each wheel centre's speed along the
    # heading minus r theta_dot (a positive wheel speed drives forward).
    C = sp.Matrix([n.dot(vel(P_o)), e.dot(vel(W_r)) - r * dq[3], e.dot(vel(W_l)) - r * dq[4]])
    A = C.jacobian(DQ)
    Adq = (A * DQ).jacobian(Q) * DQ
    args = (q, dq, (m_c, I_c, m_w, I_w, I_m, d, b, r))
    return {k: sp.lambdify(args, sp.simplify(v), "numpy") for k, v in dict(M=M, V=V, A=A, Adq=Adq).items()}


@pytest.fixture(scope="module")
def model():
    return _derive()


def _body_params(p: WmrParams, payload: bool):
    m_w = 0.5 * (p.m - p.m_c)
    m_c = p.m_c + (p.payload_mass if payload else 0.0)
    I_c = p.I_c + (p.payload_inertia if payload else 0.0)
    return (m_c, I_c, m_w, p.I_w, p.I_m, p.d, p.b, p.r)


def _qdd(model, z, body, p, inputs):
    """(qdd, A dq) of the DAE at state z = (q, dq) under held inputs."""
    q, dq = z[:5], z[5:]
    M = np.array(model["M"](q, dq, body), dtype=float)
    V = np.array(model["V"](q, dq, body), dtype=float).ravel()
    A = np.array(model["A"](q, dq, body), dtype=float)
    Adq = np.array(model["Adq"](q, dq, body), dtype=float).ravel()
    tau_r, tau_l, td_r, td_l = inputs
    # Wheel friction as WmrParams documents it: viscous + tanh-smoothed Coulomb.
    fric = [p.friction_viscous * w + p.friction_coulomb * math.tanh(w / p.friction_eps) for w in dq[3:]]
    Qf = np.array([0.0, 0.0, 0.0, tau_r - td_r - fric[0], tau_l - td_l - fric[1]])
    K = np.zeros((8, 8))
    K[:5, :5], K[:5, 5:], K[5:, :5] = M, A.T, A
    sol = np.linalg.solve(K, np.concatenate([Qf - V, -Adq]))
    return sol[:5], A @ dq


def _schedule(p: WmrParams):
    """Per step k: (inputs, payload carried). Steps are k * H as the plant is given them."""
    n = int(round(STOP / H))
    starts = [int(round(s[0] / H)) for s in SEGMENTS]
    rows = []
    for k in range(n):
        seg = max(i for i, s in enumerate(starts) if s <= k)
        carried = (p.payload_mass > 0.0 or p.payload_inertia > 0.0) and k * H >= p.payload_time
        rows.append((SEGMENTS[seg][1:], carried))
    return rows


def _reference(model, p: WmrParams):
    """The reference's (q, dq) at every step end, shape (n, 10), and its sensor readings
    (qdd_theta at each step end under the inputs just held, with the payload as carried then)."""
    rows = _schedule(p)
    n = len(rows)
    # Initial velocities from the wheel speeds through the constraints (3 equations in dx, dy, dphi).
    q0 = np.array([p.x0, p.y0, p.phi0, 0.0, 0.0])
    w0 = np.array([p.dtheta_r0, p.dtheta_l0])
    A0 = np.array(model["A"](q0, np.zeros(5), _body_params(p, False)), dtype=float)
    z = np.concatenate([q0, np.linalg.solve(A0[:, :3], -A0[:, 3:] @ w0), w0])
    states = np.zeros((n, 10))
    accels = np.zeros((n, 2))
    worst_constraint = 0.0
    k = 0
    while k < n:
        inputs, carried = rows[k]
        j = k
        while j < n and rows[j] == rows[k]:
            j += 1
        body = _body_params(p, carried)
        sol = solve_ivp(lambda t, s: np.concatenate([s[5:], _qdd(model, s, body, p, inputs)[0]]),
                        (k * H, j * H), z, method="DOP853", rtol=1e-12, atol=1e-12,
                        t_eval=[i * H for i in range(k + 1, j + 1)])
        assert sol.success, sol.message
        states[k:j] = sol.y.T
        z = sol.y[:, -1]
        for i in range(k, j):
            # The plant reads at t_{i+1} with the payload as carried at t_{i+1}.
            body_next = _body_params(p, rows[i + 1][1] if i + 1 < n else carried)
            qdd, res = _qdd(model, states[i], body_next, p, inputs)
            accels[i] = qdd[3:]
            worst_constraint = max(worst_constraint, float(np.max(np.abs(res))))
        k = j
    return states, accels, worst_constraint


def _plant_run(p: WmrParams, plant: WmrPlant | None = None):
    plant = plant or WmrPlant(p)
    rows = _schedule(p)
    states, vels, accels = np.zeros((len(rows), 7)), np.zeros((len(rows), 3)), np.zeros((len(rows), 2))
    for k, (inputs, _) in enumerate(rows):
        plant.step(k * H, H, *inputs)
        o = plant.outputs()
        states[k] = plant.state
        vels[k] = (o.dx, o.dy, o.dphi)
        accels[k] = (o.ddtheta_r, o.ddtheta_l)
    return states, vels, accels


def _errors(ref, run):
    states, accels, _ = ref
    p_states, p_vels, p_accels = run
    ref_states = np.concatenate([states[:, :5], states[:, 8:10]], axis=1)   # q, dtheta_r, dtheta_l
    return (float(np.max(np.abs(p_states - ref_states))), float(np.max(np.abs(p_vels - states[:, 5:8]))),
            float(np.max(np.abs(p_accels - accels))))


def _params(case):
    # Moving at the start (0.45 m/s, 0.2 rad/s) so the Coriolis term acts from the first step.
    return WmrParams(dtheta_r0=4.0, dtheta_l0=2.0, **CASES[case])


@pytest.fixture(scope="module")
def references(model):
    return {case: _reference(model, _params(case)) for case in CASES}


def test_the_sequence_turns_both_ways_and_keeps_the_reference_on_its_constraints(references):
    for case, (states, _, worst_constraint) in references.items():
        dphi = states[:, 7]
        assert dphi.max() > 0.8 and dphi.min() < -0.8, case
        assert worst_constraint < 1e-10, case   # A dq = 0 held by the DAE without stabilisation


@pytest.mark.parametrize("case", list(CASES))
def test_integrator_matches_the_independent_model(references, case):
    e_state, e_vel, e_acc = _errors(references[case], _plant_run(_params(case)))
    assert e_state < TOL_STATE
    assert e_vel < TOL_STATE        # dx, dy, dphi outputs against the reference's dq
    assert e_acc < TOL_ACCEL        # the ddtheta sensor readings


@pytest.mark.parametrize("case", list(CASES))
def test_a_doubled_coriolis_term_in_the_integrator_is_caught(references, case, monkeypatch):
    # The bug of issue 18: V_bar doubled in the integrator only. coriolis_gain doubled while the
    # plant is built (its closure constants come from it), restored before coriolis() is used.
    # Were the integrator to keep its own copy of the gain again, this test would fail too.
    p = _params(case)
    u = np.array([4.0, 2.0])
    V_before, gain = plant_module.coriolis(p, u), plant_module.coriolis_gain
    with monkeypatch.context() as m:
        m.setattr(plant_module, "coriolis_gain", lambda p_, extra_mass=0.0: 2.0 * gain(p_, extra_mass))
        bad = WmrPlant(p)
    np.testing.assert_array_equal(plant_module.coriolis(p, u), V_before)   # only the integrator is wrong
    e_state, e_vel, e_acc = _errors(references[case], _plant_run(p, bad))
    # Far outside the tolerance, not just across it: the comparison sees this bug at any
    # tolerance an RK4 budget could justify.
    assert e_state > 1e6 * TOL_STATE
    assert e_acc > 1e6 * TOL_ACCEL
