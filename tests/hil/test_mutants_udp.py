"""The UDP transport's host side (:class:`wmr_cosim.components.hil_udp.HilLink`) against a robot
scripted datagram by datagram (issue 30, mutation testing of the HIL link).

The robot is a plain socket in the test's own thread: what it answers is queued at the link's
port before the link waits for it, and what the link sent is read afterwards, so every case
(a late reply, a stale one, another session, a refusal, a retry, a silent robot) is one exact
sequence, not a race. Loopback only, ports chosen by the OS; waits are a few milliseconds."""
from __future__ import annotations

import socket
import time

import pytest

from wmr_cosim.components import hil_udp
from wmr_cosim.components import hil_wire as w
from wmr_cosim.components.hil_link import HardwareLinkLost, HilParams
from wmr_cosim.components.plant import PLANT_OUTPUTS

H = 1e-3
INIT = tuple(float(i) for i in range(len(PLANT_OUTPUTS)))
WELCOME = (0.0, 100.0, 0.1, 1.0, 0.1, 2.0)   # period, tau_max, max_step, max_time_jump, watchdog, session_timeout


def meas(k: float) -> list[float]:
    return [k + 0.01 * i for i in range(len(PLANT_OUTPUTS))]


class Robot:
    """A robot side that sends what the test says, from its own port (the link's peer)."""

    def __init__(self, key: bytes | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.key = key
        self.link: hil_udp.HilLink | None = None

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, ("127.0.0.1", self.link.local_port))

    def welcome(self, *, lockstep: bool = True, code: int = 0, values=WELCOME, session=None) -> None:
        self.send(w.pack(w.WELCOME, self.link.session if session is None else session, 0, 0.0, values,
                         flags=w.FLAG_LOCKSTEP if lockstep else 0, code=code, key=self.key))

    def measurement(self, seq: int, ack: int, t: float = 0.0, values=None, *, code: int = 0, session=None,
                    key=None) -> None:
        self.send(w.pack_measurement(self.link.session if session is None else session, seq, ack, t,
                                     meas(seq) if values is None else values, code=code,
                                     key=self.key if key is None else key))

    def received(self) -> list[w.Message]:
        """Every datagram the link sent so far (parsed)."""
        out = []
        self.sock.setblocking(False)
        while True:
            try:
                data, _ = self.sock.recvfrom(4096)
            except BlockingIOError:
                return out
            try:
                out.append(w.unpack(data, self.key))
            except w.PacketError:
                out.append(("v1", data))


@pytest.fixture
def robot():
    made = []

    def make(key=None, connect=True, lockstep=True, t0=0.0, **kw):
        r = Robot(key)
        kw.setdefault("reply_timeout", 0.003)
        # long unless a test is about them: a loaded machine must not lose the link of a test
        kw.setdefault("connect_timeout", 5.0)
        kw.setdefault("link_timeout", 5.0)
        r.link = hil_udp.HilLink(HilParams(port=r.port, mode="lockstep" if lockstep else "realtime", **kw),
                                 INIT, key=key)
        made.append(r)
        if connect:
            r.welcome(lockstep=lockstep)
            r.measurement(1, 0, t0, meas(0.5))
            r.link.connect(t0, H)
            r.received()
            r.link.take_messages()
        return r

    yield make
    for r in made:
        r.link.close()
        r.sock.close()


# -- the session's start ----------------------------------------------------------------------------
@pytest.mark.parametrize("lockstep", [True, False])
def test_connect_says_hello_then_queries_the_first_measurement(robot, lockstep):
    r = robot(connect=False, lockstep=lockstep)
    link = r.link
    r.welcome(lockstep=lockstep, values=(0.0 if lockstep else 1e-3, 50.0, 0.05, 0.5, 0.2, 3.0))
    r.measurement(4, 0, 0.75, meas(2.0))
    link.connect(0.25, 2e-3)
    hello, query = r.received()
    mode = w.FLAG_LOCKSTEP if lockstep else 0
    assert (hello.kind, hello.flags, hello.session, hello.seq, hello.time, hello.values) == \
        (w.HELLO, w.FLAG_RESET | mode, link.session, 0, 0.25, (2e-3,))
    assert (query.kind, query.flags, query.session, query.seq, query.time) == (w.QUERY, mode, link.session, 0, 0.25)
    assert link.welcome == dict(zip(w.WELCOME_VALUES, (0.0 if lockstep else 1e-3, 50.0, 0.05, 0.5, 0.2, 3.0)))
    assert link.measurement == tuple(meas(2.0)) and link.hw_time == 0.75 and link.last_meas_seq == 4
    assert link.counts["replies"] == 1 and link.seq == 0 and link.last_ack == 0
    (level, text), = link.take_messages()
    assert level == "info"
    assert text.startswith(f"connected to hardware at udp://127.0.0.1:{r.port} "
                           f"({'lockstep' if lockstep else 'realtime'}, session {link.session:08x}) in ")
    assert text.endswith(" ms, hardware time 0.75 s")


