"""The wire format's edges (:mod:`wmr_cosim.components.hil_wire`), each check's exact message and
the numbers' ranges (issue 30, mutation testing of the HIL link)."""
from __future__ import annotations

import math
import struct

import pytest

from wmr_cosim.components import hil_wire as w

KEY = bytes(range(16))
GOOD = w.pack_measurement(1, 1, 1, 0.0, [0.0] * 16)


@pytest.mark.parametrize("data, reason, text", [
    (b"WMRH\x02", "malformed", "5 bytes, shorter than the 32-byte header"),
    (b"WMRH\x02\x01" + bytes(25), "malformed", "31 bytes, shorter than the 32-byte header"),
    (b"XXXX\x02\x02", "malformed", "bad magic b'XXXX' (expected b'WMRH')"),
    (GOOD[:4] + b"\x07" + GOOD[5:], "version", "protocol version 7 (this side speaks 2)"),
    (GOOD[:5] + b"\x00" + GOOD[6:], "malformed", "unknown message kind 0"),
    (GOOD[:5] + b"\x07" + GOOD[6:], "malformed", "unknown message kind 7"),
    (GOOD[:6] + b"\x00\x80" + GOOD[8:], "malformed", "MEASUREMENT with unknown flag bits 0x8000"),
    (GOOD[:6] + b"\x0b\x00" + GOOD[8:], "malformed", "MEASUREMENT with unknown flag bits 0x0008"),
    (GOOD[:-8], "malformed", "MEASUREMENT of 152 bytes (expected 160)"),
    (GOOD[:6] + b"\x04\x00" + GOOD[8:], "malformed", "MEASUREMENT of 160 bytes (expected 176)"),
    (w.pack(w.QUERY, 1, 1, math.inf), "malformed", "QUERY with a non-finite time or value"),
    (w.pack(w.HELLO, 1, 1, 0.0, (math.nan,)), "malformed", "HELLO with a non-finite time or value"),
    (w.pack(w.STOP, 1, 1, 0.0, key=KEY), "auth", "an authenticated STOP, but this side has no key"),
])
def test_each_refusal_says_what_is_wrong(data, reason, text):
    with pytest.raises(w.PacketError) as e:
        w.unpack(data)
    assert str(e.value) == text and e.value.reason == reason
    assert e.value.version == (7 if reason == "version" else None)


def test_every_kind_and_known_flag_parses():
    for kind, names in w.VALUES.items():
        values = tuple(float(i + 1) for i in range(len(names)))
        for flags in (0, w.FLAG_LOCKSTEP, w.FLAG_RESET, w.FLAG_LOCKSTEP | w.FLAG_RESET):
            m = w.unpack(w.pack(kind, 3, 4, 0.5, values, flags=flags))
            assert (m.kind, m.flags, m.values, m.time) == (kind, flags, values, 0.5)


def test_tagged_datagrams_need_the_key_and_the_right_tag():
    data = w.pack(w.COMMAND, 1, 2, 0.0, (1e-3, 1.0, 2.0, 3.0, 4.0), flags=w.FLAG_LOCKSTEP, key=KEY)
    assert len(data) == w.SIZES[w.COMMAND] + w.TAG_SIZE == 88
    m = w.unpack(data, KEY)
    assert m.flags == w.FLAG_LOCKSTEP | w.FLAG_AUTH and m.values == (1e-3, 1.0, 2.0, 3.0, 4.0)
    with pytest.raises(w.PacketError) as e:
        w.unpack(data[:-1] + bytes([data[-1] ^ 0x80]), KEY)
    assert str(e.value) == "COMMAND with a wrong authentication tag" and e.value.reason == "auth"
    with pytest.raises(w.PacketError) as e:
        w.unpack(w.pack(w.COMMAND, 1, 2, 0.0, (1e-3, 0, 0, 0, 0)), KEY)
    assert str(e.value) == "an unauthenticated COMMAND (this side requires a key)" and e.value.reason == "auth"
    assert len(w.tag(KEY, b"abc")) == 16


def test_numbers_are_taken_modulo_2_to_the_32():
    m = w.unpack(w.pack(w.MEASUREMENT, 2 ** 32 + 5, 2 ** 32 + 3, 0.0, [0.0] * 16, ack=2 ** 33 + 7, code=19))
    assert (m.session, m.seq, m.ack, m.code) == (5, 3, 7, 19)
    m = w.unpack(w.pack_measurement(1, 2, 3, 0.0, [0.0] * 16, code=w.REFUSED_H))
    assert (m.ack, m.code) == (3, w.REFUSED_H)
    assert w.unpack(w.pack_command(1, 2, 0.0, 1e-3, (0,) * 4, lockstep=False)).flags == 0


def test_values_are_written_as_floats_from_any_number():
    data = w.pack(w.HELLO, 1, 0, 1, (2,))
    assert struct.unpack_from("<d", data, 24) == (1.0,) and struct.unpack_from("<d", data, 32) == (2.0,)


def test_a_v1_header_is_recognised_by_its_size_magic_and_version():
    q = w.pack_v1_query(0.5)
    assert q == w.V1_HEADER.pack(b"WMRH", 1, w.QUERY, 0, 0, 0, 0.5) and len(q) == 24
    assert w.peek_v1(q)
    for n in (64, 152):
        assert w.peek_v1(q + bytes(n - 24))
    assert not w.peek_v1(q + bytes(1)) and not w.peek_v1(q[:-1])
    assert not w.peek_v1(b"XXXX" + q[4:]) and not w.peek_v1(q[:4] + b"\x02" + q[5:])
    with pytest.raises(w.PacketError) as e:
        w.unpack(q)
    assert e.value.reason == "version" and e.value.version == 1


@pytest.mark.parametrize("a, b, newer", [(1, 0, True), (0, 1, False), (7, 7, False),
                                         (2 ** 31 - 1, 0, True), (2 ** 31, 0, False), (2 ** 31 + 1, 0, False),
                                         (0, 2 ** 31 + 1, True), (0, 2 ** 31, False)])
def test_newer_means_less_than_half_the_circle_ahead(a, b, newer):
    assert w.seq_newer(a, b) is newer


@pytest.mark.parametrize("a, nxt", [(0, 1), (1, 2), (2 ** 32 - 2, 2 ** 32 - 1), (2 ** 32 - 1, 1), (2 ** 32, 1)])
def test_the_next_sequence_number_skips_0(a, nxt):
    assert w.seq_next(a) == nxt
