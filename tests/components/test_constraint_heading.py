"""The constraint-consistent reference heading: feasible for the plant, exact on the circle."""
import math

import numpy as np
import pytest

from wmr_cosim.components.kinematics import wrap_angle
from wmr_cosim.components.trajectories import Circle, ConstraintHeading, FigureEight, TrajectoryParams, Waypoints

D = 0.03


def constraint_residual(ref):
    # First row of A(q): -sin(phi) dx + cos(phi) dy - d dphi = 0
    return -math.sin(ref.phi_r) * ref.dx_r + math.cos(ref.phi_r) * ref.dy_r - D * ref.dphi_r


@pytest.mark.parametrize("traj", [Circle(d=D), Circle(2.0, -0.4, d=D), ConstraintHeading(FigureEight(), D, 30.0),
                                  ConstraintHeading(Waypoints([(0, 0), (1, 1), (2, 0), (3, 1)]), D)],
                         ids=["circle", "circle-cw", "figure8", "waypoints"])
def test_heading_satisfies_the_nonholonomic_constraint(traj):
    for t in np.linspace(0.0, 7.0, 29):
        assert abs(constraint_residual(traj(t))) < 1e-9


def test_circle_heading_lags_tangent_by_asin_d_over_r():
    ref, tan = Circle(d=D)(1.0), Circle()(1.0)
    assert wrap_angle(tan.phi_r - ref.phi_r) == pytest.approx(math.asin(D / 1.0), rel=1e-12)
    assert ref.v_r == pytest.approx(0.5 * math.sqrt(1 - D ** 2), rel=1e-12)


def test_ode_heading_matches_circle_closed_form():
    ode = ConstraintHeading(Circle(), D, 10.0)
    exact = Circle(d=D)
    for t in np.linspace(0.0, 9.9, 12):
        a, b = ode(t), exact(t)
        assert wrap_angle(a.phi_r - b.phi_r) == pytest.approx(0.0, abs=1e-9)
        assert a.dphi_r == pytest.approx(b.dphi_r, abs=1e-8)
        assert a.ddphi_r == pytest.approx(b.ddphi_r, abs=1e-6)


def test_ode_heading_derivatives_match_finite_differences():
    tr = ConstraintHeading(FigureEight(), D, 20.0)
    eps = 1e-5
    for t in np.linspace(0.5, 15.0, 9):
        a, b, c = tr(t - eps), tr(t), tr(t + eps)
        assert b.dphi_r == pytest.approx(wrap_angle(c.phi_r - a.phi_r) / (2 * eps), abs=1e-5)
        assert b.ddphi_r == pytest.approx((c.dphi_r - a.dphi_r) / (2 * eps), abs=1e-4)


def test_params_select_heading_mode():
    tan = TrajectoryParams(heading_mode="tangent").build()(0.0)
    con = TrajectoryParams().build()(0.0)
    assert con.phi_r == pytest.approx(tan.phi_r - math.asin(0.03), rel=1e-12)
    with pytest.raises(ValueError, match="heading_mode"):
        TrajectoryParams(heading_mode="sideways")
