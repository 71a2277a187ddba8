"""A hardware emulator: the WMR plant behind the ``RemotePlant`` UDP protocol, with link faults.

``wmr-cosim emulate-hardware --port P [--lockstep]`` runs :class:`HardwareEmulator`: the
protocol-v2 robot side of :mod:`.robot` (sessions bound to one peer, limits, refusals; see
``docs/hil.md``) with ``WmrPlant`` as its plant, a UDP socket, its own clock and fault injection:

* **lockstep** (``--lockstep``): each new COMMAND of the session steps the plant once over
  [time, time + h] and is answered by one MEASUREMENT; a resent command is answered again from
  the cached reply without stepping.
* **real time** (default): while a session is open the plant steps every ``period`` seconds
  of the wall clock with the newest torques and streams a MEASUREMENT to the peer after each.

Fault injection: ``loss`` (percent of datagrams dropped, each direction independently, seeded),
``delay`` + uniform ``jitter`` on every reply, and ``disconnect_at`` (emulator time from which
it neither receives nor sends: a cable pulled). Binds to 127.0.0.1 unless another host is given.
"""
from __future__ import annotations

import heapq
import math
import os
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field

from wmr_cosim.components import hil
from wmr_cosim.components.hil import LatencyHistogram, format_us
from wmr_cosim.components.plant import WmrParams, WmrPlant

from .robot import SESSION, Robot, RobotConfig, RobotStats

#: Lockstep: commands closer together than this come back to back (an unpaced host); they are
#: spun for only when the emulator may use more than one CPU (on one CPU, a spinning emulator at
#: real-time priority would keep the host from sending the command it waits for) [s].
PREDICT_MIN_INTERVAL = 4e-4
#: Idle time needed to run a young-generation collection (collector frozen) [s].
GC_MIN_IDLE = 3e-4
#: Steps (ticks or commands) between two collections.
GC_EVERY = 1000


@dataclass
class EmulatorStats(RobotStats):
    """The emulator's counters: the robot side's (:class:`~.robot.RobotStats`), its faults, and
    its timing: ``turnaround`` (lockstep: a new COMMAND read -> its MEASUREMENT sent),
    ``tick_lateness`` (real time: how late each tick of the plant's clock ran),
    ``caught_spinning`` (messages read while polling, not after a blocking wait)."""

    sent: int = 0
    dropped_in: int = 0        # injected loss, host -> emulator
    dropped_out: int = 0       # injected loss, emulator -> host
    caught_spinning: int = 0   # messages read while polling (before a tick or an expected command)
    gc_collections: int = 0    # young-generation collections run in idle time (collector frozen)
    disconnected: bool = False
    turnaround: LatencyHistogram = field(default_factory=LatencyHistogram, repr=False)
    tick_lateness: LatencyHistogram = field(default_factory=LatencyHistogram, repr=False)

    def counters(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if not isinstance(v, LatencyHistogram)}

    def summary(self) -> str:
        text = ", ".join(f"{k} {v}" for k, v in self.counters().items())
        for name, hist in (("lockstep turnaround", self.turnaround), ("tick lateness", self.tick_lateness)):
            if hist.n:
                f = hist.figures()
                text += (f"; {name} p50 {format_us(f['p50'])}, p99 {format_us(f['p99'])}, "
                         f"p99.9 {format_us(f['p99.9'])}, max {format_us(f['max'])}")
        return text


