"""Protocol v2 sessions: the handshake's refusals, a second sender that cannot take over, the
robot side's limits and the host's stall detection (issues 31 and 25)."""
from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np
import pytest

from wmr_cosim.components import hil
from wmr_cosim.components.plant import WmrPlant
from wmr_cosim.hil.robot import Robot, RobotConfig
from wmr_cosim.master.errors import SimulationError
from wmr_cosim.master.system import load_system
from tests.hil.conftest import system_file
from tests.hil.test_hil_system import _plant_params
from tests.hil.test_link import FakeRobot

H = 1e-3
INIT = tuple(WmrPlant().outputs())


def link_to(port, **kw):
    return hil.HilLink(hil.HilParams(port=port, **kw), INIT)


# -- the handshake -------------------------------------------------------------------------------
@pytest.mark.parametrize("robot_lockstep, host_mode, words", [
    (False, "lockstep", 'runs in real time .* set the plant\'s mode = "realtime" and run with --realtime'),
    (True, "realtime", 'steps in lockstep but mode = \'realtime\': set the plant\'s mode = "lockstep"'),
])
def test_a_mode_mismatch_is_refused_at_the_handshake(emulator, robot_lockstep, host_mode, words):
    emu = emulator(lockstep=robot_lockstep)
    link = link_to(emu.address[1], mode=host_mode, link_timeout=1.0)
    t0 = time.perf_counter()
    with pytest.raises(hil.HardwareLinkLost, match=words):
        link.connect(0.0)
    assert time.perf_counter() - t0 < 0.5          # refused, not timed out
    link.close()
    assert emu.stats.refused == 1 and emu.stats.sessions == 0 and emu.stats.steps == 0


def test_a_mode_mismatch_fails_the_run_with_one_line(hil_fmus, tmp_path, emulator):
    # issue 25: emulator in real time, RemotePlant left in lockstep: before, exit 0 and 159 mm off
    emu = emulator(lockstep=False)
    path = system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="mm.csv", stop=0.2,
                       plant={"port": emu.address[1]})
    with pytest.raises(SimulationError, match="instance 'plant'.*runs in real time.*mode = \"realtime\""):
        load_system(path).run(progress=False)
    assert emu.stats.steps == 0


def test_a_step_mismatch_is_refused_by_the_first_command(emulator):
    emu = emulator(lockstep=False, period=2e-3)
    link = link_to(emu.address[1], mode="realtime", realtime_wait=0.003)
    link.connect(0.0)
    with pytest.raises(hil.HardwareLinkLost, match=r"refused the command at t = .*period of 0.002 s; set the "
                                                   r"system's step"):
        for k in range(200):
            link.step(k * H, H, (1.0, 1.0, 0.0, 0.0))
            time.sleep(H)
    link.close()
    # In real time a second command may leave before the first one's refusal arrives (2 refused,
    # seen in CI): what matters is that none was applied.
    assert emu.stats.refused >= 1 and emu.plant.inputs[:2] == (0.0, 0.0)   # never applied
    # and told in the HELLO, it is refused there
    link = link_to(emu.address[1], mode="realtime")
    with pytest.raises(hil.HardwareLinkLost, match="refused the step: .* period of 2 ms"):
        link.connect(0.0, H)
    link.close()


def test_a_second_host_is_refused_while_a_session_is_open_and_served_after_stop(emulator):
    emu = emulator(lockstep=True)
    first, second = link_to(emu.address[1]), link_to(emu.address[1])
    first.connect(0.0)
    first.step(0.0, H, (1.0, 1.0, 0.0, 0.0))
    with pytest.raises(hil.HardwareLinkLost, match="busy with another host's session"):
        second.connect(0.0)
    second.close()
    first.close()          # STOP ends the session: the next host is served at once
    third = link_to(emu.address[1])
    third.connect(0.0)
    third.step(0.0, H, (1.0, 1.0, 0.0, 0.0))
    third.close()
    deadline = time.monotonic() + 2.0
    while emu.stats.stops < 2 and time.monotonic() < deadline:
        time.sleep(0.005)
    # (the second host retried its HELLO every reply_timeout until link_timeout: busy every time)
    assert emu.stats.busy >= 5 and emu.stats.sessions == 2 and emu.stats.stops == 2


