"""Hardware in the loop: the UDP message layout and the link a ``RemotePlant`` FMU drives.

Protocol version 1 (documented for the robot side in ``docs/hil.md``). Every message is one
UDP datagram, little-endian, fixed size per kind, fields naturally aligned::

    offset size type     field
     0      4   char[4]  magic  b"WMRH"
     4      1   uint8    version (1)
     5      1   uint8    kind: 1 COMMAND, 2 MEASUREMENT, 3 QUERY, 4 STOP
     6      2   uint16   flags: bit 0 LOCKSTEP, bit 1 RESET (others 0)
     8      4   uint32   seq: the sender's sequence number (+1 per new message; a resend repeats it)
    12      4   uint32   ack: MEASUREMENT: seq of the last COMMAND applied (0: none); else 0
    16      8   float64  time [s]: COMMAND/QUERY/STOP: host simulation time t_k;
                         MEASUREMENT: the time the values refer to (robot clock)
    24      ..  float64  values: COMMAND: h, tau_r, tau_l, tau_d_r, tau_d_l     (64 bytes in all)
                                 MEASUREMENT: the 16 PLANT_OUTPUTS in order  (152 bytes in all)
                                 QUERY, STOP: none                           (24 bytes)

:class:`HilLink` is the host side: it sends commands, waits (lockstep) or takes the newest
measurement (real time), resends on timeout, drops and counts malformed, wrong-version,
foreign and out-of-order packets, and raises :class:`HardwareLinkLost` when the link has
been silent past ``link_timeout``. Timeouts use the wall clock (``time.perf_counter``): a
hardware link is the one block that must; it never paces the simulation (the master does).
Nothing here raises on a bad packet; messages for the FMU log are queued in
:attr:`HilLink.messages` as ``(level, text)`` with level "info", "warning" or "error".
"""
from __future__ import annotations

import ipaddress
import math
import select
import socket
import struct
import time
from dataclasses import dataclass
from typing import NamedTuple

from .parameters import Params, param
from .plant import PLANT_INPUTS, PLANT_OUTPUTS

MAGIC = b"WMRH"
VERSION = 1
COMMAND, MEASUREMENT, QUERY, STOP = 1, 2, 3, 4
KIND_NAMES = {COMMAND: "COMMAND", MEASUREMENT: "MEASUREMENT", QUERY: "QUERY", STOP: "STOP"}
FLAG_LOCKSTEP = 0x0001
FLAG_RESET = 0x0002

HEADER = struct.Struct("<4sBBHIId")          # magic, version, kind, flags, seq, ack, time
COMMAND_VALUES = ("h",) + PLANT_INPUTS       # what a COMMAND carries after the header
MEASUREMENT_VALUES = PLANT_OUTPUTS
_BODY = {COMMAND: struct.Struct(f"<{len(COMMAND_VALUES)}d"),
         MEASUREMENT: struct.Struct(f"<{len(MEASUREMENT_VALUES)}d"),
         QUERY: struct.Struct("<"), STOP: struct.Struct("<")}
SIZES = {k: HEADER.size + b.size for k, b in _BODY.items()}   # 64, 152, 24, 24
MAX_SIZE = 2048   # receive buffer: anything longer is malformed anyway
SEQ_MOD = 1 << 32


class Message(NamedTuple):
    kind: int
    flags: int
    seq: int
    ack: int
    time: float
    values: tuple[float, ...]


