"""A second, deliberately plain implementation of the Table 1 loop and its metric (issue 18).

Written from the paper (Tang, Mailah & Jalil 2006), ``shared/design/model-notes.md`` and
``docs/model.md``, not from ``components/`` (read only to learn which sensor reading and which
sample each block uses): nothing is imported from the project. The
parameter values are written out below (the test checks them against the shipped defaults
and system files). Every block is written the straightforward way, favouring readability over
speed:

* the reduced dynamics M_bar du + V_bar(u) + tau_d = tau as 2x2 matrices, solved with
  ``numpy.linalg.solve``; the pose from dq = S(q) u; classical RK4 on (q, u) with the torques
  held over the step;
* RAC (eqs. 14-16) -> robot frame (eq. 12) -> wheel acceleration commands (eq. 13, alpha on
  the feedback part of the lateral command, departure 5);
* AFC (eq. 17) with the one-sample delay: tau_k = IN a_cmd_k + tau_meas_k - IN a_meas_k;
* the Mamdani fuzzy IN (section 4.2; departure 7: even triangles with shoulders) by min
  implication, max aggregation and centroid on a fine uniform output grid;
* Fierro & Lewis: Kanayama's kinematic law backstepped into computed torque (departure 8
  gains);
* beyond Table 1, the two other shipped controllers: RAC with computed torque and RAC with a
  disturbance observer (DOB) in place of AFC;
* sampled-data timing of the shipped systems: over [t_k, t_k+1] the controller's inputs are
  r(t_k) and y(t_k), the plant integrates with the command u_k of the same step
  (``controller => plant``) and the disturbance d(t_k);
* the metric: 100 mean |e| / max |reference| over t >= 5 s, the heading error wrapped to
  (-pi, pi] and divided by pi, the average of the three (departure 10).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# -- Parameter values (paper; model-notes §3-6; docs/model.md departures 3, 7, 8) ------------


@dataclass(frozen=True)
class Robot:
    r: float = 0.15        # wheel radius [m]
    b: float = 0.75        # half track width [m]
    d: float = 0.03        # P_c ahead of the axle midpoint P_o [m]
    m: float = 31.0        # total mass [kg]
    m_c: float = 30.0      # platform mass [kg]
    I_c: float = 15.625    # platform yaw inertia about P_c [kg m^2]
    I_w: float = 0.005     # wheel spin inertia [kg m^2]
    I_m: float = 0.0025    # wheel inertia about a diameter [kg m^2]


ROBOT = Robot()
CIRCLE_RADIUS = 1.0        # [m]
CIRCLE_RATE = 0.5          # [rad/s]
RAC_GAIN = 10.0            # every Kp and Kd of eqs. 14-16
ALPHA = 1.0                # eq. 13 [1/m]
IN_FIXED = 0.24            # AFC benchmark [kg m^2]
IN_BAND = (0.12, 0.36)     # fuzzy output universe [kg m^2]
FL_GAINS = (5.0, 25.0, 10.0, 20.0)   # k1 [1/s], k2 [1/m^2], k3 [1/m], k4 [1/s]
DOB_CUTOFF = 100.0         # disturbance observer (beyond the paper) [rad/s]
CONSTANT_TORQUE = 6.0      # on each wheel [N m]
HARMONIC = (3.0, 0.5, 0.0, math.pi, 3.0)   # amplitude, frequency, phase right, phase left, offset
STEP = 1e-3                # communication step [s]
STOP = 20.0                # [s]
WINDOW_START = 5.0         # the metric's window starts here [s]


# -- The robot ---------------------------------------------------------------------------------

def mass_matrix(p: Robot = ROBOT) -> np.ndarray:
    c = p.r / (2 * p.b)
    m_w = (p.m - p.m_c) / 2
    I = p.I_c + p.m_c * p.d ** 2 + 2 * m_w * p.b ** 2 + 2 * p.I_m
    diag = c ** 2 * (p.m * p.b ** 2 + I) + p.I_w
    off = c ** 2 * (p.m * p.b ** 2 - I)
    return np.array([[diag, off], [off, diag]])


def coriolis(u: np.ndarray, p: Robot = ROBOT) -> np.ndarray:
    """V_bar(u) = (r^2 / 2b) m_c d dphi [dtheta_l, -dtheta_r]."""
    dphi = p.r / (2 * p.b) * (u[0] - u[1])
    return p.r ** 2 / (2 * p.b) * p.m_c * p.d * dphi * np.array([u[1], -u[0]])


def null_space(phi: float, p: Robot = ROBOT) -> np.ndarray:
    """S(q) (5x2): dq = S(q) u with q = (x, y, phi, theta_r, theta_l) and c = r / (2b)."""
    c = p.r / (2 * p.b)
    cos, sin = math.cos(phi), math.sin(phi)
    return np.array([
        [c * (p.b * cos - p.d * sin), c * (p.b * cos + p.d * sin)],
        [c * (p.b * sin + p.d * cos), c * (p.b * sin - p.d * cos)],
        [c, -c],
        [1.0, 0.0],
        [0.0, 1.0],
    ])


M_BAR = mass_matrix()


def derivative(z: np.ndarray, net_torque: np.ndarray) -> np.ndarray:
    """d/dt of z = (q, u) under the held net wheel torques tau - tau_d."""
    q, u = z[:5], z[5:]
    dq = null_space(q[2]) @ u
    du = np.linalg.solve(M_BAR, net_torque - coriolis(u))
    return np.concatenate([dq, du])


def rk4(z: np.ndarray, net_torque: np.ndarray, h: float) -> np.ndarray:
    k1 = derivative(z, net_torque)
    k2 = derivative(z + h / 2 * k1, net_torque)
    k3 = derivative(z + h / 2 * k2, net_torque)
    k4 = derivative(z + h * k3, net_torque)
    return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@dataclass
class Sensors:
    """What the controller reads at t_k."""

    pose: np.ndarray        # x, y, phi
    velocity: np.ndarray    # dx, dy, dphi of P_c
    u: np.ndarray           # wheel speeds
    accel: np.ndarray       # wheel accelerations under the torques held over the last step
    torque: np.ndarray      # motor torques applied over the last step


def read_sensors(z: np.ndarray, held_torque: np.ndarray, held_disturbance: np.ndarray) -> Sensors:
    q, u = z[:5], z[5:]
    accel = np.linalg.solve(M_BAR, held_torque - held_disturbance - coriolis(u))
    return Sensors(q[:3].copy(), (null_space(q[2]) @ u)[:3], u.copy(), accel, held_torque.copy())


# -- Reference and disturbance ---------------------------------------------------------------

@dataclass
class Ref:
    pos: np.ndarray         # x_r, y_r
    phi: float              # heading the constraint allows (departure 4), not wrapped
    vel: np.ndarray
    dphi: float
    acc: np.ndarray
    ddphi: float
    v: float                # speed of the axle midpoint P_o along the heading


def reference(t: float, R: float = CIRCLE_RADIUS, w: float = CIRCLE_RATE, p: Robot = ROBOT) -> Ref:
    """The circle for P_c with the heading of the no-slip constraint: P_o then runs on the
    concentric circle of radius sqrt(R^2 - d^2), the heading lagging the tangent by asin(d / R)."""
    a = w * t
    pos = R * np.array([math.cos(a), math.sin(a)])
    vel = R * w * np.array([-math.sin(a), math.cos(a)])
    acc = -w ** 2 * pos
    phi = a + math.pi / 2 - math.asin(p.d / R)
    return Ref(pos, phi, vel, w, acc, 0.0, w * math.sqrt(R ** 2 - p.d ** 2))


def disturbance(t: float, on: bool) -> np.ndarray:
    """Constant and harmonic torques together (departure 9), opposing the motors."""
    if not on:
        return np.zeros(2)
    A, w, ph_r, ph_l, off = HARMONIC
    return np.array([CONSTANT_TORQUE + A * math.sin(w * t + ph_r) + off,
                     CONSTANT_TORQUE + A * math.sin(w * t + ph_l) + off])


def wrap(a):
    """Angles to (-pi, pi]."""
    a = np.asarray(a, dtype=float)
    w = a - 2 * np.pi * np.floor((a + np.pi) / (2 * np.pi))
    return np.where(w <= -np.pi, w + 2 * np.pi, w)


# -- Fuzzy IN (section 4.2) ------------------------------------------------------------------

def triangles(lo: float, hi: float, x: np.ndarray) -> np.ndarray:
    """Five evenly spaced triangles on [lo, hi], the end ones cut in half (shoulders), (5, len(x))."""
    centres = np.linspace(lo, hi, 5)
    width = centres[1] - centres[0]
    return np.array([np.clip(1 - np.abs(x - c) / width, 0.0, 1.0) for c in centres])


def area_and_moment(f: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Integrals of f and of y f for f linear between the grid points (exact then)."""
    dy, f1, f2, y1, y2 = np.diff(y), f[:-1], f[1:], y[:-1], y[1:]
    area = np.sum(dy * (f1 + f2) / 2)
    moment = np.sum(dy * (y1 * (2 * f1 + f2) + y2 * (f1 + 2 * f2)) / 6)
    return float(area), float(moment)


