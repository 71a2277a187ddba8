"""Motion transforms: the behaviour mutation testing found unchecked (docs/mutation.md)."""
import math

import numpy as np
import pytest

from wmr_cosim.components.kinematics import global_to_local


@pytest.mark.parametrize("phi", [0.3, 2.0, -2.5])
def test_global_to_local_is_the_inverse_rotation_at_any_heading(phi):
    # (the existing test uses phi = pi/2, where cos(phi) vanishes and hides the cos terms)
    a = np.array([1.5, -0.7])
    c, s = math.cos(phi), math.sin(phi)
    R = np.array([[c, -s], [s, c]])   # robot frame -> global frame
    lx, ly, lphi = global_to_local(phi, *a, 0.4)
    # tolerance: a few rounding errors of products of order 1
    np.testing.assert_allclose([lx, ly], R.T @ a, rtol=0, atol=1e-15)
    assert lphi == 0.4
    # rotating back gives the global command
    np.testing.assert_allclose(R @ [lx, ly], a, rtol=0, atol=1e-15)
