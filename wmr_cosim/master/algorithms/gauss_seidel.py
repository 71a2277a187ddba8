"""Gauss-Seidel: the instances step one after the other, in the execution order.

For each macro step, in :meth:`System.execution_order`, each instance gets its inputs, steps,
and its outputs are read. What an input gets depends on the system's ``sampling``:

- ``"sampled"`` (default): the outputs at ``t_k``, held at the start of the macro step (one
  copy of the global arrays per step), except on connections passed within the step (``=>``,
  direct feedthrough), which take the value their producer, stepped earlier, computed in
  this step;
- ``"newest"``: the newest outputs (already at ``t_{k+1}`` for producers that stepped before
  it in this macro step, at ``t_k`` for the others). In a feedback loop the instance that
  comes later sees the earlier one's new outputs, the earlier one sees the later one's
  outputs of the previous step.
"""
from __future__ import annotations

from .base import Algorithm, step_plan


class GaussSeidel(Algorithm):
    name = "gauss-seidel"

    def order(self, system) -> list[str]:
        return system.execution_order()

    def prepare(self, ex):
        from fmpy.fmi1 import FMICallException

        from ..instance import FmuCallRaised

        # Everything the step touches is bound to closure variables once: attribute and
        # global look-ups are a measurable part of a few-microsecond step.
        plan = step_plan(ex)
        t0, h, n_steps = ex.t0, ex.h, ex.n_steps
        current = ex.current
        spent, timed_calls, stride_mask = ex.timer.spent, ex.timer.calls, ex.timer.stride_mask
        from time import perf_counter as perf

        from numpy import copyto

        held = [(ex.layout.held[kind], ex.layout.values[kind]) for kind in ex.layout.held_kinds]
        held_r = held[0] if len(held) == 1 else None

        def step(k: int) -> None:
            t = t0 + k * h
            i = -1
            if held_r is not None:
                copyto(*held_r)
            else:
                for dst, src in held:
                    copyto(dst, src)
            timed_step = k & stride_mask == stride_mask
            for slot, name, dec, hn, setters, getters, comp, do_step, a, b in plan:
                i += 1
                if dec == 1:
                    timed = timed_step
                elif k % dec:
                    continue
                else:
                    timed = (k // dec) & stride_mask == stride_mask
                current[0] = name
                # Gather before starting the clock: numpy's work is the master's.
                for idx, buf, src, fn, args in setters:
                    if idx is not None:
                        src.take(idx, out=buf)
                if timed:
                    ta = perf()
                # (A try block costs nothing until something raises; `call` is a local.)
                try:
                    call = "fmi2SetXxx"
                    for idx, buf, src, fn, args in setters:
                        status = fn(*args)
                        if status > 1:
                            current[1] = call
                            raise FMICallException(call, status)
                    if k + dec > n_steps:
                        hn = (n_steps - k) * h
                    call = "fmi2DoStep"
                    status = do_step(comp, t, hn, 1)
                    if status > 1:
                        current[1] = call
                        raise FMICallException(call, status)
                    call = "fmi2GetXxx"
                    for fn, args in getters:
                        status = fn(*args)
                        if status > 1:
                            current[1] = call
                            raise FMICallException(call, status)
                except FMICallException:
                    raise
                except Exception as e:
                    raise FmuCallRaised(call, e) from e
                if timed:
                    spent[i] += perf() - ta
                    timed_calls[i] += 1

        return step
