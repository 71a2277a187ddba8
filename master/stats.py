"""What a run did and how long it took (:class:`RunStats`, left in ``System.stats``)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class RunStats:
    """What a run did and how long it took.

    Times are wall-clock seconds.  ``overhead`` is the stepping loop's time outside FMU
    calls (gathering inputs, recording, writing the CSV, bookkeeping), i.e. the
    master's own cost.
    """

    steps: int = 0                 # base steps completed
    n_steps: int = 0               # base steps requested
    step: float = 0.0              # base step h [s]
    t_end: float = 0.0             # simulation time reached [s]
    setup_time: float = 0.0        # extract, instantiate, initialize
    loop_time: float = 0.0         # the stepping loop, recording included
    fmu_time: float = 0.0          # inside FMU calls during the loop
    fmu_time_by_instance: dict[str, float] = field(default_factory=dict)
    record_time: float = 0.0       # handing rows to the CSV writer during the loop
    finish_time: float = 0.0       # after the loop: last rows to disk, FMUs freed
    realtime_factor: float | None = None
    overruns: int = 0              # macro steps that finished after their wall-clock slot
    worst_lateness: float = 0.0    # s
    stopped_by: str | None = None  # None, "error" or "interrupt"
    results_path: Path | None = None

    @property
    def overhead(self) -> float:
        return max(self.loop_time - self.fmu_time, 0.0)

    @property
    def overhead_per_step_us(self) -> float:
        return self.overhead / self.steps * 1e6 if self.steps else float("nan")

    @property
    def realtime_ratio(self) -> float:
        """Simulated time over wall time of the loop (how much faster than real time)."""
        return (self.steps * self.step) / self.loop_time if self.loop_time > 0 else float("inf")

    def summary(self) -> list[str]:
        lines = [
            f"{self.steps} steps of {self.step:g} s to t = {self.t_end:g} s in "
            f"{self.loop_time:.3f} s wall ({self.realtime_ratio:.1f}x real time), "
            f"set-up {self.setup_time:.3f} s, finish {self.finish_time:.3f} s",
            f"inside FMUs {self.fmu_time:.3f} s (sampled; "
            + ", ".join(f"{k} {v:.3f}" for k, v in self.fmu_time_by_instance.items())
            + f"); master overhead {self.overhead_per_step_us:.1f} us/step "
            f"({100 * self.overhead / self.loop_time if self.loop_time else 0:.0f} %), "
            f"of which CSV {1e6 * self.record_time / max(self.steps, 1):.1f} us/step",
        ]
        if self.realtime_factor is not None:
            lines.append(f"real-time pacing x{self.realtime_factor:g}: {self.overruns} overruns, "
                         f"worst lateness {1e3 * self.worst_lateness:.3f} ms")
        return lines