def test_the_link_binds_loopback_and_names_its_endpoint(robot):
    r = robot(connect=False)
    assert r.link.sock.getsockname() == ("127.0.0.1", r.link.local_port) and r.link.local_port > 0
    assert r.link.peer == ("127.0.0.1", r.port)
    assert r.link.where == f"hardware at udp://127.0.0.1:{r.port}"
    assert 0 < r.link.session < 2 ** 32


def test_session_ids_are_random_and_never_0(monkeypatch):
    ids = {hil_udp.new_session_id() for _ in range(50)}
    assert len(ids) == 50 and 0 not in ids
    monkeypatch.setattr(hil_udp.secrets, "randbits", lambda n: 0)
    assert hil_udp.new_session_id() == 1


def test_an_unresolvable_host_is_named():
    with pytest.raises(ValueError, match=r"^HilParams.host: cannot resolve 'no-such-host.invalid' \("):
        hil_udp.HilLink(HilParams(host="no-such-host.invalid"), INIT)


def test_a_host_beyond_loopback_needs_a_key_or_consent():
    with pytest.raises(ValueError) as e:
        hil_udp.HilLink(HilParams(host="192.0.2.1"), INIT)
    assert str(e.value) == ("HilParams.host: 192.0.2.1 (192.0.2.1) is beyond loopback: give the plant a key_file "
                            "(and the robot the same key), or set allow_unauthenticated = true")
    for link in (hil_udp.HilLink(HilParams(host="192.0.2.1", allow_unauthenticated=True), INIT),
                 hil_udp.HilLink(HilParams(host="192.0.2.1"), INIT, key=b"k" * 16)):
        assert link.sock.getsockname()[0] == "0.0.0.0"   # not loopback: every interface
        link.sock.close()
        link.sock = None


def test_a_local_port_taken_is_named():
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    port = taken.getsockname()[1]
    try:
        with pytest.raises(ValueError, match=rf"^HilParams.local_port: cannot bind UDP port {port} \("):
            hil_udp.HilLink(HilParams(local_port=port), INIT)
    finally:
        taken.close()


def test_a_chosen_local_port_is_used():
    free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    link = hil_udp.HilLink(HilParams(local_port=port), INIT)
    assert link.local_port == port
    link.close()


def test_close_says_stop_once(robot):
    r = robot()
    link = r.link
    r.measurement(2, 1)
    link.step(0.0, H, (1.0, 2.0, 0.0, 0.0))
    r.received()
    link.close(1.5)
    (stop,) = r.received()
    assert (stop.kind, stop.session, stop.seq, stop.time) == (w.STOP, link.session, 2, 1.5)
    assert link.sock is None
    link.close(2.0)
    assert r.received() == []


# -- lockstep steps ---------------------------------------------------------------------------------
def test_a_lockstep_step_sends_its_command_and_takes_the_answer(robot):
    r = robot()
    link = r.link
    r.measurement(2, 1, 0.001, meas(3.0))
    out = link.step(0.0, H, (1.0, -2.0, 0.5, 0.25))
    (cmd,) = r.received()
    assert (cmd.kind, cmd.flags, cmd.session, cmd.seq, cmd.time, cmd.values) == \
        (w.COMMAND, w.FLAG_LOCKSTEP, link.session, 1, 0.0, (H, 1.0, -2.0, 0.5, 0.25))
    assert out == tuple(meas(3.0)) and link.measurement == out and link.hw_time == 0.001
    assert link.seq == 1 and link.t_sent == 0.0 and link.last_ack == 1 and link.last_meas_seq == 2
    assert link.counts["replies"] == 2 and link.counts["stale"] == 0 and link.counts["lost"] == 0
    assert link.rtt_n == 1 and 0.0 < link.rtt_last == link.rtt_max


def test_late_and_stale_replies_are_dropped_and_the_answer_taken(robot):
    r = robot()
    link = r.link
    r.measurement(1, 0, 0.0, meas(9.0))      # seq 1 again: not newer than the last taken
    r.measurement(3, 0, 0.0, meas(8.0))      # newer, but the late answer to an earlier (no) command
    r.measurement(5, 1, 0.001, meas(4.0))    # the answer
    assert link.step(0.0, H, (0.0,) * 4) == tuple(meas(4.0))
    assert link.counts["out_of_order"] == 2 and link.counts["replies"] == 2
    r.measurement(4, 2, 0.002, meas(7.0))    # answers seq 2 but is older than seq 5
    r.measurement(6, 2, 0.002, meas(6.0))
    assert link.step(H, H, (0.0,) * 4) == tuple(meas(6.0))
    assert link.counts["out_of_order"] == 3 and link.counts["lost"] == 0   # lockstep: gaps are not losses


