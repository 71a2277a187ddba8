"""Disturbance torque models (section 5 of the paper and beyond), composable by addition.

A model is called as ``model(t)`` and returns (tau_d_r, tau_d_l) in N m, per wheel; positive
values oppose positive motor torque (eq. 11). Every model is a pure function of time: random
ones (terrain bumps) draw their events once, from a seed, when built. So the disturbance block
has no hidden state. Friction depends on the wheel speeds and lives in the plant.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .parameters import Params, param


class DisturbanceModel:
    def __call__(self, t: float) -> tuple[float, float]:
        raise NotImplementedError

    def __add__(self, other: "DisturbanceModel") -> "Sum":
        return Sum(self, other)


class NoDisturbance(DisturbanceModel):
    def __call__(self, t):
        return 0.0, 0.0


class Constant(DisturbanceModel):
    """Constant torque on each wheel (paper: 6 N m on both)."""

    def __init__(self, tau_r: float = 6.0, tau_l: float = 6.0, start: float = 0.0):
        self.tau_r, self.tau_l, self.start = float(tau_r), float(tau_l), float(start)

    def __call__(self, t):
        return (self.tau_r, self.tau_l) if t >= self.start else (0.0, 0.0)


class Harmonic(DisturbanceModel):
    """A sin(w t + phase) + offset on each wheel (paper: 3 sin(0.5 t) + 3 and 3 sin(0.5 t + pi) + 3)."""

    def __init__(self, amplitude: float = 3.0, frequency: float = 0.5, phase_r: float = 0.0,
                 phase_l: float = math.pi, offset: float = 3.0, start: float = 0.0):
        self.A, self.w = float(amplitude), float(frequency)
        self.phase_r, self.phase_l, self.offset, self.start = float(phase_r), float(phase_l), float(offset), float(start)

    def __call__(self, t):
        if t < self.start:
            return 0.0, 0.0
        a = self.w * t
        return (self.A * math.sin(a + self.phase_r) + self.offset,
                self.A * math.sin(a + self.phase_l) + self.offset)


class Bumps(DisturbanceModel):
    """Terrain bumps: half-sine torque pulses of ``amplitude`` and ``width`` on one wheel each.

    Events come either as given ``times`` (with ``wheels``: 0 right, 1 left, 2 both), or from a
    seeded Poisson process of ``rate`` events per second on [0, horizon) with random wheels.
    """

    def __init__(self, amplitude: float = 10.0, width: float = 0.1, rate: float = 0.5,
                 horizon: float = 60.0, seed: int = 0, times=None, wheels=None):
        if not width > 0.0:
            raise ValueError(f"Bumps.width: must be > 0 s, got {width!r}")
        self.amplitude, self.width = float(amplitude), float(width)
        if times is None:
            if rate < 0.0:
                raise ValueError(f"Bumps.rate: must be >= 0 1/s, got {rate!r}")
            rng = np.random.default_rng(seed)
            n = rng.poisson(rate * horizon) if rate > 0 else 0
            times = np.sort(rng.uniform(0.0, horizon, n))
            wheels = rng.integers(0, 2, n)
        times = np.asarray(times, dtype=float)
        wheels = np.zeros(len(times), int) if wheels is None else np.asarray(wheels, dtype=int)
        if len(wheels) != len(times):
            raise ValueError("Bumps.wheels: need one wheel index per time")
        order = np.argsort(times)
        self.times, self.wheels = times[order], wheels[order]

    def __call__(self, t):
        # Pulses may overlap; add every pulse active at t.
        lo = int(np.searchsorted(self.times, t - self.width, side="left"))
        hi = int(np.searchsorted(self.times, t, side="right"))
        r = l = 0.0
        for i in range(lo, hi):
            s = t - self.times[i]
            if 0.0 <= s <= self.width:
                val = self.amplitude * math.sin(math.pi * s / self.width)
                w = self.wheels[i]
                if w in (0, 2):
                    r += val
                if w in (1, 2):
                    l += val
        return r, l


class Sum(DisturbanceModel):
    def __init__(self, *models: DisturbanceModel):
        self.models = models

    def __call__(self, t):
        r = l = 0.0
        for m in self.models:
            a, b = m(t)
            r += a
            l += b
        return r, l


def paper_disturbance(start: float = 0.0) -> Sum:
    """The paper's "with disturbance" condition, read as constant and harmonic applied together
    (model-notes §5; the paper does not say whether they act together or one at a time)."""
    return Constant(6.0, 6.0, start) + Harmonic(3.0, 0.5, 0.0, math.pi, 3.0, start)


@dataclass(frozen=True)
class DisturbanceParams(Params):
    """Parameters of the disturbance block. Defaults are no disturbance; the paper's condition
    is constant_r = constant_l = 6, harmonic_amplitude = 3, harmonic_frequency = 0.5,
    harmonic_phase_l = pi, harmonic_offset = 3 (see :func:`paper_disturbance_params`)."""

    start_time: float = param(0.0, "s", "time from which the constant and harmonic torques act", ge=0.0)
    constant_r: float = param(0.0, "N.m", "constant disturbance torque, right wheel")
    constant_l: float = param(0.0, "N.m", "constant disturbance torque, left wheel")
    harmonic_amplitude: float = param(0.0, "N.m", "harmonic disturbance amplitude (both wheels)")
    harmonic_frequency: float = param(0.5, "rad/s", "harmonic disturbance angular frequency", ge=0.0)
    harmonic_phase_r: float = param(0.0, "rad", "harmonic phase, right wheel")
    harmonic_phase_l: float = param(math.pi, "rad", "harmonic phase, left wheel")
    harmonic_offset: float = param(0.0, "N.m", "harmonic offset (both wheels)")
    bump_amplitude: float = param(0.0, "N.m", "terrain bump peak torque (0 = no bumps)")
    bump_width: float = param(0.1, "s", "terrain bump duration", gt=0.0)
    bump_rate: float = param(0.5, "1/s", "mean number of bumps per second (Poisson)", ge=0.0)
    bump_horizon: float = param(120.0, "s", "bumps are drawn on [0, bump_horizon)", ge=0.0)
    bump_seed: int = param(0, "", "seed of the bump event generator", ge=0)

    def build(self) -> DisturbanceModel:
        parts: list[DisturbanceModel] = []
        if self.constant_r or self.constant_l:
            parts.append(Constant(self.constant_r, self.constant_l, self.start_time))
        if self.harmonic_amplitude or self.harmonic_offset:
            parts.append(Harmonic(self.harmonic_amplitude, self.harmonic_frequency, self.harmonic_phase_r,
                                  self.harmonic_phase_l, self.harmonic_offset, self.start_time))
        if self.bump_amplitude:
            parts.append(Bumps(self.bump_amplitude, self.bump_width, self.bump_rate, self.bump_horizon,
                               self.bump_seed))
        return Sum(*parts) if parts else NoDisturbance()


def paper_disturbance_params(**changes) -> DisturbanceParams:
    """DisturbanceParams of the paper's "with disturbance" condition (constant + harmonic)."""
    base = dict(constant_r=6.0, constant_l=6.0, harmonic_amplitude=3.0, harmonic_frequency=0.5,
                harmonic_phase_r=0.0, harmonic_phase_l=math.pi, harmonic_offset=3.0)
    base.update(changes)
    return DisturbanceParams(**base)
