"""The differential-drive WMR plant: reduced Lagrangian dynamics and a fixed-step integrator.

Model (``shared/design/model-notes.md`` §1-3). Generalised coordinates
q = (x, y, phi, theta_r, theta_l) with (x, y) the point P_c a distance d ahead of the axle
midpoint P_o; controlled velocities u = (dtheta_r, dtheta_l). The reduced dynamics are eq. (11)
with E_bar = I:

    M_bar du + V_bar(u) + F(u) + tau_d = tau

with c = r / (2 b) (the paper's eq. 4 prints r / (2h): a typo, see the notes) and

    M_bar = [[c^2 (m b^2 + I) + I_w,  c^2 (m b^2 - I)],
             [c^2 (m b^2 - I),        c^2 (m b^2 + I) + I_w]]
    I     = I_c + m_c d^2 + 2 m_w b^2 + 2 I_m        (yaw inertia about P_o)
    V_bar = (r^2 / (2 b)) m_c d dphi [dtheta_l, -dtheta_r]

Disturbance torques tau_d oppose the motor torque (eq. 11). F is wheel friction (viscous +
Coulomb, smoothed with tanh so the fixed-step integrator stays deterministic and smooth).

The printed M(q) of eq. (8) uses P_o as reference point while A(q), S(q) use P_c. Here the
5-DOF M(q) and V(q, dq) are derived for P_c (platform centre of mass at P_c), so that
S^T M S and S^T (M dS u + V) give exactly the reduced model above.

A payload (extra mass at P_c and extra yaw inertia about P_c) can be added from a given time:
the plant parameters change stepwise there. Measurement noise on the wheel-acceleration and
applied-torque readings is seeded and drawn once per communication step, so outputs are a
pure function of the saved state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import numpy as np

from .parameters import Params, param


@dataclass(frozen=True)
class WmrParams(Params):
    """Physical and numerical parameters of the WMR plant (SI units)."""

    r: float = param(0.15, "m", "wheel radius", gt=0.0)
    b: float = param(0.75, "m", "half of the track width (wheel to axle midpoint P_o)", gt=0.0)
    d: float = param(0.03, "m", "distance from the axle midpoint P_o ahead to the reference point P_c", ge=0.0)
    m: float = param(31.0, "kg", "total mass m = m_c + 2 m_w", gt=0.0)
    m_c: float = param(30.0, "kg", "platform mass (centre of mass at P_c)", gt=0.0)
    I_c: float = param(15.625, "kg.m2", "platform yaw inertia about P_c (not given in the paper; Sarkar, Yun & Kumar 1994)", gt=0.0)
    I_w: float = param(0.005, "kg.m2", "wheel + rotor inertia about the wheel axis (not given in the paper)", gt=0.0)
    I_m: float = param(0.0025, "kg.m2", "wheel + rotor inertia about a wheel diameter (not given in the paper)", ge=0.0)
    x0: float = param(1.0, "m", "initial x of P_c")
    y0: float = param(0.0, "m", "initial y of P_c")
    phi0: float = param(math.pi / 2, "rad", "initial heading")
    dtheta_r0: float = param(0.0, "rad/s", "initial right wheel speed")
    dtheta_l0: float = param(0.0, "rad/s", "initial left wheel speed")
    substeps: int = param(1, "", "RK4 substeps per communication step", ge=1)
    payload_mass: float = param(0.0, "kg", "payload mass added at P_c from payload_time on", ge=0.0)
    payload_inertia: float = param(0.0, "kg.m2", "payload yaw inertia about P_c added from payload_time on", ge=0.0)
    payload_time: float = param(0.0, "s", "time from which the payload is carried", ge=0.0)
    friction_viscous: float = param(0.0, "N.m.s/rad", "viscous wheel friction coefficient", ge=0.0)
    friction_coulomb: float = param(0.0, "N.m", "Coulomb wheel friction torque", ge=0.0)
    friction_eps: float = param(0.05, "rad/s", "wheel speed scale of the tanh-smoothed Coulomb friction", gt=0.0)
    noise_accel_std: float = param(0.0, "rad/s2", "standard deviation of the wheel-acceleration measurement noise", ge=0.0)
    noise_torque_std: float = param(0.0, "N.m", "standard deviation of the applied-torque measurement noise", ge=0.0)
    noise_seed: int = param(0, "", "seed of the measurement noise generator", ge=0)
    accel_delay_steps: int = param(0, "", "delay of the wheel-acceleration reading in communication steps (sensor latency)", ge=0)

    def _validate(self) -> None:
        if self.m < self.m_c:
            raise ValueError(f"WmrParams.m: total mass {self.m} kg must be >= platform mass m_c = {self.m_c} kg")

    @property
    def c(self) -> float:
        return self.r / (2.0 * self.b)

    @property
    def m_w(self) -> float:
        return 0.5 * (self.m - self.m_c)


PLANT_INPUTS = ("tau_r", "tau_l", "tau_d_r", "tau_d_l")
STATE_NAMES = ("x", "y", "phi", "theta_r", "theta_l", "dtheta_r", "dtheta_l")


class PlantOutputs(NamedTuple):
    """Plant outputs: pose and velocities of P_c, wheel states and sensor readings (SI units)."""

    x: float
    y: float
    phi: float
    dx: float
    dy: float
    dphi: float
    v: float
    omega: float
    theta_r: float
    theta_l: float
    dtheta_r: float
    dtheta_l: float
    ddtheta_r: float
    ddtheta_l: float
    tau_meas_r: float
    tau_meas_l: float


PLANT_OUTPUTS = PlantOutputs._fields

OUTPUT_UNITS = {
    "x": "m", "y": "m", "phi": "rad", "dx": "m/s", "dy": "m/s", "dphi": "rad/s", "v": "m/s",
    "omega": "rad/s", "theta_r": "rad", "theta_l": "rad", "dtheta_r": "rad/s", "dtheta_l": "rad/s",
    "ddtheta_r": "rad/s2", "ddtheta_l": "rad/s2", "tau_meas_r": "N.m", "tau_meas_l": "N.m",
}


# ---------------------------------------------------------------------------------------------
# Model matrices
# ---------------------------------------------------------------------------------------------

def yaw_inertia(p: WmrParams, extra_mass: float = 0.0, extra_inertia: float = 0.0) -> float:
    """Total yaw inertia I about P_o (kg m^2), optionally with a payload at P_c."""
    m_c = p.m_c + extra_mass
    return p.I_c + extra_inertia + m_c * p.d ** 2 + 2.0 * p.m_w * p.b ** 2 + 2.0 * p.I_m


def mass_matrix(p: WmrParams, extra_mass: float = 0.0, extra_inertia: float = 0.0) -> np.ndarray:
    """Reduced inertia matrix M_bar (2x2, kg m^2) in wheel coordinates."""
    c = p.c
    m = p.m + extra_mass
    I = yaw_inertia(p, extra_mass, extra_inertia)
    a = c * c * (m * p.b ** 2 + I) + p.I_w
    o = c * c * (m * p.b ** 2 - I)
    return np.array([[a, o], [o, a]])


def coriolis_gain(p: WmrParams, extra_mass: float = 0.0) -> float:
    """The gain k of V_bar = k dphi [dtheta_l, -dtheta_r]: k = (r^2 / (2 b)) d (m_c + extra_mass)
    (kg m^2), with a payload at P_c. The one source of V_bar: :func:`coriolis` and the
    integrator's constants (:class:`WmrPlant`) both take it from here."""
    return p.r ** 2 / (2.0 * p.b) * p.d * (p.m_c + extra_mass)