def test_datagrams_of_other_senders_sessions_and_kinds_are_dropped_and_counted(robot):
    r = robot()
    link = r.link
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    try:
        other.sendto(w.pack_measurement(link.session, 9, 1, 0.0, meas(9.0)), ("127.0.0.1", link.local_port))
        r.measurement(9, 1, session=link.session ^ 1)
        r.send(w.pack(w.QUERY, link.session, 9, 0.0))
        r.welcome()                                   # a late answer to a resent HELLO
        r.send(b"WMRH\x02\x09" + bytes(26))           # malformed
        r.send(b"WMRH\x03\x02" + bytes(154))          # another version
        r.measurement(9, 1, key=b"k" * 16)            # a tag this link does not expect
        r.measurement(10, 1, 0.001, meas(5.0))
        assert link.step(0.0, H, (0.0,) * 4) == tuple(meas(5.0))
    finally:
        other.close()
    c = link.counts
    assert (c["foreign"], c["other_session"], c["out_of_order"], c["malformed"], c["bad_version"],
            c["bad_auth"], c["replies"]) == (2, 1, 1, 1, 1, 1, 2)
    warnings = [t for lvl, t in link.take_messages() if lvl == "warning"]
    assert len(warnings) == 3 and all(t.startswith(f"dropped a datagram from 127.0.0.1:{r.port}: ") for t in warnings)
    assert "unknown message kind 9" in warnings[0] and "protocol version 3" in warnings[1]


def test_no_reply_resends_then_holds_the_last_measurement(robot):
    r = robot(retries=2, link_timeout=5.0)
    link = r.link
    held = link.measurement
    assert link.step(0.5, H, (1.0, 1.0, 0.0, 0.0)) == held
    sent = r.received()
    assert [m.seq for m in sent] == [1, 1, 1] and all(m.kind == w.COMMAND for m in sent)
    assert link.counts["retries"] == 2 and link.counts["lost"] == 1 and link.counts["stale"] == 1
    (level, text), = link.take_messages()
    assert level == "warning"
    assert text == (f"no reply from hardware at udp://127.0.0.1:{r.port} in the step from t = 0.5 s; "
                    f"holding the last measurement (hardware time 0 s)")
    r.measurement(2, 1)                       # the first command's answer, late: dropped
    r.measurement(3, 2, 0.002, meas(6.0))
    assert link.step(0.5 + H, H, (1.0, 1.0, 0.0, 0.0)) == tuple(meas(6.0))
    assert link.counts["out_of_order"] == 1 and link.counts["retries"] == 2 and link.counts["stale"] == 1


def test_retries_stop_once_the_link_timeout_has_passed(robot):
    r = robot(retries=50, reply_timeout=0.002, link_timeout=0.02)
    link = r.link
    time.sleep(0.03)
    with pytest.raises(HardwareLinkLost):
        link.step(0.0, H, (0.0,) * 4)
    assert link.counts["retries"] == 0 and link.counts["lost"] == 1


def test_a_silent_robot_is_a_lost_link_with_zero_torque_commanded(robot):
    r = robot(retries=0, reply_timeout=0.002, link_timeout=0.02)
    link = r.link
    time.sleep(0.03)
    r.measurement(1, 0)                      # not newer: dropped, and named in the reason
    with pytest.raises(HardwareLinkLost) as e:
        link.step(0.25, H, (3.0, 4.0, 0.0, 0.0))
    text = str(e.value)
    assert text.startswith(f"link to hardware at udp://127.0.0.1:{r.port} lost at t = 0.25 s: no valid "
                           f"measurement for ")
    assert text.endswith(" s (link_timeout 0.02 s); datagrams came but were dropped: out_of_order 1; the "
                         "hardware answers older commands: it is not applying this session's commands; zero "
                         "torque commanded; check the hardware and the network")
    assert link.lost_reason == text
    sent = r.received()
    assert [m.values[1:] for m in sent] == [(3.0, 4.0, 0.0, 0.0)] + [(0.0,) * 4] * 3
    assert all((m.seq, m.time, m.values[0], m.flags) == (1, 0.25, H, w.FLAG_LOCKSTEP) for m in sent)
    level, last = link.take_messages()[-1]
    assert level == "warning" and last == f"link counts when it was lost: {link.summary()}"
    with pytest.raises(HardwareLinkLost, match="^link to hardware"):   # and every later step
        link.step(0.25 + H, H, (0.0,) * 4)
    assert r.received() == []


def test_a_lost_link_without_drops_says_only_the_silence(robot):
    r = robot(retries=0, reply_timeout=0.002, link_timeout=0.02)
    time.sleep(0.03)
    with pytest.raises(HardwareLinkLost) as e:
        r.link.step(0.0, H, (0.0,) * 4)
    assert str(e.value).endswith(" s (link_timeout 0.02 s); zero torque commanded; check the hardware and the "
                                 "network")


