"""Hardware in the loop, the wire: protocol version 2 of the RemotePlant UDP link (codec only).

The robot side's rules (sessions, seq, limits, states) are in ``docs/hil.md``; the host side is
:class:`wmr_cosim.components.hil.HilLink`, the robot side :mod:`wmr_cosim.hil.robot`. Every
message is one UDP datagram, little-endian, fixed size per kind, fields naturally aligned::

    offset size type     field
     0      4   char[4]  magic  b"WMRH"
     4      1   uint8    version (2)
     5      1   uint8    kind: 1 COMMAND, 2 MEASUREMENT, 3 QUERY, 4 STOP, 5 HELLO, 6 WELCOME
     6      2   uint16   flags: bit 0 LOCKSTEP, bit 1 RESET (HELLO only), bit 2 AUTH; others 0
     8      4   uint32   session: the id the host chose in its HELLO (never 0)
    12      4   uint32   seq: the sender's sequence number in this session (+1 per new message)
    16      4   uint32   ack: MEASUREMENT: seq of the last COMMAND of this session taken (0: none)
    20      4   uint32   code: WELCOME: 0 accepted, else why refused; MEASUREMENT: 0, or why the
                         COMMAND ``ack`` was refused (REFUSALS); else 0
    24      8   float64  time [s]
    32      ..  float64  values (VALUES[kind]); with AUTH, a 16-byte tag follows them: the first
                         16 bytes of HMAC-SHA256(key, every byte before the tag)

Nothing here raises on a bad datagram but :class:`PacketError`.
"""
from __future__ import annotations

import hashlib
import hmac
import math
import struct
from typing import NamedTuple

from .plant import PLANT_INPUTS, PLANT_OUTPUTS

MAGIC = b"WMRH"
VERSION = 2
COMMAND, MEASUREMENT, QUERY, STOP, HELLO, WELCOME = 1, 2, 3, 4, 5, 6
KIND_NAMES = {COMMAND: "COMMAND", MEASUREMENT: "MEASUREMENT", QUERY: "QUERY", STOP: "STOP",
              HELLO: "HELLO", WELCOME: "WELCOME"}
FLAG_LOCKSTEP = 0x0001
FLAG_RESET = 0x0002
FLAG_AUTH = 0x0004
KNOWN_FLAGS = FLAG_LOCKSTEP | FLAG_RESET | FLAG_AUTH

HEADER = struct.Struct("<4sBBHIIIId")       # magic, version, kind, flags, session, seq, ack, code, time
COMMAND_VALUES = ("h",) + PLANT_INPUTS       # what a COMMAND carries after the header
MEASUREMENT_VALUES = PLANT_OUTPUTS
HELLO_VALUES = ("h",)                        # the host's communication step [s]
#: what the robot tells the host it accepted: its real-time period (0 in lockstep) and its limits
WELCOME_VALUES = ("period", "tau_max", "max_step", "max_time_jump", "watchdog", "session_timeout")
VALUES = {COMMAND: COMMAND_VALUES, MEASUREMENT: MEASUREMENT_VALUES, QUERY: (), STOP: (),
          HELLO: HELLO_VALUES, WELCOME: WELCOME_VALUES}
_BODY = {k: struct.Struct(f"<{len(v)}d") for k, v in VALUES.items()}
SIZES = {k: HEADER.size + b.size for k, b in _BODY.items()}   # without a tag
TAG_SIZE = 16
MAX_SIZE = 2048   # receive buffer: anything longer is malformed anyway
SEQ_MOD = 1 << 32
V1_HEADER = struct.Struct("<4sBBHIId")       # protocol 1: to recognise (and refuse) a v1 peer

# Why a robot refused: WELCOME codes (the session) and MEASUREMENT codes (one COMMAND).
OK = 0
REFUSED_MODE, REFUSED_STEP, REFUSED_BUSY, REFUSED_AUTH_REQUIRED, REFUSED_AUTH_UNSUPPORTED = 1, 2, 3, 4, 5
REFUSED_TORQUE, REFUSED_H, REFUSED_TIME_JUMP, REFUSED_TIME_BACKWARDS = 16, 17, 18, 19
REFUSALS = {
    REFUSED_MODE: "the robot runs in the other mode (its WELCOME's LOCKSTEP flag says which)",
    REFUSED_STEP: "the HELLO's step h is not the robot's (real time: its period; lockstep: 0 < h <= max_step)",
    REFUSED_BUSY: "another host has a session with the robot",
    REFUSED_AUTH_REQUIRED: "the robot requires an authenticated link (a shared key)",
    REFUSED_AUTH_UNSUPPORTED: "the host asked for an authenticated link but the robot has no key",
    REFUSED_TORQUE: "a torque beyond the robot's limit tau_max per wheel",
    REFUSED_H: "a step h outside 0 < h <= max_step",
    REFUSED_TIME_JUMP: "lockstep: the command's time is more than max_time_jump ahead of the robot's clock",
    REFUSED_TIME_BACKWARDS: "lockstep: the command's time is before the robot's clock (by more than h/2)",
}


class Message(NamedTuple):
    kind: int
    flags: int
    session: int
    seq: int
    ack: int
    code: int
    time: float
    values: tuple[float, ...]


