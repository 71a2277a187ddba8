"""The ROS 2 transport (wmr_cosim.components.hil_ros2): what it derives, that rclpy stays optional,
and the link against the emulator node in another process over DDS on loopback (no mocks)."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import pytest

from wmr_cosim.components import hil, hil_ros2 as r2
from wmr_cosim.components.plant import PLANT_OUTPUTS, WmrParams, WmrPlant
from tests.hil.conftest import ROOT

INIT = tuple(WmrPlant().outputs())


# -- without ROS: the derivation, the profile, the lazy import ----------------------------------

def _messages(plant: WmrPlant, stamp: int, effort: bool = True):
    """The JointState and Odometry the emulator publishes for ``plant``, as the link takes them."""
    o = plant.outputs()
    d = plant.params.d
    wheels = r2.Wheels(stamp, o.theta_r, o.theta_l, o.dtheta_r, o.dtheta_l,
                       (o.tau_meas_r, o.tau_meas_l) if effort else None)
    q = r2.quaternion_of(o.phi)
    return wheels, r2.Pose(stamp, o.x - d * math.cos(o.phi), o.y - d * math.sin(o.phi), r2.yaw_of(*q))


def test_derived_outputs_follow_the_stated_method():
    """Measured outputs come back to rounding; v, omega, dx, dy, dphi by the plant's kinematics;
    ddtheta the backward difference of the velocities over the stamps; tau_meas = effort + tau_d
    (to the bit: tau + (effort - (tau - tau_d)))
    (the disturbance injected through the motors) or, without effort, the commanded torques."""
    p = hil.HilParams(transport="ros2")
    plant = WmrPlant(WmrParams(x0=1.0, y0=0.0, phi0=1.5408))
    h = 1e-3
    previous, phi = None, None
    for k in range(400):
        before = plant.outputs()
        tau = (12.0, -4.0 + 0.01 * k, 1.5, -0.5)
        plant.step(k * h, h, tau[0] - tau[2], tau[1] - tau[3], 0.0, 0.0)
        wheels, pose = _messages(plant, (k + 1) * 1_000_000)
        out = dict(zip(PLANT_OUTPUTS, r2.derive_outputs(p, wheels, pose, phi, previous, tau)))
        ref = plant.outputs()._asdict()
        for name in ("x", "y", "phi", "dx", "dy", "dphi", "v", "omega"):
            assert out[name] == pytest.approx(ref[name], abs=1e-12), name
        for name in ("theta_r", "theta_l", "dtheta_r", "dtheta_l"):
            assert out[name] == ref[name], name
        if previous is not None:
            assert out["ddtheta_r"] == pytest.approx((ref["dtheta_r"] - before.dtheta_r) / h, rel=1e-9)
            assert out["ddtheta_l"] == pytest.approx((ref["dtheta_l"] - before.dtheta_l) / h, rel=1e-9)
        else:
            assert out["ddtheta_r"] == out["ddtheta_l"] == 0.0
        # effort = tau - tau_d as applied: tau + (effort - (tau - tau_d)) is tau to the bit
        assert (out["tau_meas_r"], out["tau_meas_l"]) == tau[:2]
        exact = r2.sim_state_values(r2.SIM_STATE_OUTPUTS, tuple(ref[n] for n in r2.SIM_STATE_OUTPUTS))
        with_sim = dict(zip(PLANT_OUTPUTS, r2.derive_outputs(p, wheels, pose, phi, previous, tau, exact)))
        assert with_sim == {**ref, "tau_meas_r": tau[0], "tau_meas_l": tau[1]}   # every output to the bit
        previous, phi = wheels, out["phi"]
    bare = dict(zip(PLANT_OUTPUTS, r2.derive_outputs(p, wheels._replace(effort=None), pose, phi, None, tau)))
    assert (bare["tau_meas_r"], bare["tau_meas_l"]) == (tau[0], tau[1])


def test_a_sim_state_names_outputs_with_finite_values():
    assert r2.sim_state_values(("phi", "x"), (1.5, 2.0)) == {PLANT_OUTPUTS.index("phi"): 1.5,
                                                             PLANT_OUTPUTS.index("x"): 2.0}
    assert r2.sim_state_values(("phi", "heading"), (1.5, 2.0)) is None   # not an output
    assert r2.sim_state_values(("phi",), (math.nan,)) is None
    assert r2.sim_state_values(("phi", "x"), (1.5,)) is None             # a value missing


def test_the_heading_is_unwrapped_as_the_plants():
    phi = 0.0
    for k in range(1, 2001):   # three turns in 2000 steps
        true = 3 * 2 * math.pi * k / 2000
        phi = r2.unwrap(phi, r2.yaw_of(*r2.quaternion_of(true)))
        assert phi == pytest.approx(true, abs=1e-12)


def test_the_shipped_profile_is_the_one_the_code_writes():
    assert (ROOT / "examples" / "ros2" / "fastdds_loopback.xml").read_text() == r2.LOOPBACK_PROFILE
    text = r2.LOOPBACK_PROFILE
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in text
    assert "Multicast" not in text and "239." not in text


def test_nothing_imports_rclpy_until_a_ros2_link_is_made():
    code = ("import sys; import wmr_cosim.components.hil, wmr_cosim.fmus.remote_plant_fmu, wmr_cosim.cli, "
            "wmr_cosim.hil.emulator_ros2; print('rclpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out.stderr


def test_without_rclpy_a_ros2_link_fails_with_one_line_saying_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "rclpy", None)   # import rclpy -> ImportError
    with pytest.raises(ValueError) as e:
        hil.open_link(hil.HilParams(transport="ros2"), INIT)
    text = str(e.value)
    assert "\n" not in text
    assert isinstance(e.value, hil.RequirementMissing)
    assert text.startswith("transport = 'ros2' needs ROS 2's rclpy, not installed in this Python")
    assert "pip install 'wmr-cosim[ros2]'" in text


def test_without_rclpy_the_fmu_refuses_its_first_step_with_that_line(hil_fmus, tmp_path):
    """In the master's loop: the RemotePlant FMU with transport = "ros2" in a Python without
    rclpy (hidden here) stops the run before its first step, with the line saying what to install."""
    from tests.hil.conftest import system_file

    path = system_file(tmp_path, hil_fmus, "iafc_circle_hil.toml", out="none.csv", stop=0.01,
                       plant={"transport": "ros2"})
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "from wmr_cosim.master.system import load_system\n"
            f"load_system({str(path)!r}).run(progress=False)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode != 0
    print(out.stderr.splitlines()[-1])
    assert "(RemotePlant FMU (instance 'plant'): cannot step: transport = 'ros2' needs ROS 2's rclpy, not " \
           "installed in this Python" in out.stderr
    assert "pip install 'wmr-cosim[ros2]'" in out.stderr
    assert "bad parameter" not in out.stderr and "nan" not in out.stderr   # refused, not a NaN output


@pytest.mark.parametrize("kw,words", [(dict(transport="ros"), "transport"), (dict(ros_qos="fast"), "ros_qos"),
                                      (dict(ros_pose_type="tf"), "ros_pose_type"),
                                      (dict(ros_joints="only_one"), "ros_joints"),
                                      (dict(ros_domain_id=300), "ros_domain_id")])
def test_ros2_parameters_are_checked(kw, words):
    with pytest.raises(ValueError, match=words):
        hil.HilParams(**kw)


def test_without_rclpy_the_ros2_emulator_says_what_to_install(monkeypatch, capsys):
    from wmr_cosim.cli import main

    monkeypatch.setitem(sys.modules, "rclpy", None)
    before = os.sched_getscheduler(0)
    assert main(["emulate-hardware", "--transport", "ros2", "--duration", "0"]) != 0
    assert os.sched_getscheduler(0) == before   # its SCHED_FIFO given back (it leaked into later tests)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith(
        "emulate-hardware --transport ros2 needs ROS 2's rclpy, not installed in this Python "
        f"({sys.executable}): pip install 'wmr-cosim[ros2]' (ROS 2 Jazzy's ros-jazzy-* wheels)"), err


def test_the_udp_emulator_still_needs_its_port(capsys):
    from wmr_cosim.cli import main

    assert main(["emulate-hardware", "--duration", "0"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith("emulate-hardware: give --port P (0: any free port) for --transport udp")


def test_topic_names():
    assert r2.topic_name("", "joint_states") == "/joint_states"
    assert r2.topic_name("/robot1/", "effort_controller/commands") == "/robot1/effort_controller/commands"
    assert r2.topic_name("robot1", "/odom") == "/odom"


def test_sockets_outside_loopback_are_named():
    assert r2.off_loopback([("127.0.0.1", 7400, "udp"), ("127.0.0.53", 53, "udp"), ("::1", 1, "udp6")]) == []
    assert r2.off_loopback([("0.0.0.0", 7400, "udp"), ("192.0.2.2", 9, "udp")]) == ["0.0.0.0:7400",
                                                                                      "192.0.2.2:9"]
    assert r2._proc_ip("0100007F") == "127.0.0.1"


# -- with ROS 2: the link against the emulator node ---------------------------------------------

rclpy = pytest.importorskip("rclpy", reason="needs ROS 2's rclpy: pip install 'wmr-cosim[ros2]'")

from tests.hil.ros2_fixtures import DOMAIN, check_loopback, new_namespace, ros_robot  # noqa: E402,F401


def _link(robot, **kw) -> hil.HardwareLink:
    link = hil.open_link(hil.HilParams(**robot.params(**kw)), INIT)
    addrs = check_loopback(os.getpid())   # before anything is published
    assert addrs
    return link


def test_lockstep_steps_the_robot_once_per_command(ros_robot):
    robot = ros_robot("--lockstep")
    link = _link(robot, mode="lockstep")
    try:
        link.connect(0.0)
        ref = WmrPlant()
        worst = 0.0
        for k in range(500):
            tau = (8.0, 6.0, 1.0, 0.5)
            out = link.step(k * 1e-3, 1e-3, tau)
            ref.step(k * 1e-3, 1e-3, *tau)
            measured = [i for i, n in enumerate(PLANT_OUTPUTS) if not n.startswith("ddtheta")]
            worst = max(worst, max(abs(out[i] - ref.outputs()[i]) for i in measured))
        assert worst < 1e-12
        assert link.counts["replies"] == 501 and link.counts["stale"] == 0 and link.counts["lost"] == 0
        assert link.hw_time == pytest.approx(0.5, abs=1e-9)
        print(f"ROS 2 lockstep, 500 steps: {link.summary()}")
    finally:
        link.close()
    assert "commands 503," in robot.stop()   # 500 commands and the three zero-torque commands at close


def _wakeups(pid, prefix: str) -> int:
    """Voluntary context switches of the threads of ``pid`` whose name starts with ``prefix``
    (a DDS receive thread switches once per wait for data)."""
    n = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/comm") as f:
                if not f.read().startswith(prefix):
                    continue
            with open(f"/proc/{pid}/task/{tid}/status") as f:
                n += next(int(line.split()[1]) for line in f if line.startswith("voluntary_ctxt_switches"))
        except (OSError, StopIteration):
            pass
    return n


def test_the_data_goes_through_shared_memory(ros_robot):
    """wmr-cosim's profile lists no default unicast locator, so Fast DDS delivers the data between
    the two processes through shared memory: the host's shared-memory receive threads wake about
    once per step, its UDP ones hardly (with UDP as the default locator it was the other way
    round, and three times slower: docs/hil.md); still nothing is bound beyond loopback."""
    robot = ros_robot("--lockstep")
    link = _link(robot, mode="lockstep")
    steps = 300
    try:
        link.connect(0.0)
        shm, udp = _wakeups("self", "dds.shm."), _wakeups("self", "dds.udp.")
        for k in range(steps):
            link.step(k * 1e-3, 1e-3, (1.0, 1.0, 0.0, 0.0))
        shm, udp = _wakeups("self", "dds.shm.") - shm, _wakeups("self", "dds.udp.") - udp
        print(f"{steps} steps: shared-memory receive threads woke {shm} times, UDP ones {udp}")
        assert shm >= steps // 2 and udp < steps // 10
        check_loopback(os.getpid())
    finally:
        link.close()


@pytest.mark.parametrize("published", [True, False])
def test_the_sim_state_is_used_when_the_robot_publishes_it(ros_robot, published):
    """A simulator with the sim state: exact ddtheta (the plant's, not a backward difference); a
    robot without it (as every real one): the standard messages, derived ddtheta, same steps."""
    robot = ros_robot("--lockstep", *(() if published else ("--ros-sim-state-topic", "")))
    link = _link(robot, mode="lockstep")
    ref = WmrPlant()
    try:
        link.connect(0.0)
        assert link.sim_in_use is published
        for k in range(50):
            tau = (8.0, 6.0 - 0.1 * k, 1.0, 0.5)
            out = link.step(k * 1e-3, 1e-3, tau)
            ref.step(k * 1e-3, 1e-3, tau[0] - tau[2], tau[1] - tau[3])
        want = ref.outputs()
        i = PLANT_OUTPUTS.index("ddtheta_r")
        if published:
            assert out[i] == want.ddtheta_r and out[PLANT_OUTPUTS.index("phi")] == want.phi
        else:
            assert out[i] != want.ddtheta_r and out[i] == pytest.approx(want.ddtheta_r, rel=0.05, abs=0.5)
        assert link.counts["replies"] == 51 and link.counts["stale"] == 0
    finally:
        link.close()


def _session(robot, steps: int) -> tuple[tuple, list]:
    """One host's lockstep run against ``robot``: its outputs at connect and after each step."""
    link = _link(robot, mode="lockstep")
    try:
        link.connect(0.0)
        first = link.measurement
        outs = [link.step(k * 1e-3, 1e-3, (8.0, 6.0 - 0.01 * k, 1.0, 0.5)) for k in range(steps)]
    finally:
        link.close()
    return first, outs


def test_a_second_host_starts_from_the_initial_state_and_the_summary_counts_both(ros_robot, tmp_path):
    """As the UDP emulator's sessions: the host of the first run leaves (its command publisher
    is gone), the emulator resets the plant; the second run's outputs equal the first's bit for
    bit. --summary FILE.json has the counters."""
    js = tmp_path / "emu.json"
    robot = ros_robot("--lockstep", "--summary", str(js))
    first = _session(robot, 200)
    time.sleep(0.5)   # the emulator sees the departure within IDLE_REPUBLISH (0.1 s) on loopback
    second = _session(robot, 200)
    assert second == first
    assert first[0][PLANT_OUTPUTS.index("x")] == WmrPlant().outputs().x
    last = robot.stop().strip().splitlines()[-1]
    assert "sessions 2" in last and "lockstep turnaround p50" in last
    s = json.loads(js.read_text())
    assert s["format"] == "wmr-cosim-emulator-summary" and s["transport"] == "ros2" and s["mode"] == "lockstep"
    assert s["stopped_by"] == "SIGTERM" and s["address"] == f"ros2://{robot.domain}/{robot.namespace.strip('/')}"
    c = s["counters"]
    assert c["sessions"] == 2 and c["commands"] == 2 * (200 + 3) and c["steps"] == c["commands"]   # + 3 zero torques
    assert s["turnaround"]["n"] == c["steps"] and 0.0 < s["turnaround"]["p50"] <= s["turnaround"]["max"]
    assert s["command_age"]["n"] == c["commands"]


def test_a_silent_topic_at_start_fails_after_link_timeout_naming_what_is_missing():
    link = hil.open_link(hil.HilParams(transport="ros2", ros_domain_id=DOMAIN, ros_namespace=new_namespace(),
                                       link_timeout=0.3, connect_timeout=1.5), INIT)
    t0 = time.perf_counter()
    with pytest.raises(hil.HardwareLinkLost) as e:
        link.connect(0.0)
    waited = time.perf_counter() - t0
    link.close()
    text = str(e.value)
    assert "\n" not in text and text.startswith("no reply from robot at ros2://")
    assert "no subscriber of /wmr_test_" in text and "no JointState on /wmr_test_" in text
    assert f"--ros-domain-id {DOMAIN}" in text
    assert waited >= 1.5


def test_joint_names_that_do_not_match_fail_with_one_line(ros_robot):
    robot = ros_robot("--lockstep", "--ros-joints", "wheel_right,wheel_left")
    link = _link(robot)
    with pytest.raises(hil.HardwareLinkLost) as e:
        link.connect(0.0)
    link.close()
    text = str(e.value)
    assert "\n" not in text
    assert "names the joints ['wheel_right', 'wheel_left'], not 'right_wheel_joint' and 'left_wheel_joint'" in text
    assert 'ros_joints = "wheel_right,wheel_left"' in text


def test_a_pose_of_the_wrong_type_is_named(ros_robot):
    robot = ros_robot("--lockstep", "--ros-pose-type", "pose_stamped")
    link = _link(robot, connect_timeout=2.0)   # expects nav_msgs/Odometry
    with pytest.raises(hil.HardwareLinkLost) as e:
        link.connect(0.0)
    link.close()
    text = str(e.value)
    assert "\n" not in text
    assert f"{robot.namespace}/odom carries geometry_msgs/msg/PoseStamped, not nav_msgs/msg/Odometry" in text


def test_pose_stamped_works_as_odometry_does(ros_robot):
    robot = ros_robot("--lockstep", "--ros-pose-type", "pose_stamped", "--no-effort")
    link = _link(robot, ros_pose_type="pose_stamped")
    try:
        link.connect(0.0)
        for k in range(50):
            out = dict(zip(PLANT_OUTPUTS, link.step(k * 1e-3, 1e-3, (5.0, 5.0, 1.0, 1.0))))
        ref = WmrPlant()
        for k in range(50):
            ref.step(k * 1e-3, 1e-3, 4.0, 4.0, 0.0, 0.0)   # the robot drove tau - tau_d
        assert out["x"] == pytest.approx(ref.outputs().x, abs=1e-12)
        assert out["tau_meas_r"] == 5.0   # no effort published: the commanded motor torque
    finally:
        link.close()


def test_the_robot_killed_mid_run_stops_the_link_naming_the_topic_and_time(ros_robot):
    from std_msgs.msg import Float64MultiArray

    robot = ros_robot("--lockstep")
    link = _link(robot, link_timeout=1.0)   # not so short that a loaded machine's pause trips it
    # a listener on the robot's command topic sees the zero torque the link publishes on loss
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node("listener", context=ctx)
    heard: list = []
    sub = node.create_subscription(Float64MultiArray, f"{robot.namespace}/effort_controller/commands",
                                   lambda m: heard.append(list(m.data)), r2.qos_profiles("reliable", True)[0])
    waiter = r2.Waiter(ctx, [sub])
    try:
        link.connect(0.0)
        k = 0
        with pytest.raises(hil.HardwareLinkLost) as e:
            while True:
                if k == 100:
                    robot.proc.kill()
                    robot.proc.wait(10)
                link.step(k * 1e-3, 1e-3, (7.0, 7.0, 0.0, 0.0))
                k += 1
        deadline = time.monotonic() + 5
        while [0.0, 0.0] not in heard and time.monotonic() < deadline:
            waiter.wait(0.05)
            waiter.take()
    finally:
        link.close()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    text = str(e.value)
    assert "\n" not in text
    assert text.startswith(f"link to robot at ros2://{DOMAIN}{robot.namespace} lost at t = 0.1 s")
    assert f"no new JointState on {robot.namespace}/joint_states" in text
    assert f"zero torque commanded on {robot.namespace}/effort_controller/commands" in text
    assert [7.0, 7.0] in heard and heard[-1] == [0.0, 0.0]


@pytest.mark.parametrize("apart", ["domain", "namespace"])
def test_two_robots_in_separate_domains_or_namespaces_at_once(ros_robot, apart):
    ns = new_namespace()   # by domain: the same names in both, only the domain separates them
    a = ros_robot("--lockstep", "--set", "x0=1.0", namespace=ns, domain=DOMAIN)
    if apart == "domain":
        b = ros_robot("--lockstep", "--set", "x0=5.0", namespace=ns, domain=DOMAIN % 100 + 1)
    else:
        b = ros_robot("--lockstep", "--set", "x0=5.0", namespace=new_namespace(), domain=DOMAIN)
    links = [_link(a), _link(b)]
    try:
        for link in links:
            link.connect(0.0)
        for k in range(100):
            outs = [link.step(k * 1e-3, 1e-3, (3.0, 3.0, 0.0, 0.0)) for link in links]
        assert outs[0][0] == pytest.approx(1.0, abs=0.01) and outs[1][0] == pytest.approx(5.0, abs=0.01)
        assert all(link.counts["replies"] == 101 for link in links)
    finally:
        for link in links:
            link.close()


@pytest.mark.parametrize("qos", ["sensor_data", "reliable"])
def test_realtime_takes_the_newest_state_at_1khz(ros_robot, qos):
    robot = ros_robot()   # real time, period 1 ms
    link = _link(robot, mode="realtime", realtime_wait=3e-4, ros_qos=qos, link_timeout=2.0)
    try:
        link.connect(0.0)
        start = time.perf_counter()
        k = 0
        while k < 1000:
            link.step(k * 1e-3, 1e-3, (4.0, 4.0, 0.0, 0.0))
            k += 1
            while time.perf_counter() < start + k * 1e-3:   # paced at 1 kHz
                pass
        c = link.counts
        print(f"ROS 2 real time, 1000 steps at 1 kHz: {link.summary()}")
        assert c["replies"] > 100 and c["replies"] + c["stale"] >= 1000
        assert link.measurement[PLANT_OUTPUTS.index("dtheta_r")] > 0.0   # it drove forward
        assert abs(time.time() - link.hw_time) < 1.0   # stamps of the robot's (system) clock
    finally:
        link.close()


@pytest.mark.parametrize("seed", range(5))
def test_the_cdr_codec_agrees_with_rclpys_serialisation(seed):
    """The link reads and the emulator writes JointState, Odometry and PoseStamped as bytes
    (hil_ros2.read_*/write_*): the same as rclpy's own (de)serialisation, for names and
    sequences of every length (alignment after strings and empty sequences)."""
    import random

    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    rng = random.Random(seed)
    word = lambda: "".join(rng.choice("abcxyz_") for _ in range(rng.randint(0, 9)))  # noqa: E731
    js = JointState()
    js.header.stamp.sec, js.header.stamp.nanosec, js.header.frame_id = rng.randint(0, 2**31 - 1), rng.randint(0, 10**9 - 1), word()
    js.name = [word() for _ in range(rng.randint(0, 4))]
    js.position, js.velocity, js.effort = ([rng.uniform(-9, 9) for _ in range(rng.randint(0, 4))] for _ in range(3))
    stamp = js.header.stamp.sec * 10**9 + js.header.stamp.nanosec
    assert r2.read_joint_state(serialize_message(js)) == (stamp, list(js.name), tuple(js.position),
                                                          tuple(js.velocity), tuple(js.effort))
    back = deserialize_message(r2.write_joint_state(stamp, js.name, js.position, js.velocity, js.effort), JointState)
    assert (list(back.name), list(back.position), list(back.effort)) == (list(js.name), list(js.position), list(js.effort))
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (js.header.stamp.sec, js.header.stamp.nanosec)
    pose7 = tuple(rng.uniform(-5, 5) for _ in range(7))
    for msg, odometry in ((Odometry(), True), (PoseStamped(), False)):
        msg.header.frame_id = word()
        p = msg.pose.pose if odometry else msg.pose
        if odometry:
            msg.child_frame_id = word()
        p.position.x, p.position.y, p.position.z = pose7[:3]
        p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = pose7[3:]
        assert r2.read_pose(serialize_message(msg), odometry) == (0, *pose7)
        data = r2.write_pose(stamp, msg.header.frame_id, pose7, child=msg.child_frame_id if odometry else None,
                             twist6=(1.0, 2.0, 3.0, 4.0, 5.0, 6.0) if odometry else None)
        back = deserialize_message(data, type(msg))
        q = back.pose.pose if odometry else back.pose
        assert (q.position.x, q.position.y, q.orientation.z, q.orientation.w) == (pose7[0], pose7[1], pose7[5], pose7[6])
        if odometry:
            assert back.child_frame_id == msg.child_frame_id and back.twist.twist.angular.z == 6.0
    _check_float64_array(rng, word)


def _check_float64_array(rng, word) -> None:
    """The commands (Float64MultiArray), written by the link and read by the emulator."""
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    values = [rng.uniform(-9, 9) for _ in range(rng.randint(0, 4))]
    back = deserialize_message(r2.write_float64_array(values), Float64MultiArray)
    assert list(back.data) == values and list(back.layout.dim) == []
    msg = Float64MultiArray(data=values)
    msg.layout.dim = [MultiArrayDimension(label=word(), size=rng.randint(0, 9), stride=2)
                      for _ in range(rng.randint(0, 2))]
    msg.layout.data_offset = rng.randint(0, 5)
    assert r2.read_float64_array(serialize_message(msg)) == tuple(values)


def test_a_state_older_than_ros_max_age_counts_stale(tmp_path):
    """A robot whose states come on time but stamped 50 ms in the past (its clock behind, or
    the messages queued): every step has a new JointState, and every step counts stale."""
    from std_msgs.msg import Float64MultiArray

    from tests.hil.ros2_fixtures import new_namespace as fresh

    ns = fresh()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node("old_robot", context=ctx)
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    _, state_qos = r2.qos_profiles("reliable", True)
    pub_js = node.create_publisher(JointState, f"{ns}/joint_states", state_qos)
    pub_pose = node.create_publisher(Odometry, f"{ns}/odom", state_qos)
    node.create_subscription(Float64MultiArray, f"{ns}/effort_controller/commands", lambda m: None,
                             r2.qos_profiles("reliable", False)[0])
    link = hil.open_link(hil.HilParams(transport="ros2", ros_domain_id=DOMAIN, ros_namespace=ns, mode="realtime",
                                       realtime_wait=2e-3, ros_max_age=0.005), INIT)

    def publish():
        stamp = time.time_ns() - 50_000_000
        pub_js.publish(r2.write_joint_state(stamp, ["right_wheel_joint", "left_wheel_joint"], (0.0, 0.0),
                                            (0.0, 0.0), ()))
        pub_pose.publish(r2.write_pose(stamp, "odom", (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0), child="base_link"))

    try:
        deadline = time.monotonic() + 10
        while link.pub.get_subscription_count() == 0 or pub_js.get_subscription_count() == 0:
            assert time.monotonic() < deadline, "no discovery"
            time.sleep(0.01)
        publish()
        link.connect(0.0)
        for k in range(20):
            publish()
            link.step(k * 1e-3, 1e-3, (0.0, 0.0, 0.0, 0.0))
        assert link.counts["stale"] == 20 and link.counts["replies"] >= 15
    finally:
        link.close()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