def test_a_session_whose_host_went_silent_expires(emulator):
    emu = emulator(lockstep=True, session_timeout=0.1)
    first = link_to(emu.address[1])
    first.connect(0.0)
    first.sock.close()     # the host died without a STOP
    first.sock = None
    time.sleep(0.25)
    second = link_to(emu.address[1])
    second.connect(0.0)
    second.close()
    assert emu.stats.sessions_expired == 1 and emu.stats.sessions == 2


def test_a_v1_robot_is_refused_with_one_line():
    v1 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    v1.bind(("127.0.0.1", 0))
    v1.settimeout(0.05)

    def serve():   # a v1 robot: drops v2, answers a v1 QUERY with a v1 MEASUREMENT
        for _ in range(40):
            try:
                data, addr = v1.recvfrom(2048)
            except (socket.timeout, OSError):
                continue
            if data[4] == 1:
                v1.sendto(hil.V1_HEADER.pack(b"WMRH", 1, hil.MEASUREMENT, 0, 1, 0, 0.0) + bytes(128), addr)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    link = link_to(v1.getsockname()[1], link_timeout=1.0, reply_timeout=0.02)
    try:
        with pytest.raises(hil.HardwareLinkLost, match="speaks protocol version 1; this wmr-cosim speaks version 2"):
            link.connect(0.0)
    finally:
        link.close()
        th.join(5.0)
        v1.close()
    assert link.counts["bad_version"] >= 1


# -- a second sender cannot take over ------------------------------------------------------------
class Attacker:
    """A second UDP socket on the same machine that knows everything but cannot send from the
    host's or the robot's port: the session id, the host's seq, the ports (read from the
    emulator). Sends every ``period`` until stopped."""

    def __init__(self, emu, period=2e-4):
        self.emu, self.period = emu, period
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.stop = threading.Event()
        self.sent = 0
        self.thread = threading.Thread(target=self.run, daemon=True)

    def datagrams(self):
        robot = self.emu.robot
        s, seq, lock = robot.session, robot.last_cmd, robot.config.lockstep
        to_robot = [hil.pack(hil.QUERY, s, 0, 0.0, flags=hil.FLAG_LOCKSTEP if lock else 0),
                    hil.pack_command(s, hil.seq_next(seq), robot.plant.t, H, (1000.0, -1000.0, 0.0, 0.0), lockstep=lock),
                    hil.pack_command(s, seq + 50, robot.plant.t, H, (1000.0, 1000.0, 0.0, 0.0), lockstep=lock),
                    hil.pack(hil.HELLO, s ^ 1, 0, 0.0, (H,), flags=hil.FLAG_RESET | (hil.FLAG_LOCKSTEP if lock else 0)),
                    hil.pack(hil.STOP, s, hil.seq_next(seq), 0.0),
                    hil.pack_command(s, hil.seq_next(seq), 1e9, H, (1e150, 0.0, 0.0, 0.0), lockstep=lock)]
        to_host = [hil.pack_measurement(s, robot.meas_seq + 1, seq, robot.plant.t, [6.2] * 16)]
        return to_robot, to_host

    def run(self):
        while not self.stop.is_set():
            peer = self.emu.robot.peer   # read once: the emulator's thread ends sessions meanwhile
            if peer is not None:
                try:
                    to_robot, to_host = self.datagrams()
                except (TypeError, struct.error):   # the session ended while it was read: next round
                    time.sleep(self.period)
                    continue
                for d in to_robot:
                    self.sock.sendto(d, self.emu.address)
                for d in to_host:
                    self.sock.sendto(d, ("127.0.0.1", peer[1]))
                self.sent += len(to_robot) + len(to_host)
            time.sleep(self.period)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(5.0)
        self.sock.close()


