"""What a run did and how long it took (:class:`RunStats`, left in ``System.stats``)."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

#: ``format`` and ``version`` of :meth:`RunStats.to_dict` (``wmr-cosim run --summary``).
SUMMARY_FORMAT = "wmr-cosim-run-summary"
SUMMARY_VERSION = 1


@dataclass
class RunStats:
    """What a run did and how long it took.

    Times are wall-clock seconds.  ``overhead`` is the stepping loop's time outside FMU
    calls and outside the pacer's waits (gathering inputs, recording, handing rows to the
    CSV writer, bookkeeping), i.e. the master's own cost.
    """

    steps: int = 0                 # base steps completed
    n_steps: int = 0               # base steps requested
    step: float = 0.0              # base step h [s]
    t_end: float = 0.0             # simulation time reached [s]
    setup_time: float = 0.0        # extract, instantiate, initialize
    loop_time: float = 0.0         # the stepping loop, recording and pacing waits included
    fmu_time: float = 0.0          # inside FMU calls during the loop (sampled)
    fmu_time_stride: int = 1       # the calls were timed one in this many (1: every call)
    fmu_time_by_instance: dict[str, float] = field(default_factory=dict)
    record_time: float = 0.0       # block work in the loop: rows to the CSV writer, NaN check, progress
    finish_time: float = 0.0       # after the loop: last rows to disk, FMUs freed
    realtime_factor: float | None = None   # the pacing asked for (None: not paced)
    overruns: int = 0              # releases a paced step started more than 50 us after
    worst_lateness: float = 0.0    # s
    pacing_wait: float = 0.0       # s the pacer slept and spun (not overhead)
    gc_time: float = 0.0           # s of garbage collection the pacer ran in the slack
    pacing: dict | None = None     # the pacer's figures (observers.pacing), None unless paced
    links: dict[str, dict] = field(default_factory=dict)   # hardware links by instance (observers.links)
    stopped_by: str | None = None  # None, "error", "interrupt" or "terminated" (an FMU asked to stop)
    terminated: str | None = None  # which instance asked to end the run, and when
    results_path: Path | None = None

    @property
    def overhead(self) -> float:
        return max(self.loop_time - self.fmu_time - self.pacing_wait, 0.0)

    @property
    def overhead_per_step_us(self) -> float:
        return self.overhead / self.steps * 1e6 if self.steps else float("nan")

    @property
    def busy_time(self) -> float:
        """The loop's time minus the pacer's waits."""
        return max(self.loop_time - self.pacing_wait, 0.0)

    @property
    def realtime_ratio(self) -> float:
        """Simulated time over wall time of the loop (how much faster than real time)."""
        return (self.steps * self.step) / self.loop_time if self.loop_time > 0 else float("inf")

    def ended(self, error: str | None = None) -> str:
        """"completed", "error", "interrupted" or "incomplete" (stopped early, no error known)."""
        if self.stopped_by == "interrupt":
            return "interrupted"
        if self.stopped_by == "terminated":
            return "terminated"
        if self.stopped_by == "error" or error is not None:
            return "error"
        return "completed" if self.steps == self.n_steps else "incomplete"

    def summary(self) -> list[str]:
        busy = self.busy_time
        lines = [
            f"{self.steps} steps of {self.step:g} s to t = {self.t_end:g} s in "
            f"{self.loop_time:.3f} s wall ({self.realtime_ratio:.1f}x real time), "
            f"set-up {self.setup_time:.3f} s, finish {self.finish_time:.3f} s",
            f"inside FMUs {self.fmu_time:.3f} s ({self._timed_how()}; "
            + ", ".join(f"{k} {v:.3f}" for k, v in self.fmu_time_by_instance.items())
            + f"); master overhead {self.overhead_per_step_us:.1f} us/step "
            f"({100 * self.overhead / busy if busy else 0:.0f} % of the "
            f"{'time not spent waiting' if self.pacing_wait else 'loop'}), "
            f"block work (rows to the CSV writer, NaN check, progress) "
            f"{1e6 * self.record_time / max(self.steps, 1):.1f} us/step",
        ]
        if self.terminated:
            lines.append(f"ended early: {self.terminated}")
        if self.realtime_factor is not None:
            lines += _pacing_lines(self)
        for name, link in self.links.items():
            lines.append(_link_line(name, link))
        return lines

    def _timed_how(self) -> str:
        return "every call timed" if self.fmu_time_stride <= 1 else f"sampled, 1 call in {self.fmu_time_stride}"

    def to_dict(self, *, system: str | Path | None = None, error: str | None = None) -> dict:
        """The run summary as plain JSON types (``wmr-cosim run --summary FILE.json``).

        Every time in seconds. Keys: ``format``, ``version``, ``system``, ``results``,
        ``ended`` ("completed", "error", "interrupted", "incomplete"), ``error`` (the message or
        None), ``steps``, ``steps_requested``, ``step``, ``t_end``, ``wall_time`` (set-up + loop
        + finish), ``times`` (``setup``, ``loop``, ``finish``, ``fmu``, ``overhead``,
        ``block_work``, ``pacing_wait``, ``gc``), ``realtime_ratio`` (simulated s per wall s of the
        loop), ``realtime_factor`` (the pacing asked for, None if unpaced), ``overhead_per_step``,
        ``overhead_fraction`` (of the loop's time not spent waiting), ``fmu_time_by_instance``,
        ``fmu_time_stride`` (FMU calls were timed one in this many and scaled; 1: every call),
        ``pacing`` (None unless paced: ``period``, ``spin``, ``overrun_threshold``, ``releases``,
        ``overruns``, ``overruns_per_10000``, ``finished_late`` (steps whose work ended more than the
        threshold after the next release: the count before issue 17), ``overrun_causes`` (``work``,
        ``late_wake_up``, ``while_spinning``: why each overrun was late), ``lateness`` and ``busy`` as ``p50``, ``p99``,
        ``p99.9``, ``max``, ``mean``, ``n``, ``sleep_overshoot`` (the same figures: how late
        each sleep before the spin woke up), ``worst_at``, ``wait``, ``scheduling`` (``policy``,
        ``priority``, ``cpu``, ``notes``), ``os_delays`` (``run_queue``: the stepping thread
        runnable but waiting for a CPU; ``steal``: hypervisor steal, all CPUs; Linux only), ``gc``)
        and ``links`` (per hardware-link instance:
        ``endpoint``, ``mode``, ``steps``, ``counters``, ``stale_fraction``, ``rtt``).
        """
        busy = self.busy_time
        d = {
            "format": SUMMARY_FORMAT,
            "version": SUMMARY_VERSION,
            "system": None if system is None else str(system),
            "results": None if self.results_path is None else str(self.results_path),
            "ended": self.ended(error),
            "error": error,
            "steps": self.steps,
            "steps_requested": self.n_steps,
            "step": self.step,
            "t_end": self.t_end,
            "wall_time": self.setup_time + self.loop_time + self.finish_time,
            "times": {"setup": self.setup_time, "loop": self.loop_time, "finish": self.finish_time,
                      "fmu": self.fmu_time, "overhead": self.overhead, "block_work": self.record_time,
                      "pacing_wait": self.pacing_wait, "gc": self.gc_time},
            "realtime_ratio": self.realtime_ratio,
            "realtime_factor": self.realtime_factor,
            "overhead_per_step": self.overhead / self.steps if self.steps else None,
            "overhead_fraction": self.overhead / busy if busy else None,
            "fmu_time_by_instance": dict(self.fmu_time_by_instance),
            "fmu_time_stride": self.fmu_time_stride,
            "pacing": self.pacing,
            "links": self.links,
        }
        return _plain(d)

    def write_json(self, path: str | Path, **kw) -> Path:
        """Write :meth:`to_dict` to ``path`` (its folder is created)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(**kw), indent=2) + "\n")
        return path


