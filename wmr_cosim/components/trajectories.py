"""Reference trajectories for the point P_c: pose, velocity and acceleration at time t.

Every trajectory gives the path of P_c and its derivatives up to third order. Two reference
headings are offered:

* ``"constraint"`` (default): the heading a robot must have to follow the path of P_c exactly
  under the nonholonomic constraint (first row of A(q)): -sin(phi) dx + cos(phi) dy = d dphi,
  i.e. the axle midpoint P_o = P_c - d e_phi moves along the heading. With d > 0 this is not
  the tangent of the P_c path: on the default circle it lags the tangent by asin(d / R)
  (0.03 rad), and a tangent reference cannot be tracked in x, y and phi at once.
  Circle: closed form; line: the tangent; other shapes: the ODE integrated once at build
  time with RK4 on a fine grid (Hermite interpolation between nodes, with phi_dot and
  phi_ddot evaluated from the ODE), so the trajectory is still a pure function of time.
* ``"tangent"``: phi_r = atan2(dy_r, dx_r), exact only for d = 0.

Headings are wrapped to (-pi, pi]. v_r is the speed of P_o along the heading
(dx_r cos phi_r + dy_r sin phi_r) and omega_r = dphi_r.

Shapes: circle (the paper's benchmark, model-notes §6: radius 1 m at 0.5 rad/s), straight
line, figure-eight (lemniscate of Gerono), and a natural cubic spline through waypoints
(timed by chord length at a constant speed; written in numpy so the trajectory FMU needs no
scipy).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .parameters import Params, param


class Reference(NamedTuple):
    """Reference posture of P_c and its derivatives (SI units)."""

    x_r: float
    y_r: float
    phi_r: float
    dx_r: float
    dy_r: float
    dphi_r: float
    ddx_r: float
    ddy_r: float
    ddphi_r: float
    v_r: float
    omega_r: float


REFERENCE_OUTPUTS = Reference._fields
REFERENCE_UNITS = {"x_r": "m", "y_r": "m", "phi_r": "rad", "dx_r": "m/s", "dy_r": "m/s",
                   "dphi_r": "rad/s", "ddx_r": "m/s2", "ddy_r": "m/s2", "ddphi_r": "rad/s2",
                   "v_r": "m/s", "omega_r": "rad/s"}


#: A Reference from one tuple of its 11 values, without the named tuple's Python-level __new__
#: (which parses 11 arguments): the references are built at every control step.
_new_reference = tuple.__new__


def reference_from_path(p, dp, ddp, dddp) -> Reference:
    """Tangent heading and its derivatives from a path point and its first three derivatives."""
    x, y = p
    dx, dy = dp
    ddx, ddy = ddp
    dddx, dddy = dddp
    s2 = dx * dx + dy * dy
    if s2 == 0.0:
        raise ValueError("trajectory: the path has zero speed here, its heading is undefined")
    cross = dx * ddy - dy * ddx
    dphi = cross / s2
    ddphi = ((dx * dddy - dy * dddx) * s2 - cross * 2.0 * (dx * ddx + dy * ddy)) / (s2 * s2)
    phi = math.atan2(dy, dx)
    v = math.sqrt(s2)
    return _new_reference(Reference, (x, y, phi, dx, dy, dphi, ddx, ddy, ddphi, v, dphi))


def reference_with_heading(p, dp, ddp, phi: float, dphi: float, ddphi: float) -> Reference:
    """Reference from a path point and a given heading (with its derivatives)."""
    v = dp[0] * math.cos(phi) + dp[1] * math.sin(phi)
    return _new_reference(Reference, (p[0], p[1], _wrap(phi), dp[0], dp[1], dphi, ddp[0], ddp[1], ddphi, v, dphi))


def _wrap(a: float) -> float:
    w = math.remainder(a, 2.0 * math.pi)
    return math.pi if w == -math.pi else w


class Trajectory:
    """Base class: subclasses implement :meth:`path` (position and 3 derivatives at t)."""

    def path(self, t: float):
        raise NotImplementedError

    def __call__(self, t: float) -> Reference:
        return reference_from_path(*self.path(t))


class ConstraintHeading(Trajectory):
    """A path of P_c with the heading of the nonholonomic constraint for offset ``d`` (m).

    phi_dot = (-sin(phi) dx + cos(phi) dy) / d, integrated with RK4 on a grid of ``dt`` over
    [0, horizon] from the quasi-static start phi(0) = tangent - asin(d * curvature).
    Beyond the horizon the quasi-static heading is used.
    """

    def __init__(self, base: Trajectory, d: float, horizon: float = 120.0, dt: float = 5e-3):
        if not (math.isfinite(d) and d > 0.0):
            raise ValueError(f"ConstraintHeading.d: must be > 0 m, got {d!r}")
        if not (math.isfinite(horizon) and horizon > 0.0):
            raise ValueError(f"ConstraintHeading.horizon: must be > 0 s, got {horizon!r}")
        self.base, self.d, self.dt = base, d, dt
        self.end = getattr(base, "duration", None)  # a path that ends holds its end point
        if self.end is not None:
            horizon = min(horizon, self.end)
        n = max(1, int(math.ceil(horizon / dt)))
        self.horizon = n * dt
        phi = np.empty(n + 1)
        phi[0] = self._quasi_static(0.0)
        f = self._rate
        y = phi[0]
        for k in range(n):
            t = k * dt
            k1 = f(t, y)
            k2 = f(t + 0.5 * dt, y + 0.5 * dt * k1)
            k3 = f(t + 0.5 * dt, y + 0.5 * dt * k2)
            k4 = f(t + dt, y + dt * k3)
            y += dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            phi[k + 1] = y
        self._phi = phi.tolist()

    def path(self, t):
        return self.base.path(t)

    def _quasi_static(self, t: float) -> float:
        (_, (dx, dy), (ddx, ddy), _) = self.base.path(t)
        s2 = dx * dx + dy * dy
        kappa = (dx * ddy - dy * ddx) / s2 ** 1.5
        return math.atan2(dy, dx) - math.asin(max(-1.0, min(1.0, self.d * kappa)))

    def _rate(self, t: float, phi: float) -> float:
        _, (dx, dy), _, _ = self.base.path(t)
        return (-math.sin(phi) * dx + math.cos(phi) * dy) / self.d

    def heading(self, t: float) -> float:
        if t < 0.0 or t >= self.horizon:
            return self._quasi_static(t)
        dt = self.dt
        i = int(t / dt)
        s = t / dt - i
        p0, p1 = self._phi[i], self._phi[i + 1]
        m0, m1 = dt * self._rate(i * dt, p0), dt * self._rate((i + 1) * dt, p1)
        h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
        h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
        return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1

    def __call__(self, t: float) -> Reference:
        if self.end is not None and not 0.0 <= t <= self.end:
            held = self.base(t)
            return held._replace(phi_r=_wrap(self.heading(min(max(t, 0.0), self.horizon - 1e-12))))
        p, (dx, dy), (ddx, ddy), _ = self.base.path(t)
        phi = self.heading(t)
        c, s = math.cos(phi), math.sin(phi)
        dphi = (-s * dx + c * dy) / self.d
        ddphi = (-c * dphi * dx - s * ddx - s * dphi * dy + c * ddy) / self.d
        return reference_with_heading(p, (dx, dy), (ddx, ddy), phi, dphi, ddphi)


class Circle(Trajectory):
    """Circle of ``radius`` about (cx, cy), angular rate ``rate`` (sign = direction), phase ``phase``.

    With ``d`` > 0 the heading is the constraint-consistent one, tangent - sign(rate) asin(d / R)
    (exact: P_o then runs on the concentric circle of radius sqrt(R^2 - d^2)); with d = 0 the tangent.
    """

    def __init__(self, radius: float = 1.0, rate: float = 0.5, phase: float = 0.0,
                 cx: float = 0.0, cy: float = 0.0, d: float = 0.0):
        for name, val in (("radius", radius), ("rate", rate), ("phase", phase), ("cx", cx), ("cy", cy), ("d", d)):
            if not math.isfinite(val):
                raise ValueError(f"Circle.{name}: must be finite, got {val!r}")
        if not radius > 0.0:
            raise ValueError(f"Circle.radius: must be > 0 m, got {radius!r}")
        if rate == 0.0:
            raise ValueError("Circle.rate: must be non-zero rad/s (its sign gives the direction)")
        if not 0.0 <= d < radius:
            raise ValueError(f"Circle.d: the offset of P_c must be in [0, radius), got {d!r}")
        self.radius, self.rate, self.phase, self.cx, self.cy, self.d = radius, rate, phase, cx, cy, d
        self.offset = -math.copysign(math.asin(d / radius), rate)
        self._quarter_turn = math.copysign(0.5 * math.pi, rate)

    def __call__(self, t: float) -> Reference:
        if self.d == 0.0:
            return super().__call__(t)
        # reference_with_heading(*path(t)[:3], phi, w, 0) written out: this runs every
        # control step (1 kHz in the FMU), and the general path costs twice as much.
        R, w = self.radius, self.rate
        a = w * t + self.phase
        c, s = math.cos(a), math.sin(a)
        dx, dy = -R * w * s, R * w * c
        phi = a + self._quarter_turn + self.offset
        v = dx * math.cos(phi) + dy * math.sin(phi)
        return _new_reference(Reference, (self.cx + R * c, self.cy + R * s, _wrap(phi), dx, dy, w,
                                          -R * w * w * c, -R * w * w * s, 0.0, v, w))

    def path(self, t):
        R, w = self.radius, self.rate
        a = w * t + self.phase
        c, s = math.cos(a), math.sin(a)
        return ((self.cx + R * c, self.cy + R * s), (-R * w * s, R * w * c),
                (-R * w * w * c, -R * w * w * s), (R * w ** 3 * s, -R * w ** 3 * c))


class Line(Trajectory):
    """Straight line from (x0, y0) along ``heading`` at constant ``speed``."""

    def __init__(self, x0: float = 0.0, y0: float = 0.0, heading: float = 0.0, speed: float = 0.5):
        for name, val in (("x0", x0), ("y0", y0), ("heading", heading), ("speed", speed)):
            if not math.isfinite(val):
                raise ValueError(f"Line.{name}: must be finite, got {val!r}")
        if not speed > 0.0:
            raise ValueError(f"Line.speed: must be > 0 m/s, got {speed!r}")
        self.x0, self.y0, self.speed = x0, y0, speed
        self.ux, self.uy = math.cos(heading), math.sin(heading)

    def path(self, t):
        v = self.speed
        return ((self.x0 + v * t * self.ux, self.y0 + v * t * self.uy), (v * self.ux, v * self.uy),
                (0.0, 0.0), (0.0, 0.0))


class FigureEight(Trajectory):
    """Lemniscate of Gerono: x = cx + A sin(w t + p), y = cy + (A/2) sin(2 (w t + p)).

    Its speed never vanishes, so the tangent heading is defined everywhere.
    """

    def __init__(self, amplitude: float = 1.0, rate: float = 0.25, phase: float = 0.0,
                 cx: float = 0.0, cy: float = 0.0):
        for name, val in (("amplitude", amplitude), ("rate", rate), ("phase", phase), ("cx", cx), ("cy", cy)):
            if not math.isfinite(val):
                raise ValueError(f"FigureEight.{name}: must be finite, got {val!r}")
        if not amplitude > 0.0:
            raise ValueError(f"FigureEight.amplitude: must be > 0 m, got {amplitude!r}")
        if rate == 0.0:
            raise ValueError("FigureEight.rate: must be non-zero rad/s")
        self.A, self.w, self.phase, self.cx, self.cy = amplitude, rate, phase, cx, cy

    def path(self, t):
        A, w = self.A, self.w
        a = w * t + self.phase
        s1, c1 = math.sin(a), math.cos(a)
        s2, c2 = math.sin(2 * a), math.cos(2 * a)
        h = 0.5 * A
        return ((self.cx + A * s1, self.cy + h * s2),
                (A * w * c1, 2 * h * w * c2),
                (-A * w * w * s1, -4 * h * w * w * s2),
                (-A * w ** 3 * c1, -8 * h * w ** 3 * c2))


class Waypoints(Trajectory):
    """Natural cubic spline through waypoints, timed by chord length at constant ``speed``.

    Before t = 0 and after the last waypoint the reference holds the end point with zero
    velocity and the end tangent as heading.
    """

    def __init__(self, points, speed: float = 0.5):
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"Waypoints.points: expected a list of (x, y) pairs, got shape {pts.shape}")
        if len(pts) < 2:
            raise ValueError(f"Waypoints.points: need at least two waypoints, got {len(pts)}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("Waypoints.points: all coordinates must be finite")
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"Waypoints.speed: must be > 0 m/s, got {speed!r}")
        seg = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(seg == 0.0):
            i = int(np.argmax(seg == 0.0))
            raise ValueError(f"Waypoints.points: waypoints {i} and {i + 1} are duplicates {tuple(pts[i])}")
        self.points = pts
        self.speed = speed
        self.knots = np.concatenate([[0.0], np.cumsum(seg) / speed])
        self.second = _natural_spline_second_derivatives(self.knots, pts)

    @property
    def duration(self) -> float:
        return float(self.knots[-1])

    def _eval(self, t):
        tk, P, Mk = self.knots, self.points, self.second
        i = int(np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2))
        h = tk[i + 1] - tk[i]
        a, b = tk[i + 1] - t, t - tk[i]
        m0, m1, p0, p1 = Mk[i], Mk[i + 1], P[i], P[i + 1]
        pos = (m0 * a ** 3 + m1 * b ** 3) / (6 * h) + (p0 / h - m0 * h / 6) * a + (p1 / h - m1 * h / 6) * b
        vel = (-m0 * a ** 2 + m1 * b ** 2) / (2 * h) - (p0 / h - m0 * h / 6) + (p1 / h - m1 * h / 6)
        acc = (m0 * a + m1 * b) / h
        jerk = (m1 - m0) / h
        return pos, vel, acc, jerk

    def path(self, t):
        pos, vel, acc, jerk = self._eval(t)
        return tuple(pos), tuple(vel), tuple(acc), tuple(jerk)

    def __call__(self, t: float) -> Reference:
        if 0.0 <= t <= self.duration:
            return super().__call__(t)
        end = 0.0 if t < 0.0 else self.duration
        pos, vel, _, _ = self._eval(end)
        phi = math.atan2(vel[1], vel[0])
        return Reference(float(pos[0]), float(pos[1]), phi, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _natural_spline_second_derivatives(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Second derivatives at the knots of the natural cubic spline through (t_i, p_i)."""
    n = len(t)
    M = np.zeros_like(p)
    if n < 3:
        return M
    h = np.diff(t)
    A = np.zeros((n - 2, n - 2))
    rhs = 6.0 * ((p[2:] - p[1:-1]) / h[1:, None] - (p[1:-1] - p[:-2]) / h[:-1, None])
    for i in range(n - 2):
        A[i, i] = 2.0 * (h[i] + h[i + 1])
        if i > 0:
            A[i, i - 1] = h[i]
        if i < n - 3:
            A[i, i + 1] = h[i + 1]
    M[1:-1] = np.linalg.solve(A, rhs)
    return M