# -- real time ------------------------------------------------------------------------------------
def test_realtime_takes_the_newest_measurement_and_counts_the_gaps(robot):
    r = robot(lockstep=False, link_timeout=5.0)
    link = r.link
    for seq in (2, 3, 6):
        r.measurement(seq, 1, 0.001 * seq, meas(float(seq)))
    time.sleep(0.005)
    assert link.step(0.0, H, (1.0, 1.0, 0.0, 0.0)) == tuple(meas(6.0))
    (cmd,) = r.received()
    assert (cmd.flags, cmd.seq) == (0, 1)
    assert link.counts["lost"] == 2 and link.counts["replies"] == 4 and link.hw_time == 0.006
    assert link.last_ack == 1 and link.rtt_n == 1     # one round trip per acknowledged command
    # nothing new: the measurement is held (realtime_wait 0: no wait)
    assert link.step(H, H, (1.0, 1.0, 0.0, 0.0)) == tuple(meas(6.0)) and link.counts["stale"] == 1
    (level, text), = link.take_messages()
    assert text == (f"no fresh measurement from hardware at udp://127.0.0.1:{r.port} in the step from "
                    f"t = 0.001 s; holding the last measurement (hardware time 0.006 s)")


def test_realtime_waits_up_to_realtime_wait_for_a_fresh_measurement(robot):
    r = robot(lockstep=False, link_timeout=5.0, realtime_wait=0.02)
    link = r.link
    assert link.step(0.0, H, (0.0,) * 4) == link.measurement and link.counts["stale"] == 1
    # one queued after the drain found none would be waited for; here two come during the wait
    r2 = robot(lockstep=False, link_timeout=5.0, realtime_wait=0.5)
    import threading
    th = threading.Timer(0.01, lambda: (r2.measurement(2, 1, 0.1, meas(2.0)), r2.measurement(3, 1, 0.2, meas(3.0))))
    th.start()
    try:
        out = r2.link.step(0.0, H, (0.0,) * 4)
    finally:
        th.join()
    assert out in (tuple(meas(2.0)), tuple(meas(3.0))) and r2.link.counts["stale"] == 0


def test_realtime_measurements_that_acknowledge_nothing_new_are_a_stall(robot):
    r = robot(lockstep=False, link_timeout=0.02)
    link = r.link
    r.measurement(2, 1)
    link.step(0.0, H, (0.0,) * 4)
    time.sleep(0.03)
    r.measurement(3, 1)                      # fresh, but acknowledging the old command
    with pytest.raises(HardwareLinkLost) as e:
        link.step(H, H, (0.0,) * 4)
    assert str(e.value).startswith(f"link to hardware at udp://127.0.0.1:{r.port} stalled at t = 0.001 s: "
                                   f"measurements come (replies 3) but none acknowledged a command for ")
    assert str(e.value).endswith(" s (last ack 1, commands sent up to seq 2, link_timeout 0.02 s): the hardware "
                                 "is not applying this session's commands (docs/hil.md, sessions); zero torque "
                                 "commanded")
    assert [m.values[1:] for m in r.received()][-3:] == [(0.0,) * 4] * 3


def test_a_realtime_link_acknowledged_in_time_is_no_stall(robot):
    r = robot(lockstep=False, link_timeout=0.2)
    link = r.link
    for k in range(1, 6):     # 5 x 0.06 s: longer than link_timeout, each step acknowledged
        r.measurement(k + 1, k)
        link.step((k - 1) * H, H, (0.0,) * 4)
        time.sleep(0.06)
    assert link.counts["replies"] == 6 and link.last_ack == 5 and link.rtt_n == 5


# -- refusals -------------------------------------------------------------------------------------
REFUSED = [
    (w.REFUSED_TORQUE, "a torque beyond its limit of 100 N m per wheel; limit the controller's torque (tau_max) "
                       "or raise the hardware's limit"),
    (w.REFUSED_H, "the step h outside (0, 0.1] s"),
    (w.REFUSED_STEP, "the step: it runs in real time with a period of 0 s; set the system's step to that (or "
                     "start the hardware with --period equal to the step)"),
    (w.REFUSED_TIME_JUMP, "the command's time, more than 1 s ahead of its clock (0.125 s)"),
    (w.REFUSED_TIME_BACKWARDS, "the command's time, before its clock (0.125 s)"),
    (99, "code 99: unknown code"),
    (w.REFUSED_BUSY, f"code 3: {w.REFUSALS[w.REFUSED_BUSY]}"),
]


@pytest.mark.parametrize("code, why", REFUSED)
def test_a_refused_command_fails_the_step_with_why(robot, code, why):
    r = robot()
    r.measurement(2, 1, 0.125, code=code)
    with pytest.raises(HardwareLinkLost) as e:
        r.link.step(0.0625, H, (500.0, 0.0, 0.0, 0.0))
    assert str(e.value) == (f"hardware at udp://127.0.0.1:{r.port} refused the command at t = 0.0625 s (seq 1): "
                            f"{why}; it commands zero torque")
    assert r.link.lost_reason == str(e.value)