def _plain(obj):
    """JSON-safe copy: non-finite floats become None, tuples lists, keys strings."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    try:
        return _plain(obj.item())   # numpy scalars
    except AttributeError:
        return str(obj)


def _us(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    us = 1e6 * seconds
    return f"{us:.0f} us" if us < 1000 else f"{us / 1000:.3g} ms"


def _figures(f: dict) -> str:
    return f"p50 {_us(f['p50'])}, p99 {_us(f['p99'])}, p99.9 {_us(f['p99.9'])}, max {_us(f['max'])}"


def _pacing_lines(st: RunStats) -> list[str]:
    p = st.pacing
    if p is None:   # paced, but the loop never started
        return [f"real-time pacing x{st.realtime_factor:g}: {st.overruns} overruns, "
                f"worst lateness {1e3 * st.worst_lateness:.3f} ms"]
    sched = p["scheduling"]
    how = f"SCHED_FIFO priority {sched['priority']}" if sched["policy"] == "SCHED_FIFO" else "normal scheduling"
    if sched["cpu"] is not None:
        how += f", CPU {sched['cpu']}"
    gcd = p["gc"]
    how += (f", collector frozen ({gcd['collections']} collections in the slack, longest {_us(gcd['max_pause'])})"
            if gcd.get("frozen") else ", collector not frozen")
    worst_at = f" at t = {p['worst_at']:.6g} s" if p.get("worst_at") is not None else ""
    lines = [
        f"real-time pacing x{st.realtime_factor:g} (period {_us(p['period'])}, spin {_us(p['spin'])}; {how})",
        f"  lateness {_figures(p['lateness'])}{worst_at}; {p['overruns']} overruns (> {_us(p['overrun_threshold'])}) "
        f"= {p['overruns_per_10000']:.1f} per 10,000 steps" + _causes(p.get("overrun_causes"), p["overruns"]),
        f"  busy per step {_figures(p['busy'])}; sleeps woke late by {_figures(p['sleep_overshoot'])}",
    ]
    od = p.get("os_delays") or {}
    if od:
        lines[-1] += ("; lost to the OS: " + ", ".join(
            f"{'waiting for a CPU' if k == 'run_queue' else 'hypervisor steal (all CPUs)'} {_us(v)}"
            for k, v in od.items()))
    lines += [f"  real-time: {note}" for note in sched["notes"]]
    return lines


def _causes(c: dict | None, n: int) -> str:
    """ "(3 the step's work, 40 woken late, 2 while spinning)" for n > 0 overruns."""
    if not c or not n:
        return ""
    return (f" ({c['work']} the step's own work, {c['late_wake_up']} woken late by the OS, "
            f"{c['while_spinning']} lost the CPU while spinning)")


def _link_line(name: str, link: dict) -> str:
    c = link.get("counters", {})
    parts = []
    for k, v in c.items():
        parts.append(f"{k} {v}")
        if k == "stale" and link.get("stale_fraction") is not None:
            parts[-1] += f" ({100 * link['stale_fraction']:.2f} % of steps)"
    rtt = link.get("rtt", {})
    where = ", ".join(x for x in (link.get("endpoint"), link.get("mode")) if x)
    text = f"link {name}" + (f" ({where})" if where else "") + ": " + ", ".join(parts)
    if rtt.get("p50") is not None and rtt.get("max"):
        text += f"; round trip {_figures({k: rtt.get(k) for k in ('p50', 'p99', 'p99.9', 'max')})}"
    return text