class FuzzyIN:
    """Mamdani: input sin(e_phi) in [-1, 1] (NB..PB), outputs IN_R, IN_L (VS..VL); rule k: k-th
    input set -> k-th IN_R set and (6-k)-th IN_L set; min, max, centroid on a uniform grid of
    ``points`` output values. The aggregate is piecewise linear; integrated as linear between
    grid points it is exact but for the cells holding a kink off the grid (where a set is cut at
    a firing level), an error that shrinks as 1 / points^2 (under 7e-9 kg m^2 at 4801 points)."""

    def __init__(self, points: int = 4801, band=IN_BAND):
        self.y = np.linspace(band[0], band[1], points)
        self.sets = triangles(band[0], band[1], self.y)

    def centroid(self, firing: np.ndarray) -> float:
        aggregate = np.max(np.minimum(firing[:, None], self.sets), axis=0)
        area, moment = area_and_moment(aggregate, self.y)
        return moment / area

    def __call__(self, e_phi: float) -> tuple[float, float]:
        s = min(1.0, max(-1.0, math.sin(e_phi)))
        firing = triangles(-1.0, 1.0, np.array([s]))[:, 0]     # NB, NS, ZE, PS, PB
        return self.centroid(firing), self.centroid(firing[::-1])


# -- Controllers -----------------------------------------------------------------------------

