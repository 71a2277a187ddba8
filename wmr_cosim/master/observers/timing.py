"""The time spent inside FMU calls, sampled per instance (the master's own overhead follows)."""
from __future__ import annotations

from .base import Observer
from .links import PREFIX as LINK_PREFIX

#: The time inside FMU calls is measured on one macro step in this many (a power of two).
TIMING_STRIDE = 8


class FmuTimer(Observer):
    """Per instance in stepping order: ``spent`` (seconds in timed calls) and ``calls`` (timed
    calls), which the algorithms fill in.

    Time inside the FMU calls is measured on one call in :data:`TIMING_STRIDE` of each
    instance (the last of each group, so not the first call, which warms caches up) and
    scaled to all its calls: a clock read around every call would add about 0.5 us per
    step to the loop it measures. Short runs are timed on every call, and so are the runs of a
    system with a hardware link (an instance with ``hil_*`` variables, see ``links``): a link's
    call time is heavy-tailed (a lost datagram costs a retry timeout, tens of ms, against a round
    trip of tens of us), so one call in eight scaled up can put more time inside the FMUs than
    the loop took. Against a network round trip the clock reads cost nothing.
    """

    def __init__(self, ex):
        super().__init__(ex)
        ex.timer = self
        sampled = ex.n_steps >= 64 * TIMING_STRIDE and not has_hardware_link(ex.system)
        self.stride_mask = TIMING_STRIDE - 1 if sampled else 0
        self.spent: list[float] = []
        self.calls: list[int] = []

    def started(self) -> None:
        n = len(self.ex.ordered)
        self.spent[:] = [0.0] * n
        self.calls[:] = [0] * n

    def finished(self) -> None:
        ex, stats = self.ex, self.ex.stats
        if not ex.ordered:
            return
        fmu_time = {}
        stride = 1
        for a, dt, n_timed in zip(ex.ordered, self.spent, self.calls):
            calls = -(-stats.steps // a.decimation)   # the sampled time, scaled to all calls
            fmu_time[a.name] = dt * calls / n_timed if n_timed else 0.0
            if n_timed:   # what the algorithm really timed (Jacobi times every call)
                stride = max(stride, round(calls / n_timed))
        stats.fmu_time_by_instance = fmu_time
        stats.fmu_time_stride = stride
        stats.fmu_time = sum(fmu_time.values())


def has_hardware_link(system) -> bool:
    """Whether an instance of ``system`` follows the hardware-link convention (``hil_*``)."""
    return any(v.startswith(LINK_PREFIX) for inst in system.instances.values() for v in inst.variables)
