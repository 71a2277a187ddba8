"""The client side of ``wmr-cosim check-hardware`` (:mod:`.check`): sockets, sessions, rows.

The checker is its own host: it talks to the robot with the codec of
:mod:`wmr_cosim.components.hil_wire` from one or two UDP sockets of its own (a *peer* and, for the
rules about strangers, a second one on another port, and on loopback another address), drives it
through every rule of the spec (sessions, seq and acks, duplicates, older commands, seq wrap at
2^32, QUERY, RESET, STOP, the limits, the handshake refusals, strangers, the real-time watchdog,
streaming and the session timeout, the key) and returns one :class:`Row` per rule: the rule,
what the spec expects, what the robot did, pass or fail.

Every rule opens a session of its own (STOP the last one, HELLO with a new id; in lockstep with
RESET at t = 0), so one failure does not hide the next rule. Waits are bounded: "no reply" means
none within ``reply_timeout``; real-time rules watch the stream for a few periods. The robot's
limits, period, watchdog and session timeout come from its WELCOME.
"""
from __future__ import annotations

import secrets
import select
import socket
import time
from dataclasses import dataclass

from wmr_cosim.components import hil_wire as w
from wmr_cosim.errors import UserError

I_X, I_Y, I_PHI, I_TAU_R, I_TAU_L = 0, 1, 2, 14, 15
#: |tau_meas - commanded| accepted (N m): a real robot measures its torques.
TORQUE_TOL = 1.0
T1 = (3.0, -2.0, 0.0, 0.0)   # the torques of a first command
T2 = (9.0, 7.0, 0.0, 0.0)    # torques a robot must not take (duplicates, strangers)


@dataclass
class Row:
    rule: str
    expected: str
    observed: str
    ok: bool


class Observed(Exception):
    """What the robot did when a rule was broken (the row's ``observed``)."""


def need(cond, observed: str) -> None:
    if not cond:
        raise Observed(observed)


def sid() -> int:
    return secrets.randbits(32) or 1


class Peer:
    """One UDP socket of the checker, talking to the robot at ``target``."""

    def __init__(self, target, key, bind_host: str = ""):
        self.target, self.key = target, key
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((bind_host, 0))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.raw = b""      # the last datagram accepted by recv

    def close(self) -> None:
        self.sock.close()

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.target)
        except OSError:
            pass

    def recv(self, timeout: float):
        """The next valid message from the robot's address and port within ``timeout`` (an
        untagged WELCOME is taken with a key too: the refusal of an AUTH mismatch), else None."""
        end = time.perf_counter() + timeout
        while True:
            try:
                data, addr = self.sock.recvfrom(w.MAX_SIZE)
            except (BlockingIOError, InterruptedError):
                left = end - time.perf_counter()
                if left <= 0.0:
                    return None
                select.select([self.sock], [], [], left)
                continue
            except OSError:    # ICMP port unreachable, reported on the socket
                continue
            if addr != self.target:
                continue
            m = self._parse(data)
            if m is not None:
                self.raw = data
                return m

    def _parse(self, data: bytes):
        for key in (self.key, None) if self.key is not None else (None,):
            try:
                return w.unpack(data, key)
            except w.PacketError:
                continue
        return None

    def collect(self, duration: float, kind: int | None = None) -> list:
        out, end = [], time.perf_counter() + duration
        while (left := end - time.perf_counter()) > 0.0:
            m = self.recv(left)
            if m is not None and (kind is None or m.kind == kind):
                out.append(m)
        return out

    def drain(self) -> None:
        while self.recv(0.0) is not None:
            pass


