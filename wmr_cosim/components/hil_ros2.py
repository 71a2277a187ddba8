"""Hardware in the loop, host side, the ROS 2 transport (``transport = "ros2"``): the topics of a
ros2_control differential-drive robot.

:class:`Ros2Link` publishes the torque commands as ``std_msgs/Float64MultiArray`` on the
``commands`` topic of an ``effort_controllers/JointGroupEffortController`` (data in the order of
``ros_joints``: right, left) and builds the 16 ``PLANT_OUTPUTS`` from ``sensor_msgs/JointState``
(wheel positions, velocities and, if the robot senses it, efforts) and the pose
(``nav_msgs/Odometry`` or ``geometry_msgs/PoseStamped``). :func:`derive_outputs` is the one
place that says which outputs are measured and how the others are derived (docs/hil.md).

Lockstep: the robot steps once per command and publishes its state stamped with its simulation
clock; the step ends when a JointState and a pose stamped later than the last ones have come
(command-counted steps, stamped replies; docs/hil.md says why not ``/clock``). A simulator or
test rig may also publish, with the same stamp, the exact values of the outputs the standard
messages round or derive (``ros_sim_state_topic``): then lockstep equals the all-FMU run bit for
bit. Real time: one
command per step, the newest state is taken; one whose ``header.stamp`` is older than
``ros_max_age`` counts as stale.

rclpy is imported when a link is made, never at import time, so the FMUs and everything else
import without ROS. DDS stays on this machine unless ``ros_profile`` says otherwise: the
process's DDS environment is set by :func:`configure_dds` (wmr-cosim's Fast DDS profile: shared
memory and UDPv4 on 127.0.0.1, no multicast, localhost the only peer), and the link checks that
no socket its node opened is bound outside 127.0.0.0/8 before it publishes anything.
"""
from __future__ import annotations

import math
import os
import struct
import sys
import tempfile
import time
from typing import NamedTuple

from .hil_link import HardwareLink, HardwareLinkLost, HilParams, RequirementMissing
from .plant import PLANT_OUTPUTS

#: what to install for transport = "ros2" (the pip extra and its packages)
INSTALL_HINT = "pip install 'wmr-cosim[ros2]' (ROS 2 Jazzy's ros-jazzy-* wheels)"
RMW = "rmw_fastrtps_cpp"
#: Stopping: wait at most this long for the robot to acknowledge the zero-torque commands [s].
ZERO_ACK_WAIT = 0.2
#: Lockstep and the start-up wait: block in the wait set at most this long before checking [s].
_SPIN_SLICE = 0.002
#: Waiting for the robot's state, take messages from the subscriptions directly (no wait) for
#: this long before blocking in the wait set [s]. 0: always block (polling on a loaded 2-core
#: machine took the CPU from the robot's process and doubled the round trip).
REPLY_POLL = 0.0

#: wmr-cosim's Fast DDS profile (also shipped as examples/ros2/fastdds_loopback.xml; a test keeps
#: the two equal): the built-in transports off, only shared memory and UDPv4 on 127.0.0.1, unicast
#: discovery with 127.0.0.1 the only initial peer, no multicast locator. No default unicast
#: locator list: the transports' own locators are announced, so the data between two processes
#: on this machine goes through shared memory (a UDP-only list made it go through loopback UDP and
#: a receive thread: lockstep round trip p50 1.5-1.9 ms against 0.45-0.52 ms with shared memory,
#: measured in one session at load 11, docs/hil.md).
LOOPBACK_PROFILE = """\
<?xml version="1.0" encoding="UTF-8" ?>
<!-- wmr-cosim's Fast DDS profile: discovery and traffic confined to this machine.
     The built-in transports (UDPv4 on every interface, multicast discovery) are disabled; only
     shared memory and UDPv4 on 127.0.0.1 are declared; discovery is unicast to 127.0.0.1 only
     (no multicast locator, localhost the only initial peer); the data between two processes
     goes through shared memory. RemotePlant (transport = "ros2")
     and `wmr-cosim emulate-hardware` (transport ros2) load it unless ros_profile names another;
     docs/hil.md says how to widen it for a robot on the LAN. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>wmr_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>wmr_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="wmr_cosim_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>wmr_shm</transport_id>
          <transport_id>wmr_udp_loopback</transport_id>
        </userTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
"""

_written_profile: str | None = None


def loopback_profile_path() -> str:
    """A file holding :data:`LOOPBACK_PROFILE` (written once per process, in the temp folder)."""
    global _written_profile
    if _written_profile is None or not os.path.exists(_written_profile):
        fd, path = tempfile.mkstemp(prefix="wmr_cosim_fastdds_", suffix=".xml")
        with os.fdopen(fd, "w") as f:
            f.write(LOOPBACK_PROFILE)
        _written_profile = path
    return _written_profile