class PacketError(ValueError):
    """A datagram that is not a valid message; ``reason`` is "malformed", "version" (another
    protocol version; ``version`` says which) or "auth" (a missing, unexpected or wrong tag)."""

    def __init__(self, reason: str, detail: str, version: int | None = None):
        super().__init__(detail)
        self.reason = reason
        self.version = version


def tag(key: bytes, data: bytes) -> bytes:
    """The 16-byte authentication tag of ``data``: HMAC-SHA256 truncated (RFC 2104, 4868)."""
    return hmac.new(key, data, hashlib.sha256).digest()[:TAG_SIZE]


def pack(kind: int, session: int, seq: int, time_: float, values=(), *, flags: int = 0, ack: int = 0,
         code: int = 0, key: bytes | None = None) -> bytes:
    """One datagram of ``kind`` (values in the order of VALUES[kind]); with ``key``, the AUTH
    flag is set and the tag appended."""
    if key is not None:
        flags |= FLAG_AUTH
    data = HEADER.pack(MAGIC, VERSION, kind, flags, session % SEQ_MOD, seq % SEQ_MOD, ack % SEQ_MOD,
                       code, float(time_)) + _BODY[kind].pack(*[float(v) for v in values])
    return data + tag(key, data) if key is not None else data


def pack_command(session: int, seq: int, t: float, h: float, inputs, *, lockstep: bool,
                 key: bytes | None = None) -> bytes:
    return pack(COMMAND, session, seq, t, (h, *inputs), flags=FLAG_LOCKSTEP if lockstep else 0, key=key)


def pack_measurement(session: int, seq: int, ack: int, t: float, outputs, *, code: int = 0,
                     key: bytes | None = None) -> bytes:
    return pack(MEASUREMENT, session, seq, t, outputs, ack=ack, code=code, key=key)


def unpack(data: bytes, key: bytes | None = None) -> Message:
    """Parse a datagram; raises :class:`PacketError` (never anything else) if it is not valid:
    wrong size, magic, kind, flags or version, a non-finite time or value, or (with ``key``) a
    missing or wrong tag (without ``key``, a tagged datagram is refused too)."""
    n = len(data)
    if n < 6:
        raise PacketError("malformed", f"{n} bytes, shorter than the {HEADER.size}-byte header")
    if data[:4] != MAGIC:
        raise PacketError("malformed", f"bad magic {bytes(data[:4])!r} (expected {MAGIC!r})")
    if data[4] != VERSION:
        raise PacketError("version", f"protocol version {data[4]} (this side speaks {VERSION})", data[4])
    if n < HEADER.size:
        raise PacketError("malformed", f"{n} bytes, shorter than the {HEADER.size}-byte header")
    _, _, kind, flags, session, seq, ack, code, t = HEADER.unpack_from(data)
    body = _BODY.get(kind)
    if body is None:
        raise PacketError("malformed", f"unknown message kind {kind}")
    if flags & ~KNOWN_FLAGS:
        raise PacketError("malformed", f"{KIND_NAMES[kind]} with unknown flag bits 0x{flags & ~KNOWN_FLAGS:04x}")
    size = HEADER.size + body.size + (TAG_SIZE if flags & FLAG_AUTH else 0)
    if n != size:
        raise PacketError("malformed", f"{KIND_NAMES[kind]} of {n} bytes (expected {size})")
    if flags & FLAG_AUTH:
        if key is None:
            raise PacketError("auth", f"an authenticated {KIND_NAMES[kind]}, but this side has no key")
        if not hmac.compare_digest(tag(key, data[:-TAG_SIZE]), data[-TAG_SIZE:]):
            raise PacketError("auth", f"{KIND_NAMES[kind]} with a wrong authentication tag")
    elif key is not None:
        raise PacketError("auth", f"an unauthenticated {KIND_NAMES[kind]} (this side requires a key)")
    values = body.unpack_from(data, HEADER.size)
    if not math.isfinite(t) or not all(map(math.isfinite, values)):
        raise PacketError("malformed", f"{KIND_NAMES[kind]} with a non-finite time or value")
    return Message(kind, flags, session, seq, ack, code, t, values)


def peek_v1(data: bytes) -> bool:
    """Whether a datagram is a well-formed protocol-1 header (to name a v1 peer, not to use it)."""
    return len(data) in (24, 64, 152) and data[:4] == MAGIC and data[4] == 1


def pack_v1_query(t: float) -> bytes:
    """A protocol-1 QUERY without RESET: a v1 robot answers it in v1, and the host can say so
    (a v2 robot drops it). It resets nothing and carries no command."""
    return V1_HEADER.pack(MAGIC, 1, QUERY, 0, 0, 0, float(t))


def seq_newer(a: int, b: int) -> bool:
    """Whether sequence number a is newer than b (serial-number arithmetic, RFC 1982)."""
    return 0 < (a - b) % SEQ_MOD < (1 << 31)


def seq_next(a: int) -> int:
    """The sequence number after a (wraps at 2^32 and skips 0, which means "none")."""
    return (a + 1) % SEQ_MOD or 1
