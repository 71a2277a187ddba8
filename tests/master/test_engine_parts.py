"""The engine's extension points: a new algorithm or observer is one class and a registry entry."""
from __future__ import annotations

import numpy as np
import pytest

from wmr_cosim.master import load_system
from wmr_cosim.master import algorithms, observers
from wmr_cosim.master.algorithms import GaussSeidel
from wmr_cosim.master.observers import Observer


class ReverseGaussSeidel(GaussSeidel):
    """Gauss-Seidel in the reverse of the derived order (a test-only third algorithm)."""

    name = "reverse-gauss-seidel"

    def order(self, system):
        return list(reversed(system.execution_order()))


class StepCounter(Observer):
    """Counts the hooks it sees; records every mass position after its step."""

    seen: dict = {}

    def started(self):
        vreal = self.ex.layout.values["r"]
        _, j = self.ex.layout.position[("mass", "x")]
        xs = StepCounter.seen.setdefault("x", [])
        steps = StepCounter.seen.setdefault("steps", [])

        def on_step(k):
            steps.append(k)
            xs.append(vreal[j])

        self.on_step = on_step

    def block(self, rows, final=False):
        StepCounter.seen.setdefault("blocks", []).append((rows, final))

    def finished(self):
        StepCounter.seen["finished"] = True


def test_a_third_algorithm_is_one_class_and_a_registry_entry(mass_spring, monkeypatch):
    monkeypatch.setitem(algorithms.ALGORITHMS, ReverseGaussSeidel.name, ReverseGaussSeidel)
    # (sampling = "newest": with the default the spring, whose force feeds through, must step
    # first, which a reversed order would break.)
    path = mass_spring(stop=0.5, step=0.01, algorithm="reverse-gauss-seidel", mass_first=True,
                       sampling="newest")
    reverse = load_system(path).run()
    # Same results as Gauss-Seidel with the instances declared the other way round.
    other = load_system(mass_spring(stop=0.5, step=0.01, mass_first=False, sampling="newest")).run()
    np.testing.assert_array_equal(reverse["mass.x"], other["mass.x"])
    np.testing.assert_array_equal(reverse["spring.F"], other["spring.F"])


def test_an_unknown_algorithm_lists_the_registered_ones(mass_spring):
    from wmr_cosim.master import UserError

    with pytest.raises(UserError, match="'gauss-seidel', 'jacobi'"):
        load_system(mass_spring(algorithm="reverse-gauss-seidel"))


def test_an_observer_is_one_class_and_a_registry_entry(mass_spring, monkeypatch):
    monkeypatch.setattr(observers, "OBSERVERS", observers.OBSERVERS + [StepCounter])
    StepCounter.seen = {}
    r = load_system(mass_spring(stop=6.0, step=0.01)).run(out=False)
    seen = StepCounter.seen
    assert seen["steps"] == list(range(600)) and seen["finished"]
    np.testing.assert_array_equal(seen["x"], r["mass.x"][1:])
    # a block after every 512 steps (rows: t0 and 512 steps), then the final one
    assert seen["blocks"] == [(513, False), (601, True)]