def test_a_code_without_an_acknowledged_command_is_no_refusal(robot):
    r = robot()
    r.measurement(2, 0, code=w.REFUSED_TORQUE)   # ack 0: it refers to no command; late for this one
    r.measurement(3, 1, 0.001, meas(3.0))
    assert r.link.step(0.0, H, (0.0,) * 4) == tuple(meas(3.0))


def test_the_welcome_of_a_robot_without_limits_says_nan(robot):
    r = robot(connect=False)
    r.welcome(values=WELCOME)
    r.measurement(1, 0)
    r.link.connect(0.0)
    r.link.welcome = {}
    r.measurement(2, 1, code=w.REFUSED_TORQUE)
    with pytest.raises(HardwareLinkLost, match=r"a torque beyond its limit of nan N m per wheel"):
        r.link.step(0.0, H, (0.0,) * 4)


SESSION_REFUSED = [
    (w.REFUSED_MODE, True, "steps in lockstep but mode = 'lockstep': set the plant's mode = \"lockstep\" (or start "
                           "the hardware in real time, without --lockstep)"),
    (w.REFUSED_MODE, False, "runs in real time (period 1 ms) but mode = 'lockstep': set the plant's mode = "
                            "\"realtime\" and run with --realtime (or start the hardware with --lockstep)"),
    (w.REFUSED_STEP, True, "refused the step: it runs in real time with a period of 1 ms; set the system's step to "
                           "0.001 s (or start the hardware with --period equal to the system's step)"),
    (w.REFUSED_AUTH_REQUIRED, True, "requires an authenticated link: give the plant the robot's key (key_file)"),
    (w.REFUSED_AUTH_UNSUPPORTED, True, "has no key but the plant has one: give the robot the same key "
                                       "(--key-file) or remove the plant's key_file"),
    (42, True, "refused the session (code 42: unknown code)"),
    (w.REFUSED_TORQUE, True, f"refused the session (code 16: {w.REFUSALS[w.REFUSED_TORQUE]})"),
]


@pytest.mark.parametrize("code, robot_lockstep, text", SESSION_REFUSED)
def test_a_refused_session_says_which_side_to_change(robot, code, robot_lockstep, text):
    r = robot(connect=False)
    r.welcome(lockstep=robot_lockstep, code=code, values=(1e-3,) + WELCOME[1:])
    with pytest.raises(HardwareLinkLost) as e:
        r.link.connect(0.0)
    assert str(e.value) == f"hardware at udp://127.0.0.1:{r.port} {text}"
    assert r.link.welcome == {}


@pytest.mark.parametrize("robot_lockstep, host_lockstep, words", [
    (False, True, "runs in real time (period 1 ms) but mode = 'lockstep'"),
    (True, False, "steps in lockstep but mode = 'realtime'"),
])
def test_a_robot_that_accepts_the_other_mode_is_refused_here(robot, robot_lockstep, host_lockstep, words):
    r = robot(connect=False, lockstep=host_lockstep)
    r.welcome(lockstep=robot_lockstep, values=(1e-3,) + WELCOME[1:])
    with pytest.raises(HardwareLinkLost) as e:
        r.link.connect(0.0)
    assert words in str(e.value)


def test_a_busy_robot_is_asked_again_until_link_timeout_then_named(robot):
    r = robot(connect=False, link_timeout=0.2, connect_timeout=5.0)
    r.welcome(code=w.REFUSED_BUSY)
    with pytest.raises(HardwareLinkLost) as e:
        r.link.connect(0.0)
    assert str(e.value) == (f"hardware at udp://127.0.0.1:{r.port} is busy with another host's session (still "
                            f"after link_timeout = 0.2 s): stop that run (or wait for the robot's session_timeout "
                            f"of 2 s) and start again")
    hellos = [m for m in r.received() if isinstance(m, w.Message)]
    assert len(hellos) >= 2 and all(m.kind == w.HELLO for m in hellos)   # asked again


def test_a_busy_robot_that_frees_up_is_connected(robot):
    r = robot(connect=False, link_timeout=5.0)
    r.welcome(code=w.REFUSED_BUSY)
    r.welcome()
    r.measurement(1, 0)
    r.link.connect(0.0)
    assert r.link.welcome == dict(zip(w.WELCOME_VALUES, WELCOME))


# -- start-up without an answer -------------------------------------------------------------------
def test_a_silent_robot_gets_connect_timeout_and_a_v1_probe(robot):
    r = robot(connect=False, link_timeout=0.01, connect_timeout=0.2, reply_timeout=0.005)
    with pytest.raises(HardwareLinkLost) as e:
        r.link.connect(0.0)
    assert str(e.value) == (f"no reply from hardware at udp://127.0.0.1:{r.port} within connect_timeout = 0.2 s "
                            f"at start-up (no WELCOME to the HELLO); is the hardware (or `wmr-cosim emulate-hardware "
                            f"--port {r.port} --lockstep`) running, speaking protocol 2?")
    sent = r.received()
    assert isinstance(sent[0], w.Message) and sent[0].kind == w.HELLO
    probes = [m for m in sent if isinstance(m, tuple) and m[0] == "v1"]
    assert len(probes) == 1 and probes[0][1] == w.pack_v1_query(0.0)   # after the first try only
    assert sent[1] == probes[0]
    assert len(sent) >= 4   # HELLO resent every reply_timeout


