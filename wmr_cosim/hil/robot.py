"""The robot side of protocol v2 as a state machine without I/O (docs/hil.md, "The robot side").

:class:`Robot` takes datagrams (``receive(data, addr, now)``) and clock ticks (``tick(now)``,
real time) and returns the datagrams to send; the emulator (:mod:`.emulator`) adds the socket,
the timing and the faults, and the fuzzing tests drive it directly. States:

* IDLE: no session. Only a HELLO is taken; everything else is dropped (``no_session``).
* SESSION (peer address, port and session id fixed by the HELLO taken): messages from that peer
  with that id are handled; a HELLO from another peer is refused (BUSY); anything else from
  another peer or with another id is dropped (``foreign``, ``other_session``). It ends on STOP
  or after ``session_timeout`` without a valid message from the peer.

A COMMAND is refused (not applied, torques zeroed, the refusal reported in the MEASUREMENT's
``code``) when a torque is beyond ``tau_max``, h is outside (0, ``max_step``] or (real time) not
the period, or (lockstep) its time is before the robot's clock or too far ahead; non-finite
values never get here (the codec drops them). The plant is any object with ``step(t, h, tau_r,
tau_l, tau_d_r, tau_d_l)``, ``outputs()``, ``t`` and ``inputs`` (``WmrPlant``'s interface).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields
from typing import Callable

from wmr_cosim.components import hil_wire as w

#: Lockstep: a command further ahead than this many of its own steps is refused, whatever
#: max_time_jump says, so a tiny h cannot make the catch-up run for ever.
MAX_CATCH_UP_STEPS = 10000
#: Ended sessions whose ids are refused in a new HELLO (a replayed HELLO cannot reopen them).
RECENT_SESSIONS = 64


@dataclass(frozen=True)
class RobotConfig:
    """What a robot side is: its mode and its limits (told to the host in WELCOME)."""

    lockstep: bool = False
    period: float = 1e-3            # real time: the control loop's period [s]
    tau_max: float = 200.0          # largest |torque| per wheel taken in a COMMAND [N m]
    max_step: float = 0.1           # largest h taken [s]
    max_time_jump: float = 1.0      # lockstep: largest catch-up ahead of the robot's clock [s]
    watchdog: float = 0.1           # real time: no COMMAND for this long -> zero torque [s]
    session_timeout: float = 2.0    # no valid message from the peer for this long -> the session ends [s]
    key: bytes | None = None        # shared key: every datagram tagged (HMAC-SHA256/128)
    simulator: bool = True          # a RESET in HELLO restarts the plant (a physical robot cannot)

    def check(self) -> None:
        for name in ("period", "tau_max", "max_step", "max_time_jump", "watchdog", "session_timeout"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be > 0 and finite, got {v!r}")
        if self.key is not None and len(self.key) < 16:
            raise ValueError(f"the key must have at least 16 bytes, got {len(self.key)}")

    def welcome_values(self) -> tuple[float, ...]:
        return (0.0 if self.lockstep else self.period, self.tau_max, self.max_step, self.max_time_jump,
                self.watchdog, self.session_timeout)


@dataclass
class RobotStats:
    """The robot side's protocol counters (all datagrams it dropped are counted by reason)."""

    received: int = 0
    commands: int = 0
    resent: int = 0            # replies re-sent for a repeated command
    queries: int = 0
    stops: int = 0
    steps: int = 0
    catch_up_steps: int = 0
    malformed: int = 0
    bad_version: int = 0
    bad_auth: int = 0
    out_of_order: int = 0
    unexpected: int = 0        # valid messages of a kind the host does not send (MEASUREMENT, WELCOME)
    foreign: int = 0           # from another peer than the session's (a HELLO of theirs: busy)
    other_session: int = 0     # from the session's peer with another session id
    no_session: int = 0        # anything but a HELLO while no session is open
    busy: int = 0              # HELLOs refused because another peer has the session
    refused: int = 0           # sessions or commands refused (mode, step, auth, limits, time)
    replayed: int = 0          # HELLOs with the id of a session that ended
    watchdog: int = 0          # real time: torques zeroed because no COMMAND came in time
    sessions: int = 0
    sessions_expired: int = 0  # ended by session_timeout (not by STOP)


IDLE, SESSION = "IDLE", "SESSION"