def rac_wheel_accelerations(ref: Ref, y: Sensors) -> np.ndarray:
    """Eqs. 14-16 (gains 10, sin of the heading error), eq. 12 into the robot frame, eq. 13."""
    K = RAC_GAIN
    feedback = K * (ref.vel - y.velocity[:2]) + K * (ref.pos - y.pose[:2])
    a_global = ref.acc + feedback
    a_phi = ref.ddphi + K * (ref.dphi - y.velocity[2]) + K * math.sin(ref.phi - y.pose[2])
    phi = y.pose[2]
    to_robot = np.array([[math.cos(phi), math.sin(phi)], [-math.sin(phi), math.cos(phi)]])
    a_forward = (to_robot @ a_global)[0]
    a_lateral_feedback = (to_robot @ feedback)[1]    # departure 5: alpha on the feedback only
    yaw = a_phi + ALPHA * a_lateral_feedback
    # v = r (w_r + w_l) / 2, omega = r (w_r - w_l) / (2 b), inverted
    return np.array([a_forward + ROBOT.b * yaw, a_forward - ROBOT.b * yaw]) / ROBOT.r


class Afc:
    """RAC + AFC (eq. 17), one sample late: the disturbance estimate uses the torque applied over
    the last step and the acceleration it produced."""

    def __init__(self, fuzzy: FuzzyIN | None = None):
        self.fuzzy = fuzzy

    def inertia(self, ref: Ref, y: Sensors) -> np.ndarray:
        if self.fuzzy is None:
            return np.array([IN_FIXED, IN_FIXED])
        return np.array(self.fuzzy(float(wrap(ref.phi - y.pose[2]))))

    def __call__(self, ref: Ref, y: Sensors) -> np.ndarray:
        IN = self.inertia(ref, y)
        tau_d_estimate = y.torque - IN * y.accel
        return IN * rac_wheel_accelerations(ref, y) + tau_d_estimate


def fierro_lewis(ref: Ref, y: Sensors) -> np.ndarray:
    """Kanayama's law v_c = v_r cos e3 + k1 e1, w_c = w_r + k2 v_r e2 + k3 v_r sin e3 (errors in
    the robot frame), differentiated along the motion, and tau = M (du_c + k4 (u_c - u)) + V(u)."""
    k1, k2, k3, k4 = FL_GAINS
    phi, dphi = y.pose[2], y.velocity[2]
    to_robot = np.array([[math.cos(phi), math.sin(phi)], [-math.sin(phi), math.cos(phi)]])
    d_to_robot = dphi * np.array([[-math.sin(phi), math.cos(phi)], [-math.cos(phi), -math.sin(phi)]])
    e1, e2 = to_robot @ (ref.pos - y.pose[:2])
    de1, de2 = d_to_robot @ (ref.pos - y.pose[:2]) + to_robot @ (ref.vel - y.velocity[:2])
    e3 = float(wrap(ref.phi - phi))
    de3 = ref.dphi - dphi
    v_r, w_r, dv_r, dw_r = ref.v, ref.dphi, 0.0, ref.ddphi    # constant speed on the circle
    v_c = v_r * math.cos(e3) + k1 * e1
    w_c = w_r + k2 * v_r * e2 + k3 * v_r * math.sin(e3)
    dv_c = dv_r * math.cos(e3) - v_r * math.sin(e3) * de3 + k1 * de1
    dw_c = dw_r + k2 * (dv_r * e2 + v_r * de2) + k3 * (dv_r * math.sin(e3) + v_r * math.cos(e3) * de3)
    to_wheels = np.array([[1.0, ROBOT.b], [1.0, -ROBOT.b]]) / ROBOT.r
    u_c, du_c = to_wheels @ [v_c, w_c], to_wheels @ [dv_c, dw_c]
    return M_BAR @ (du_c + k4 * (u_c - y.u)) + coriolis(y.u)