def test_a_second_sender_cannot_affect_a_lockstep_run(hil_fmus, tmp_path, emulator):
    from wmr_cosim.hil.emulator import make_params

    stop = 1.0
    ref = load_system(system_file(tmp_path, hil_fmus, "iafc_circle.toml", out="fmu.csv", stop=stop)).run(progress=False)
    emu = emulator(params=make_params(_plant_params()), lockstep=True)
    system = load_system(system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="hil.csv", stop=stop,
                                     plant={"port": emu.address[1]}))
    with Attacker(emu) as attacker:
        res = system.run(progress=False)
    worst = max(float(np.max(np.abs(res[n] - ref[n]))) for n in ref.dtype.names)
    st, link = emu.stats, system.stats.links["plant"]["counters"]
    print(f"attacker sent {attacker.sent}; emulator {st.summary()}; link {link}")
    assert worst == 0.0                                    # not a bit changed
    assert attacker.sent > 100
    # (after the host's STOP the robot is free, and the attacker's HELLO may open a session then;
    # its commands would step the plant: 1000 steps are the host's. That session's commands may be
    # refused, as seen at load 10: so no refusal only while the host's session was the one)
    assert st.foreign > 50 and st.busy > 5 and st.sessions in (1, 2) and st.steps == 1000
    assert st.refused == 0 or st.sessions == 2
    assert link["foreign"] > 5 and link["replies"] == 1001 and link["lost"] == link["out_of_order"] == 0


# -- the robot side's limits ----------------------------------------------------------------------
def _session(robot, lockstep=True, h=H):
    out = robot.receive(hil.pack(hil.HELLO, 42, 0, 0.0, (h,), flags=hil.FLAG_RESET | (hil.FLAG_LOCKSTEP if lockstep else 0)),
                        ("127.0.0.1", 9), 0.0)
    assert hil.unpack(out[0][0]).code == hil.OK
    return ("127.0.0.1", 9)


@pytest.mark.parametrize("values, t, code", [
    ((H, 1e150, 0.0, 0.0, 0.0), 0.0, hil.REFUSED_TORQUE),
    ((H, 0.0, -200.001, 0.0, 0.0), 0.0, hil.REFUSED_TORQUE),
    ((H, 0.0, 0.0, 0.0, 1e100), 0.0, hil.REFUSED_TORQUE),
    ((0.0, 1.0, 1.0, 0.0, 0.0), 0.0, hil.REFUSED_H),
    ((-H, 1.0, 1.0, 0.0, 0.0), 0.0, hil.REFUSED_H),
    ((0.5, 1.0, 1.0, 0.0, 0.0), 0.0, hil.REFUSED_H),
    ((H, 1.0, 1.0, 0.0, 0.0), 1e9, hil.REFUSED_TIME_JUMP),
    ((H, 1.0, 1.0, 0.0, 0.0), 1.5, hil.REFUSED_TIME_JUMP),
    ((1e-6, 1.0, 1.0, 0.0, 0.0), 0.5, hil.REFUSED_TIME_JUMP),   # 500,000 steps of catch-up
    ((H, 1.0, 1.0, 0.0, 0.0), -0.01, hil.REFUSED_TIME_BACKWARDS),
])
def test_out_of_range_commands_are_refused_never_applied(values, t, code):
    robot = Robot(lambda t0: WmrPlant(), RobotConfig(lockstep=True))
    peer = _session(robot)
    before = robot.plant.get_state()
    # refused before any stepping: steps == 0 below says so (a 50 ms bound on the call's time
    # said it too, but a VM's stolen CPU alone can exceed that)
    out = robot.receive(hil.pack(hil.COMMAND, 42, 1, t, values, flags=hil.FLAG_LOCKSTEP), peer, 0.0)
    m = hil.unpack(out[0][0])
    assert (m.kind, m.code, m.ack) == (hil.MEASUREMENT, code, 1)
    assert robot.plant.get_state() == before and robot.stats.refused == 1 and robot.stats.steps == 0
    assert all(np.isfinite(m.values))
    # the next good command is taken again
    out = robot.receive(hil.pack(hil.COMMAND, 42, 2, 0.0, (H, 1.0, 1.0, 0.0, 0.0), flags=hil.FLAG_LOCKSTEP), peer, 0.0)
    assert hil.unpack(out[0][0]).code == hil.OK and robot.stats.steps == 1


