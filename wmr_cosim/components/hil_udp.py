"""Hardware in the loop, host side, the UDP transport (``transport = "udp"``): wmr-cosim's protocol 2.

The wire (protocol version 2: layout, kinds, flags, refusal codes, the optional tag) is
:mod:`.hil_wire`, re-exported here; what a robot must do is ``docs/hil.md``.

:class:`HilLink` opens a *session* with the robot (HELLO with a random session id, the mode and
options; the robot answers WELCOME or refuses, and that refusal becomes one line saying which
side to change), then sends commands, waits (lockstep) or takes the newest measurement (real
time), resends on timeout, and takes measurements only from the robot's address and port with
its session id: everything else is dropped and counted (``foreign``, ``other_session``,
``malformed``, ``bad_version``, ``bad_auth``, ``out_of_order``). It raises
:class:`HardwareLinkLost` when the link has been silent past ``link_timeout``, when measurements
come but none acknowledges a command for as long (a stall: the robot is not applying this
session's commands), and when the robot refuses a command (a torque beyond its limit, ...).
Timeouts use the wall clock (``time.perf_counter``): a hardware link is the one block that must;
it never paces the simulation (the master does). Nothing here raises on a bad packet; messages
for the FMU log are queued in :attr:`HilLink.messages` as ``(level, text)`` with level "info",
"warning" or "error".
"""
from __future__ import annotations

import math
import secrets
import select
import socket
import time

from .hil_link import HardwareLink, HardwareLinkLost, HilParams, format_us, is_loopback, read_key
from .hil_wire import (FLAG_LOCKSTEP, FLAG_RESET, HELLO, MAX_SIZE, MEASUREMENT, OK, QUERY, REFUSALS,
                       REFUSED_AUTH_REQUIRED, REFUSED_AUTH_UNSUPPORTED, REFUSED_BUSY, REFUSED_H, REFUSED_MODE,
                       REFUSED_STEP, REFUSED_TIME_BACKWARDS, REFUSED_TIME_JUMP, REFUSED_TORQUE, SEQ_MOD, STOP,
                       VERSION, WELCOME, WELCOME_VALUES, Message, PacketError, pack, pack_command, pack_v1_query,
                       peek_v1, seq_newer, seq_next, unpack)
from .plant import PLANT_INPUTS

_RTT_RING = 4096
#: Waiting for a reply, poll the socket without sleeping this long before blocking in select [s].
#: A reply usually comes within 20-100 us; a thread that blocked is woken late by the scheduler
#: (on a virtual machine an idle CPU is halted and takes 50-100 us to wake), and that wake-up
#: was most of the lockstep round trip.
REPLY_SPIN = 5e-4
#: Counters whose moves say what a robot did while the link starved (for the lost/stall lines).
_DROP_COUNTERS = ("out_of_order", "foreign", "other_session", "malformed", "bad_version", "bad_auth")


def new_session_id() -> int:
    """A random session id, never 0."""
    return secrets.randbits(32) or 1


