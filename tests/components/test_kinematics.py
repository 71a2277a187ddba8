"""Motion transforms (eqs. 5, 6, 12, 13) against the null space S(q) and each other."""
import math

import numpy as np
import pytest

from wmr_cosim.components.kinematics import (
    body_to_wheel, forward_motion, global_to_local, wheel_acceleration_command, wheel_to_body, wrap_angle,
)
from wmr_cosim.components.plant import WmrParams, null_space

P = WmrParams()


def test_forward_motion_equals_null_space():
    rng = np.random.default_rng(3)
    for _ in range(50):
        phi, wr, wl = rng.uniform(-5, 5, 3)
        S = null_space(P, np.array([0, 0, phi, 0, 0]))
        np.testing.assert_allclose(forward_motion(P.r, P.b, P.d, phi, wr, wl), S[:3] @ [wr, wl], atol=1e-14)


def test_wheel_body_round_trip():
    v, om = wheel_to_body(P.r, P.b, *body_to_wheel(P.r, P.b, 0.4, -0.3))
    assert (v, om) == (pytest.approx(0.4), pytest.approx(-0.3))


def test_global_to_local_is_a_rotation():
    ax, ay, ap = global_to_local(math.pi / 2, 1.0, 2.0, 3.0)
    assert (ax, ay, ap) == (pytest.approx(2.0), pytest.approx(-1.0), 3.0)


def test_wheel_acceleration_command_eq13():
    r, b = P.r, P.b
    ar, al = wheel_acceleration_command(r, b, 1.0, 0.3, 0.2, 0.1)
    # v-dot = r/2 (ar + al) = ax; yaw-dot = r/(2b) (ar - al) = aphi + alpha ay
    assert r / 2 * (ar + al) == pytest.approx(0.3)
    assert r / (2 * b) * (ar - al) == pytest.approx(0.1 + 0.2)


def test_wrap_angle():
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(0.5 + 4 * math.pi) == pytest.approx(0.5)