class HardwareEmulator:
    """The plant component behind the UDP protocol; see the module docstring.

    Parameters
    ----------
    params : WmrParams, optional
        The emulated robot.
    host, port : str, int
        Address to bind (port 0: a free port; read :attr:`address`).
    lockstep : bool
        Step once per command instead of on the wall clock.
    period : float
        Real time: the plant's step [s].
    loss : float
        Percent of datagrams dropped in each direction.
    delay, jitter : float
        Every reply leaves ``delay + U(0, jitter)`` seconds late.
    disconnect_at : float, optional
        Emulator time [s] (the plant's clock) from which the link is dead.
    seed : int
        Seed of the fault generator.
    priority, cpu : int, optional
        While serving: SCHED_FIFO priority (0: normal scheduling) and a CPU to pin to, when
        the OS allows it (``wmr_cosim.master.observers.pacing.RealtimeThread``).
    spin : float
        Poll without sleeping from this long [s] before each tick (real time), each delayed
        reply and each expected command (lockstep: commands at least
        :data:`PREDICT_MIN_INTERVAL` apart, predicted from their spacing; back-to-back ones too
        when it may use more than one CPU), so the emulator is
        awake when it must act. 0: always block (the default: an emulator in a thread of the
        host's process must not hold the interpreter).
    freeze_gc : bool
        Freeze and disable the garbage collector while serving (a collection of the young
        generation runs in idle time); for a process of its own (``emulate-hardware``).
    **robot
        The robot side's limits and options (:class:`~.robot.RobotConfig`: ``tau_max``,
        ``max_step``, ``max_time_jump``, ``watchdog``, ``session_timeout``, ``key``).
    """

    def __init__(self, params: WmrParams | None = None, *, host: str = "127.0.0.1", port: int = 0,
                 lockstep: bool = False, period: float = 1e-3, loss: float = 0.0, delay: float = 0.0,
                 jitter: float = 0.0, disconnect_at: float | None = None, seed: int = 0,
                 priority: int = 0, cpu: int | None = None, spin: float = 0.0, freeze_gc: bool = False,
                 allow_unauthenticated: bool = False, **robot):
        if not 0.0 <= loss <= 100.0:
            raise ValueError(f"loss must be a percentage in [0, 100], got {loss!r}")
        if not (period > 0.0 and math.isfinite(period)):
            raise ValueError(f"period must be > 0 s, got {period!r}")
        if delay < 0.0 or jitter < 0.0:
            raise ValueError(f"delay and jitter must be >= 0 s, got {delay!r}, {jitter!r}")
        if not (0.0 <= spin < 1.0):
            raise ValueError(f"spin must be in [0, 1) s, got {spin!r}")
        if not (0 <= priority <= 99):
            raise ValueError(f"priority must be 0-99 (0: normal scheduling), got {priority!r}")
        self.priority, self.cpu, self.spin, self.freeze_gc = priority, cpu, spin, freeze_gc
        self.rt = None             # RealtimeThread once serving (realtime_setup)
        self._gc = None
        self._last_cmd_at = None   # lockstep: when the last new command was read
        self._cmd_interval = None  # lockstep: their spacing (moving average)
        self._t_read = 0.0
        self.params = params if params is not None else WmrParams()
        self.lockstep = lockstep
        self.period = period
        self.loss = loss / 100.0
        self.delay = delay
        self.jitter = jitter
        self.disconnect_at = disconnect_at
        self.rng = random.Random(seed)
        self.stats = EmulatorStats()
        try:
            config = RobotConfig(lockstep=lockstep, period=period, **robot)
        except TypeError as e:
            raise ValueError(str(e)) from None
        if not hil.is_loopback(host) and config.key is None and not allow_unauthenticated:
            raise ValueError(f"{host} is beyond loopback: give a shared key (--key-file) or say "
                             f"--allow-unauthenticated")
        self.robot = Robot(self._make_plant, config, self.stats)
        self._queue: list = []     # (due, n, data, addr) for delayed replies
        self._n = 0
        self._stop = threading.Event()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()

    # -- life cycle ----------------------------------------------------------------------------
    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        self.close()

    def stop(self) -> None:
        self._stop.set()

    def start_thread(self) -> threading.Thread:
        """Serve in a daemon thread (for tests); :meth:`stop` ends it."""
        th = threading.Thread(target=self.serve, name="hardware-emulator", daemon=True)
        th.start()
        self._thread = th
        return th

    def join(self, timeout: float = 5.0) -> None:
        th = getattr(self, "_thread", None)
        if th is not None:
            th.join(timeout)

    @property
    def dead(self) -> bool:
        if self.disconnect_at is not None and self.plant.t >= self.disconnect_at - 1e-12:
            self.stats.disconnected = True
            return True
        return False

    def realtime_setup(self) -> str:
        """Apply the real-time settings (priority, CPU, collector) to the calling thread; returns
        what was done, in words. :meth:`serve` calls it if nobody did."""
        from wmr_cosim.master.observers.pacing import GcPause, RealtimeThread

        if self.rt is None:
            self.rt = RealtimeThread(self.priority, self.cpu).apply()
            if self.freeze_gc:
                self._gc = GcPause().start()
        parts = [self.rt.text(), f"spin {format_us(self.spin)}" if self.spin else "no spinning",
                 "collector frozen" if self._gc is not None else "collector normal"]
        return "; ".join([", ".join(parts)] + self.rt.notes)

    def _realtime_restore(self) -> None:
        if self._gc is not None:
            self._gc.stop()
            self.stats.gc_collections = self._gc.collections
            self._gc = None
        if self.rt is not None:
            self.rt.restore()

    def serve(self, duration: float | None = None) -> EmulatorStats:
        """Serve until :meth:`stop` (or ``duration`` seconds of wall clock).

        Waits block in select on the socket, up to the next deadline (a tick, a delayed reply
        due, an expected lockstep command) minus ``spin``; from there the loop polls the socket
        without sleeping until the deadline (for a command: until it arrives or ``spin`` after
        it was expected), so it is awake when it must act rather than woken late.
        """
        self.realtime_setup()
        try:
            return self._serve(duration)
        finally:
            self._realtime_restore()

    def _serve(self, duration: float | None) -> EmulatorStats:
        perf = time.perf_counter
        inf = math.inf
        end = inf if duration is None else perf() + duration
        next_tick = None
        spin = self.spin
        stop = self._stop
        stats = self.stats
        tick_late = stats.tick_lateness.add
        queue = self._queue
        sock = self.sock
        gcp = self._gc
        gc_at = 0          # stats.steps at the last collection
        try:
            several_cpus = len(os.sched_getaffinity(0)) > 1
        except (AttributeError, OSError):
            several_cpus = (os.cpu_count() or 1) > 1
        while not stop.is_set():
            now = perf()
            if now >= end:
                break
            self.robot.expire(now)
            if not self.lockstep and self.streaming:
                if next_tick is None:
                    next_tick = now + self.period
                if now >= next_tick:
                    tick_late(now - next_tick)
                    self._tick(now)
                    next_tick += self.period
                    if now - next_tick > 0.1:  # fell far behind (suspended): do not burst
                        next_tick = now + self.period
                    continue
            else:
                next_tick = None
            if queue:
                self._flush_queue(now)
            # Windows to be awake (polling) in: before a tick or a delayed reply (up to it), and
            # around a command expected in lockstep (+-spin); otherwise block until the next one.
            wake = min(end, now + 0.05)
            poll = False
            if spin:
                windows = []
                if next_tick is not None:
                    windows.append((next_tick - spin, next_tick))
                if queue:
                    windows.append((queue[0][0] - spin, queue[0][0]))
                iv = self._cmd_interval
                if self.lockstep and iv is not None and (iv >= PREDICT_MIN_INTERVAL or several_cpus):
                    expected = self._last_cmd_at + iv
                    windows.append((expected - spin, expected + spin))
                for a, b in windows:
                    if a <= now < b:
                        poll = True
                        break
                    if now < a < wake:
                        wake = a
            else:
                if next_tick is not None and next_tick < wake:
                    wake = next_tick
                if queue and queue[0][0] < wake:
                    wake = queue[0][0]
            if poll:
                self._receive_all(spinning=True)
                continue
            if gcp is not None and stats.steps - gc_at >= GC_EVERY and wake - now > GC_MIN_IDLE:
                gcp.collect()
                gc_at = stats.steps
                continue
            timeout = wake - perf()
            ready, _, _ = select.select([sock], [], [], timeout if timeout > 0.0 else 0.0)
            if ready:
                self._receive_all()
        return stats

    # -- messages ------------------------------------------------------------------------------
    def _receive_all(self, spinning: bool = False) -> int:
        """Read and handle every queued datagram; returns how many were read."""
        n = 0
        for n in range(1000):
            try:
                data, addr = self.sock.recvfrom(hil.MAX_SIZE)
            except (BlockingIOError, InterruptedError):
                return n
            except OSError:
                continue
            self._t_read = time.perf_counter()
            if spinning:
                self.stats.caught_spinning += 1
            if self.dead:
                self.stats.received += 1
                continue
            if self.loss and self.rng.random() < self.loss:
                self.stats.received += 1
                self.stats.dropped_in += 1
                continue
            self._handle(data, addr)
        return n + 1

    def _handle(self, data: bytes, addr) -> None:
        robot = self.robot
        replies = robot.receive(data, addr, self._t_read)
        for reply, to in replies:
            self._send(reply, to)
        if robot.new_command and self.lockstep:
            t_read = self._t_read
            if self._last_cmd_at is not None:
                gap = min(t_read - self._last_cmd_at, 0.1)
                iv = self._cmd_interval
                self._cmd_interval = gap if iv is None else iv + 0.125 * (gap - iv)
            self._last_cmd_at = t_read
            if replies and not self.dead:
                self.stats.turnaround.add(time.perf_counter() - t_read)

    def _make_plant(self, t0: float) -> WmrPlant:
        plant = WmrPlant(self.params)
        if t0:
            s = plant.get_state()
            s["t"] = t0
            plant.set_state(s)
        return plant

    @property
    def plant(self) -> WmrPlant:
        return self.robot.plant

    @property
    def streaming(self) -> bool:
        """Real time: a session is open, so the clock ticks and measurements flow."""
        return self.robot.state == SESSION

    def _tick(self, now: float) -> None:
        if self.dead:
            return
        for reply, to in self.robot.tick(now):
            self._send(reply, to)

    def _send(self, data: bytes, addr) -> None:
        if addr is None or self.dead:
            return
        if self.loss and self.rng.random() < self.loss:
            self.stats.dropped_out += 1
            return
        lag = self.delay + (self.rng.uniform(0.0, self.jitter) if self.jitter else 0.0)
        if lag > 0.0:
            self._n += 1
            heapq.heappush(self._queue, (time.perf_counter() + lag, self._n, data, addr))
            return
        self._sendto(data, addr)

    def _flush_queue(self, now: float) -> None:
        q = self._queue
        while q and q[0][0] <= now:
            _, _, data, addr = heapq.heappop(q)
            if not self.dead:
                self._sendto(data, addr)

    def _sendto(self, data: bytes, addr) -> None:
        try:
            self.sock.sendto(data, addr)
            self.stats.sent += 1
        except OSError:
            pass

    def to_dict(self, stopped_by: str | None = None) -> dict:
        """The counters and timing figures as plain JSON types (times in seconds)."""
        st = self.stats
        d = {"format": "wmr-cosim-emulator-summary", "version": 1,
             "address": f"udp://{self.address[0]}:{self.address[1]}",
             "mode": "lockstep" if self.lockstep else "realtime", "period": self.period,
             "stopped_by": stopped_by, "counters": st.counters(),
             "turnaround": st.turnaround.figures(), "tick_lateness": st.tick_lateness.figures(),
             "scheduling": self.rt.describe() if self.rt is not None else None, "spin": self.spin}
        return d

    def write_summary(self, path, stopped_by: str | None = None):
        import json
        from pathlib import Path

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(stopped_by), indent=2) + "\n")
        return path

    def describe(self) -> str:
        faults = [f"loss {100 * self.loss:g} %" if self.loss else "",
                  f"delay {1e3 * self.delay:g} ms" if self.delay else "",
                  f"jitter {1e3 * self.jitter:g} ms" if self.jitter else "",
                  f"disconnect at t = {self.disconnect_at:g} s" if self.disconnect_at is not None else ""]
        faults = ", ".join(f for f in faults if f) or "none"
        mode = "lockstep" if self.lockstep else f"real time, period {1e3 * self.period:g} ms"
        c = self.robot.config
        limits = (f"tau_max {c.tau_max:g} N m, max_step {c.max_step:g} s, "
                  + (f"max_time_jump {c.max_time_jump:g} s" if c.lockstep else f"watchdog {c.watchdog:g} s")
                  + f", session_timeout {c.session_timeout:g} s, " + ("key" if c.key else "no key"))
        return (f"emulated WMR on udp://{self.address[0]}:{self.address[1]} ({mode}; {limits}; faults: {faults}; "
                f"protocol v{hil.VERSION})")


