"""Protocol v2: the byte layout documented in docs/hil.md, and a parser that only ever raises
PacketError."""
from __future__ import annotations

import hashlib
import hmac
import math
import random
import struct

import pytest

from wmr_cosim.components import hil
from wmr_cosim.components.plant import PLANT_INPUTS, PLANT_OUTPUTS


def test_sizes_and_value_orders():
    assert hil.HEADER.size == 32
    assert hil.SIZES == {hil.COMMAND: 72, hil.MEASUREMENT: 160, hil.QUERY: 32, hil.STOP: 32,
                         hil.HELLO: 40, hil.WELCOME: 80}
    assert hil.COMMAND_VALUES == ("h",) + PLANT_INPUTS
    assert hil.MEASUREMENT_VALUES == PLANT_OUTPUTS and len(PLANT_OUTPUTS) == 16


def test_command_bytes_at_the_documented_offsets():
    data = hil.pack_command(0xA0B0C0D0, 0x01020304, 1.5, 1e-3, (2.0, -3.0, 0.25, 0.5), lockstep=True)
    assert data[0:4] == b"WMRH"
    assert data[4] == 2 and data[5] == 1                       # version, kind COMMAND
    assert data[6:8] == b"\x01\x00"                            # flags: LOCKSTEP, little-endian
    assert data[8:12] == b"\xd0\xc0\xb0\xa0"                   # session, little-endian
    assert data[12:16] == b"\x04\x03\x02\x01"                  # seq
    assert data[16:24] == b"\x00" * 8                          # ack, code
    assert struct.unpack("<d", data[24:32]) == (1.5,)          # time
    assert struct.unpack("<5d", data[32:72]) == (1e-3, 2.0, -3.0, 0.25, 0.5)


def test_measurement_round_trip():
    values = tuple(float(i) * 0.5 - 3 for i in range(16))
    m = hil.unpack(hil.pack_measurement(9, 7, 6, 0.25, values, code=16))
    assert m == hil.Message(hil.MEASUREMENT, 0, 9, 7, 6, 16, 0.25, values)
    assert hil.pack_measurement(9, 7, 6, 0.25, values)[20:24] == b"\x00" * 4


@pytest.mark.parametrize("kind", [hil.QUERY, hil.STOP])
def test_header_only_messages(kind):
    m = hil.unpack(hil.pack(kind, 5, 3, 0.0, flags=hil.FLAG_LOCKSTEP))
    assert (m.kind, m.flags, m.session, m.seq, m.values) == (kind, hil.FLAG_LOCKSTEP, 5, 3, ())


def test_hello_and_welcome():
    m = hil.unpack(hil.pack(hil.HELLO, 77, 0, 0.5, (1e-3,), flags=hil.FLAG_RESET))
    assert (m.kind, m.session, m.time, m.values) == (hil.HELLO, 77, 0.5, (1e-3,))
    values = (1e-3, 200.0, 0.1, 1.0, 0.1, 2.0)
    m = hil.unpack(hil.pack(hil.WELCOME, 77, 0, 0.0, values, code=hil.REFUSED_BUSY))
    assert (m.code, m.values) == (hil.REFUSED_BUSY, values)


def test_a_tag_is_checked_and_required_both_ways():
    key = bytes(range(32))
    data = hil.pack(hil.QUERY, 5, 3, 0.0, key=key)
    assert len(data) == 32 + 16 and data[6] & hil.FLAG_AUTH
    assert data[-16:] == hmac.new(key, data[:-16], hashlib.sha256).digest()[:16]
    assert hil.unpack(data, key).seq == 3
    for bad, words in [(data, "no key"), (data[:-1] + bytes([data[-1] ^ 1]), "wrong")]:
        with pytest.raises(hil.PacketError, match=words) as e:
            hil.unpack(bad, None if words == "no key" else key)
        assert e.value.reason == "auth"
    with pytest.raises(hil.PacketError, match="unauthenticated") as e:
        hil.unpack(hil.pack(hil.QUERY, 5, 3, 0.0), key)
    assert e.value.reason == "auth"
    with pytest.raises(hil.PacketError, match="wrong"):   # another key
        hil.unpack(data, bytes(32))


GOOD = hil.pack_measurement(1, 1, 1, 0.0, [0.0] * 16)


@pytest.mark.parametrize("data,reason,words", [
    (b"", "malformed", "shorter"),
    (GOOD[:30], "malformed", "shorter"),
    (GOOD[:40], "malformed", "160"),
    (GOOD + b"\0", "malformed", "160"),
    (b"XXXX" + GOOD[4:], "malformed", "magic"),
    (GOOD[:4] + b"\x01" + GOOD[5:], "version", "version 1"),
    (GOOD[:4] + b"\x03" + GOOD[5:], "version", "version 3"),
    (GOOD[:5] + b"\x09" + GOOD[6:], "malformed", "kind 9"),
    (GOOD[:6] + b"\x08\x00" + GOOD[8:], "malformed", "unknown flag bits 0x0008"),
    (GOOD[:5] + b"\x01" + GOOD[6:], "malformed", "COMMAND of 160 bytes"),   # size and kind disagree
    (GOOD[:32] + struct.pack("<d", math.nan) + GOOD[40:], "malformed", "non-finite"),
    (GOOD[:24] + struct.pack("<d", math.inf) + GOOD[32:], "malformed", "non-finite"),
])
def test_bad_datagrams_are_classified(data, reason, words):
    with pytest.raises(hil.PacketError, match=words) as e:
        hil.unpack(data)
    assert e.value.reason == reason


def test_random_bytes_never_raise_anything_but_packet_error():
    rng = random.Random(1)
    for _ in range(3000):
        n = rng.choice([0, 3, 24, 32, 40, 72, 80, 160, rng.randrange(0, 300)])
        data = bytes(rng.randrange(256) for _ in range(n))
        if rng.random() < 0.5 and n >= 6:  # valid magic/version so deeper checks run
            data = b"WMRH\x02" + bytes([rng.randrange(1, 7)]) + data[6:]
        try:
            hil.unpack(data)
        except hil.PacketError:
            pass


def test_sequence_numbers_wrap():
    assert hil.seq_newer(2, 1) and not hil.seq_newer(1, 2) and not hil.seq_newer(5, 5)
    assert hil.seq_newer(0, 2**32 - 1) and hil.seq_newer(3, 2**32 - 10)
    assert hil.seq_next(2**32 - 1) == 1 and hil.seq_next(7) == 8   # 0 means "none"


@pytest.mark.parametrize("kw,words", [(dict(mode="fast"), "mode"), (dict(host=" "), "host"),
                                      (dict(port=0), "port"), (dict(link_timeout=0.0), "link_timeout")])
def test_parameters_are_checked(kw, words):
    with pytest.raises(ValueError, match=words):
        hil.HilParams(**kw)


def test_docs_parameter_table_is_current():
    from pathlib import Path

    from wmr_cosim.components.parameters import markdown_table

    doc = (Path(__file__).resolve().parents[2] / "docs" / "hil.md").read_text()
    assert markdown_table(hil.HilParams) in doc, "docs/hil.md: update the RemotePlant parameter table"
    for kind, size in hil.SIZES.items():
        assert f"{size} bytes" in doc
