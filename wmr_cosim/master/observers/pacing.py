"""Real-time pacing: every macro step starts at its wall-clock time, and the run says how well.

Step ``k`` is *released* at ``wall0 + k * h / realtime``. After a step and its block work (the
results rows handed to the CSV writer, the NaN check, the progress bar: all in the step's
slack, before the wait), the pacer waits for the next release: it sleeps until
:attr:`PacingOptions.spin` seconds before it, then spins on the clock. A sleep alone wakes up
late by the scheduler's latency (tens of microseconds when idle, milliseconds under load);
the spin absorbs it. While a paced loop runs (:class:`RealtimeThread`, undone afterwards):

- the garbage collector is frozen and disabled: an automatic collection is a pause of up to
  milliseconds at an arbitrary step. Instead a young-generation collection (about 5 us after
  the freeze) runs in the slack after each block of steps, only when the slack allows it;
- the stepping thread runs at ``SCHED_FIFO`` priority :attr:`PacingOptions.priority`, pinned
  to :attr:`PacingOptions.cpu` if given, when the OS allows it (root, ``CAP_SYS_NICE`` or an
  ``ulimit -r``); the run's summary says what was and was not possible. A run more than
  :data:`DEMOTE_AFTER` behind gives the priority back (it cannot keep up; a real-time thread
  that never sleeps would starve the machine);
- the thread's timer slack is 1 ns (Linux adds up to 50 us to a normal thread's sleeps).

**Lateness** of a release: how long after it the step started (the pacer's wait returned, or
the previous step ended if that was later). A release more than :data:`OVERRUN_THRESHOLD`
late is an **overrun**. (Before, a step counted only when its work *ended* more than that after
the next release; that count is kept as ``finished_late``: it misses every late wake-up.) Both, with the percentiles of the lateness and of the time each step
kept the thread busy, go to the run's stats (:attr:`RunStats.pacing`).

Options (:class:`PacingOptions`) come from ``run(pacing=...)``, else from the environment:
``WMR_COSIM_RT_PRIORITY`` (1-99; 0: leave the scheduling alone; default 10),
``WMR_COSIM_RT_CPU`` (a CPU number; default: not pinned), ``WMR_COSIM_RT_SPIN`` (seconds,
default 0.00025; 0: sleep only), ``WMR_COSIM_RT_GC`` (1: freeze the collector, default; 0:
leave it alone). The hardware emulator (``wmr-cosim emulate-hardware``) uses the same
:class:`RealtimeThread`.
"""
from __future__ import annotations

import gc
import os
import sys
import time
from dataclasses import dataclass, fields, replace

from .base import Observer

#: Lateness below this is scheduling noise, not an overrun [s].
OVERRUN_THRESHOLD = 5e-5
#: A paced run this far behind its releases gives its real-time priority back [s].
DEMOTE_AFTER = 0.1
#: A young-generation collection runs after a block only with at least this much slack [s].
GC_MIN_SLACK = 3e-4
#: Every this many collections, the middle generation too (the objects promoted meanwhile). The
#: oldest is never collected in the loop: a full collection also empties the interpreter's free
#: lists (the next steps then allocate from malloc) and costs 60-150 us; after the loop the
#: collector runs normally again.
GC_MIDDLE_EVERY = 10

_ENV = {"priority": "WMR_COSIM_RT_PRIORITY", "cpu": "WMR_COSIM_RT_CPU", "spin": "WMR_COSIM_RT_SPIN",
        "gc": "WMR_COSIM_RT_GC"}


