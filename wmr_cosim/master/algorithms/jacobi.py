"""Jacobi: all inputs from the outputs at ``t_k``, then all steps, then all outputs.

With ``sampling = "newest"`` every connection has a one-step delay and the order is
irrelevant (the instances step in system-file order, all in one stage): libcosim's and ecos'
scheme. With ``sampling = "sampled"`` (default) the connections passed within the macro step
(``=>``, direct feedthrough) are honoured: the instances step in stages
(:meth:`System.stages`), each stage set from the values held at ``t_k`` and from the outputs
of the stages before it, so the results equal Gauss-Seidel's. Timed on every step: Jacobi is
the slower, checking algorithm anyway.
"""
from __future__ import annotations

from .base import Algorithm, step_plan


class Jacobi(Algorithm):
    name = "jacobi"
    checks_outputs_itself = True

    def order(self, system) -> list[str]:
        if system.sampling != "sampled":
            return list(system.instances)
        stage = system.stages()
        return sorted(system.execution_order(), key=stage.__getitem__)

    def prepare(self, ex):
        from fmpy.fmi1 import FMICallException
        from numpy import copyto

        from ..instance import FmuCallRaised

        plan = step_plan(ex)
        t0, h, n_steps = ex.t0, ex.h, ex.n_steps
        current = ex.current
        spent, timed_calls = ex.timer.spent, ex.timer.calls
        vreal = ex.layout.values["r"]
        held = [(ex.layout.held[kind], ex.layout.values[kind]) for kind in ex.layout.held_kinds]
        check_instance = ex.finiteness.check_instance
        system = ex.system
        stage_of = system.stages() if system.sampling == "sampled" else {}
        stage_ids = [stage_of.get(p[1], 0) for p in plan]
        n_stages = max(stage_ids) + 1   # a system has at least one instance (load_system refuses none)
        from math import isfinite
        from time import perf_counter as perf

        def step(k: int) -> None:
            t = t0 + k * h
            for dst, src in held:
                copyto(dst, src)
            for s in range(n_stages):
                active = [(i, p) for i, p in enumerate(plan) if stage_ids[i] == s and k % p[2] == 0]
                for i, p in active:
                    current[:] = [p[1], "fmi2SetXxx"]
                    ta = perf()
                    p[0].set_inputs()
                    spent[i] += perf() - ta
                    timed_calls[i] += 1
                for i, (slot, name, dec, hn, setters, getters, comp, do_step, a, b) in active:
                    current[:] = [name, "fmi2DoStep"]
                    if k + dec > n_steps:
                        hn = (n_steps - k) * h
                    ta = perf()
                    try:
                        status = do_step(comp, t, hn, 1)
                    except Exception as e:
                        raise FmuCallRaised("fmi2DoStep", e) from e
                    spent[i] += perf() - ta
                    if status > 1:
                        raise FMICallException("fmi2DoStep", status)
                for i, (slot, name, dec, hn, setters, getters, comp, do_step, a, b) in active:
                    current[:] = [name, "fmi2GetXxx"]
                    ta = perf()
                    slot.get_outputs()
                    spent[i] += perf() - ta
                    if b > a and not isfinite(vreal[a:b] @ vreal[a:b]):
                        check_instance(slot, t + hn)

        return step