def test_a_refused_command_stops_the_run_with_one_line(emulator):
    emu = emulator(lockstep=True, tau_max=50.0)
    link = link_to(emu.address[1])
    link.connect(0.0)
    link.step(0.0, H, (10.0, 10.0, 0.0, 0.0))
    with pytest.raises(hil.HardwareLinkLost, match=r"refused the command at t = 0.001 s \(seq 2\): a torque beyond "
                                                   r"its limit of 50 N m per wheel"):
        link.step(H, H, (60.0, 10.0, 0.0, 0.0))
    link.close()
    assert emu.stats.refused == 1 and emu.stats.steps == 1


def test_the_realtime_watchdog_zeroes_the_torques(emulator):
    emu = emulator(lockstep=False, watchdog=0.02)
    link = link_to(emu.address[1], mode="realtime")
    link.connect(0.0)
    link.step(0.0, H, (5.0, 5.0, 0.0, 0.0))
    deadline = time.monotonic() + 2.0
    while emu.stats.watchdog == 0 and time.monotonic() < deadline:
        time.sleep(0.005)
    link.close()
    assert emu.stats.watchdog == 1 and emu.robot.torques == (0.0, 0.0, 0.0, 0.0)


# -- a silent stall is an error -------------------------------------------------------------------
@pytest.mark.parametrize("mode, words", [
    ("realtime", r"stalled at t = .*none acknowledged a command for .*last ack 7.*not applying this session's commands"),
    ("lockstep", r"lost at t = .*out_of_order \d+; the hardware answers older commands: it is not applying"),
])
def test_a_robot_that_drops_every_command_stops_the_run(mode, words):
    robot = FakeRobot(stuck_ack=7)      # like a v1 robot that kept its seq across sessions

    def serve():
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            try:
                robot.serve_one()
            except (socket.timeout, OSError):
                break

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    link = link_to(robot.port, mode=mode, link_timeout=0.15, reply_timeout=0.01, retries=1, realtime_wait=0.002)
    try:
        link.connect(0.0)
        t0 = time.perf_counter()
        with pytest.raises(hil.HardwareLinkLost, match=words):
            for k in range(2000):
                link.step(k * H, H, (1.0, 1.0, 0.0, 0.0))
                time.sleep(H)
        assert 0.15 <= time.perf_counter() - t0 < 1.0
    finally:
        link.close()
        th.join(5.0)
        robot.close()


ATTACKER = """
import socket, sys, time, random
sys.path.insert(0, sys.argv[2])
from wmr_cosim.components import hil
port, end = int(sys.argv[1]), time.monotonic() + float(sys.argv[3])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
s.setblocking(False)
rng, n, k = random.Random(1), 0, 0
while time.monotonic() < end:   # 5 kHz: STOPs, full-torque commands, RESET HELLOs, under guessed ids
    sid = rng.randrange(1, 2**32)
    for d in (hil.pack(hil.STOP, sid, 1, 0.0), hil.pack_command(sid, 50, 0.0, 1e-3, (1000.0, 1000.0, 0, 0), lockstep=False),
              hil.pack(hil.QUERY, sid, 0, 0.0)) + ((hil.pack(hil.HELLO, sid, 0, 0.0, (1e-3,), flags=hil.FLAG_RESET),)
                                                  if k % 10 == 0 else ()):
        s.sendto(d, ("127.0.0.1", port))
        n += 1
    k += 1
    try:   # a HELLO that got the idle robot: let it go at once (holding it is a denial of service,
        data = s.recv(2048)   # which the host reports as busy; it is not what this test is about)
        m = hil.unpack(data)
        if m.kind == hil.WELCOME and m.code == 0:
            s.sendto(hil.pack(hil.STOP, m.session, 1, 0.0), ("127.0.0.1", port))
    except (BlockingIOError, hil.PacketError):
        pass
    time.sleep(2e-4)
print(n)
"""