@dataclass(frozen=True)
class PacingOptions:
    """How a paced run (``realtime=...``) keeps its deadlines (see the module docstring)."""

    #: sleep until this long before each release, then spin [s]; 0: sleep only
    spin: float = 2.5e-4
    #: SCHED_FIFO priority of the stepping thread while paced (1-99); 0 or None: unchanged
    priority: int | None = 10
    #: pin the stepping thread to this CPU while paced; None: wherever the OS puts it
    cpu: int | None = None
    #: freeze and disable the garbage collector in the loop, collect in the slack
    gc: bool = True

    def __post_init__(self):
        if not (0.0 <= self.spin < 1.0):
            raise ValueError(f"pacing spin must be in [0, 1) s, got {self.spin!r}")
        if self.priority is not None and not (0 <= self.priority <= 99):
            raise ValueError(f"pacing priority must be 0-99 (0: normal scheduling), got {self.priority!r}")
        if self.cpu is not None and self.cpu < 0:
            raise ValueError(f"pacing cpu must be a CPU number >= 0, got {self.cpu!r}")

    @classmethod
    def from_env(cls, environ=None) -> "PacingOptions":
        """The defaults, overridden by ``WMR_COSIM_RT_*`` variables (a bad value: UserError)."""
        from ..errors import UserError

        env = os.environ if environ is None else environ
        kw = {}
        for name, var in _ENV.items():
            text = env.get(var, "").strip()
            if not text:
                continue
            try:
                if name == "spin":
                    kw[name] = float(text)
                elif name == "gc":
                    if text.lower() not in ("0", "1", "true", "false", "yes", "no", "on", "off"):
                        raise ValueError(text)
                    kw[name] = text.lower() in ("1", "true", "yes", "on")
                else:
                    kw[name] = int(text)
            except ValueError:
                raise UserError(f"${var}={text!r}: not a valid value (see `wmr_cosim.master.observers.pacing`)") \
                    from None
        try:
            return cls(**kw)
        except ValueError as e:
            raise UserError(f"${' / $'.join(_ENV.values())}: {e}") from None

    @classmethod
    def resolve(cls, given) -> "PacingOptions":
        """``run(pacing=...)``: None (the environment's), a PacingOptions, or a dict of fields
        (over the environment's)."""
        from ..errors import UserError

        if isinstance(given, PacingOptions):
            return given
        base = cls.from_env()
        if given is None:
            return base
        if not isinstance(given, dict):
            raise UserError(f"pacing must be a PacingOptions or a dict, got {type(given).__name__}")
        unknown = set(given) - {f.name for f in fields(cls)}
        if unknown:
            raise UserError(f"pacing: unknown option(s) {', '.join(sorted(unknown))} "
                            f"(known: {', '.join(f.name for f in fields(cls))})")
        try:
            return replace(base, **given)
        except ValueError as e:
            raise UserError(f"pacing: {e}") from None


_HOW_TO_RT = ("run as root, give the Python CAP_SYS_NICE (`sudo setcap cap_sys_nice+ep "
              "$(readlink -f .venv/bin/python)`) or allow it in /etc/security/limits.conf (rtprio)")


class RealtimeThread:
    """Real-time settings of the calling thread, and how to undo them.

    :meth:`apply` asks for SCHED_FIFO ``priority`` and the ``cpu`` affinity and sets the timer
    slack to 1 ns; what the OS refused is said in :attr:`notes`. :meth:`restore` puts
    everything back; :meth:`demote` gives the priority back early.
    """

    def __init__(self, priority: int | None = None, cpu: int | None = None):
        self.want_priority = priority or 0
        self.want_cpu = cpu
        self.priority = 0          # the SCHED_FIFO priority held now (0: normal scheduling)
        self.granted = 0           # the one granted by apply (kept after a demotion)
        self.cpu: int | None = None
        self.notes: list[str] = []
        self._old_sched = None
        self._old_affinity = None
        self._old_slack = None

    def apply(self) -> "RealtimeThread":
        if self.want_priority:
            try:
                old = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.want_priority))
            except AttributeError:
                self.notes.append(f"real-time priority not available on {sys.platform}: normal scheduling")
            except OSError as e:
                self.notes.append(f"real-time priority {self.want_priority} refused ({e.strerror or e}): "
                                  f"normal scheduling; to allow it, {_HOW_TO_RT}")
            else:
                self._old_sched = old
                self.priority = self.granted = self.want_priority
        if self.want_cpu is not None:
            try:
                old_aff = os.sched_getaffinity(0)
                os.sched_setaffinity(0, {self.want_cpu})
            except AttributeError:
                self.notes.append(f"CPU affinity not available on {sys.platform}: not pinned")
            except (OSError, ValueError) as e:
                avail = ""
                try:
                    avail = f"; CPUs available: {sorted(os.sched_getaffinity(0))}"
                except (AttributeError, OSError):
                    pass
                self.notes.append(f"cannot pin to CPU {self.want_cpu} ({getattr(e, 'strerror', None) or e}){avail}")
            else:
                self._old_affinity = old_aff
                self.cpu = self.want_cpu
        self._old_slack = _timer_slack(1)
        return self

    def demote(self, why: str) -> None:
        if self._old_sched is not None:
            self._restore_sched()
            self.notes.append(f"gave the real-time priority back: {why}")

    def _restore_sched(self) -> None:
        policy, param = self._old_sched
        self._old_sched = None
        self.priority = 0
        try:
            os.sched_setscheduler(0, policy, param)
        except OSError:
            pass

    def restore(self) -> None:
        if self._old_sched is not None:
            self._restore_sched()
        if self._old_affinity is not None:
            try:
                os.sched_setaffinity(0, self._old_affinity)
            except OSError:
                pass
            self._old_affinity = None
        if self._old_slack is not None:
            _timer_slack(self._old_slack)
            self._old_slack = None

    def describe(self) -> dict:
        """``{"policy", "priority", "cpu", "notes"}``: what the thread got (kept after a demotion)."""
        return {"policy": "SCHED_FIFO" if self.granted else "normal", "priority": self.granted,
                "cpu": self.cpu, "notes": list(self.notes)}

    def text(self) -> str:
        """One phrase for a summary line: "SCHED_FIFO priority 10, CPU 1" or "normal scheduling"."""
        parts = [f"SCHED_FIFO priority {self.granted}" if self.granted else "normal scheduling"]
        if self.cpu is not None:
            parts.append(f"CPU {self.cpu}")
        return ", ".join(parts)