def test_a_robot_that_answers_but_not_validly_gets_link_timeout(robot):
    r = robot(connect=False, lockstep=False, link_timeout=0.02, connect_timeout=5.0, reply_timeout=0.005,
              key_file="")
    r.welcome(lockstep=False, session=r.link.session ^ 1)    # heard from it, another session
    with pytest.raises(HardwareLinkLost) as e:
        r.link.connect(0.0)
    assert str(e.value) == (f"no reply from hardware at udp://127.0.0.1:{r.port} within link_timeout = 0.02 s at "
                            f"start-up (no WELCOME to the HELLO; datagrams came but were dropped: other_session 1); "
                            f"is the hardware (or `wmr-cosim emulate-hardware --port {r.port}`) running, speaking "
                            f"protocol 2?")


def test_no_first_measurement_after_the_welcome_is_named(robot):
    r = robot(connect=False, link_timeout=0.2, connect_timeout=0.2, reply_timeout=0.005)
    r.welcome()
    with pytest.raises(HardwareLinkLost, match=r"at start-up \(no measurement after the WELCOME\); is the hardware"):
        r.link.connect(0.0)
    queries = [m for m in r.received() if isinstance(m, w.Message) and m.kind == w.QUERY]
    assert len(queries) >= 2


def test_a_keyed_link_that_gets_no_answer_asks_for_the_same_key(robot):
    key = b"0123456789abcdef"
    r = robot(key=key, connect=False, link_timeout=0.01, connect_timeout=0.02, reply_timeout=0.005)
    with pytest.raises(HardwareLinkLost, match=r"speaking protocol 2, with the same key\?$"):
        r.link.connect(0.0)
    assert r.received()[0].flags & w.FLAG_AUTH


def test_a_keyed_link_tags_every_datagram_and_takes_tagged_answers(robot):
    key = b"0123456789abcdef"
    r = robot(key=key)
    r.measurement(2, 1, 0.001, meas(2.0))
    assert r.link.step(0.0, H, (0.0,) * 4) == tuple(meas(2.0))
    (cmd,) = r.received()          # parsed with the key: tagged and the tag right
    assert cmd.flags & w.FLAG_AUTH and cmd.flags & w.FLAG_LOCKSTEP
    r.measurement(3, 2, key=b"another key 1234")
    r.measurement(4, 2, 0.002, meas(4.0))
    assert r.link.step(H, H, (0.0,) * 4) == tuple(meas(4.0)) and r.link.counts["bad_auth"] == 1


def test_a_welcome_from_a_v1_robot_names_the_version(robot):
    r = robot(connect=False, link_timeout=1.0, reply_timeout=0.005)
    r.send(w.V1_HEADER.pack(b"WMRH", 1, w.MEASUREMENT, 0, 1, 0, 0.0) + bytes(128))
    with pytest.raises(HardwareLinkLost) as e:
        r.link.connect(0.0)
    assert str(e.value) == (f"hardware at udp://127.0.0.1:{r.port} speaks protocol version 1; this wmr-cosim speaks "
                            f"version 2: update the robot side to docs/hil.md (protocol 2) or use wmr-cosim < 0.3")
    assert r.link.counts["bad_version"] == 1


def test_a_v3_datagram_is_no_v1_robot(robot):
    r = robot(connect=False, link_timeout=0.01, connect_timeout=0.02, reply_timeout=0.005)
    r.send(b"WMRH\x03\x02" + bytes(154))
    with pytest.raises(HardwareLinkLost, match="^no reply from"):
        r.link.connect(0.0)


# -- warnings: the first ten, then one summary per warn_every -----------------------------------
def test_warnings_after_the_tenth_are_summarised_per_warn_every(robot):
    r = robot(connect=False, warn_every=1.0)
    link = r.link
    for k in range(10):
        link._warn(0.1 * k, f"w{k}")
    taken = link.take_messages()
    assert {level for level, _ in taken} == {"warning"}
    texts = [t for _, t in taken]
    assert texts == [f"w{k}" for k in range(9)] + ["w9 (further warnings are summarised)"]
    link._warn(1.0, "a")                 # the first summary at once
    link._warn(1.5, "b")                 # within warn_every: only counted
    link._warn(None, "c")                # a warning without time is never a summary
    link._warn(2.0, "d")                 # warn_every later: the next summary
    taken = link.take_messages()
    assert [level for level, _ in taken] == ["warning", "warning"]
    texts = [t for _, t in taken]
    assert texts == [f"1 more link warnings up to t = 1 s; last: a; counts: {link.summary()}",
                     f"3 more link warnings up to t = 2 s; last: d; counts: {link.summary()}"]
    assert link._suppressed == 0