class Robot:
    """The protocol-v2 robot side (see the module docstring). ``make_plant(t0)`` gives a plant
    at time t0 (called at start and on a RESET)."""

    def __init__(self, make_plant: Callable[[float], object], config: RobotConfig, stats: RobotStats | None = None):
        config.check()
        self.config = config
        self.make_plant = make_plant
        self.plant = make_plant(0.0)
        self.stats = stats if stats is not None else RobotStats()
        self.state = IDLE
        self.peer = None
        self.session = 0
        self.h = 0.0                   # the session's step (0: not told yet)
        self.last_cmd = 0              # seq of the last COMMAND taken (0: none)
        self.code = w.OK               # why the last COMMAND was refused (0: it was not)
        self.torques = (0.0, 0.0, 0.0, 0.0)
        self.last_reply: bytes | None = None   # lockstep: the reply to the last COMMAND
        self.meas_seq = 0
        self.last_heard = 0.0          # when the peer last sent a valid message
        self.last_cmd_at = 0.0         # when the last COMMAND was taken (watchdog)
        self.new_command = False       # the last receive took a new COMMAND (and stepped, in lockstep)
        self._ended = deque(maxlen=RECENT_SESSIONS)

    # -- datagrams -----------------------------------------------------------------------------
    def receive(self, data: bytes, addr, now: float) -> list[tuple[bytes, object]]:
        """Handle one datagram; returns the datagrams to send, as (bytes, address)."""
        st = self.stats
        st.received += 1
        self.new_command = False
        try:
            m = w.unpack(data, self.config.key)
        except w.PacketError as e:
            if e.reason == "version":
                st.bad_version += 1
            elif e.reason == "auth":
                st.bad_auth += 1
                return self._auth_refusal(data, addr)
            else:
                st.malformed += 1
            return []
        if self.state == SESSION and m.session == self.session and addr == self.peer:
            self.last_heard = now
            return self._in_session(m, now)
        if m.kind == w.HELLO:
            return self._hello(m, addr, now)
        if self.state == IDLE:
            st.no_session += 1
        elif addr == self.peer:
            st.other_session += 1
        else:
            st.foreign += 1
        return []

    def _auth_refusal(self, data: bytes, addr) -> list:
        """A HELLO whose tag this side cannot check: refuse it in words (untagged, so a host with
        no key can read it; a host with a key ignores it and times out naming the key)."""
        if self.state == SESSION or len(data) < w.HEADER.size or data[5] != w.HELLO:
            return []
        _, _, _, flags, session, *_ = w.HEADER.unpack_from(data)
        code = w.REFUSED_AUTH_UNSUPPORTED if flags & w.FLAG_AUTH else w.REFUSED_AUTH_REQUIRED
        self.stats.refused += 1
        return [(self._welcome(session, code, key=None), addr)]

    def _welcome(self, session: int, code: int, key=...) -> bytes:
        c = self.config
        return w.pack(w.WELCOME, session, 0, self.plant.t, c.welcome_values(),
                      flags=w.FLAG_LOCKSTEP if c.lockstep else 0, code=code,
                      key=c.key if key is ... else key)

    def _hello(self, m: w.Message, addr, now: float) -> list:
        st, c = self.stats, self.config
        if m.session == 0 or m.session in self._ended:
            st.replayed += 1
            return []
        if self.state == SESSION and addr != self.peer:
            st.busy += 1
            st.foreign += 1
            return [(self._welcome(m.session, w.REFUSED_BUSY), addr)]
        code = self._hello_refusal(m)
        if code != w.OK:
            st.refused += 1
            return [(self._welcome(m.session, code), addr)]
        if self.state == SESSION:
            self._end()            # the same peer opens a new session (it restarted)
        if m.flags & w.FLAG_RESET and c.simulator:
            self.plant = self.make_plant(m.time)
        self.state, self.peer, self.session, self.h = SESSION, addr, m.session, m.values[0]
        self.last_cmd, self.code, self.meas_seq, self.last_reply = 0, w.OK, 0, None
        self.torques = (0.0, 0.0, 0.0, 0.0)
        self.last_heard = self.last_cmd_at = now
        st.sessions += 1
        return [(self._welcome(m.session, w.OK), addr)]

    def _hello_refusal(self, m: w.Message) -> int:
        c = self.config
        if bool(m.flags & w.FLAG_LOCKSTEP) != c.lockstep:
            return w.REFUSED_MODE
        h = m.values[0]
        if h != 0.0 and not self._step_ok(h):
            return w.REFUSED_STEP
        return w.OK

    def _step_ok(self, h: float) -> bool:
        c = self.config
        if c.lockstep:
            return 0.0 < h <= c.max_step
        return abs(h - c.period) <= 1e-6 * c.period

    def _in_session(self, m: w.Message, now: float) -> list:
        st = self.stats
        kind = m.kind
        if kind == w.COMMAND:
            return self._command(m, now)
        if kind == w.QUERY:
            st.queries += 1
            return [(self._measurement(), self.peer)]
        if kind == w.STOP:
            if self.last_cmd and not w.seq_newer(m.seq, self.last_cmd):
                st.out_of_order += 1   # a STOP older than the commands taken: a replay
                return []
            st.stops += 1
            self._end()
            return []
        if kind == w.HELLO:            # its WELCOME was lost: answer again, reset nothing
            return [(self._welcome(self.session, w.OK), self.peer)]
        st.unexpected += 1
        return []

    def _command(self, m: w.Message, now: float) -> list:
        st = self.stats
        st.commands += 1
        seq = m.seq
        if seq == self.last_cmd and seq:
            st.resent += 1
            if self.config.lockstep and self.last_reply is not None:
                return [(self.last_reply, self.peer)]
            return []
        if seq == 0 or (self.last_cmd and not w.seq_newer(seq, self.last_cmd)):
            st.out_of_order += 1
            return []
        self.last_cmd = seq
        code = self._command_refusal(m)
        if code != w.OK:
            st.refused += 1
            self.code, self.torques = code, (0.0, 0.0, 0.0, 0.0)
            if self.config.lockstep:
                self.last_reply = self._measurement()
                return [(self.last_reply, self.peer)]
            return []
        self.code = w.OK
        h, *torques = m.values
        self.torques = tuple(torques)
        self.last_cmd_at = now
        self.new_command = True
        if not self.config.lockstep:
            if self.h == 0.0:
                self.h = h
            return []
        self._lockstep_step(m.time, h)
        self.last_reply = self._measurement()
        return [(self.last_reply, self.peer)]

    def _command_refusal(self, m: w.Message) -> int:
        c = self.config
        h, *torques = m.values
        if not 0.0 < h <= c.max_step:
            return w.REFUSED_H
        if not c.lockstep and self.h == 0.0 and not self._step_ok(h):
            return w.REFUSED_STEP
        if max(abs(v) for v in torques) > c.tau_max:
            return w.REFUSED_TORQUE
        if c.lockstep:
            ahead = m.time - self.plant.t
            if ahead < -0.5 * h:
                return w.REFUSED_TIME_BACKWARDS
            if ahead > c.max_time_jump or ahead > MAX_CATCH_UP_STEPS * h:
                return w.REFUSED_TIME_JUMP
        return w.OK

    def _lockstep_step(self, t: float, h: float) -> None:
        """Step once over [t, t + h], first catching up to t with the last torques held
        (commands were lost; bounded by the refusal rules)."""
        plant = self.plant
        held = plant.inputs
        for _ in range(MAX_CATCH_UP_STEPS + 1):
            if t - plant.t <= 0.5 * h:
                break
            plant.step(plant.t, h, *held)
            self.stats.catch_up_steps += 1
        plant.step(t, h, *self.torques)
        self.stats.steps += 1

    # -- the clock -----------------------------------------------------------------------------
    def tick(self, now: float) -> list:
        """Real time: one period of the plant with the newest torques, and its MEASUREMENT to the
        peer (nothing while no session is open)."""
        if self.state != SESSION or self.config.lockstep:
            return []
        c = self.config
        if now - self.last_cmd_at > c.watchdog and self.torques != (0.0, 0.0, 0.0, 0.0):
            self.torques = (0.0, 0.0, 0.0, 0.0)
            self.stats.watchdog += 1
        plant = self.plant
        plant.step(plant.t, c.period, *self.torques)
        self.stats.steps += 1
        return [(self._measurement(), self.peer)]

    def expire(self, now: float) -> bool:
        """End a session whose peer has been silent past session_timeout; True if it ended."""
        if self.state == SESSION and now - self.last_heard > self.config.session_timeout:
            self.stats.sessions_expired += 1
            self._end()
            return True
        return False

    def _end(self) -> None:
        self._ended.append(self.session)
        self.state, self.peer, self.session = IDLE, None, 0
        self.torques = (0.0, 0.0, 0.0, 0.0)
        self.last_reply = None

    def _measurement(self) -> bytes:
        self.meas_seq = w.seq_next(self.meas_seq)
        return w.pack_measurement(self.session, self.meas_seq, self.last_cmd, self.plant.t,
                                  self.plant.outputs(), code=self.code, key=self.config.key)

    def counters(self) -> dict:
        return {f.name: getattr(self.stats, f.name) for f in fields(RobotStats)}