def coriolis(p: WmrParams, u: np.ndarray, extra_mass: float = 0.0) -> np.ndarray:
    """Reduced centripetal/Coriolis vector V_bar(u) (N m)."""
    wr, wl = float(u[0]), float(u[1])
    k = coriolis_gain(p, extra_mass) * (p.c * (wr - wl))
    return np.array([k * wl, -k * wr])


def constraint_matrix(p: WmrParams, q: np.ndarray) -> np.ndarray:
    """A(q) of eq. (2): A(q) dq = 0 (3x5)."""
    s, co = math.sin(q[2]), math.cos(q[2])
    return np.array([
        [-s, co, -p.d, 0.0, 0.0],
        [-co, -s, -p.b, p.r, 0.0],
        [-co, -s, p.b, 0.0, p.r],
    ])


def null_space(p: WmrParams, q: np.ndarray) -> np.ndarray:
    """S(q) of eq. (3) with c = r / (2 b): dq = S(q) u (5x2)."""
    c, b, d = p.c, p.b, p.d
    s, co = math.sin(q[2]), math.cos(q[2])
    return np.array([
        [c * (b * co - d * s), c * (b * co + d * s)],
        [c * (b * s + d * co), c * (b * s - d * co)],
        [c, -c],
        [1.0, 0.0],
        [0.0, 1.0],
    ])