def os_delays() -> dict | None:
    """Counters of time lost to the OS, for a before/after difference: ``run_queue`` (this thread
    runnable but waiting for a CPU, /proc/thread-self/schedstat) and ``steal`` (all CPUs: the
    hypervisor running something else, /proc/stat), in seconds; None where unavailable."""
    out = {}
    try:
        with open("/proc/thread-self/schedstat") as f:
            out["run_queue"] = int(f.read().split()[1]) * 1e-9
    except (OSError, ValueError, IndexError):
        pass
    try:
        with open("/proc/stat") as f:
            first = f.readline().split()
        if first and first[0] == "cpu" and len(first) > 8:
            out["steal"] = int(first[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, AttributeError):
        pass
    return out or None


def delays_since(before: dict | None) -> dict | None:
    after = os_delays()
    if before is None or after is None:
        return None
    return {k: after[k] - before[k] for k in after if k in before}


def _timer_slack(ns: int) -> int | None:
    """Set the calling thread's timer slack (Linux prctl); returns the old value, or None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        old = libc.prctl(30, 0, 0, 0, 0)     # PR_GET_TIMERSLACK
        if old < 0 or libc.prctl(29, ctypes.c_ulong(ns), 0, 0, 0) != 0:   # PR_SET_TIMERSLACK
            return None
        return old
    except (OSError, AttributeError):
        return None


class GcPause:
    """The garbage collector frozen and disabled for a real-time loop; :meth:`collect` runs the
    young generation (every :data:`GC_MIDDLE_EVERY` calls, the middle one too; about 5 us once
    frozen) and times it."""

    def __init__(self):
        self.active = False
        self.collections = 0
        self.time = 0.0
        self.max = 0.0
        self._was_enabled = gc.isenabled()

    def start(self) -> "GcPause":
        self._was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()     # the objects that exist now are never scanned again
        gc.disable()
        self.active = True
        return self

    def collect(self) -> float:
        t = time.perf_counter()
        self.collections += 1
        gc.collect(1 if self.collections % GC_MIDDLE_EVERY == 0 else 0)
        dt = time.perf_counter() - t
        self.time += dt
        if dt > self.max:
            self.max = dt
        return dt

    def stop(self) -> None:
        if self.active:
            self.active = False
            gc.unfreeze()
            if self._was_enabled:
                gc.enable()

    def describe(self) -> dict:
        return {"frozen": True, "collections": self.collections, "time": self.time, "max_pause": self.max}


class Pacer(Observer):
    """``realtime`` simulated seconds per wall second (see the module docstring); the figures go
    to the run's stats."""

    @classmethod
    def create(cls, ex):
        return cls(ex) if ex.realtime is not None else None

    def __init__(self, ex):
        super().__init__(ex)
        self.options = PacingOptions.resolve(getattr(ex, "pacing", None))
        self.rt: RealtimeThread | None = None
        self.gc: GcPause | None = None
        self._report = None

    def started(self) -> None:
        from wmr_cosim.components.hil import LatencyHistogram  # imported before the clock starts

        self._histogram = LatencyHistogram
        ex, opts = self.ex, self.options
        if opts.gc:
            self.gc = GcPause().start()
        self.rt = RealtimeThread(opts.priority, opts.cpu).apply()
        ex.pace = self._make_wait

    def _make_wait(self, wall0: float):
        """The wait after step k, until the release of step k + 1 (bound once per run)."""
        ex, opts, rt, gcp = self.ex, self.options, self.rt, self.gc
        perf, sleep = time.perf_counter, time.sleep
        period = ex.h / ex.realtime
        spin = opts.spin
        every = ex.block_steps
        t0, h = ex.t0, ex.h
        late_hist, busy_hist, wake_hist = self._histogram(), self._histogram(), self._histogram()
        late_add, busy_add, wake_add = late_hist.add, busy_hist.add, wake_hist.add
        threshold = OVERRUN_THRESHOLD
        overruns = 0
        finished_late = 0    # steps whose work ended past the next release (+ threshold)
        woke_late = 0        # overruns whose sleep returned past the release (+ threshold)
        worst = 0.0
        worst_k = -1
        waited = 0.0
        start = wall0        # when the current step started
        delays0 = os_delays()
        gc_pending = False
        demoted = False

        def wait(k: int) -> None:
            nonlocal overruns, finished_late, woke_late, worst, worst_k, waited, start
            nonlocal gc_pending, demoted
            now = perf()
            busy_add(now - start)
            target = wall0 + (k + 1) * period
            work_late = now - target > threshold
            if work_late:
                finished_late += 1
            woke = 0.0
            if gcp is not None:
                if (k + 1) % every == 0:
                    gc_pending = True
                if gc_pending and target - now > GC_MIN_SLACK:
                    gcp.collect()
                    gc_pending = False
                    now = perf()
            t_wait = now
            if now < target:
                wake = target - spin
                if now < wake:
                    sleep(wake - now)
                    woke = perf()
                    wake_add(woke - wake)
                while True:
                    now = perf()
                    if now >= target:
                        break
            late = now - target
            late_add(late)
            if late > worst:
                worst = late
                worst_k = k + 1
            if late > threshold:
                overruns += 1
                if not work_late and woke - target > threshold:
                    woke_late += 1
                if late > DEMOTE_AFTER and not demoted and rt.priority:
                    demoted = True
                    rt.demote(f"the run fell {1e3 * late:.0f} ms behind at t = {t0 + (k + 1) * h:.6g} s "
                              f"(a real-time thread that cannot keep up would starve the machine)")
            waited += now - t_wait
            start = now

        def report() -> None:
            stats = ex.stats
            stats.overruns, stats.worst_lateness, stats.pacing_wait = overruns, worst, waited
            stats.pacing = self._figures(period, overruns, finished_late, woke_late, late_hist, busy_hist,
                                         wake_hist, t0 + worst_k * h if worst_k >= 0 else None, waited, delays0)

        self._report = report
        return wait

    def _figures(self, period, overruns, finished_late, woke_late, late, busy, wake, worst_at, waited,
                 delays0) -> dict:
        n = late.n
        return {
            "factor": self.ex.realtime,
            "period": period,
            "spin": self.options.spin,
            "overrun_threshold": OVERRUN_THRESHOLD,
            "releases": n,
            "overruns": overruns,
            "overruns_per_10000": 1e4 * overruns / n if n else 0.0,
            "finished_late": finished_late,
            # Why each overrun was late: the step's own work ended past the release; else the
            # sleep before it returned past the release (the OS or the hypervisor woke the thread
            # late); else the thread lost the CPU while spinning (or a collection ran).
            # (a step whose work ended late is always an overrun: no wait follows it)
            "overrun_causes": {"work": finished_late, "late_wake_up": woke_late,
                               "while_spinning": overruns - finished_late - woke_late},
            "lateness": late.figures(),
            "worst_at": worst_at,
            "busy": busy.figures(),
            "sleep_overshoot": wake.figures(),
            "wait": waited,
            "scheduling": self.rt.describe(),
            "os_delays": delays_since(delays0),
            "gc": self.gc.describe() if self.gc is not None else {"frozen": False},
        }

    def finished(self) -> None:
        try:
            if self._report is not None:
                self._report()
        finally:
            if self.rt is not None:
                self.rt.restore()
            if self.gc is not None:
                self.gc.stop()
                self.ex.stats.gc_time = self.gc.time


__all__ = ["Pacer", "PacingOptions", "RealtimeThread", "GcPause", "OVERRUN_THRESHOLD"]