def computed_torque_rac(ref: Ref, y: Sensors) -> np.ndarray:
    """RAC with computed torque on the nominal model, no compensation: tau = M a_cmd + V(u)."""
    return M_BAR @ rac_wheel_accelerations(ref, y) + coriolis(y.u)


class Dob:
    """RAC with a disturbance observer per wheel (docs/model.md, "also shipped"; the velocity form
    of Ohnishi et al.): with J = M_bar_11 and cutoff g, tau_dis = g / (s + g) (tau - J s w) is
    xi - J g w with xi = LPF_g(tau + J g w), so w is never differentiated. The filter is
    discretised exactly for a held input, its input the last command and the current speed;
    it starts on the current speed (zero estimate). Command: tau = J a_cmd + tau_dis. (The
    docs give only the cutoff; this discretisation is the one components/controllers.py
    describes.)"""

    def __init__(self, h: float, cutoff: float = DOB_CUTOFF):
        self.h, self.g = h, cutoff
        self.J = M_BAR[0, 0]
        self.xi = None
        self.last_tau = np.zeros(2)

    def __call__(self, ref: Ref, y: Sensors) -> np.ndarray:
        Jg = self.J * self.g
        if self.xi is None:
            self.xi = Jg * y.u
        else:
            self.xi = self.xi + (1 - math.exp(-self.g * self.h)) * (self.last_tau + Jg * y.u - self.xi)
        tau = self.J * rac_wheel_accelerations(ref, y) + (self.xi - Jg * y.u)
        self.last_tau = tau
        return tau


CONTROLLERS = ("IAFC", "AFC", "F&L", "RAC", "DOB")


def make_controller(name: str, h: float = STEP):
    if name == "IAFC":
        return Afc(FuzzyIN())
    if name == "AFC":
        return Afc()
    if name == "F&L":
        return fierro_lewis
    if name == "RAC":
        return computed_torque_rac
    if name == "DOB":
        return Dob(h)
    raise ValueError(f"unknown controller {name!r}")


# -- The loop and the metric -----------------------------------------------------------------

def run(controller: str, disturbed: bool, stop: float = STOP, h: float = STEP) -> dict[str, np.ndarray]:
    """The sampled-data loop; returns the rows t_0 .. t_N of time, pose and reference."""
    n = int(round(stop / h))
    ref0 = reference(0.0)
    z = np.array([ref0.pos[0], ref0.pos[1], ref0.phi, 0.0, 0.0, 0.0, 0.0])   # at rest on the reference
    control = make_controller(controller, h)
    held_torque, held_disturbance = np.zeros(2), np.zeros(2)                 # nothing applied before t_0
    rows = np.zeros((n + 1, 7))
    rows[0] = (0.0, *z[:3], *ref0.pos, ref0.phi)
    for k in range(n):
        t = k * h
        tau = control(reference(t), read_sensors(z, held_torque, held_disturbance))
        d = disturbance(t, disturbed)
        z = rk4(z, tau - d, h)
        held_torque, held_disturbance = tau, d
        r = reference((k + 1) * h)
        rows[k + 1] = ((k + 1) * h, *z[:3], *r.pos, r.phi)
    return dict(zip(("time", "x", "y", "phi", "x_r", "y_r", "phi_r"), rows.T))


def table1_row(rec: dict[str, np.ndarray], window_start: float = WINDOW_START, h: float = STEP) -> dict[str, float]:
    """Percentage deviations over t >= window_start (half a step of slack for the clock's rounding)."""
    w = rec["time"] >= window_start - h / 2

    def pct(error, scale):
        return 100 * np.mean(np.abs(error[w])) / scale

    row = {"x_pct": pct(rec["x_r"] - rec["x"], np.max(np.abs(rec["x_r"][w]))),
           "y_pct": pct(rec["y_r"] - rec["y"], np.max(np.abs(rec["y_r"][w]))),
           "phi_pct": pct(wrap(rec["phi_r"] - rec["phi"]), np.pi)}
    row["avg_pct"] = (row["x_pct"] + row["y_pct"] + row["phi_pct"]) / 3
    return {k: float(v) for k, v in row.items()}


def table1(stop: float = STOP) -> dict[tuple[str, str], dict[str, float]]:
    """Table 1's six rows: {(controller, "without" | "with"): row}."""
    return {(c, cond): table1_row(run(c, cond == "with", stop))
            for c in ("IAFC", "AFC", "F&L") for cond in ("without", "with")}
