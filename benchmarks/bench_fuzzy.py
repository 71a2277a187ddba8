"""Benchmark: fuzzy IN estimation, fast path against scikit-fuzzy's ControlSystemSimulation.

Prints microseconds per call; asserts nothing about time (target: fast path <= 10 us).
"""
import time
import warnings

import numpy as np

from wmr_cosim.components.fuzzy import FuzzyInertia, reference_simulation


def per_call_us(fn, xs, repeat=3):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for v in xs:
            fn(v)
        best = min(best, (time.perf_counter() - t0) / len(xs))
    return best * 1e6


def main():
    xs = np.random.default_rng(0).uniform(-1.2, 1.2, 20000).tolist()
    t0 = time.perf_counter()
    fast = FuzzyInertia()
    build = time.perf_counter() - t0
    sim = reference_simulation()

    def ref(v):
        sim.input["sin_phi_error"] = v
        sim.compute()
        return sim.output["IN_R"], sim.output["IN_L"]

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        ref_us = per_call_us(ref, xs[:300], repeat=1)
    print(f"fuzzy IN fast path : {per_call_us(fast.from_input, xs):8.3f} us/call (target <= 10 us)")
    print(f"fuzzy IN estimate(): {per_call_us(fast.estimate, xs):8.3f} us/call (with sin and scaling)")
    print(f"scikit-fuzzy       : {ref_us:8.1f} us/call (ControlSystemSimulation.compute)")
    print(f"fast path table build: {build * 1e3:.0f} ms (once per controller instance)")


if __name__ == "__main__":
    main()