@pytest.mark.slow
def test_a_flood_from_a_second_sender_cannot_affect_a_realtime_run(hil_fmus, tmp_path, emulator_process):
    import subprocess
    import sys

    from tests.hil.conftest import ROOT

    stop = 3.0
    proc, port = emulator_process("--params-from", str(ROOT / "systems" / "iafc_circle.toml"))
    attacker = subprocess.Popen([sys.executable, "-c", ATTACKER, str(port), str(ROOT), str(stop + 3.0)],
                                stdout=subprocess.PIPE, text=True)
    try:
        system = load_system(system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="rt.csv", stop=stop,
                                         plant={"port": port, "mode": "realtime"}))
        res = system.run(progress=False, realtime=1.0)
    finally:
        sent = int(attacker.communicate(timeout=20.0)[0])
    ref = load_system(system_file(tmp_path, hil_fmus, "iafc_circle.toml", out="ref.csv", stop=stop)).run(progress=False)
    after = res["time"] >= 1.0
    err = np.hypot(res["controller.e_x"], res["controller.e_y"])[after]
    path = np.hypot(res["plant.x"] - ref["plant.x"], res["plant.y"] - ref["plant.y"])
    link = system.stats.links["plant"]
    print(f"attacker sent {sent}; path off the all-FMU one by at most {1e3 * path.max():.1f} mm; tracking error "
          f"max {1e3 * err.max():.1f} mm; link {link['counters']}, stale {100 * link['stale_fraction']:.2f} %")
    assert sent > 5000
    # before: 2.2 m off (a COMMAND with seq + 50) and 82.7 % stale (the STOP flood)
    assert path.max() < 0.05 and err.max() < 0.05
    # Stale steps also come from the load: a real-time link on a busy machine holds the last
    # measurement whenever the emulator or this loop waits for a CPU (11.2 % at load 10, no
    # attack needed; issue 30), and a flood takes CPU from the emulator on 2 cores (50.2 % with
    # 13,000 datagrams in CI, the path still within 34 mm). No application stops a flood from
    # taking CPU: what this bounds is the STOP flood (82.7 %); the path bounds above are the test.
    assert link["stale_fraction"] < 0.75 and link["counters"]["other_session"] == 0


# -- the shared key -------------------------------------------------------------------------------
KEY = b"0123456789abcdef0123456789abcdef"


def test_a_keyed_link_equals_the_component_and_a_wrong_key_is_named(emulator, tmp_path):
    emu = emulator(lockstep=True, key=KEY)
    key_file = tmp_path / "key"
    key_file.write_bytes(KEY + b"\n")
    link = link_to(emu.address[1], key_file=str(key_file))
    link.connect(0.0)
    ref = WmrPlant()
    for k in range(50):
        out = link.step(k * H, H, (1.0, 0.5, 0.0, 0.0))
        ref.step(k * H, H, 1.0, 0.5, 0.0, 0.0)
        assert out == tuple(ref.outputs())
    link.close()
    # no key at all: refused in words; another key: the robot drops it, the host names the key
    with pytest.raises(hil.HardwareLinkLost, match="requires an authenticated link: give the plant the robot's key"):
        link_to(emu.address[1]).connect(0.0)
    other = tmp_path / "other"
    other.write_bytes(b"x" * 32)
    with pytest.raises(hil.HardwareLinkLost, match="no reply .* speaking protocol 2, with the same key"):
        link_to(emu.address[1], key_file=str(other), link_timeout=0.2).connect(0.0)
    assert emu.stats.bad_auth >= 2 and emu.stats.sessions == 1


def test_a_host_with_a_key_and_a_robot_without_is_refused(emulator, tmp_path):
    emu = emulator(lockstep=True)
    key_file = tmp_path / "key"
    key_file.write_bytes(KEY)
    with pytest.raises(hil.HardwareLinkLost, match="no reply .* with the same key"):
        # the robot's untagged refusal cannot be told from a forgery by a host with a key
        link_to(emu.address[1], key_file=str(key_file), link_timeout=0.2).connect(0.0)
    assert emu.stats.refused >= 1 and emu.stats.sessions == 0


@pytest.mark.parametrize("kw, words", [
    (dict(host="192.0.2.1"), r"HilParams.host: 192.0.2.1 .* is beyond loopback: give the plant a key_file"),
    (dict(key_file="/nonexistent/key"), r"HilParams.key_file: cannot read the key file /nonexistent/key"),
])
def test_key_rules_on_the_host(kw, words):
    with pytest.raises(ValueError, match=words):
        hil.HilLink(hil.HilParams(**kw), INIT)
    hil.HilLink(hil.HilParams(host="192.0.2.1", allow_unauthenticated=True), INIT).close()   # said explicitly
