"""Property-based fuzzing (Hypothesis) of protocol v2: both codecs and both state machines, fed
header-valid datagrams with any values (huge, tiny, negative, non-finite) from several senders.
Neither side may raise (but the documented errors), hang, or send or hold a non-finite value."""
from __future__ import annotations

import math
import struct
import time

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wmr_cosim.components import hil, hil_wire
from wmr_cosim.components.plant import WmrPlant
from wmr_cosim.hil.robot import Robot, RobotConfig

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

anything = st.floats(allow_nan=True, allow_infinity=True)
wild = st.one_of(anything, st.sampled_from([0.0, -0.0, 1e-3, -1e-3, 1e-300, 1e150, -1e150, 1e308, 2e-3, 0.5]))
u32 = st.one_of(st.integers(0, 2**32 - 1), st.sampled_from([0, 1, 2, 3, 2**31, 2**32 - 1]))
SESSIONS = [11, 12, 2**32 - 1]
PEERS = [("127.0.0.1", 5001), ("127.0.0.1", 5002), ("127.0.0.2", 5001)]


@st.composite
def datagrams(draw, kinds=tuple(hil.KIND_NAMES), key=None):
    """A datagram whose header is valid for its kind (size, magic, version, known flags), its
    fields and values drawn freely."""
    kind = draw(st.sampled_from(kinds))
    n = len(hil_wire.VALUES[kind])
    values = draw(st.lists(wild, min_size=n, max_size=n))
    flags = draw(st.sampled_from([0, hil.FLAG_LOCKSTEP, hil.FLAG_RESET, hil.FLAG_LOCKSTEP | hil.FLAG_RESET]))
    header = hil.HEADER.pack(hil_wire.MAGIC, hil.VERSION, kind, flags | (hil.FLAG_AUTH if key else 0),
                             draw(st.sampled_from(SESSIONS) | u32), draw(u32), draw(u32), draw(u32),
                             draw(wild))
    data = header + struct.pack(f"<{n}d", *values)
    return data + hil_wire.tag(key, data) if key else data


@FUZZ
@given(st.binary(max_size=300))
def test_the_codec_raises_nothing_but_packet_error_on_any_bytes(data):
    try:
        m = hil.unpack(data)
    except hil.PacketError:
        return
    assert all(map(math.isfinite, m.values)) and math.isfinite(m.time)


@FUZZ
@given(datagrams())
def test_a_header_valid_datagram_parses_to_finite_values_or_is_refused(data):
    try:
        m = hil.unpack(data)
    except hil.PacketError as e:
        assert e.reason == "malformed" and "non-finite" in str(e)
        return
    assert len(data) == hil.SIZES[m.kind] and all(map(math.isfinite, (m.time, *m.values)))
    assert hil.pack(m.kind, m.session, m.seq, m.time, m.values, flags=m.flags, ack=m.ack, code=m.code) == data


def _robot(lockstep):
    return Robot(lambda t0: _plant_at(t0), RobotConfig(lockstep=lockstep, session_timeout=0.05, watchdog=0.01))


def _plant_at(t0):
    plant = WmrPlant()
    s = plant.get_state()
    s["t"] = t0
    plant.set_state(s)
    return plant


def _hello(lockstep, session):
    flags = hil.FLAG_RESET | (hil.FLAG_LOCKSTEP if lockstep else 0)
    return hil.pack(hil.HELLO, session, 0, 0.0, (1e-3 if not lockstep else 0.0,), flags=flags)


host_traffic = st.lists(st.tuples(datagrams(kinds=(hil.COMMAND, hil.QUERY, hil.STOP, hil.HELLO, hil.MEASUREMENT)),
                                  st.sampled_from(PEERS), st.floats(0.0, 0.03), st.booleans()),
                        min_size=1, max_size=40)


@FUZZ
@given(st.booleans(), host_traffic)
def test_the_robot_side_never_crashes_hangs_or_sends_nan(lockstep, traffic):
    robot = _robot(lockstep)
    now = 0.0
    robot.receive(_hello(lockstep, 11), PEERS[0], now)   # a session is open, so the fuzz gets in
    for data, peer, dt, tick in traffic:
        now += dt
        t0 = time.perf_counter()
        out = robot.receive(data, peer, now)
        if tick:
            out += robot.tick(now)
        session_peer = robot.peer
        robot.expire(now)
        assert time.perf_counter() - t0 < 0.5        # bounded work (no endless catch-up)
        for reply, to in out:
            m = hil.unpack(reply)                    # valid, so finite
            assert m.kind in (hil.MEASUREMENT, hil.WELCOME)
            # a WELCOME (or a refusal) goes to whoever sent the HELLO; everything else to the peer
            assert to == (peer if m.kind == hil.WELCOME else session_peer)
        assert all(map(math.isfinite, robot.plant.state)) and math.isfinite(robot.plant.t)
        assert all(abs(v) <= robot.config.tau_max for v in robot.torques)


robot_traffic = st.lists(st.tuples(datagrams(kinds=(hil.MEASUREMENT, hil.WELCOME, hil.COMMAND)),
                                   st.booleans()), min_size=1, max_size=40)


@FUZZ
@given(st.booleans(), robot_traffic)
def test_the_host_side_never_crashes_or_holds_nan(lockstep, traffic):
    link = hil.HilLink(hil.HilParams(port=9, mode="lockstep" if lockstep else "realtime"), tuple(WmrPlant().outputs()))
    link.session = 11
    link.seq = 5
    try:
        for data, from_peer in traffic:
            try:
                link._accept((data, link.peer if from_peer else ("127.0.0.1", 1)), ack=None)
            except hil.HardwareLinkLost as e:           # a refusal: one line, and the link stays failed
                assert "refused the command" in str(e) and "\n" not in str(e)
                link.lost_reason = None
            assert all(map(math.isfinite, link.measurement)) and math.isfinite(link.hw_time)
            assert sum(link.counts.values()) <= 2 * len(traffic)
    finally:
        link.close()