class PacketError(ValueError):
    """A datagram that is not a valid message; ``reason`` is "malformed" or "version"."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


def pack(kind: int, seq: int, time_: float, values=(), *, flags: int = 0, ack: int = 0) -> bytes:
    """One datagram of ``kind`` (values in the order of COMMAND_VALUES / MEASUREMENT_VALUES)."""
    body = _BODY[kind]
    return HEADER.pack(MAGIC, VERSION, kind, flags, seq % SEQ_MOD, ack % SEQ_MOD, float(time_)) + \
        body.pack(*[float(v) for v in values])


def pack_command(seq: int, t: float, h: float, inputs, *, lockstep: bool) -> bytes:
    return pack(COMMAND, seq, t, (h, *inputs), flags=FLAG_LOCKSTEP if lockstep else 0)


def pack_measurement(seq: int, ack: int, t: float, outputs) -> bytes:
    return pack(MEASUREMENT, seq, t, outputs, ack=ack)


def unpack(data: bytes) -> Message:
    """Parse a datagram; raises :class:`PacketError` (never anything else) if it is not valid:
    wrong size, magic, kind or version, or a non-finite time or value."""
    n = len(data)
    if n < HEADER.size:
        raise PacketError("malformed", f"{n} bytes, shorter than the {HEADER.size}-byte header")
    magic, version, kind, flags, seq, ack, t = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise PacketError("malformed", f"bad magic {magic!r} (expected {MAGIC!r})")
    if version != VERSION:
        raise PacketError("version", f"protocol version {version} (this side speaks {VERSION})")
    body = _BODY.get(kind)
    if body is None:
        raise PacketError("malformed", f"unknown message kind {kind}")
    if n != HEADER.size + body.size:
        raise PacketError("malformed", f"{KIND_NAMES[kind]} of {n} bytes (expected {HEADER.size + body.size})")
    values = body.unpack_from(data, HEADER.size)
    if not math.isfinite(t) or not math.isfinite(sum(values)):
        raise PacketError("malformed", f"{KIND_NAMES[kind]} with a non-finite time or value")
    return Message(kind, flags, seq, ack, t, values)


def seq_newer(a: int, b: int) -> bool:
    """Whether sequence number a is newer than b (serial-number arithmetic, RFC 1982)."""
    return 0 < (a - b) % SEQ_MOD < (1 << 31)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class LatencyHistogram:
    """Durations counted in bins: 1 us wide below 1 ms, 10 us below 10 ms, 100 us below 100 ms;
    longer ones kept exactly (the first :data:`OVER_KEEP`, then only counted). Percentiles to
    the bin width (upper edge), the exact maximum and mean, O(1) time per value and memory that
    does not grow with the run (a one-hour run at 1 kHz is 3.6 million values).

    Used for the link's round trips, the master's pacing lateness and the emulator's timing.
    """

    __slots__ = ("counts", "over", "n_over", "n", "max", "sum")
    OVER_KEEP = 10000
    _EDGES = ((1000, 1), (1900, 10), (2800, 100))   # (end index, bin width in us)

    def __init__(self):
        self.counts = [0] * 2800
        self.over: list[float] = []
        self.n_over = 0
        self.n = 0
        self.max = 0.0
        self.sum = 0.0

    def add(self, v: float) -> None:
        us = v * 1e6
        if us < 1000.0:
            self.counts[int(us) if us > 0.0 else 0] += 1
        elif us < 10000.0:
            self.counts[900 + int(us * 0.1)] += 1
        elif us < 100000.0:
            self.counts[1800 + int(us * 0.01)] += 1
        else:
            self.n_over += 1
            if len(self.over) < self.OVER_KEEP:
                self.over.append(v)
        self.n += 1
        self.sum += v
        if v > self.max:
            self.max = v

    @staticmethod
    def _upper_edge(i: int) -> float:
        """The upper edge of bin i [s]."""
        if i < 1000:
            return (i + 1) * 1e-6
        if i < 1900:
            return (i - 899) * 1e-5
        return (i - 1799) * 1e-4

    def percentile(self, q: float) -> float:
        """The q-th percentile (nearest rank) [s]: the upper edge of its bin, at most the max."""
        if self.n == 0:
            return 0.0
        rank = max(1, math.ceil(q / 100.0 * self.n))
        seen = 0
        for i, c in enumerate(self.counts):
            if c:
                seen += c
                if seen >= rank:
                    return min(self._upper_edge(i), self.max)
        over = sorted(self.over)
        k = rank - seen
        return over[k - 1] if k <= len(over) else self.max

    @property
    def mean(self) -> float:
        return self.sum / self.n if self.n else 0.0

    def figures(self) -> dict[str, float]:
        """``{"p50", "p99", "p99.9", "max", "mean", "n"}`` in seconds (all 0 when empty)."""
        return {"p50": self.percentile(50.0), "p99": self.percentile(99.0), "p99.9": self.percentile(99.9),
                "max": self.max, "mean": self.mean, "n": self.n}


def format_us(seconds: float) -> str:
    """A duration for a summary line: "12 us", "1.23 ms"."""
    us = 1e6 * seconds
    return f"{us:.0f} us" if us < 1000 else f"{us / 1000:.3g} ms"


MODES = ("lockstep", "realtime")


@dataclass(frozen=True)
class HilParams(Params):
    """Parameters of the ``RemotePlant`` hardware link (wall-clock times in seconds)."""

    host: str = param("127.0.0.1", "", "IP address or name of the hardware endpoint")
    port: int = param(47600, "", "UDP port of the hardware endpoint", ge=1, le=65535)
    local_port: int = param(0, "", "local UDP port the FMU receives on (0: any free port)", ge=0, le=65535)
    mode: str = param("lockstep", "", "'lockstep': the hardware steps once per command and replies; "
                      "'realtime': it runs on its own clock and the newest measurement is used")
    reply_timeout: float = param(0.02, "s", "lockstep: wait for the reply this long before resending the command",
                                 gt=0.0)
    retries: int = param(3, "", "lockstep: resends of a command before the step holds the last measurement", ge=0)
    realtime_wait: float = param(0.0, "s", "realtime: longest wait in a step for a measurement newer than "
                                 "the last one before holding it", ge=0.0)
    link_timeout: float = param(0.5, "s", "no valid measurement for this long: the link is lost, zero torque "
                                "is commanded and the step fails", gt=0.0)
    warn_every: float = param(1.0, "s", "after the first 10 warnings, at most one summary warning per this "
                              "much simulation time", gt=0.0)

    def _validate(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"HilParams.mode: must be one of {', '.join(MODES)}, got {self.mode!r}")
        if not self.host.strip():
            raise ValueError("HilParams.host: must name the hardware endpoint, got an empty string")


class HardwareLinkLost(RuntimeError):
    """The hardware has been silent past ``link_timeout`` (zero torque was commanded)."""


COUNTERS = ("replies", "lost", "stale", "retries", "malformed", "bad_version", "out_of_order", "foreign")
COUNTER_DESCRIPTIONS = {
    "replies": "measurements accepted",
    "lost": "lockstep: steps whose reply never came (after the retries); realtime: measurements "
            "missing from the hardware's sequence numbers",
    "stale": "steps that held the last measurement (no fresh one in time)",
    "retries": "lockstep: commands resent after reply_timeout",
    "malformed": "datagrams dropped: wrong size, magic, kind or a non-finite value",
    "bad_version": "datagrams dropped: another protocol version",
    "out_of_order": "measurements dropped: older than or equal to the last accepted one, or answering an older command",
    "foreign": "datagrams dropped: from another host than the endpoint, or not a MEASUREMENT",
}
_RTT_RING = 4096
#: Waiting for a reply, poll the socket without sleeping this long before blocking in select [s].
#: A reply usually comes within 20-100 us; a thread that blocked is woken late by the scheduler
#: (on a virtual machine an idle CPU is halted and takes 50-100 us to wake), and that wake-up
#: was most of the lockstep round trip.
REPLY_SPIN = 5e-4


class HilLink:
    """The host side of one hardware link (the core of the ``RemotePlant`` FMU).

    ``HilLink(params)`` resolves the host and binds the local socket (loopback only when the
    host is loopback); :meth:`connect` queries the first measurement; :meth:`step` sends one
    command and returns the measurement the step ends with. :meth:`close` sends STOP.
    """

    def __init__(self, params: HilParams, initial: tuple[float, ...]):
        self.params = params
        self.lockstep = params.mode == "lockstep"
        self.measurement = tuple(float(v) for v in initial)
        self.hw_time = 0.0       # hardware time of the held measurement (0 before the first)
        self.counts = dict.fromkeys(COUNTERS, 0)
        self.rtt_last = 0.0      # s; 0 before the first acknowledged command
        self.rtt_sum = 0.0
        self.rtt_n = 0
        self.rtt_max = 0.0
        self.rtt_hist = LatencyHistogram()   # every acknowledged command's round trip
        self.messages: list[tuple[str, str]] = []
        self.lost_reason: str | None = None
        self.seq = 0                       # last command seq sent
        self.last_meas_seq: int | None = None
        self.last_ack = 0
        self._sent_at = [0.0] * _RTT_RING
        self._sent_seq = [-1] * _RTT_RING
        self._warnings = 0
        self._suppressed = 0
        self._next_summary = -math.inf
        self._last_valid = time.perf_counter()
        self.sock = None
        try:
            infos = socket.getaddrinfo(params.host, params.port, socket.AF_INET, socket.SOCK_DGRAM)
        except OSError as e:
            raise ValueError(f"HilParams.host: cannot resolve {params.host!r} ({e})") from None
        self.peer = infos[0][4]
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(("127.0.0.1" if is_loopback(self.peer[0]) else "0.0.0.0", params.local_port))
        except OSError as e:
            sock.close()
            raise ValueError(f"HilParams.local_port: cannot bind UDP port {params.local_port} ({e})") from None
        sock.setblocking(False)
        self.sock = sock
        self.local_port = sock.getsockname()[1]

    @property
    def where(self) -> str:
        return f"hardware at udp://{self.peer[0]}:{self.peer[1]}"

    # -- life cycle ----------------------------------------------------------------------------
    def close(self, t: float = 0.0) -> None:
        if self.sock is None:
            return
        try:
            self.sock.sendto(pack(STOP, self.seq + 1, t), self.peer)
        except OSError:
            pass
        self.sock.close()
        self.sock = None

    def __del__(self):
        sock = getattr(self, "sock", None)
        if sock is not None:
            sock.close()

    def connect(self, t0: float) -> None:
        """QUERY (with RESET) until the first measurement arrives; raises HardwareLinkLost after
        ``link_timeout``."""
        p = self.params
        flags = FLAG_RESET | (FLAG_LOCKSTEP if self.lockstep else 0)
        data = pack(QUERY, 0, t0, flags=flags)
        start = time.perf_counter()
        deadline = start + p.link_timeout
        while True:
            self._send(data)
            m = self._wait(min(p.reply_timeout, max(deadline - time.perf_counter(), 0.0)), ack=None)
            if m is not None:
                self.messages.append(("info", f"connected to {self.where} ({p.mode}) in "
                                      f"{1e3 * (time.perf_counter() - start):.1f} ms, hardware time {self.hw_time:.6g} s"))
                return
            if time.perf_counter() >= deadline:
                self.lost_reason = (f"no reply from {self.where} within link_timeout = {p.link_timeout:g} s at "
                                    f"start-up; is the hardware (or `wmr-cosim emulate-hardware --port "
                                    f"{self.peer[1]}{' --lockstep' if self.lockstep else ''}`) running?")
                raise HardwareLinkLost(self.lost_reason)

    def step(self, t: float, h: float, inputs) -> tuple[float, ...]:
        """Send the command for [t, t + h]; return the measurement the step ends with (the held
        one if none came in time). Raises HardwareLinkLost when the link is lost."""
        if self.lost_reason is not None:
            raise HardwareLinkLost(self.lost_reason)
        p = self.params
        self.seq = (self.seq + 1) % SEQ_MOD or 1
        seq = self.seq
        data = pack_command(seq, t, h, inputs, lockstep=self.lockstep)
        now = time.perf_counter()
        self._sent_at[seq % _RTT_RING] = now
        self._sent_seq[seq % _RTT_RING] = seq
        fresh = False
        if self.lockstep:
            for attempt in range(p.retries + 1):
                if attempt:
                    self.counts["retries"] += 1
                self._send(data)
                if self._wait(p.reply_timeout, ack=seq) is not None:
                    fresh = True
                    break
                if time.perf_counter() - self._last_valid > p.link_timeout:
                    break
            if not fresh:
                self.counts["lost"] += 1
        else:
            self._send(data)
            fresh = self._drain()
            if not fresh and p.realtime_wait > 0.0:
                fresh = self._wait(p.realtime_wait, ack=None) is not None
        if not fresh:
            self.counts["stale"] += 1
            silent = time.perf_counter() - self._last_valid
            if silent > p.link_timeout:
                self._lose(t, h, silent)
            self._warn(t, f"no {'reply' if self.lockstep else 'fresh measurement'} from {self.where} in the "
                       f"step from t = {t:.9g} s; holding the last measurement (hardware time "
                       f"{self.hw_time:.6g} s)")
        return self.measurement

    # -- internals -----------------------------------------------------------------------------
    def _lose(self, t: float, h: float, silent: float) -> None:
        zero = pack_command(self.seq, t, h, (0.0,) * len(PLANT_INPUTS), lockstep=self.lockstep)
        for _ in range(3):
            self._send(zero)
        self.messages.append(("warning", f"link counts when it was lost: {self.summary()}"))
        self.lost_reason = (f"link to {self.where} lost at t = {t:.9g} s: no valid measurement for "
                            f"{silent:.3g} s (link_timeout {self.params.link_timeout:g} s); zero torque "
                            f"commanded; check the hardware and the network")
        raise HardwareLinkLost(self.lost_reason)

    def _send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            # e.g. ECONNREFUSED from an earlier ICMP port-unreachable: the reply timeout
            # and the link timeout deal with a peer that is not there.
            pass

    def _recv(self):
        try:
            return self.sock.recvfrom(MAX_SIZE)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:  # an ICMP error queued on the socket; nothing to read
            return False

    def _drain(self) -> bool:
        """Read every queued datagram; True if a fresh measurement was accepted."""
        fresh = False
        for _ in range(10000):   # bounded: a flood cannot hold the step forever
            got = self._recv()
            if got is None:
                break
            if got is False:
                continue
            if self._accept(got, ack=None):
                fresh = True
        return fresh

    def _wait(self, timeout: float, ack: int | None):
        """Wait up to ``timeout`` for an acceptable measurement (answering ``ack`` if given):
        polling for the first :data:`REPLY_SPIN`, then blocking in select."""
        perf = time.perf_counter
        start = perf()
        deadline = start + timeout
        spin_until = start + min(timeout, REPLY_SPIN)
        recv = self._recv
        for _ in range(100000):
            got = recv()
            if got is None:
                now = perf()
                if now < spin_until:
                    continue
                remaining = deadline - now
                if remaining <= 0.0:
                    return None
                select.select([self.sock], [], [], remaining)
                continue
            if got is not False and self._accept(got, ack=ack):
                if not self.lockstep:
                    self._drain()   # take the newest if several are queued
                return self.measurement
        return None

    def _accept(self, got, ack: int | None) -> bool:
        data, addr = got
        if addr[0] != self.peer[0]:
            self.counts["foreign"] += 1
            return False
        try:
            m = unpack(data)
        except PacketError as e:
            key = "bad_version" if e.reason == "version" else "malformed"
            self.counts[key] += 1
            self._warn(None, f"dropped a datagram from {addr[0]}:{addr[1]}: {e}")
            return False
        if m.kind != MEASUREMENT:
            self.counts["foreign"] += 1
            return False
        if self.last_meas_seq is not None and not seq_newer(m.seq, self.last_meas_seq):
            self.counts["out_of_order"] += 1
            return False
        if ack is not None and m.ack != ack:
            # lockstep: the late answer to an earlier command
            self.counts["out_of_order"] += 1
            return False
        if self.last_meas_seq is not None:
            self.counts["lost"] += (m.seq - self.last_meas_seq) % SEQ_MOD - 1 if not self.lockstep else 0
        self.last_meas_seq = m.seq
        now = time.perf_counter()
        self._last_valid = now
        if m.ack and m.ack != self.last_ack and self._sent_seq[m.ack % _RTT_RING] == m.ack:
            rtt = now - self._sent_at[m.ack % _RTT_RING]
            self.rtt_last = rtt
            self.rtt_sum += rtt
            self.rtt_n += 1
            if rtt > self.rtt_max:
                self.rtt_max = rtt
            self.rtt_hist.add(rtt)
        self.last_ack = m.ack
        self.measurement = m.values
        self.hw_time = m.time
        self.counts["replies"] += 1
        return True

    def _warn(self, t: float | None, text: str) -> None:
        """Queue a warning; after the first 10, one summary per ``warn_every`` of simulation time."""
        self._warnings += 1
        if self._warnings <= 10:
            self.messages.append(("warning", text + (" (further warnings are summarised)" if self._warnings == 10 else "")))
            return
        self._suppressed += 1
        if t is not None and t >= self._next_summary:
            self._next_summary = t + self.params.warn_every
            self.messages.append(("warning", f"{self._suppressed} more link warnings up to t = {t:.6g} s; "
                                  f"last: {text}; counts: {self.summary()}"))
            self._suppressed = 0

    @property
    def rtt_mean(self) -> float:
        return self.rtt_sum / self.rtt_n if self.rtt_n else 0.0

    def rtt_percentile(self, q: float) -> float:
        """The q-th percentile of the acknowledged commands' round trips [s] (0 before any)."""
        return self.rtt_hist.percentile(q)

    def summary(self) -> str:
        parts = [f"{k} {v}" for k, v in self.counts.items()]
        if self.rtt_n:
            h = self.rtt_hist
            parts.append(f"round trip p50 {format_us(h.percentile(50))}, p99 {format_us(h.percentile(99))}, "
                         f"max {format_us(self.rtt_max)}, mean {format_us(self.rtt_mean)}")
        return ", ".join(parts)

    def take_messages(self) -> list[tuple[str, str]]:
        out, self.messages = self.messages, []
        return out

    # -- FMU state: what can be restored (the hardware itself cannot be rewound) -------------
    def get_state(self) -> dict:
        return {"measurement": list(self.measurement), "hw_time": self.hw_time, "counts": dict(self.counts)}

    def set_state(self, s: dict) -> None:
        self.measurement = tuple(float(v) for v in s["measurement"])
        self.hw_time = float(s["hw_time"])
        self.counts.update({k: int(v) for k, v in s["counts"].items()})