class Session:
    """A session of the checker with the robot (or an attempt at one) from ``peer``."""

    def __init__(self, chk: "Checker", peer: Peer, lockstep: bool):
        self.chk, self.peer, self.lockstep = chk, peer, lockstep
        self.id = sid()
        self.seq = 0          # last command seq taken
        self.t = 0.0          # host time of the next command
        self.h = chk.h
        self.welcome = None
        self.taken_at = time.perf_counter()   # when the last COMMAND taken was sent

    @property
    def mode_flag(self) -> int:
        return w.FLAG_LOCKSTEP if self.lockstep else 0

    def pack(self, kind, seq=0, t=None, values=(), *, session=None, flags=None, key=...) -> bytes:
        return w.pack(kind, self.id if session is None else session, seq, self.t if t is None else t, values,
                      flags=self.mode_flag if flags is None else flags, key=self.peer.key if key is ... else key)

    def hello(self, *, reset=True, h=None, t=0.0, flags=None, key=...):
        """HELLO until a WELCOME with this id (or ``hello_timeout``); the WELCOME or None."""
        f = (self.mode_flag | (w.FLAG_RESET if reset else 0)) if flags is None else flags
        data = self.pack(w.HELLO, 0, t, (self.h if h is None else h,), flags=f, key=key)
        end = time.perf_counter() + self.chk.hello_timeout
        while time.perf_counter() < end:
            self.peer.send(data)
            stop = min(end, time.perf_counter() + self.chk.reply_timeout)
            while (left := stop - time.perf_counter()) > 0.0:
                m = self.peer.recv(left)
                if m is not None and m.kind == w.WELCOME and m.session == self.id:
                    self.welcome = m
                    self.t = t
                    return m
        return None

    def open(self):
        m = self.hello()
        need(m is not None, "no WELCOME to the HELLO")
        need(m.code == w.OK, f"HELLO refused with code {m.code}")
        return m

    def send_command(self, torques, *, seq=None, t=None, h=None, session=None) -> int:
        seq = w.seq_next(self.seq) if seq is None else seq
        values = (self.h if h is None else h, *torques)
        self.peer.send(self.pack(w.COMMAND, seq, t, values, session=session))
        return seq

    def reply(self, timeout=None):
        """The next MEASUREMENT of this session within ``timeout`` (default reply_timeout)."""
        end = time.perf_counter() + (self.chk.reply_timeout if timeout is None else timeout)
        while (left := end - time.perf_counter()) > 0.0:
            m = self.peer.recv(left)
            if m is not None and m.kind == w.MEASUREMENT and m.session == self.id:
                return m
        return None

    def step(self, torques=T1, **kw):
        """Lockstep: one COMMAND (the next seq, at self.t) and its reply (None if none came); a
        reply taken moves the session on (seq, t)."""
        self.peer.drain()
        seq = self.send_command(torques, **kw)
        m = self.reply()
        if m is not None and m.ack == seq and m.code == w.OK:
            self.seq, self.t = seq, self.t + self.h
        elif m is not None and m.ack == seq:
            self.seq = seq
        return m

    def query(self):
        self.peer.drain()
        self.peer.send(self.pack(w.QUERY))
        return self.reply()

    def stop(self) -> None:
        self.peer.send(self.pack(w.STOP, w.seq_next(self.seq)))

    def latest(self, periods: int = 5):
        """Real time: drain, then the first measurement of the stream (None if none within
        ``periods`` periods + reply_timeout)."""
        self.peer.drain()
        return self.reply(periods * self.chk.period + self.chk.reply_timeout)

    def until(self, pred, timeout: float):
        end = time.perf_counter() + timeout
        while (left := end - time.perf_counter()) > 0.0:
            m = self.reply(left)
            if m is not None and pred(m):
                return m
        return None

    def silent(self, timeout=None) -> bool:
        """Nothing at all came to this peer within ``timeout`` (default reply_timeout)."""
        return self.peer.recv(self.chk.reply_timeout if timeout is None else timeout) is None


def tau(m) -> tuple[float, float]:
    return (m.values[I_TAU_R], m.values[I_TAU_L])


def torques_are(m, torques) -> bool:
    return all(abs(a - b) <= TORQUE_TOL for a, b in zip(tau(m), torques[:2]))