def test_a_drained_socket_with_an_icmp_error_goes_on(robot, monkeypatch):
    r = robot(lockstep=False, link_timeout=5.0)
    link = r.link
    results = iter([False, ((w.pack_measurement(link.session, 2, 1, 0.0, meas(2.0))), ("127.0.0.1", r.port)), None])
    monkeypatch.setattr(link, "_recv", lambda: next(results))
    link.seq = 1
    assert link._drain() is True and link.measurement == tuple(meas(2.0))


def test_recv_says_none_for_nothing_and_false_for_an_error(robot, monkeypatch):
    r = robot()
    assert r.link._recv() is None

    class Sock:
        def __init__(self, exc):
            self.exc = exc

        def recvfrom(self, n):
            raise self.exc

    real = r.link.sock
    try:
        r.link.sock = Sock(ConnectionRefusedError())
        assert r.link._recv() is False
        r.link.sock = Sock(InterruptedError())
        assert r.link._recv() is None
    finally:
        r.link.sock = real


def test_a_send_error_is_left_to_the_timeouts(robot):
    r = robot()

    class Sock:
        def sendto(self, data, peer):
            raise ConnectionRefusedError()

    real = r.link.sock
    try:
        r.link.sock = Sock()
        r.link._send(b"x")   # no exception
    finally:
        r.link.sock = real


# -- what a lost link says it saw -----------------------------------------------------------------
def test_a_foreign_sender_is_no_sign_of_the_robot_at_start_up(robot):
    r = robot(connect=False, link_timeout=0.01, connect_timeout=0.04, reply_timeout=0.005)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    try:
        other.sendto(w.pack(w.WELCOME, r.link.session, 0, 0.0, WELCOME, flags=w.FLAG_LOCKSTEP),
                     ("127.0.0.1", r.link.local_port))
        with pytest.raises(HardwareLinkLost, match=r"within connect_timeout = 0\.04 s at start-up \(no WELCOME to the "
                                                   r"HELLO; datagrams came but were dropped: foreign 1\); is the"):
            r.link.connect(0.0)
    finally:
        other.close()
    assert r.link.counts["foreign"] == 1


def test_the_drops_named_are_those_since_the_last_valid_measurement(robot):
    r = robot(retries=0, reply_timeout=0.002, link_timeout=0.02)
    link = r.link
    r.measurement(1, 0)                        # dropped before a valid one: not named
    r.measurement(2, 1)
    link.step(0.0, H, (0.0,) * 4)
    time.sleep(0.03)
    r.measurement(9, 1, session=link.session ^ 1)
    r.measurement(2, 2)                        # not newer than seq 2
    with pytest.raises(HardwareLinkLost) as e:
        link.step(H, H, (0.0,) * 4)
    assert "; datagrams came but were dropped: out_of_order 1, other_session 1; the hardware answers older commands" \
        in str(e.value)
    assert link.counts["out_of_order"] == 2


def test_drops_of_other_kinds_do_not_say_the_robot_answers_older_commands(robot):
    r = robot(retries=0, reply_timeout=0.002, link_timeout=0.02)
    time.sleep(0.03)
    r.measurement(9, 1, session=r.link.session ^ 1)
    with pytest.raises(HardwareLinkLost) as e:
        r.link.step(0.0, H, (0.0,) * 4)
    assert str(e.value).endswith(" s (link_timeout 0.02 s); datagrams came but were dropped: other_session 1; zero "
                                 "torque commanded; check the hardware and the network")


def test_the_zero_torque_of_a_keyed_link_is_tagged(robot):
    key = b"0123456789abcdef"
    r = robot(key=key, retries=0, reply_timeout=0.002, link_timeout=0.02)
    time.sleep(0.03)
    with pytest.raises(HardwareLinkLost):
        r.link.step(0.0, H, (5.0, 5.0, 0.0, 0.0))
    sent = r.received()              # parsed with the key: a datagram without the tag would not be a Message
    assert len(sent) == 4 and all(isinstance(m, w.Message) and m.flags & w.FLAG_AUTH for m in sent)
    assert [m.values[1:] for m in sent[1:]] == [(0.0,) * 4] * 3


def test_a_step_refusal_names_the_robots_period(robot):
    r = robot(connect=False, lockstep=False)
    r.welcome(lockstep=False, values=(2e-3,) + WELCOME[1:])
    r.measurement(1, 0)
    r.link.connect(0.0)
    r.measurement(2, 1, code=w.REFUSED_STEP)
    with pytest.raises(HardwareLinkLost) as e:
        r.link.step(0.0, H, (0.0,) * 4)
        time.sleep(0.005)
        r.link.step(H, H, (0.0,) * 4)
    assert "(seq 1): the step: it runs in real time with a period of 0.002 s; set the system's step to that" \
        in str(e.value)