def null_space_dot(p: WmrParams, q: np.ndarray, dphi: float) -> np.ndarray:
    """dS/dt along the motion (5x2)."""
    c, b, d = p.c, p.b, p.d
    s, co = math.sin(q[2]), math.cos(q[2])
    return dphi * np.array([
        [c * (-b * s - d * co), c * (-b * s + d * co)],
        [c * (b * co - d * s), c * (b * co + d * s)],
        [0.0, 0.0],
        [0.0, 0.0],
        [0.0, 0.0],
    ])


def full_mass_matrix(p: WmrParams, q: np.ndarray) -> np.ndarray:
    """5-DOF M(q) of eq. (8), derived for reference point P_c (see module docstring)."""
    s, co = math.sin(q[2]), math.cos(q[2])
    mw = p.m_w
    I_pc = p.I_c + 2.0 * mw * (p.d ** 2 + p.b ** 2) + 2.0 * p.I_m
    k = 2.0 * mw * p.d
    return np.array([
        [p.m, 0.0, k * s, 0.0, 0.0],
        [0.0, p.m, -k * co, 0.0, 0.0],
        [k * s, -k * co, I_pc, 0.0, 0.0],
        [0.0, 0.0, 0.0, p.I_w, 0.0],
        [0.0, 0.0, 0.0, 0.0, p.I_w],
    ])


