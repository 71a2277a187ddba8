"""The host side of the link (wmr_cosim.components.hil.HilLink) against the emulator and a fake robot."""
from __future__ import annotations

import socket
import time

import pytest

from wmr_cosim.components import hil
from wmr_cosim.components.plant import WmrParams, WmrPlant

H = 1e-3
INIT = tuple(WmrPlant().outputs())


def torques(k):
    return (1.0 + 0.5 * (k % 7), 0.8 - 0.1 * (k % 5), 0.2, -0.1)


def link_to(port, **kw):
    return hil.HilLink(hil.HilParams(port=port, **kw), INIT)


def test_lockstep_equals_the_component_exactly(emulator):
    p = WmrParams(phi0=0.3, friction_viscous=0.01)
    emu = emulator(params=p, lockstep=True)
    link = link_to(emu.address[1])
    try:
        link.connect(0.0)
        assert link.measurement == tuple(WmrPlant(p).outputs())
        ref = WmrPlant(p)
        for k in range(300):
            out = link.step(k * H, H, torques(k))
            ref.step(k * H, H, *torques(k))
            assert out == tuple(ref.outputs()), k
        assert link.counts["replies"] == 301 and link.counts["stale"] == 0
        assert link.rtt_n == 300 and 0 < link.rtt_mean < link.params.reply_timeout
    finally:
        link.close()


def test_lockstep_retries_through_loss_without_stepping_twice(emulator):
    emu = emulator(lockstep=True, loss=20.0, seed=3)
    link = link_to(emu.address[1], reply_timeout=0.003, retries=20)
    try:
        link.connect(0.0)
        ref = WmrPlant()
        for k in range(300):
            out = link.step(k * H, H, torques(k))
            ref.step(k * H, H, *torques(k))
            assert out == tuple(ref.outputs()), k
        c = link.counts
        print(f"20 % loss each way, lockstep: {c['retries']} resends, emulator {emu.stats.summary()}")
        assert c["retries"] > 20 and c["lost"] == 0 and emu.stats.steps == 300
        assert emu.stats.resent > 0  # lost replies answered again from the cache, not re-stepped
    finally:
        link.close()


def test_no_hardware_fails_fast_with_a_clear_message():
    free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()  # nobody listens there now
    link = link_to(port, link_timeout=0.2, reply_timeout=0.02, connect_timeout=0.2)
    t0 = time.perf_counter()
    with pytest.raises(hil.HardwareLinkLost, match=f"no reply from hardware at udp://127.0.0.1:{port} "
                                                   r"within connect_timeout = 0\.2 s at start-up"):
        link.connect(0.0)
    assert time.perf_counter() - t0 < 1.0
    with pytest.raises(hil.HardwareLinkLost):  # and every later step fails the same way
        link.step(0.0, H, (0.0,) * 4)
    link.close()


def test_a_robot_that_starts_after_the_host_is_waited_for_up_to_connect_timeout():
    """`emulate-hardware ... & wmr-cosim run ...` (docs/master.md): the emulator binds its port
    a second or more after the run began on a loaded machine; the start-up waits for it."""
    import threading

    from wmr_cosim.hil.emulator import HardwareEmulator

    free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    started: list = []

    def start_late():
        time.sleep(0.8)
        emu = HardwareEmulator(host="127.0.0.1", port=port, lockstep=True)
        started.append(emu)
        emu.start_thread()

    late = threading.Thread(target=start_late)
    late.start()
    link = link_to(port, link_timeout=0.2, reply_timeout=0.02, connect_timeout=10.0)
    try:
        link.connect(0.0)
        assert link.step(0.0, H, (0.0,) * 4) is not None
    finally:
        link.close()
        late.join()
        for emu in started:
            emu.stop()
            emu.join(5.0)
            emu.close()