def configure_dds(profile: str = "") -> str:
    """Set this process's DDS environment before rclpy creates a participant: Fast DDS with
    ``profile`` (empty: the loopback-only profile); returns the profile's path.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is set to SYSTEM_DEFAULT (the profile decides): with
    LOCALHOST, rmw_fastrtps adds transports of its own, and a probe here showed its participant
    with UDP sockets bound to 0.0.0.0 and to the machine's interface address.
    ``ROS_STATIC_PEERS`` is removed for the same reason."""
    path = profile or loopback_profile_path()
    os.environ["RMW_IMPLEMENTATION"] = RMW
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = path
    os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = path
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
    for name in ("ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY"):
        os.environ.pop(name, None)
    return path


def import_rclpy(what: str):
    """rclpy, or :class:`RequirementMissing` with one line: ``what`` needs rclpy, and what to
    install."""
    try:
        import rclpy
    except ImportError:
        # short: the master keeps 300 characters of an FMU's message
        raise RequirementMissing(f"{what} needs ROS 2's rclpy, not installed in this Python "
                                 f"({sys.executable}): {INSTALL_HINT}") from None
    import warnings

    with warnings.catch_warnings():
        # rclpy's type support imports lark-parser 0.12, which imports the deprecated sre_parse
        # (a DeprecationWarning at the first node; an error where warnings are errors)
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            import lark  # noqa: F401
        except ImportError:
            pass
    return rclpy


def _thread_ids() -> set[int]:
    """The ids of this process's threads (Linux; empty elsewhere)."""
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:
        return set()


# -- sockets: the evidence that DDS stays on loopback -------------------------------------------