def plant_params_from(system_file, instance: str = "plant") -> dict:
    """The ``[instances.<instance>.parameters]`` of a system file (for emulating that plant)."""
    import tomllib
    from pathlib import Path

    from wmr_cosim.master.errors import UserError

    path = Path(system_file)
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise UserError(f"{path}: cannot read the system file ({e})") from None
    inst = doc.get("instances", {}).get(instance)
    if inst is None:
        raise UserError(f"{path}: no instance '{instance}' to take the plant parameters from")
    return dict(inst.get("parameters", {}))


def make_params(values: dict) -> WmrParams:
    """WmrParams from ``{name: value}`` (strings converted), with one-line errors."""
    from wmr_cosim.master.errors import UserError

    fields = {s.name: s.kind for s in WmrParams.specs()}
    kw = {}
    for k, v in values.items():
        if k not in fields:
            raise UserError(f"emulate-hardware: WmrPlant has no parameter '{k}' (known: {', '.join(fields)})")
        try:
            kw[k] = fields[k](v) if not isinstance(v, str) or fields[k] is str else \
                (v.lower() in ("1", "true") if fields[k] is bool else fields[k](float(v)) if fields[k] is int else fields[k](v))
        except ValueError:
            raise UserError(f"emulate-hardware: parameter {k}={v!r} is not a {fields[k].__name__}") from None
    try:
        return WmrParams(**kw)
    except ValueError as e:
        raise UserError(f"emulate-hardware: {e}") from None