class FakeRobot:
    """A minimal robot side on a raw socket: answers HELLO, QUERY and COMMAND until told to go
    silent (``stuck_ack``: acknowledges that seq whatever comes, like a robot that kept its seq)."""

    def __init__(self, stuck_ack=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.5)
        self.port = self.sock.getsockname()[1]
        self.seq = 0
        self.stuck_ack = stuck_ack

    def serve_one(self, silent=False):
        data, addr = self.sock.recvfrom(2048)
        m = hil.unpack(data)
        if m.kind == hil.HELLO:
            self.sock.sendto(hil.pack(hil.WELCOME, m.session, 0, 0.0, (0.0, 100.0, 0.1, 1.0, 0.1, 2.0),
                                      flags=m.flags & hil.FLAG_LOCKSTEP), addr)
        elif not silent and m.kind != hil.STOP:
            self.seq += 1
            ack = m.seq if m.kind == hil.COMMAND else 0
            self.sock.sendto(hil.pack_measurement(m.session, self.seq, ack if self.stuck_ack is None else self.stuck_ack,
                                                  m.time, [float(self.seq)] * 16), addr)
        return m

    def close(self):
        self.sock.close()


def test_silent_link_commands_zero_torque_and_fails():
    robot = FakeRobot()
    link = link_to(robot.port, reply_timeout=0.01, retries=1, link_timeout=0.15)
    import threading
    seen = []

    def serve():
        seen.append(robot.serve_one())           # HELLO
        seen.append(robot.serve_one())           # QUERY
        seen.append(robot.serve_one())           # first command, answered
        end = time.monotonic() + 3.0
        while time.monotonic() < end:            # then silent
            try:
                seen.append(robot.serve_one(silent=True))
            except (socket.timeout, OSError):
                break

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        link.connect(0.0)
        assert link.step(0.0, H, (1.0, 2.0, 0.0, 0.0)) == (2.0,) * 16
        t0 = time.perf_counter()
        k = 1
        with pytest.raises(hil.HardwareLinkLost, match="lost at t = .*no valid measurement.*zero torque"):
            for k in range(1, 1000):
                assert link.step(k * H, H, (1.0, 2.0, 0.0, 0.0)) == (2.0,) * 16  # held
        assert 0.15 <= time.perf_counter() - t0 < 1.0
        assert link.counts["stale"] == k
        messages = link.take_messages()
        assert "holding the last measurement" in messages[1][1]
        assert messages[-1][1].startswith("link counts when it was lost: replies 2, lost")
    finally:
        link.close()
        th.join(5.0)
        robot.close()
    commands = [m for m in seen if m.kind == hil.COMMAND]
    assert commands[-1].values[1:] == (0.0, 0.0, 0.0, 0.0)   # zero torque once the link is lost
    assert commands[-4].values[1:] == (1.0, 2.0, 0.0, 0.0)   # the three zero commands follow the last real one
    assert seen[-1].kind == hil.STOP                          # and close() says STOP


def test_bad_datagrams_to_the_link_are_dropped_and_counted(emulator):
    emu = emulator(lockstep=False, period=1e-3)
    link = link_to(emu.address[1], mode="realtime", realtime_wait=0.005)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        link.connect(0.0)
        good = hil.pack_measurement(link.session, 1, 0, 0.0, [123.0] * 16)  # seq 1: older than what came already
        bad = [b"hello", b"XXXX" + good[4:], good[:5] + b"\x07" + good[6:], good[:4] + b"\x01" + good[5:],
               hil.pack(hil.QUERY, link.session, 1, 0.0), good]
        for k in range(50):
            # from the endpoint's own port (as a robot with a bug would send them): every one gets
        # as far as the checks after the address (one from elsewhere is only "foreign")
            emu.sock.sendto(bad[k % len(bad)], ("127.0.0.1", link.local_port))
        for k in range(7):
            junk.sendto(good, ("127.0.0.1", link.local_port))
        time.sleep(0.01)
        for k in range(20):
            out = link.step(k * H, H, (0.0,) * 4)
            assert 123.0 not in out
        c = link.counts
        print(f"junk to the link: {c}")
        # 50 datagrams cycling through 6 kinds: 26 malformed, 8 of each other kind; and 7 from
        # another port, foreign whatever they hold
        assert (c["malformed"], c["bad_version"], c["foreign"], c["out_of_order"]) == (26, 8, 15, 8)
        assert c["replies"] > 10
    finally:
        junk.close()
        link.close()