def socket_inodes(pid: int | str = "self") -> set[str]:
    """The inodes of the sockets process ``pid`` has open."""
    out = set()
    fd_dir = f"/proc/{pid}/fd"
    try:
        fds = os.listdir(fd_dir)
    except OSError:
        return out
    for fd in fds:
        try:
            target = os.readlink(f"{fd_dir}/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            out.add(target[8:-1])
    return out


def bound_addresses(inodes: set[str]) -> list[tuple[str, int, str]]:
    """(address, port, table) of every IPv4/IPv6 UDP or TCP socket among ``inodes``."""
    found = []
    for table in ("udp", "udp6", "tcp", "tcp6"):
        try:
            with open(f"/proc/net/{table}") as f:
                lines = f.read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            if len(parts) > 9 and parts[9] in inodes:
                ip, port = parts[1].split(":")
                found.append((_proc_ip(ip), int(port, 16), table))
    return found


def _proc_ip(hexip: str) -> str:
    if len(hexip) == 8:
        return ".".join(str(int(hexip[i:i + 2], 16)) for i in (6, 4, 2, 0))
    words = [hexip[i:i + 8] for i in range(0, 32, 8)]
    raw = b"".join(bytes.fromhex(w)[::-1] for w in words)
    import ipaddress

    return str(ipaddress.IPv6Address(raw))


def off_loopback(addresses) -> list[str]:
    """The ``address:port`` of those not bound within 127.0.0.0/8 (or ::1); 0.0.0.0 counts."""
    import ipaddress

    bad = []
    for addr, port, _ in addresses:
        ip = ipaddress.ip_address(addr)
        mapped = getattr(ip, "ipv4_mapped", None)
        if not (ip.is_loopback or (mapped is not None and mapped.is_loopback)):
            bad.append(f"{addr}:{port}")
    return bad


# -- messages --------------------------------------------------------------------------------

def qos_profiles(params_qos: str, lockstep: bool):
    """(commands, measurements) QoS: commands reliable, keep last 1 (forward_command_controller
    subscribes reliable, which a best-effort publisher would never match); measurements
    sensor-data (best effort, keep last 1) unless ``reliable`` or lockstep (keep last 10)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = ReliabilityPolicy.RELIABLE
    commands = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10 if lockstep else 1, reliability=reliable,
                          durability=DurabilityPolicy.VOLATILE)
    if lockstep or params_qos == "reliable":
        meas = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=reliable,
                          durability=DurabilityPolicy.VOLATILE)
    else:
        meas = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)
    return commands, meas


def topic_name(namespace: str, topic: str) -> str:
    """The absolute name of ``topic`` in ``namespace`` (a topic starting with / is absolute)."""
    if topic.startswith("/"):
        return topic
    ns = namespace.strip("/")
    return f"/{ns}/{topic}" if ns else f"/{topic}"


def yaw_of(x: float, y: float, z: float, w: float) -> float:
    """The heading (rotation about z) of a unit quaternion, in (-pi, pi]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_of(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# -- the three state messages in CDR, without rclpy's Python conversion -------------------------
# rclpy turns a taken message into Python objects field by field: 150 us of CPU for an Odometry
# (two 36-value covariances), 45 us for a JointState, per step. The link takes them serialized
# (``raw``) and reads only the fields it uses; the emulator publishes bytes it packed itself.
# Layout: XCDR1 as rmw_fastrtps writes it, a 4-byte encapsulation header (0x0001: little-endian
# CDR), then every primitive aligned to its size counted from after that header; a string is a
# uint32 length (with its NUL) and the bytes; a sequence a uint32 count and the elements.
# Tested against rclpy's own (de)serialisation (tests/hil/test_ros2_link.py).

_CDR_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_F64x7 = struct.Struct("<7d")


class CdrReader:
    """Read a little-endian XCDR1 buffer (see above); raises ValueError on a short or
    big-endian one."""

    __slots__ = ("b", "p")

    def __init__(self, data: bytes):
        if data[:2] != _CDR_LE[:2]:
            raise ValueError("not a little-endian CDR buffer")
        self.b = data
        self.p = 4

    def align(self, n: int) -> None:
        r = (self.p - 4) % n
        if r:
            self.p += n - r

    def u32(self) -> int:
        self.align(4)
        v = _U32.unpack_from(self.b, self.p)[0]
        self.p += 4
        return v

    def stamp(self) -> int:
        self.align(4)
        sec, nsec = _STAMP.unpack_from(self.b, self.p)
        self.p += 8
        return sec * 1_000_000_000 + nsec

    def string(self) -> str:
        n = self.u32()
        text = self.b[self.p:self.p + n - 1].decode("utf-8", "replace") if n else ""
        self.p += n
        return text

    def doubles(self, n: int) -> tuple[float, ...]:
        self.align(8)
        v = struct.unpack_from(f"<{n}d", self.b, self.p)
        self.p += 8 * n
        return v

    def double_seq(self) -> tuple[float, ...]:
        n = self.u32()
        return self.doubles(n) if n else ()   # an empty sequence is not aligned


class CdrWriter:
    """Pack a little-endian XCDR1 buffer (see above)."""

    __slots__ = ("parts", "n")

    def __init__(self):
        self.parts = [_CDR_LE]
        self.n = 0   # bytes after the encapsulation header

    def _pad(self, k: int) -> None:
        r = self.n % k
        if r:
            self.parts.append(b"\x00" * (k - r))
            self.n += k - r

    def raw(self, data: bytes, align: int) -> None:
        self._pad(align)
        self.parts.append(data)
        self.n += len(data)

    def stamp(self, ns: int) -> None:
        sec, nsec = divmod(ns, 1_000_000_000)
        self.raw(_STAMP.pack(sec, nsec), 4)

    def string(self, text: str) -> None:
        data = text.encode() + b"\x00"
        self.raw(_U32.pack(len(data)) + data, 4)

    def u32(self, v: int) -> None:
        self.raw(_U32.pack(v), 4)

    def doubles(self, values) -> None:
        self.raw(struct.pack(f"<{len(values)}d", *values), 8)

    def double_seq(self, values) -> None:
        self.u32(len(values))
        if values:
            self.doubles(values)

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def read_joint_state(data: bytes):
    """(stamp ns, names, positions, velocities, efforts) of a serialized sensor_msgs/JointState."""
    r = CdrReader(data)
    stamp = r.stamp()
    r.string()                                    # header.frame_id
    names = [r.string() for _ in range(r.u32())]
    return stamp, names, r.double_seq(), r.double_seq(), r.double_seq()


def read_pose(data: bytes, odometry: bool):
    """(stamp ns, px, py, pz, qx, qy, qz, qw) of a serialized nav_msgs/Odometry or
    geometry_msgs/PoseStamped (the pose; the rest is not read)."""
    r = CdrReader(data)
    stamp = r.stamp()
    r.string()                                    # header.frame_id
    if odometry:
        r.string()                                # child_frame_id
    return (stamp, *r.doubles(7))


def read_float64_array(data: bytes) -> tuple[float, ...]:
    """``data`` of a serialized std_msgs/Float64MultiArray (its layout skipped)."""
    r = CdrReader(data)
    for _ in range(r.u32()):                      # layout.dim: label, size, stride
        r.string()
        r.u32()
        r.u32()
    r.u32()                                       # layout.data_offset
    return r.double_seq()


def write_float64_array(values) -> bytes:
    """A serialized std_msgs/Float64MultiArray of ``values`` (no layout dimensions, as
    JointGroupEffortController takes it)."""
    w = CdrWriter()
    w.u32(0)
    w.u32(0)
    w.double_seq(values)
    return w.bytes()


def write_joint_state(stamp: int, names, position, velocity, effort) -> bytes:
    w = CdrWriter()
    w.stamp(stamp)
    w.string("")
    w.u32(len(names))
    for name in names:
        w.string(name)
    for seq in (position, velocity, effort):
        w.double_seq(seq)
    return w.bytes()


_ZERO36 = (0.0,) * 36


def write_pose(stamp: int, frame: str, pose7, *, child: str | None = None, twist6=None) -> bytes:
    """A serialized Odometry (``child`` given: its child_frame_id; ``twist6``: linear and angular
    twist) or PoseStamped; covariances zero."""
    w = CdrWriter()
    w.stamp(stamp)
    w.string(frame)
    if child is None:
        w.doubles(pose7)
        return w.bytes()
    w.string(child)
    w.doubles(tuple(pose7) + _ZERO36 + tuple(twist6 if twist6 is not None else (0.0,) * 6) + _ZERO36)
    return w.bytes()


class Wheels(NamedTuple):
    """One JointState, the two wheels taken out: stamp [ns] and right/left values (SI)."""

    stamp: int
    theta_r: float
    theta_l: float
    dtheta_r: float
    dtheta_l: float
    effort: tuple[float, float] | None   # None: the robot publishes no effort


class Pose(NamedTuple):
    """One pose message: stamp [ns], the pose frame's origin (axle midpoint) and heading."""

    stamp: int
    x: float
    y: float
    yaw: float   # in (-pi, pi]


def unwrap(previous: float, angle: float) -> float:
    """``angle`` plus the multiple of 2 pi that puts it nearest ``previous`` (a continuous
    heading, as the plant's ``phi``, from a quaternion's (-pi, pi])."""
    return previous + math.remainder(angle - previous, 2.0 * math.pi)


#: what the emulator publishes on ``ros_sim_state_topic`` in lockstep: the outputs the standard
#: messages cannot carry bit for bit (docs/hil.md, "Lockstep bit for bit")
SIM_STATE_OUTPUTS = ("x", "y", "phi", "ddtheta_r", "ddtheta_l")
_OUTPUT_INDEX = {name: i for i, name in enumerate(PLANT_OUTPUTS)}
_PHI = _OUTPUT_INDEX["phi"]


def sim_state_values(names, values) -> dict[int, float] | None:
    """{index in PLANT_OUTPUTS: value} of a sim-state message (None: a name that is not an
    output, a missing or non-finite value)."""
    if len(values) < len(names):
        return None
    out = {}
    for name, value in zip(names, values):
        i = _OUTPUT_INDEX.get(name)
        if i is None or not math.isfinite(value):
            return None
        out[i] = value
    return out


def derive_outputs(p: HilParams, wheels: Wheels, pose: Pose, phi_previous: float | None,
                   previous: Wheels | None, commanded: tuple[float, float, float, float],
                   exact: dict[int, float] | None = None) -> tuple[float, ...]:
    """The 16 PLANT_OUTPUTS from one JointState and one pose (docs/hil.md, "which outputs are
    measured"). Measured: ``theta_*``, ``dtheta_*`` (JointState position, velocity), the pose's
    position and heading. Derived:

    * ``phi``: the quaternion's yaw, unwrapped to the nearest of the previous ``phi``;
    * ``x``, ``y``: P_c, ``pose_offset`` ahead of the pose's origin along the heading;
    * ``v = r (dtheta_r + dtheta_l) / 2``, ``omega = r (dtheta_r - dtheta_l) / wheel_separation``
      (the plant's kinematics, r = ``wheel_radius``), ``dphi = omega``, ``dx = v cos phi -
      d omega sin phi``, ``dy = v sin phi + d omega cos phi`` (d = ``pose_offset``);
    * ``ddtheta_*``: the backward difference of the wheel velocities over the two JointStates'
      stamps (0 for the first): the mean acceleration over the last step;
    * ``tau_meas_*``: the JointState's efforts plus the commanded disturbance torques (the
      disturbance is injected through the motors: the robot applied tau - tau_d), computed as
      ``tau + (effort - (tau - tau_d))``, the commanded torque plus what the robot measured
      beyond what it was sent (exactly ``tau`` when it reports what it applied); a robot that
      publishes no effort: the commanded motor torques ``tau_r``, ``tau_l``.

    ``exact`` ({index in PLANT_OUTPUTS: value}, from ``ros_sim_state_topic``) replaces those
    outputs; an exact ``phi`` is also the heading the others are derived with.
    """
    if exact is not None and _PHI in exact:
        phi = exact[_PHI]
    else:
        phi = pose.yaw if phi_previous is None else unwrap(phi_previous, pose.yaw)
    d = p.pose_offset
    cp, sp = math.cos(phi), math.sin(phi)
    wr, wl = wheels.dtheta_r, wheels.dtheta_l
    v = 0.5 * p.wheel_radius * (wr + wl)
    om = p.wheel_radius / p.wheel_separation * (wr - wl)
    if previous is not None and wheels.stamp > previous.stamp:
        dt = (wheels.stamp - previous.stamp) * 1e-9
        ar, al = (wr - previous.dtheta_r) / dt, (wl - previous.dtheta_l) / dt
    else:
        ar = al = 0.0
    if wheels.effort is not None:
        tau_r, tau_l, td_r, td_l = commanded
        tr = tau_r + (wheels.effort[0] - (tau_r - td_r))
        tl = tau_l + (wheels.effort[1] - (tau_l - td_l))
    else:
        tr, tl = commanded[0], commanded[1]
    out = (pose.x + d * cp, pose.y + d * sp, phi, v * cp - d * om * sp, v * sp + d * om * cp, om, v, om,
           wheels.theta_r, wheels.theta_l, wr, wl, ar, al, tr, tl)
    if not exact:
        return out
    out = list(out)
    for i, value in exact.items():
        out[i] = value
    return tuple(out)


def joint_indices(names, joints: tuple[str, str]) -> tuple[int, int] | None:
    """Where the right and the left wheel are in a JointState's ``name`` (None: not both there)."""
    names = list(names)
    try:
        return names.index(joints[0]), names.index(joints[1])
    except ValueError:
        return None


class Waiter:
    """Messages of some subscriptions, without rclpy's executor: one rcl wait set built once,
    messages taken directly and handed to the subscriptions' callbacks. rclpy's ``spin_once``
    rebuilds its wait set and tasks on every call: about 2,700 Python calls and 3 ms of CPU per
    lockstep step here, more than the DDS round trip itself."""

    def __init__(self, context, subs):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self.subs = list(subs)
        self.context = context
        self.ws = _rclpy.WaitSet(len(self.subs), 0, 0, 0, 0, 0, context.handle)

    def take(self) -> int:
        """Take every queued message (callbacks called); how many."""
        n = 0
        for sub in self.subs:
            handle, kind, callback, raw = sub.handle, sub.msg_type, sub.callback, sub.raw
            for _ in range(1000):   # bounded: a flood cannot hold the step forever
                got = handle.take_message(kind, raw)
                if got is None:
                    break
                callback(got[0])
                n += 1
        return n

    def wait(self, timeout: float) -> None:
        """Block until a subscription has a message or ``timeout`` seconds passed."""
        ws = self.ws
        ws.clear_entities()
        for sub in self.subs:
            ws.add_subscription(sub.handle)
        ws.wait(max(int(timeout * 1e9), 0))


class Ros2Link(HardwareLink):
    """The host side of a link to a ROS 2 robot (see the module docstring).

    ``Ros2Link(params, initial)`` sets the DDS environment, creates its own rclpy context (in
    ``ros_domain_id``), node, publisher and subscriptions, and checks the node's sockets;
    :meth:`connect` waits for the robot's endpoints and first state; :meth:`step` publishes one
    command and returns the outputs the step ends with; :meth:`close` publishes zero torque.
    """

    def __init__(self, params: HilParams, initial):
        self._init_link(params, initial)
        self.node = None
        rclpy = import_rclpy("transport = 'ros2'")
        configure_dds(params.ros_profile)
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.joints = tuple(j.strip() for j in params.ros_joints.split(",") if j.strip())
        ns = params.ros_namespace
        self.topics = {"commands": topic_name(ns, params.ros_command_topic),
                       "joint_states": topic_name(ns, params.ros_joint_state_topic),
                       "pose": topic_name(ns, params.ros_pose_topic)}
        if self.lockstep and params.ros_sim_state_topic:
            self.topics["sim_state"] = topic_name(ns, params.ros_sim_state_topic)
        before = socket_inodes()
        tids = _thread_ids()
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=params.ros_domain_id)
        try:
            self.node = rclpy.create_node(f"wmr_cosim_remote_plant_{os.getpid()}_{id(self) % 100000}",
                                          context=self.context)
            cmd_qos, meas_qos = qos_profiles(params.ros_qos, self.lockstep)
            self.pub = self.node.create_publisher(Float64MultiArray, self.topics["commands"], cmd_qos)
            pose_type = self._pose_type()
            self._subs = [
                self.node.create_subscription(JointState, self.topics["joint_states"], self._on_joint_state, meas_qos,
                                              raw=True),
                self.node.create_subscription(pose_type, self.topics["pose"], self._on_pose, meas_qos, raw=True)]
            if "sim_state" in self.topics:
                self._subs.append(self.node.create_subscription(JointState, self.topics["sim_state"],
                                                                self._on_sim_state, meas_qos, raw=True))
            self._odometry = params.ros_pose_type == "odometry"
            self._pose_type_name = f"{pose_type.__module__.split('.')[0]}/msg/{pose_type.__name__}"
            self.waiter = Waiter(self.context, self._subs)
            self._dds_threads = _thread_ids() - tids   # Fast DDS's receive and event threads
            self._sched = (os.SCHED_OTHER, 0)
            if not params.ros_profile:
                self._check_loopback(before)
        except BaseException:
            self._shutdown()
            raise
        self.local_port = 0
        self.wheels: Wheels | None = None      # the newest JointState taken
        self.pose: Pose | None = None
        self.sim: tuple[int, dict[int, float]] | None = None   # the newest sim state: stamp, values
        self.sim_in_use = False   # lockstep: the robot publishes ros_sim_state_topic (seen at connect)
        self._used: tuple[int, int] = (-1, -1)   # stamps of the JointState and pose last used
        self._previous: Wheels | None = None   # the JointState before the one in the outputs
        self._phi: float | None = None
        self._commanded = (0.0, 0.0, 0.0, 0.0)
        self._problem: str | None = None       # wrong joint names: one line, raised at the step
        self._sent_at = 0.0
        self._last_valid = time.perf_counter()
        self.t_sent = 0.0
        self._h = 0.0

    def _pose_type(self):
        if self.params.ros_pose_type == "pose_stamped":
            from geometry_msgs.msg import PoseStamped

            return PoseStamped
        from nav_msgs.msg import Odometry

        return Odometry

    def _check_loopback(self, before: set[str]) -> None:
        bad = off_loopback(bound_addresses(socket_inodes() - before))
        if bad:
            raise ValueError(f"HilParams.ros_profile: the DDS participant opened sockets beyond loopback "
                             f"({', '.join(bad)}) with wmr-cosim's loopback profile; refusing to publish "
                             f"(is {RMW} the ROS middleware in use?)")

    @property
    def where(self) -> str:
        ns = self.params.ros_namespace or "/"
        return f"robot at ros2://{self.params.ros_domain_id}{'' if ns.startswith('/') else '/'}{ns}"

    # -- callbacks (called by the Waiter, i.e. in step's thread) -----------------------------
    def _on_joint_state(self, data: bytes) -> None:
        try:
            stamp, names, pos, vel, eff = read_joint_state(data)
        except (ValueError, struct.error, IndexError):
            self.counts["malformed"] += 1
            return
        idx = joint_indices(names, self.joints)
        if idx is None:
            self._problem = (f"{self.where}: the JointState on {self.topics['joint_states']} names the joints "
                             f"{names}, not {self.joints[0]!r} and {self.joints[1]!r}: set the plant's "
                             f"ros_joints to the right and the left wheel's names, e.g. "
                             f"ros_joints = \"{','.join(names[:2])}\"")
            return
        i, j = idx
        if len(pos) <= max(i, j) or len(vel) <= max(i, j):
            self.counts["malformed"] += 1
            return
        effort = (eff[i], eff[j]) if len(eff) > max(i, j) else None
        values = (pos[i], pos[j], vel[i], vel[j])
        if not all(map(math.isfinite, values)) or (effort is not None and not all(map(math.isfinite, effort))):
            self.counts["malformed"] += 1
            return
        if self.wheels is not None and stamp <= self.wheels.stamp:
            if stamp < self.wheels.stamp:
                self.counts["out_of_order"] += 1
            return
        self.wheels = Wheels(stamp, *values, effort)

    def _on_pose(self, data: bytes) -> None:
        try:
            stamp, px, py, _, qx, qy, qz, qw = read_pose(data, self._odometry)
        except (ValueError, struct.error, IndexError):
            self.counts["malformed"] += 1
            return
        if not all(map(math.isfinite, (px, py, qx, qy, qz, qw))):
            self.counts["malformed"] += 1
            return
        if self.pose is not None and stamp <= self.pose.stamp:
            if stamp < self.pose.stamp:
                self.counts["out_of_order"] += 1
            return
        self.pose = Pose(stamp, px, py, yaw_of(qx, qy, qz, qw))

    def _on_sim_state(self, data: bytes) -> None:
        try:
            stamp, names, values, _, _ = read_joint_state(data)
        except (ValueError, struct.error, IndexError):
            self.counts["malformed"] += 1
            return
        exact = sim_state_values(names, values)
        if exact is None:
            self.counts["malformed"] += 1
            return
        if self.sim is None or stamp > self.sim[0]:
            self.sim = (stamp, exact)

    # -- life cycle ----------------------------------------------------------------------------
    def connect(self, t0: float, h: float = 0.0) -> None:
        """Wait for the robot: its command subscription matched and a first JointState and pose
        (for ``connect_timeout``, at least ``link_timeout``: DDS discovery on loopback takes
        0.1-1 s, a robot started just before the run longer); they are the outputs at ``t0``."""
        p = self.params
        start = time.perf_counter()
        deadline = start + max(p.connect_timeout, p.link_timeout)
        while time.perf_counter() < deadline:
            self._spin(_SPIN_SLICE)
            self._raise_problem()
            if self.wheels is not None and self.pose is not None and self.pub.get_subscription_count() > 0 \
                    and self._sim_ready():
                break
        else:
            self._fail(self._silent_text(time.perf_counter() - start))
        self.sim_in_use = self.sim is not None
        self._take()
        self.messages.append(("info", f"connected to {self.where} ({p.mode}; commands {self.topics['commands']}, "
                              f"state {self.topics['joint_states']}, pose {self.topics['pose']}) in "
                              f"{1e3 * (time.perf_counter() - start):.1f} ms, hardware time {self.hw_time:.6g} s"))

    def _sim_ready(self) -> bool:
        """No sim-state topic wanted, none published, or its first message came. The emulator
        creates that publisher before the others, and Fast DDS announces a participant's
        endpoints in order on a reliable channel: a host that matched the JointState's
        publisher knows of the sim-state one already."""
        topic = self.topics.get("sim_state")
        return topic is None or self.sim is not None or self.node.count_publishers(topic) == 0

    def _silent_text(self, waited: float) -> str:
        """Why start-up failed: which endpoint never showed, naming a topic of another type."""
        missing = []
        if self.pub.get_subscription_count() == 0:
            missing.append(f"no subscriber of {self.topics['commands']}")
        if self.wheels is None:
            missing.append(f"no JointState on {self.topics['joint_states']}")
        if self.pose is None:
            missing.append(f"no {self._pose_type_name} on {self.topics['pose']}")
        types = dict(self.node.get_topic_names_and_types())   # (our own endpoints' types among them)
        wanted = ((self.topics["joint_states"], "sensor_msgs/msg/JointState"),
                  (self.topics["pose"], self._pose_type_name),
                  (self.topics["commands"], "std_msgs/msg/Float64MultiArray"))
        wrong = [f"{topic} carries {', '.join(t for t in types[topic] if t != want)}, not {want}"
                 for topic, want in wanted if any(t != want for t in types.get(topic, ()))]
        hint = ("; " + "; ".join(wrong) + " (set the plant's ros_pose_type or the topic names)") if wrong else ""
        lock = " --lockstep" if self.lockstep else ""
        return (f"no reply from {self.where} within {waited:.3g} s at start-up ({', '.join(missing)}){hint}; is "
                f"the robot (or `wmr-cosim emulate-hardware --transport ros2 --ros-domain-id "
                f"{self.params.ros_domain_id}{lock}`) running in ROS domain {self.params.ros_domain_id}"
                f"{' with namespace ' + self.params.ros_namespace if self.params.ros_namespace else ''}?")

    def close(self, t: float = 0.0) -> None:
        """Publish zero torque (three times: best effort may lose one), then end the node."""
        if self.node is None:
            return
        try:
            self._publish_zero()
        except Exception:  # noqa: BLE001 - a context already shut down: nothing left to tell
            pass
        self._shutdown()

    def _shutdown(self) -> None:
        import rclpy

        node, self.node = self.node, None
        try:
            if node is not None:
                node.destroy_node()
        finally:
            if self.context.ok():
                rclpy.shutdown(context=self.context)

    def __del__(self):
        if getattr(self, "node", None) is not None:
            try:
                self._shutdown()
            except Exception:  # noqa: BLE001 - at interpreter exit
                pass

    def _fail(self, reason: str) -> None:
        self.lost_reason = reason
        raise HardwareLinkLost(reason)

    def _raise_problem(self) -> None:
        if self._problem is not None:
            self._fail(self._problem)

    def _publish(self, inputs) -> None:
        tau_r, tau_l, td_r, td_l = inputs
        # the disturbance is injected through the motors: the robot drives tau - tau_d; packed
        # here (rclpy's message object costs ~30 us a step to fill and convert)
        self.pub.publish(write_float64_array((float(tau_r) - float(td_r), float(tau_l) - float(td_l))))

    def _publish_zero(self) -> None:
        """Zero torque, three times, and wait (at most ZERO_ACK_WAIT) until the robot's reliable
        subscription acknowledged them: the node may be destroyed right after."""
        from rclpy.duration import Duration

        for _ in range(3):
            self._publish((0.0, 0.0, 0.0, 0.0))
        self.pub.wait_for_all_acked(Duration(nanoseconds=int(ZERO_ACK_WAIT * 1e9)))

    def _spin(self, timeout: float) -> None:
        self.waiter.take()
        if timeout > 0.0:
            self.waiter.wait(timeout)
            self.waiter.take()

    # -- stepping ------------------------------------------------------------------------------
    def step(self, t: float, h: float, inputs) -> tuple[float, ...]:
        """Publish the command for [t, t + h]; return the outputs the step ends with."""
        if self.lost_reason is not None:
            raise HardwareLinkLost(self.lost_reason)
        p = self.params
        self._follow_scheduling()
        inputs = tuple(float(v) for v in inputs)
        self.t_sent = t
        self._h = h
        self._commanded = inputs
        self._sent_at = time.perf_counter()
        self._publish(inputs)
        if self.lockstep:
            fresh = self._wait_fresh(p.link_timeout)
        else:
            self.waiter.take()
            fresh = self._has_fresh() or (p.realtime_wait > 0.0 and self._wait_fresh(p.realtime_wait))
        self._raise_problem()
        now = time.perf_counter()
        if fresh:
            self._take()
            if not self.lockstep and time.time_ns() - self.wheels.stamp > p.ros_max_age * 1e9:
                fresh = False   # came, but too old to count as this step's
        if not fresh:
            self.counts["stale"] += 1
            silent = now - self._last_valid
            if silent > p.link_timeout:
                self._lose(t, silent)
            if self.lockstep:
                self.counts["lost"] += 1
        return self.measurement

    def _follow_scheduling(self) -> None:
        """Give the node's DDS threads the stepping thread's policy and priority when it changes
        (the master's --realtime makes it SCHED_FIFO after the node exists): a state reaches
        take() only through Fast DDS's receive thread, which at normal priority waited behind
        the machine's other processes (thousands of late steps per 10,000 on a loaded VM)."""
        try:
            now = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        except (AttributeError, OSError):
            return
        if now == self._sched:
            return
        self._sched = now
        for tid in self._dds_threads:
            try:
                os.sched_setscheduler(tid, now[0], os.sched_param(now[1]))
            except (OSError, ValueError):
                pass   # the thread ended, or not allowed: it keeps its scheduling

    def _has_fresh(self) -> bool:
        w, q = self.wheels, self.pose
        if w is None or q is None or w.stamp <= self._used[0]:
            return False
        if self.lockstep:
            # the step's JointState and pose, stamped after the last step's; with a sim state,
            # the JointState and the sim state (it carries the pose's outputs exactly: the host
            # does not wait for the pose, which the emulator publishes last)
            if self.sim_in_use:
                return self.sim[0] >= w.stamp
            return q.stamp >= w.stamp
        return True

    def _wait_fresh(self, timeout: float) -> bool:
        perf = time.perf_counter
        start = perf()
        deadline = start + timeout
        poll_until = start + min(timeout, REPLY_POLL)
        take, wait = self.waiter.take, self.waiter.wait
        while True:
            take()
            if self._has_fresh():
                return True
            if self._problem is not None:
                return False
            now = perf()
            if now < poll_until:
                continue
            remaining = deadline - now
            if remaining <= 0.0:
                return False
            wait(min(remaining, _SPIN_SLICE))

    def _take(self) -> None:
        w, q = self.wheels, self.pose
        if self.lockstep and self._previous is not None and self._h > 0.0:
            stepped = (w.stamp - self._previous.stamp) * 1e-9
            if abs(stepped - self._h) > 0.5 * self._h:
                self._fail(f"{self.where} stepped {stepped:.6g} s for the command at t = {self.t_sent:.9g} s, "
                           f"but the system's step is {self._h:g} s: give the robot the same step (e.g. "
                           f"`wmr-cosim emulate-hardware --transport ros2 --lockstep --step {self._h:g}`)")
        exact = self.sim[1] if self.sim_in_use and self.sim[0] == w.stamp else None
        self.measurement = derive_outputs(self.params, w, q, self._phi, self._previous, self._commanded, exact)
        self._phi = self.measurement[2]
        if self.lockstep and self._previous is not None:
            self._add_rtt(time.perf_counter() - self._sent_at)
        self._previous = w
        self._used = (w.stamp, q.stamp)
        self.hw_time = w.stamp * 1e-9
        self.counts["replies"] += 1
        self._last_valid = time.perf_counter()

    def _lose(self, t: float, silent: float) -> None:
        self._publish_zero()
        self.messages.append(("warning", f"link counts when it was lost: {self.summary()}"))
        w = self.wheels
        silent_topic = (f"JointState on {self.topics['joint_states']}" if w is None or w.stamp <= self._used[0]
                        else f"pose on {self.topics['pose']}")
        # short: the master keeps 300 characters of an FMU's message
        self._fail(f"link to {self.where} lost at t = {t:.9g} s: no new {silent_topic} for {silent:.3g} s "
                   f"(> link_timeout); zero torque commanded on {self.topics['commands']}")
