"""Motion transforms of the paper: forward (eqs. 5-6), inverse (eq. 12), wheel commands (eq. 13)."""
from __future__ import annotations

import math


def wheel_to_body(r: float, b: float, dtheta_r: float, dtheta_l: float) -> tuple[float, float]:
    """Eq. (6): wheel speeds (rad/s) -> linear speed v of P_o (m/s) and yaw rate omega (rad/s)."""
    return 0.5 * r * (dtheta_r + dtheta_l), r / (2.0 * b) * (dtheta_r - dtheta_l)


def body_to_wheel(r: float, b: float, v: float, omega: float) -> tuple[float, float]:
    """Inverse of eq. (6): (v, omega) -> wheel speeds (dtheta_r, dtheta_l)."""
    return (v + b * omega) / r, (v - b * omega) / r


def body_to_global(d: float, phi: float, v: float, omega: float) -> tuple[float, float, float]:
    """Eq. (5): (v, omega) -> velocity of P_c in the global frame (dx, dy, dphi)."""
    c, s = math.cos(phi), math.sin(phi)
    return v * c - d * omega * s, v * s + d * omega * c, omega


def forward_motion(r: float, b: float, d: float, phi: float,
                   dtheta_r: float, dtheta_l: float) -> tuple[float, float, float]:
    """Forward motion transform, eqs. (5) and (6): wheel speeds -> global velocities of P_c."""
    v, om = wheel_to_body(r, b, dtheta_r, dtheta_l)
    return body_to_global(d, phi, v, om)


def global_to_local(phi: float, ax: float, ay: float, aphi: float) -> tuple[float, float, float]:
    """Eq. (12): rotate global acceleration commands into the robot (V-N) frame."""
    c, s = math.cos(phi), math.sin(phi)
    return c * ax + s * ay, -s * ax + c * ay, aphi


def wheel_acceleration_command(r: float, b: float, alpha: float,
                               ax_local: float, ay_local: float, aphi_local: float) -> tuple[float, float]:
    """Eq. (13): local acceleration commands -> wheel angular acceleration commands (rad/s^2).

    ``alpha`` is the paper's "virtual correcting radius" (alpha = 1). It adds the lateral
    acceleration (m/s^2) to the yaw acceleration (rad/s^2), so it carries units of 1/m.
    """
    yaw = aphi_local + alpha * ay_local
    return (ax_local + b * yaw) / r, (ax_local - b * yaw) / r


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    w = math.remainder(a, 2.0 * math.pi)
    return math.pi if w == -math.pi else w