def describe(m) -> str:
    if m is None:
        return "nothing"
    kind = w.KIND_NAMES.get(m.kind, str(m.kind))
    return (f"{kind} seq {m.seq} ack {m.ack} code {m.code} t {m.time:.6g}"
            + (f" tau_meas ({m.values[I_TAU_R]:.3g}, {m.values[I_TAU_L]:.3g})" if m.kind == w.MEASUREMENT else ""))


class Checker:
    """Runs the rules against the robot at ``target`` (see the module docstring)."""

    def __init__(self, target, *, key=None, reply_timeout: float = 0.1, hello_timeout: float = 1.0):
        self.target, self.key = target, key
        self.reply_timeout, self.hello_timeout = reply_timeout, hello_timeout
        self.rows: list[Row] = []
        self.peers: list[Peer] = []
        self.a = self.peer()
        self.current: Session | None = None
        self.lockstep = True
        self.period = self.h = 1e-3
        self.limits: dict[str, float] = {}

    def peer(self, bind_host: str | None = None) -> Peer:
        """A socket of the checker: on loopback bound to 127.0.0.1 (nothing beyond it sees it)."""
        if bind_host is None:
            bind_host = "127.0.0.1" if self.target[0].startswith("127.") else ""
        p = Peer(self.target, self.key, bind_host)
        self.peers.append(p)
        return p

    def close(self) -> None:
        if self.current is not None:
            self.current.stop()
        for p in self.peers:
            p.close()

    def row(self, rule: str, expected: str, fn) -> None:
        try:
            observed = fn()
            ok = True
        except Observed as e:
            observed, ok = str(e), False
        self.rows.append(Row(rule, expected, observed, ok))

    def fresh(self, peer: Peer | None = None) -> Session:
        """A new session from ``peer`` (default the main peer), the previous one stopped."""
        if self.current is not None:
            self.current.stop()
            self.current = None
        time.sleep(0.002)
        s = Session(self, peer or self.a, self.lockstep)
        s.peer.drain()
        s.open()
        self.current = s
        return s

    def second(self) -> Peer:
        """A stranger: on loopback another address (127.0.0.2) when it can bind one, else
        another port of the same address."""
        if self.target[0].startswith("127."):
            try:
                return self.peer("127.0.0.2" if self.target[0] != "127.0.0.2" else "127.0.0.3")
            except OSError:
                pass
        return self.peer()

    # -- the probe -----------------------------------------------------------------------------
    def probe(self) -> None:
        """Learn the robot's mode and limits from a WELCOME (a lockstep HELLO with h = 0: a
        real-time robot refuses it with code 1 and says its mode); user errors when it cannot."""
        where = f"udp://{self.target[0]}:{self.target[1]}"
        s = Session(self, self.a, True)
        m = s.hello(h=0.0, reset=False)
        if m is None:
            raise UserError(f"no reply from the robot at {where} within {self.hello_timeout:g} s: is it "
                            f"running (e.g. `wmr-cosim emulate-hardware --port {self.target[1]}`), "
                            f"speaking protocol {w.VERSION}?")
        if m.code == w.REFUSED_AUTH_REQUIRED:
            raise UserError(f"the robot at {where} requires a key: give --key-file")
        if m.code == w.REFUSED_AUTH_UNSUPPORTED:
            raise UserError(f"the robot at {where} cannot check this key (code 5): it has none (drop "
                            f"--key-file) or another one")
        if m.code == w.REFUSED_BUSY:
            raise UserError(f"the robot at {where} is busy with another host's session: stop that host first")
        if m.code == w.OK:
            s.stop()
        self.lockstep = bool(m.flags & w.FLAG_LOCKSTEP)
        self.limits = dict(zip(w.WELCOME_VALUES, m.values))
        # (a real-time robot without a period fails the handshake row; the others use 1 ms)
        self.period = self.limits["period"] if not self.lockstep and self.limits["period"] > 0.0 else 1e-3
        self.h = 1e-3 if self.lockstep else self.period
        # every wait for "no reply" well inside the session timeout (silence ends the session)
        if self.limits["session_timeout"] > 0.0:
            self.reply_timeout = min(self.reply_timeout, self.limits["session_timeout"] / 4)
        time.sleep(0.002)