# -- counters add up over steps -------------------------------------------------------------------
def test_stale_and_lost_steps_add_up_and_warnings_are_summarised(robot):
    r = robot(retries=0, reply_timeout=0.001, warn_every=0.005)
    link = r.link
    for k in range(12):
        link.step(k * H, H, (0.0,) * 4)
    assert link.counts["stale"] == 12 and link.counts["lost"] == 12
    taken = link.take_messages()
    assert len(taken) == 11     # ten warnings, then the first summary (at t = 10 ms); t = 11 ms is within warn_every
    assert taken[10][1].startswith("1 more link warnings up to t = 0.01 s; last: no reply from hardware")


def test_realtime_gaps_add_up_and_a_fresh_measurement_is_not_waited_for(robot):
    r = robot(lockstep=False, realtime_wait=5.0)
    link = r.link
    r.measurement(3, 1)
    assert link.step(0.0, H, (0.0,) * 4) == tuple(meas(3.0))   # queued: taken without waiting realtime_wait
    r.measurement(6, 2)
    time.sleep(0.002)
    link.step(H, H, (0.0,) * 4)
    assert link.counts["lost"] == 1 + 2 and link.counts["stale"] == 0
    assert link._drain() is False and 0.0 < link.rtt_last < 60.0


def test_an_acknowledgement_going_backwards_is_a_stall(robot):
    r = robot(lockstep=False, link_timeout=0.05)
    link = r.link
    r.measurement(2, 5)
    link.step(0.0, H, (0.0,) * 4)
    with pytest.raises(HardwareLinkLost, match=r"stalled at t = .* for (0\.0[5-9]\d*|0\.[1-9]\d*|[1-9][\d.]*) s \(last "
                                               r"ack 3, "):
        for k in range(1, 2000):
            r.measurement(2 + k, 3)     # fresh measurements, each acknowledging an older command
            time.sleep(0.002)
            link.step(k * H, H, (0.0,) * 4)
    since = float(str(link.lost_reason).split("command for ")[1].split(" s")[0])
    assert 0.05 <= since < 60.0


# -- the last survivors of the hil part -----------------------------------------------------------
def test_a_key_file_is_read_and_a_short_one_named(tmp_path):
    good, short = tmp_path / "good.key", tmp_path / "short.key"
    good.write_bytes(b"0123456789abcdef0123\n")
    short.write_bytes(b"0123")
    link = hil_udp.HilLink(HilParams(key_file=str(good)), INIT)
    assert link.key == b"0123456789abcdef0123"
    link.close()
    with pytest.raises(ValueError, match=rf"^HilParams.key_file: the key in {short} has 4 bytes; give at least 16"):
        hil_udp.HilLink(HilParams(key_file=str(short)), INIT)


def test_a_keyed_session_is_tagged_from_hello_to_stop(robot):
    key = b"0123456789abcdef"
    r = robot(key=key, connect=False)
    r.welcome()
    r.measurement(1, 0)
    r.link.connect(0.0)
    r.link.close(0.5)
    sent = r.received()
    assert [m.kind for m in sent] == [w.HELLO, w.QUERY, w.STOP] and all(m.flags & w.FLAG_AUTH for m in sent)


def test_the_connect_line_gives_a_sane_duration(robot):
    r = robot(connect=False)
    r.welcome()
    r.measurement(1, 0)
    r.link.connect(0.0)
    (_, text), = r.link.take_messages()
    ms = float(text.split(") in ")[1].split(" ms")[0])
    assert 0.0 <= ms < 60000.0


def test_a_dropped_link_object_closes_its_socket():
    import gc

    link = hil_udp.HilLink(HilParams(), INIT)
    sock = link.sock
    del link
    gc.collect()
    assert sock.fileno() == -1


def test_a_realtime_wait_skips_an_icmp_error_and_takes_the_newest(robot, monkeypatch):
    r = robot(lockstep=False, realtime_wait=5.0)
    link = r.link
    peer = ("127.0.0.1", r.port)
    feed = iter([None, False, (w.pack_measurement(link.session, 2, 1, 0.1, meas(2.0)), peer),
                 (w.pack_measurement(link.session, 3, 1, 0.2, meas(3.0)), peer), None])
    monkeypatch.setattr(link, "_recv", lambda: next(feed))
    assert link.step(0.0, H, (0.0,) * 4) == tuple(meas(3.0)) and link.counts["stale"] == 0


def test_every_dropped_datagram_is_counted(robot):
    r = robot()
    link = r.link
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    try:
        for _ in range(2):
            other.sendto(w.pack_measurement(link.session, 9, 1, 0.0, meas(9.0)), ("127.0.0.1", link.local_port))
            r.welcome()
            r.send(b"WMRH\x02\x09" + bytes(26))
            r.send(b"WMRH\x03\x02" + bytes(154))
        r.measurement(10, 1)
        link.step(0.0, H, (0.0,) * 4)
    finally:
        other.close()
    c = link.counts
    assert (c["foreign"], c["out_of_order"], c["malformed"], c["bad_version"]) == (2, 2, 2, 2)
