"""Disturbance models: the paper's values, composition, seeded bumps."""
import math

import numpy as np
import pytest

from wmr_cosim.components.disturbances import (
    Bumps, Constant, DisturbanceParams, Harmonic, NoDisturbance, paper_disturbance, paper_disturbance_params,
)


@pytest.mark.parametrize("t", [0.0, 1.0, 3.7, 12.5, 20.0])
def test_paper_values(t):
    assert Constant()(t) == (6.0, 6.0)
    hr, hl = Harmonic()(t)
    assert hr == pytest.approx(3 * math.sin(0.5 * t) + 3, abs=1e-12)
    assert hl == pytest.approx(3 * math.sin(0.5 * t + math.pi) + 3, abs=1e-12)
    r, l = paper_disturbance()(t)
    assert (r, l) == (pytest.approx(6 + hr, abs=1e-12), pytest.approx(6 + hl, abs=1e-12))
    assert paper_disturbance_params().build()(t) == (pytest.approx(r, abs=1e-12), pytest.approx(l, abs=1e-12))


def test_defaults_are_no_disturbance():
    assert isinstance(DisturbanceParams().build(), NoDisturbance)
    assert DisturbanceParams().build()(3.0) == (0.0, 0.0)


def test_start_time():
    d = paper_disturbance(start=2.0)
    assert d(1.999) == (0.0, 0.0)
    assert d(2.0)[0] > 0


def test_sum_by_addition():
    d = Constant(1.0, 2.0) + Constant(0.5, -1.0)
    assert d(0.0) == (1.5, 1.0)


def test_bumps_at_given_times():
    b = Bumps(amplitude=4.0, width=0.2, times=[1.0, 2.0], wheels=[0, 2])
    assert b(0.99) == (0.0, 0.0)
    assert b(1.1) == (pytest.approx(4.0), 0.0)
    assert b(2.1) == (pytest.approx(4.0), pytest.approx(4.0))
    assert b(2.25) == (0.0, 0.0)


def test_random_bumps_are_seeded_and_reproducible():
    a = Bumps(amplitude=5.0, rate=2.0, horizon=30.0, seed=11)
    b = Bumps(amplitude=5.0, rate=2.0, horizon=30.0, seed=11)
    c = Bumps(amplitude=5.0, rate=2.0, horizon=30.0, seed=12)
    ts = np.arange(0, 30, 0.01)
    va = [a(t) for t in ts]
    assert va == [b(t) for t in ts]
    assert va != [c(t) for t in ts]
    assert 30 < len(a.times) < 90  # Poisson(60)
    # each pulse peaks at the amplitude half a width after its start (pulses may overlap and add)
    ti, wi = a.times[0], a.wheels[0]
    assert a(ti + 0.05)[wi] >= 5.0 - 1e-9
    assert min(min(v) for v in va) >= 0.0


def test_bad_parameters():
    with pytest.raises(ValueError, match="bump_width"):
        DisturbanceParams(bump_width=0.0)
    with pytest.raises(ValueError, match="harmonic_frequency"):
        DisturbanceParams(harmonic_frequency=-1.0)
    with pytest.raises(ValueError, match="constant_r"):
        DisturbanceParams(constant_r=float("nan"))