class HilLink(HardwareLink):
    """The host side of one hardware link (the core of the ``RemotePlant`` FMU).

    ``HilLink(params)`` resolves the host and binds the local socket (loopback only when the
    host is loopback); :meth:`connect` opens the session (HELLO/WELCOME) and queries the first
    measurement; :meth:`step` sends one command and returns the measurement the step ends with.
    :meth:`close` sends STOP, which ends the session.
    """

    def __init__(self, params: HilParams, initial: tuple[float, ...], *, key: bytes | None = None):
        self._init_link(params, initial)
        self.key = key if key is not None else read_key(params.key_file, "HilParams.key_file")
        self.session = new_session_id()
        self.welcome: dict[str, float] = {}  # what the robot accepted (WELCOME_VALUES)
        self.seq = 0                       # last command seq sent in this session
        self.last_meas_seq: int | None = None
        self.last_ack = 0
        self.t_sent = 0.0                  # simulation time of the last command
        self._sent_at = [0.0] * _RTT_RING
        self._sent_seq = [-1] * _RTT_RING
        self._warnings = 0
        self._suppressed = 0
        self._next_summary = -math.inf
        self._last_valid = time.perf_counter()
        self._ack_at = self._last_valid    # when the acknowledged seq last advanced
        self._drops_at_valid = dict.fromkeys(_DROP_COUNTERS, 0)
        self._v1_peer = False
        self._busy: str | None = None    # the robot's BUSY refusal, if that was its answer
        self.sock = None
        try:
            infos = socket.getaddrinfo(params.host, params.port, socket.AF_INET, socket.SOCK_DGRAM)
        except OSError as e:
            raise ValueError(f"HilParams.host: cannot resolve {params.host!r} ({e})") from None
        self.peer = infos[0][4]
        if not is_loopback(self.peer[0]) and self.key is None and not params.allow_unauthenticated:
            raise ValueError(f"HilParams.host: {params.host} ({self.peer[0]}) is beyond loopback: give the plant "
                             f"a key_file (and the robot the same key), or set allow_unauthenticated = true")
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
            self.sock.sendto(pack(STOP, self.session, seq_next(self.seq), t, key=self.key), self.peer)
        except OSError:
            pass
        self.sock.close()
        self.sock = None

    def __del__(self):
        sock = getattr(self, "sock", None)
        if sock is not None:
            sock.close()

    def connect(self, t0: float, h: float = 0.0) -> None:
        """Open the session: HELLO (with RESET: a simulator restarts at ``t0``) until WELCOME,
        then QUERY until the first measurement. ``h``: the communication step if known (0: the
        first COMMAND tells the robot). Raises HardwareLinkLost after ``link_timeout`` or on a
        refusal, with one line saying which side to change."""
        p = self.params
        flags = FLAG_RESET | (FLAG_LOCKSTEP if self.lockstep else 0)
        start = time.perf_counter()
        deadline = start + p.link_timeout
        self._exchange(pack(HELLO, self.session, 0, t0, (h,), flags=flags, key=self.key), deadline,
                       want=WELCOME, t0=t0)
        # A robot that came up late (within connect_timeout) gets link_timeout from its WELCOME.
        deadline = max(deadline, time.perf_counter() + p.link_timeout)
        query = pack(QUERY, self.session, 0, t0, flags=flags & FLAG_LOCKSTEP, key=self.key)
        self._exchange(query, deadline, want=MEASUREMENT, t0=t0)
        self.messages.append(("info", f"connected to {self.where} ({p.mode}, session {self.session:08x}) in "
                              f"{1e3 * (time.perf_counter() - start):.1f} ms, hardware time {self.hw_time:.6g} s"))
        self._ack_at = self._last_valid

    def _exchange(self, data: bytes, deadline: float, *, want: int, t0: float) -> None:
        """Send ``data`` every ``reply_timeout`` until a message of kind ``want`` is accepted;
        between tries, a protocol-1 QUERY probe names a v1 robot (a v2 robot drops it)."""
        p = self.params
        tries = 0
        silent_deadline = deadline - p.link_timeout + max(p.connect_timeout, p.link_timeout)
        while True:
            self._send(data)
            got = self._wait(min(p.reply_timeout, max(deadline - time.perf_counter(), 0.0)), ack=None, want=want)
            if got is not None:
                return
            if self._v1_peer:
                self._fail(f"{self.where} speaks protocol version 1; this wmr-cosim speaks version {VERSION}: "
                           f"update the robot side to docs/hil.md (protocol {VERSION}) or use wmr-cosim < 0.3")
            tries += 1
            if tries == 1 and want == WELCOME:
                self._send(pack_v1_query(t0))
            now = time.perf_counter()
            # A silent peer gets connect_timeout, one that answers (busy, a wrong key, ...)
            # link_timeout: `emulate-hardware ... & wmr-cosim run ...` (docs/master.md) races the
            # emulator's start-up, which takes seconds on a loaded machine.
            if now >= deadline and (self._heard_from_peer() or now >= silent_deadline):
                if self._busy is not None:
                    self._fail(self._busy)
                what = "WELCOME to the HELLO" if want == WELCOME else "measurement after the WELCOME"
                drops = self._drops_text()
                waited = (f"link_timeout = {p.link_timeout:g} s" if self._heard_from_peer() else
                          f"connect_timeout = {max(p.connect_timeout, p.link_timeout):g} s")
                self._fail(f"no reply from {self.where} within {waited} at start-up (no {what}{'; ' + drops if drops else ''}); is the hardware (or "
                           f"`wmr-cosim emulate-hardware --port {self.peer[1]}"
                           f"{' --lockstep' if self.lockstep else ''}`) running, speaking protocol "
                           f"{VERSION}{', with the same key' if self.key else ''}?")

    def _fail(self, reason: str) -> None:
        self.lost_reason = reason
        raise HardwareLinkLost(reason)

    def step(self, t: float, h: float, inputs) -> tuple[float, ...]:
        """Send the command for [t, t + h]; return the measurement the step ends with (the held
        one if none came in time). Raises HardwareLinkLost when the link is lost, stalled or a
        command was refused."""
        if self.lost_reason is not None:
            raise HardwareLinkLost(self.lost_reason)
        p = self.params
        self.seq = seq = seq_next(self.seq)
        self.t_sent = t
        data = pack_command(self.session, seq, t, h, inputs, lockstep=self.lockstep, key=self.key)
        now = time.perf_counter()
        self._sent_at[seq % _RTT_RING] = now
        self._sent_seq[seq % _RTT_RING] = seq
        if self.lockstep:
            fresh = self._lockstep_exchange(data, seq)
        else:
            self._send(data)
            fresh = self._drain()
            if not fresh and p.realtime_wait > 0.0:
                fresh = self._wait(p.realtime_wait, ack=None) is not None
        now = time.perf_counter()
        if not fresh:
            self.counts["stale"] += 1
            silent = now - self._last_valid
            if silent > p.link_timeout:
                self._lose(t, h, self._lost_text(silent))
            self._warn(t, f"no {'reply' if self.lockstep else 'fresh measurement'} from {self.where} in the "
                       f"step from t = {t:.9g} s; holding the last measurement (hardware time "
                       f"{self.hw_time:.6g} s)")
        if not self.lockstep and now - self._ack_at > p.link_timeout:
            # (in lockstep a reply must acknowledge its command, so a stall is a lost link)
            self._lose(t, h, self._stall_text(now - self._ack_at))
        return self.measurement

    def _lockstep_exchange(self, data: bytes, seq: int) -> bool:
        p = self.params
        for attempt in range(p.retries + 1):
            if attempt:
                self.counts["retries"] += 1
            self._send(data)
            if self._wait(p.reply_timeout, ack=seq) is not None:
                return True
            if time.perf_counter() - self._last_valid > p.link_timeout:
                break
        self.counts["lost"] += 1
        return False

    # -- internals -----------------------------------------------------------------------------
    def _heard_from_peer(self) -> bool:
        """Whether anything came from the robot's address since the last valid measurement."""
        return self._busy is not None or any(self.counts[k] != self._drops_at_valid[k] for k in _DROP_COUNTERS
                                             if k != "foreign")

    def _drops_text(self) -> str:
        """The drop counters that moved since the last valid measurement, in words."""
        moved = {k: self.counts[k] - self._drops_at_valid[k] for k in _DROP_COUNTERS}
        moved = {k: v for k, v in moved.items() if v}
        return ("datagrams came but were dropped: " + ", ".join(f"{k} {v}" for k, v in moved.items())) \
            if moved else ""

    def _lost_text(self, silent: float) -> str:
        drops = self._drops_text()
        did = (f"; {drops}" + ("; the hardware answers older commands: it is not applying this session's "
                                "commands" if "out_of_order" in drops else "")) if drops else ""
        return (f"link to {self.where} lost at t = {self.t_sent:.9g} s: no valid measurement for {silent:.3g} s "
                f"(link_timeout {self.params.link_timeout:g} s){did}; zero torque commanded; check the "
                f"hardware and the network")

    def _stall_text(self, since: float) -> str:
        return (f"link to {self.where} stalled at t = {self.t_sent:.9g} s: measurements come "
                f"(replies {self.counts['replies']}) but none acknowledged a command for {since:.3g} s "
                f"(last ack {self.last_ack}, commands sent up to seq {self.seq}, link_timeout "
                f"{self.params.link_timeout:g} s): the hardware is not applying this session's commands "
                f"(docs/hil.md, sessions); zero torque commanded")

    def _lose(self, t: float, h: float, reason: str) -> None:
        zero = pack_command(self.session, self.seq, t, h, (0.0,) * len(PLANT_INPUTS), lockstep=self.lockstep,
                            key=self.key)
        for _ in range(3):
            self._send(zero)
        self.messages.append(("warning", f"link counts when it was lost: {self.summary()}"))
        self._fail(reason)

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

    def _wait(self, timeout: float, ack: int | None, want: int = MEASUREMENT):
        """Wait up to ``timeout`` for an acceptable message of kind ``want`` (a measurement
        answering ``ack`` if given): polling for the first :data:`REPLY_SPIN`, then blocking in
        select."""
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
            if got is not False and self._accept(got, ack=ack, want=want):
                if not self.lockstep and want == MEASUREMENT:
                    self._drain()   # take the newest if several are queued
                return self.measurement
        return None

    def _parse(self, got) -> Message | None:
        """The message of a datagram if it is from the endpoint, of this session and valid;
        else None, counted."""
        data, addr = got
        if addr[0] != self.peer[0] or addr[1] != self.peer[1]:
            self.counts["foreign"] += 1
            return None
        try:
            m = unpack(data, self.key)
        except PacketError as e:
            key = {"version": "bad_version", "auth": "bad_auth"}.get(e.reason, "malformed")
            self.counts[key] += 1
            if e.reason == "version" and peek_v1(data):
                self._v1_peer = True
            self._warn(None, f"dropped a datagram from {addr[0]}:{addr[1]}: {e}")
            return None
        if m.session != self.session:
            self.counts["other_session"] += 1
            return None
        return m

    def _accept(self, got, ack: int | None, want: int = MEASUREMENT) -> bool:
        m = self._parse(got)
        if m is None:
            return False
        if m.kind == WELCOME:
            if want == WELCOME:
                return self._welcome(m)
            self.counts["out_of_order"] += 1   # a late answer to a resent HELLO
            return False
        if m.kind != MEASUREMENT or want != MEASUREMENT:
            self.counts["foreign"] += 1
            return False
        if self.last_meas_seq is not None and not seq_newer(m.seq, self.last_meas_seq):
            self.counts["out_of_order"] += 1
            return False
        if m.code != OK and m.ack:
            self._refused(m)
        if ack is not None and m.ack != ack:
            # lockstep: the late answer to an earlier command
            self.counts["out_of_order"] += 1
            return False
        self._take(m)
        return True

    def _take(self, m: Message) -> None:
        if self.last_meas_seq is not None and not self.lockstep:
            self.counts["lost"] += (m.seq - self.last_meas_seq) % SEQ_MOD - 1
        self.last_meas_seq = m.seq
        now = time.perf_counter()
        self._last_valid = now
        self._drops_at_valid = {k: self.counts[k] for k in _DROP_COUNTERS}
        if m.ack and m.ack != self.last_ack:
            if seq_newer(m.ack, self.last_ack) or not self.last_ack:
                self._ack_at = now
            if self._sent_seq[m.ack % _RTT_RING] == m.ack:
                self._add_rtt(now - self._sent_at[m.ack % _RTT_RING])
        self.last_ack = m.ack
        self.measurement = m.values
        self.hw_time = m.time
        self.counts["replies"] += 1

    def _welcome(self, m: Message) -> bool:
        """Take the robot's WELCOME, or fail with what to change if it refused."""
        w = dict(zip(WELCOME_VALUES, m.values))
        robot_lockstep = bool(m.flags & FLAG_LOCKSTEP)
        if m.code == OK and robot_lockstep != self.lockstep:
            m = m._replace(code=REFUSED_MODE)   # a robot that accepted the wrong mode: refuse here
        if m.code == REFUSED_BUSY:
            # transient (another session is ending, or a stray sender holds it): try again until
            # link_timeout, then say so
            self._busy = self._refusal_text(m.code, w, robot_lockstep)
            return False
        if m.code != OK:
            self._fail(self._refusal_text(m.code, w, robot_lockstep))
        self.welcome = w
        return True

    def _refusal_text(self, code: int, w: dict, robot_lockstep: bool) -> str:
        where, mode = self.where, self.params.mode
        if code == REFUSED_MODE:
            if robot_lockstep:
                return (f"{where} steps in lockstep but mode = '{mode}': set the plant's mode = "
                        f"\"lockstep\" (or start the hardware in real time, without --lockstep)")
            return (f"{where} runs in real time (period {format_us(w.get('period', 0.0))}) but mode = "
                    f"'{mode}': set the plant's mode = \"realtime\" and run with --realtime (or start the "
                    f"hardware with --lockstep)")
        if code == REFUSED_STEP:
            return (f"{where} refused the step: it runs in real time with a period of "
                    f"{format_us(w.get('period', 0.0))}; set the system's step to {w.get('period', 0.0):g} s "
                    f"(or start the hardware with --period equal to the system's step)")
        if code == REFUSED_BUSY:
            return (f"{where} is busy with another host's session (still after link_timeout = "
                    f"{self.params.link_timeout:g} s): stop that run (or wait for the robot's "
                    f"session_timeout of {w.get('session_timeout', math.nan):g} s) and start again")
        if code == REFUSED_AUTH_REQUIRED:
            return f"{where} requires an authenticated link: give the plant the robot's key (key_file)"
        if code == REFUSED_AUTH_UNSUPPORTED:
            return (f"{where} has no key but the plant has one: give the robot the same key (--key-file) "
                    f"or remove the plant's key_file")
        return f"{where} refused the session (code {code}: {REFUSALS.get(code, 'unknown code')})"

    def _refused(self, m: Message) -> None:
        """The robot refused this session's latest command: fail with why (it zeroed its torques)."""
        w = self.welcome
        why = {REFUSED_TORQUE: f"a torque beyond its limit of {w.get('tau_max', math.nan):g} N m per wheel; "
                               f"limit the controller's torque (tau_max) or raise the hardware's limit",
               REFUSED_H: f"the step h outside (0, {w.get('max_step', math.nan):g}] s",
               REFUSED_STEP: f"the step: it runs in real time with a period of {w.get('period', 0.0):g} s; set the "
                             f"system's step to that (or start the hardware with --period equal to the step)",
               REFUSED_TIME_JUMP: f"the command's time, more than {w.get('max_time_jump', math.nan):g} s ahead "
                                  f"of its clock ({m.time:.9g} s)",
               REFUSED_TIME_BACKWARDS: f"the command's time, before its clock ({m.time:.9g} s)"}
        text = why.get(m.code, f"code {m.code}: {REFUSALS.get(m.code, 'unknown code')}")
        self._fail(f"{self.where} refused the command at t = {self.t_sent:.9g} s (seq {m.ack}): {text}; it "
                   f"commands zero torque")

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

