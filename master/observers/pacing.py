"""Real-time pacing: each macro step ends no earlier than its wall-clock slot."""
from __future__ import annotations

import time

from .base import Observer

#: Lateness below this is scheduling noise, not an overrun [s].
OVERRUN_THRESHOLD = 5e-5


class Pacer(Observer):
    """``realtime`` simulated seconds per wall second; overruns and the worst lateness go to
    the run's stats."""

    @classmethod
    def create(cls, ex):
        return cls(ex) if ex.realtime is not None else None

    def started(self) -> None:
        ex = self.ex
        stats = ex.stats
        perf, sleep = time.perf_counter, time.sleep
        wall0 = perf()
        h, realtime = ex.h, ex.realtime

        def on_step(k: int) -> None:
            target = wall0 + (k + 1) * h / realtime
            now = perf()
            if now < target:
                sleep(target - now)
            else:
                late = now - target
                if late > OVERRUN_THRESHOLD:
                    stats.overruns += 1
                    if late > stats.worst_lateness:
                        stats.worst_lateness = late

        self.on_step = on_step