SHAPES = ("circle", "line", "figure8", "waypoints")
HEADING_MODES = ("constraint", "tangent")


@dataclass(frozen=True)
class TrajectoryParams(Params):
    """Parameters of the trajectory block (the FMU's parameters)."""

    shape: str = param("circle", "", "one of: circle, line, figure8, waypoints")
    radius: float = param(1.0, "m", "circle radius; figure-eight half width")
    rate: float = param(0.5, "rad/s", "angular rate along the circle / figure-eight (sign = direction)")
    phase: float = param(0.0, "rad", "phase at t = 0 (circle: polar angle of the start point)")
    cx: float = param(0.0, "m", "centre x (circle, figure-eight)")
    cy: float = param(0.0, "m", "centre y (circle, figure-eight)")
    x0: float = param(0.0, "m", "line start x")
    y0: float = param(0.0, "m", "line start y")
    heading: float = param(0.0, "rad", "line heading")
    speed: float = param(0.5, "m/s", "speed along the line and the waypoint spline")
    waypoints: str = param("0,0; 1,1; 2,0", "", "waypoints as 'x1,y1; x2,y2; ...' (m)")
    heading_mode: str = param("constraint", "", "reference heading: 'constraint' (feasible for offset d) or 'tangent' (of the P_c path)")
    d: float = param(0.03, "m", "offset of P_c ahead of the axle used by the constraint heading (the plant's d)", ge=0.0)
    horizon: float = param(120.0, "s", "time span over which the constraint heading ODE is precomputed (figure8, waypoints)", gt=0.0)

    def _validate(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"TrajectoryParams.shape: must be one of {', '.join(SHAPES)}, got {self.shape!r}")
        if self.heading_mode not in HEADING_MODES:
            raise ValueError(f"TrajectoryParams.heading_mode: must be one of {', '.join(HEADING_MODES)}, "
                             f"got {self.heading_mode!r}")
        self._base()  # raises ValueError naming the bad parameter

    def _base(self) -> Trajectory:
        d = self.d if self.heading_mode == "constraint" else 0.0
        if self.shape == "circle":
            if d >= self.radius > 0:
                raise ValueError(f"TrajectoryParams.d: must be below radius = {self.radius} m, got {d}")
            return Circle(self.radius, self.rate, self.phase, self.cx, self.cy, d)
        if self.shape == "line":
            return Line(self.x0, self.y0, self.heading, self.speed)
        if self.shape == "figure8":
            return FigureEight(self.radius, self.rate, self.phase, self.cx, self.cy)
        return Waypoints(parse_waypoints(self.waypoints), self.speed)

    def build(self) -> Trajectory:
        base = self._base()
        if self.heading_mode == "constraint" and self.d > 0.0 and self.shape in ("figure8", "waypoints"):
            return ConstraintHeading(base, self.d, self.horizon)
        return base


def parse_waypoints(text: str) -> list[tuple[float, float]]:
    """Parse 'x1,y1; x2,y2; ...' into pairs; ValueError names the parameter."""
    pts = []
    for i, item in enumerate(s for s in text.split(";") if s.strip()):
        parts = item.split(",")
        try:
            if len(parts) != 2:
                raise ValueError
            pts.append((float(parts[0]), float(parts[1])))
        except ValueError:
            raise ValueError(f"TrajectoryParams.waypoints: entry {i} {item.strip()!r} is not 'x,y'") from None
    return pts