def full_coriolis(p: WmrParams, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """5-DOF V(q, dq) of eq. (8) for reference point P_c."""
    k = 2.0 * p.m_w * p.d * dq[2] ** 2
    return np.array([k * math.cos(q[2]), k * math.sin(q[2]), 0.0, 0.0, 0.0])


def kinetic_energy(p: WmrParams, u: np.ndarray) -> float:
    """Kinetic energy 1/2 u^T M_bar u (J)."""
    u = np.asarray(u, dtype=float)
    return 0.5 * float(u @ mass_matrix(p) @ u)


# ---------------------------------------------------------------------------------------------
# The integrating plant
# ---------------------------------------------------------------------------------------------

_make_outputs = partial(tuple.__new__, PlantOutputs)   # no Python-level _make: every step


class WmrPlant:
    """Fixed-step RK4 simulation of the WMR with sensor readings.

    ``step(t, h, tau_r, tau_l, tau_d_r, tau_d_l)`` advances from t to t + h holding the inputs
    (zero-order hold) over ``params.substeps`` RK4 substeps. ``outputs()`` gives the readings at
    the current time: the wheel accelerations are those under the inputs held during the last
    step (what an accelerometer reads just before the next command), the measured torque is
    the motor torque applied during the last step (K_t I_t of eq. 18); noise, if enabled, is
    drawn once per step.
    """

    def __init__(self, params: WmrParams | None = None):
        self.params = params if params is not None else WmrParams()
        p = self.params
        self._c = p.c
        # M_bar^-1 and V_bar's gain per payload phase, from mass_matrix() and coriolis_gain(),
        # the functions the model tests check: the integrator keeps no formula of its own.
        self._M = [mass_matrix(p), mass_matrix(p, p.payload_mass, p.payload_inertia)]
        self._Minv = [np.linalg.inv(M) for M in self._M]
        # Plain floats in the hot path: 2x2 numpy operations cost more than they compute.
        self._Mi = [tuple(float(v) for v in Mi.ravel()) for Mi in self._Minv]
        self._kv = [float(coriolis_gain(p)), float(coriolis_gain(p, p.payload_mass))]
        # Per payload phase, the constants of the state derivative and the derivative itself.
        self._deriv_constants = [(0.5 * p.r, self._c, p.d, self._kv[k], p.friction_viscous, p.friction_coulomb,
                                  p.friction_eps, *self._Mi[k]) for k in (0, 1)]
        self._derivs = [self._make_deriv(k) for k in (0, 1)]
        self.reset()

    # -- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        p = self.params
        self.t = 0.0
        self.state = [p.x0, p.y0, p.phi0, 0.0, 0.0, p.dtheta_r0, p.dtheta_l0]
        self.inputs = (0.0, 0.0, 0.0, 0.0)
        self.noise = (0.0, 0.0, 0.0, 0.0)
        self._rng = np.random.Generator(np.random.PCG64(p.noise_seed))
        # Delayed acceleration readings: the last accel_delay_steps true readings, oldest first,
        # primed with the reading at the start.
        a0 = self._wheel_accel(self._phase(self.t), p.dtheta_r0, p.dtheta_l0, self.inputs)
        self.accel_history = [a0] * p.accel_delay_steps
        self.accel_reading = a0

    def get_state(self) -> dict:
        """Everything ``step`` and ``outputs`` need: restoring it reproduces the run exactly."""
        return {"t": self.t, "state": list(self.state), "inputs": self.inputs, "noise": self.noise,
                "rng": self._rng.bit_generator.state,
                "accel_history": [list(a) for a in self.accel_history], "accel_reading": list(self.accel_reading)}

    def set_state(self, s: dict) -> None:
        self.t = float(s["t"])
        self.state = [float(v) for v in s["state"]]
        self.inputs = tuple(float(v) for v in s["inputs"])
        self.noise = tuple(float(v) for v in s["noise"])
        self._rng.bit_generator.state = s["rng"]
        self.accel_history = [tuple(float(v) for v in a) for a in s["accel_history"]]
        self.accel_reading = tuple(float(v) for v in s["accel_reading"])

    # -- dynamics ------------------------------------------------------------------------------
    def _phase(self, t: float) -> int:
        p = self.params
        return 1 if (p.payload_mass > 0.0 or p.payload_inertia > 0.0) and t >= p.payload_time else 0

    def _wheel_accel(self, k: int, wr: float, wl: float, inputs) -> tuple[float, float]:
        p = self.params
        tau_r, tau_l, td_r, td_l = inputs
        dphi = self._c * (wr - wl)
        kv = self._kv[k] * dphi
        fr = p.friction_viscous * wr
        fl = p.friction_viscous * wl
        if p.friction_coulomb > 0.0:
            fr += p.friction_coulomb * math.tanh(wr / p.friction_eps)
            fl += p.friction_coulomb * math.tanh(wl / p.friction_eps)
        gr = tau_r - td_r - kv * wl - fr
        gl = tau_l - td_l + kv * wr - fl
        a, b_, c_, d_ = self._Mi[k]
        return a * gr + b_ * gl, c_ * gr + d_ * gl

    def _make_deriv(self, k: int):
        """The state derivative for payload phase k, ``deriv(phi, wr, wl, ur, ul)`` with the
        net wheel torques ur = tau_r - tau_d_r, ul = tau_l - tau_d_l held: a closure over
        local constants, built once (the integrator's hot path: four calls per substep)."""
        half_r, c, d, kv0, fv, fc, eps, a11, a12, a21, a22 = self._deriv_constants[k]
        cos, sin, tanh = math.cos, math.sin, math.tanh

        def deriv(phi, wr, wl, ur, ul):
            # Only phi and the wheel speeds drive the motion; x, y and the wheel angles are
            # quadratures. Returns (dx, dy, dphi, ddtheta_r, ddtheta_l).
            om = c * (wr - wl)
            v = half_r * (wr + wl)
            kv = kv0 * om
            gr = ur - kv * wl - fv * wr
            gl = ul + kv * wr - fv * wl
            if fc > 0.0:
                gr -= fc * tanh(wr / eps)
                gl -= fc * tanh(wl / eps)
            cp, sp = cos(phi), sin(phi)
            return (v * cp - d * om * sp, v * sp + d * om * cp, om,
                    a11 * gr + a12 * gl, a21 * gr + a22 * gl)
        return deriv

    def step(self, t: float, h: float, tau_r: float, tau_l: float,
             tau_d_r: float = 0.0, tau_d_l: float = 0.0) -> None:
        if not 0.0 < h < math.inf:
            raise ValueError(f"step size h must be > 0 and finite, got {h!r}")
        inputs = (float(tau_r), float(tau_l), float(tau_d_r), float(tau_d_l))
        # One test for the usual case; the loop names the culprit (a finite set can still
        # overflow the sum, then nothing is raised).
        if not math.isfinite(sum(inputs)):
            for name, val in zip(PLANT_INPUTS, inputs):
                if not math.isfinite(val):
                    raise ValueError(f"input {name} must be finite, got {val!r}")
        n = self.params.substeps
        dt = h / n
        s = self.state
        # A payload switch inside a step takes effect from the step that starts at/after it.
        f = self._derivs[self._phase(t)]
        ur, ul = inputs[0] - inputs[2], inputs[1] - inputs[3]
        hdt, sixth = 0.5 * dt, dt / 6.0
        x, y, ph, thr, thl, wr, wl = s
        for _ in range(n):
            # Classical RK4 on (x, y, phi, theta_r, theta_l, w_r, w_l), written out.
            x1, y1, p1, ar1, al1 = f(ph, wr, wl, ur, ul)
            wr2, wl2 = wr + hdt * ar1, wl + hdt * al1
            x2, y2, p2, ar2, al2 = f(ph + hdt * p1, wr2, wl2, ur, ul)
            wr3, wl3 = wr + hdt * ar2, wl + hdt * al2
            x3, y3, p3, ar3, al3 = f(ph + hdt * p2, wr3, wl3, ur, ul)
            wr4, wl4 = wr + dt * ar3, wl + dt * al3
            x4, y4, p4, ar4, al4 = f(ph + dt * p3, wr4, wl4, ur, ul)
            x += sixth * (x1 + 2.0 * x2 + 2.0 * x3 + x4)
            y += sixth * (y1 + 2.0 * y2 + 2.0 * y3 + y4)
            ph += sixth * (p1 + 2.0 * p2 + 2.0 * p3 + p4)
            thr += sixth * (wr + 2.0 * wr2 + 2.0 * wr3 + wr4)
            thl += sixth * (wl + 2.0 * wl2 + 2.0 * wl3 + wl4)
            wr += sixth * (ar1 + 2.0 * ar2 + 2.0 * ar3 + ar4)
            wl += sixth * (al1 + 2.0 * al2 + 2.0 * al3 + al4)
        self.state = [x, y, ph, thr, thl, wr, wl]
        self.t = t + h
        self.inputs = inputs
        p = self.params
        if p.accel_delay_steps:
            now = self._wheel_accel(self._phase(self.t), wr, wl, inputs)
            self.accel_history.append(now)
            self.accel_reading = self.accel_history.pop(0)
        if p.noise_accel_std > 0.0 or p.noise_torque_std > 0.0:
            z = self._rng.standard_normal(4)
            self.noise = (p.noise_accel_std * z[0], p.noise_accel_std * z[1],
                          p.noise_torque_std * z[2], p.noise_torque_std * z[3])

    def outputs(self) -> PlantOutputs:
        return _make_outputs(self.output_list())

    def output_list(self) -> list[float]:
        """:meth:`outputs` as a new list, in the order of ``PLANT_OUTPUTS`` (what the FMU hands
        to its host: one list built, no named tuple in between)."""
        p = self.params
        x, y, phi, thr, thl, wr, wl = self.state
        v = 0.5 * p.r * (wr + wl)
        om = self._c * (wr - wl)
        cp, sp = math.cos(phi), math.sin(phi)
        inputs = self.inputs
        if p.accel_delay_steps:
            ar, al = self.accel_reading
        else:
            ar, al = self._wheel_accel(self._phase(self.t), wr, wl, inputs)
        nr, nl, ntr, ntl = self.noise
        d = p.d
        return [x, y, phi, v * cp - d * om * sp, v * sp + d * om * cp, om, v, om,
                thr, thl, wr, wl, ar + nr, al + nl, inputs[0] + ntr, inputs[1] + ntl]
