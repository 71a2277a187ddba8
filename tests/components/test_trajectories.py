"""Reference trajectories: analytic derivatives, tangency, waypoints, bad parameters."""
import math

import numpy as np
import pytest

from wmr_cosim.components.kinematics import wrap_angle
from wmr_cosim.components.trajectories import (
    Circle, FigureEight, Line, TrajectoryParams, Waypoints, parse_waypoints,
)

TRAJECTORIES = [Circle(), Circle(2.0, -0.3, 1.0, 0.5, -1.0), Line(1.0, 2.0, 0.4, 0.7), FigureEight(),
                Waypoints([(0, 0), (1, 1), (2, 0), (3, 1), (3.5, 3)], 0.5)]


@pytest.mark.parametrize("traj", TRAJECTORIES, ids=lambda t: type(t).__name__)
def test_derivatives_match_finite_differences(traj):
    eps = 1e-5
    for t in np.linspace(0.3, 8.0, 17):
        a, b, c = traj(t - eps), traj(t), traj(t + eps)
        dphi = wrap_angle(c.phi_r - a.phi_r) / (2 * eps)
        assert b.dx_r == pytest.approx((c.x_r - a.x_r) / (2 * eps), abs=1e-6)
        assert b.dy_r == pytest.approx((c.y_r - a.y_r) / (2 * eps), abs=1e-6)
        assert b.ddx_r == pytest.approx((c.dx_r - a.dx_r) / (2 * eps), abs=1e-5)
        assert b.ddy_r == pytest.approx((c.dy_r - a.dy_r) / (2 * eps), abs=1e-5)
        assert b.dphi_r == pytest.approx(dphi, abs=1e-5)
        assert b.ddphi_r == pytest.approx((c.dphi_r - a.dphi_r) / (2 * eps), abs=1e-4)
        assert b.omega_r == b.dphi_r


@pytest.mark.parametrize("traj", TRAJECTORIES, ids=lambda t: type(t).__name__)
def test_heading_is_tangent(traj):
    for t in np.linspace(0.0, 8.0, 9):
        ref = traj(t)
        assert ref.v_r > 0
        assert ref.dx_r == pytest.approx(ref.v_r * math.cos(ref.phi_r), abs=1e-12)
        assert ref.dy_r == pytest.approx(ref.v_r * math.sin(ref.phi_r), abs=1e-12)


def test_default_circle():
    c = Circle()
    ref = c(0.0)
    assert (ref.x_r, ref.y_r, ref.phi_r, ref.v_r, ref.omega_r) == (1.0, 0.0, pytest.approx(math.pi / 2), 0.5, 0.5)
    ref = c(math.pi)  # a quarter turn at 0.5 rad/s
    assert (ref.x_r, ref.y_r, ref.phi_r) == (pytest.approx(0.0, abs=1e-12), pytest.approx(1.0), pytest.approx(math.pi))


def test_waypoints_are_passed_through_in_order():
    pts = [(0, 0), (1, 2), (3, 2), (4, 0)]
    w = Waypoints(pts, speed=0.8)
    for tk, p in zip(w.knots, pts):
        ref = w(tk)
        assert (ref.x_r, ref.y_r) == (pytest.approx(p[0], abs=1e-12), pytest.approx(p[1], abs=1e-12))
    after = w(w.duration + 5.0)
    assert (after.x_r, after.y_r, after.v_r) == (pytest.approx(4.0), pytest.approx(0.0, abs=1e-12), 0.0)


def test_two_waypoints_give_a_line():
    w = Waypoints([(0, 0), (2, 0)], 0.5)
    ref = w(1.0)
    assert (ref.x_r, ref.y_r, ref.phi_r, ref.v_r) == (pytest.approx(0.5), 0.0, 0.0, pytest.approx(0.5))


@pytest.mark.parametrize("make,name", [
    (lambda: Circle(radius=0.0), "radius"),
    (lambda: Circle(rate=0.0), "rate"),
    (lambda: Line(speed=-1.0), "speed"),
    (lambda: FigureEight(amplitude=0.0), "amplitude"),
    (lambda: Waypoints([(0, 0)]), "points"),
    (lambda: Waypoints([(0, 0), (1, 1), (1, 1)]), "duplicate"),
    (lambda: Waypoints([(0, 0), (float("nan"), 1)]), "points"),
    (lambda: TrajectoryParams(shape="spiral"), "shape"),
    (lambda: TrajectoryParams(shape="circle", radius=-1.0), "radius"),
    (lambda: TrajectoryParams(shape="waypoints", waypoints="0,0; 1"), "waypoints"),
])
def test_bad_parameters_raise(make, name):
    with pytest.raises(ValueError, match=name):
        make()


def test_params_build_each_shape():
    for shape in ("circle", "line", "figure8", "waypoints"):
        ref = TrajectoryParams(shape=shape).build()(1.0)
        assert all(math.isfinite(v) for v in ref)


def test_parse_waypoints():
    assert parse_waypoints("0,0; 1.5,-2 ;") == [(0.0, 0.0), (1.5, -2.0)]
