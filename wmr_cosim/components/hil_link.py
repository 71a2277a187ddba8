"""Hardware in the loop, host side: the transport interface every RemotePlant link implements,
and the parameters of all transports.

A *link* (:class:`HardwareLink`) is what the ``RemotePlant`` FMU drives: :meth:`~HardwareLink.connect`
at the end of initialisation, :meth:`~HardwareLink.step` once per ``doStep`` (send the torque
commands for [t, t + h], return the 16 ``PLANT_OUTPUTS`` the step ends with), and
:meth:`~HardwareLink.close` (zero torque / end of session). One file per transport:
:mod:`.hil_udp` (wmr-cosim's UDP protocol 2, ``transport = "udp"``) and :mod:`.hil_ros2` (ROS 2
topics of a ros2_control robot, ``transport = "ros2"``); :mod:`.hil` picks one. Every transport
keeps the same counters (:data:`COUNTERS`), round-trip histogram and FMU state, raises
:class:`HardwareLinkLost` with one line when it cannot go on, and queues its log messages in
``messages`` as ``(level, text)``.
"""
from __future__ import annotations

import ipaddress
import math
from dataclasses import dataclass

from .parameters import Params, param

def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class LatencyHistogram:
    """Durations counted in bins: 1 us wide below 1 ms, 10 us below 10 ms, 100 us below 100 ms;
    longer ones kept exactly (the first :data:`OVER_KEEP`, then only counted). Percentiles to
    the bin width (upper edge), the exact maximum and mean, O(1) time per value and memory that
    does not grow with the run (a one-hour run at 1 kHz is 3.6 million values).

    Used for the link's round trips, the master's pacing lateness and the emulator's timing.
    """

    __slots__ = ("counts", "over", "n_over", "n", "max", "sum")
    OVER_KEEP = 10000
    _EDGES = ((1000, 1), (1900, 10), (2800, 100))   # (end index, bin width in us)

    def __init__(self):
        self.counts = [0] * 2800
        self.over: list[float] = []
        self.n_over = 0
        self.n = 0
        self.max = 0.0
        self.sum = 0.0

    def add(self, v: float) -> None:
        us = v * 1e6
        if us < 1000.0:
            self.counts[int(us) if us > 0.0 else 0] += 1
        elif us < 10000.0:
            self.counts[900 + int(us * 0.1)] += 1
        elif us < 100000.0:
            self.counts[1800 + int(us * 0.01)] += 1
        else:
            self.n_over += 1
            if len(self.over) < self.OVER_KEEP:
                self.over.append(v)
        self.n += 1
        self.sum += v
        if v > self.max:
            self.max = v

    @staticmethod
    def _upper_edge(i: int) -> float:
        """The upper edge of bin i [s]."""
        if i < 1000:
            return (i + 1) * 1e-6
        if i < 1900:
            return (i - 899) * 1e-5
        return (i - 1799) * 1e-4

    def percentile(self, q: float) -> float:
        """The q-th percentile (nearest rank) [s]: the upper edge of its bin, at most the max."""
        if self.n == 0:
            return 0.0
        rank = max(1, math.ceil(q / 100.0 * self.n))
        seen = 0
        for i, c in enumerate(self.counts):
            if c:
                seen += c
                if seen >= rank:
                    return min(self._upper_edge(i), self.max)
        over = sorted(self.over)
        k = rank - seen
        return over[k - 1] if k <= len(over) else self.max

    @property
    def mean(self) -> float:
        return self.sum / self.n if self.n else 0.0

    def figures(self) -> dict[str, float]:
        """``{"p50", "p99", "p99.9", "max", "mean", "n"}`` in seconds (all 0 when empty)."""
        return {"p50": self.percentile(50.0), "p99": self.percentile(99.0), "p99.9": self.percentile(99.9),
                "max": self.max, "mean": self.mean, "n": self.n}


def format_us(seconds: float) -> str:
    """A duration for a summary line: "12 us", "1.23 ms"."""
    us = 1e6 * seconds
    return f"{us:.0f} us" if us < 1000 else f"{us / 1000:.3g} ms"


MODES = ("lockstep", "realtime")
TRANSPORTS = ("udp", "ros2")
ROS_QOS = ("sensor_data", "reliable")
ROS_POSE_TYPES = ("odometry", "pose_stamped")


@dataclass(frozen=True)
class HilParams(Params):
    """Parameters of the ``RemotePlant`` hardware link (wall-clock times in seconds)."""

    host: str = param("127.0.0.1", "", "IP address or name of the hardware endpoint")
    port: int = param(47600, "", "UDP port of the hardware endpoint", ge=1, le=65535)
    local_port: int = param(0, "", "local UDP port the FMU receives on (0: any free port)", ge=0, le=65535)
    mode: str = param("lockstep", "", "'lockstep': the hardware steps once per command and replies; "
                      "'realtime': it runs on its own clock and the newest measurement is used")
    reply_timeout: float = param(0.02, "s", "lockstep: wait for the reply this long before resending the command",
                                 gt=0.0)
    retries: int = param(3, "", "lockstep: resends of a command before the step holds the last measurement", ge=0)
    realtime_wait: float = param(0.0, "s", "realtime: longest wait in a step for a measurement newer than "
                                 "the last one before holding it", ge=0.0)
    link_timeout: float = param(0.5, "s", "no valid measurement for this long: the link is lost, zero torque "
                                "is commanded and the step fails", gt=0.0)
    connect_timeout: float = param(5.0, "s", "start-up: wait this long for the hardware's first reply (a robot "
                                   "or emulator started just before the run may still be starting up)", gt=0.0)
    warn_every: float = param(1.0, "s", "after the first 10 warnings, at most one summary warning per this "
                              "much simulation time", gt=0.0)
    key_file: str = param("", "", "file holding the key shared with the robot (at least 16 bytes): every "
                          "datagram authenticated (HMAC-SHA256); empty: no key")
    allow_unauthenticated: bool = param(False, "", "allow a hardware endpoint beyond loopback without a key "
                                        "(anyone on the network could then see and disturb the link)")
    transport: str = param("udp", "", "'udp': wmr-cosim's UDP protocol 2 (host, port); 'ros2': the topics of a "
                           "ROS 2 ros2_control robot (the ros_* parameters)")
    ros_namespace: str = param("", "", "ros2: namespace of the robot's topics (e.g. /robot1; empty: none)")
    ros_domain_id: int = param(0, "", "ros2: ROS_DOMAIN_ID of the robot's DDS domain", ge=0, le=232)
    ros_command_topic: str = param("effort_controller/commands", "", "ros2: std_msgs/Float64MultiArray topic "
                                   "of the robot's JointGroupEffortController (torques in ros_joints order)")
    ros_joint_state_topic: str = param("joint_states", "", "ros2: sensor_msgs/JointState topic (position, "
                                       "velocity and, if the robot senses it, effort of each wheel)")
    ros_pose_topic: str = param("odom", "", "ros2: topic of the robot's pose (ros_pose_type)")
    ros_pose_type: str = param("odometry", "", "ros2: 'odometry' (nav_msgs/Odometry) or 'pose_stamped' "
                               "(geometry_msgs/PoseStamped, e.g. motion capture)")
    ros_joints: str = param("right_wheel_joint,left_wheel_joint", "", "ros2: the right and the left wheel's "
                            "joint names, comma-separated (the order of the commands' data)")
    ros_qos: str = param("sensor_data", "", "ros2: 'sensor_data' (best effort, keep last 1) or 'reliable' "
                         "(keep last 10) for every topic; lockstep always uses 'reliable'")
    ros_max_age: float = param(0.005, "s", "ros2, realtime: a measurement whose header.stamp is older than "
                               "this is counted stale", gt=0.0)
    ros_profile: str = param("", "", "ros2: Fast DDS XML profile (empty: wmr-cosim's loopback-only profile)")
    ros_sim_state_topic: str = param("wmr_cosim/sim_state", "", "ros2, lockstep: sensor_msgs/JointState topic "
                                     "of a simulator's or test rig's exact values of outputs ROS does not carry "
                                     "exactly (name: output names, position: values; docs/hil.md), used when "
                                     "the robot publishes it; empty: never")
    wheel_radius: float = param(0.15, "m", "ros2: the robot's wheel radius (v and omega from the wheel speeds)",
                                gt=0.0)
    wheel_separation: float = param(1.5, "m", "ros2: distance between the wheels (twice WmrPlant's b)", gt=0.0)
    pose_offset: float = param(0.03, "m", "ros2: distance from the pose's origin (the axle midpoint) ahead to "
                               "the plant's output point P_c (WmrPlant's d)", ge=0.0)

    def _validate(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"HilParams.mode: must be one of {', '.join(MODES)}, got {self.mode!r}")
        if not self.host.strip():
            raise ValueError("HilParams.host: must name the hardware endpoint, got an empty string")
        for name, allowed in (("transport", TRANSPORTS), ("ros_qos", ROS_QOS), ("ros_pose_type", ROS_POSE_TYPES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"HilParams.{name}: must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        if len([j for j in self.ros_joints.split(",") if j.strip()]) != 2:
            raise ValueError(f"HilParams.ros_joints: give the right and the left wheel's joint names, "
                             f"comma-separated, got {self.ros_joints!r}")


class RequirementMissing(ValueError):
    """A transport's Python package is not installed (one line saying what to install): the
    RemotePlant FMU reports it as it is, not as a bad parameter."""


class HardwareLinkLost(RuntimeError):
    """The link cannot go on: the hardware is silent past ``link_timeout``, stalled, refused the
    session or a command, or speaks another protocol (zero torque was commanded)."""


COUNTERS = ("replies", "lost", "stale", "retries", "malformed", "bad_version", "out_of_order", "foreign",
            "other_session", "bad_auth")
COUNTER_DESCRIPTIONS = {
    "replies": "measurements accepted",
    "lost": "lockstep: steps whose reply never came (after the retries); realtime: measurements "
            "missing from the hardware's sequence numbers",
    "stale": "steps that held the last measurement (no fresh one in time)",
    "retries": "lockstep: commands resent after reply_timeout",
    "malformed": "datagrams dropped: wrong size, magic, kind, flags or a non-finite value",
    "bad_version": "datagrams dropped: another protocol version",
    "out_of_order": "measurements dropped: older than or equal to the last accepted one, or answering an older command",
    "foreign": "datagrams dropped: from another address or port than the endpoint's, or not a MEASUREMENT",
    "other_session": "datagrams dropped: from the endpoint but with another session id than this link's",
    "bad_auth": "datagrams dropped: a missing, unexpected or wrong authentication tag",
}


def read_key(path: str, what: str) -> bytes | None:
    """The shared key in file ``path`` (surrounding whitespace stripped; None for ""), with a
    one-line ValueError naming ``what``."""
    if not path:
        return None
    try:
        with open(path, "rb") as f:
            key = f.read().strip()
    except OSError as e:
        raise ValueError(f"{what}: cannot read the key file {path} ({e.strerror or e})") from None
    if len(key) < 16:
        raise ValueError(f"{what}: the key in {path} has {len(key)} bytes; give at least 16 (e.g. "
                         f"`head -c 32 /dev/urandom | base64 > {path}`)")
    return key



class HardwareLink:
    """The transport interface: the state every link keeps and what the FMU reads of it.

    A transport sets ``params``, ``lockstep``, ``measurement`` (the held outputs), ``hw_time``
    and ``local_port``, counts in ``counts`` (:data:`COUNTERS`), adds each acknowledged round
    trip with :meth:`_add_rtt`, and implements :meth:`connect`, :meth:`step`, :meth:`close` and
    :attr:`where`.
    """

    local_port = 0

    def _init_link(self, params: "HilParams", initial) -> None:
        self.params = params
        self.lockstep = params.mode == "lockstep"
        self.measurement = tuple(float(v) for v in initial)
        self.hw_time = 0.0       # hardware time of the held measurement (0 before the first)
        self.counts = dict.fromkeys(COUNTERS, 0)
        self.rtt_last = 0.0      # s; 0 before the first acknowledged command
        self.rtt_sum = 0.0
        self.rtt_n = 0
        self.rtt_max = 0.0
        self.rtt_hist = LatencyHistogram()   # every acknowledged command's round trip
        self.messages: list[tuple[str, str]] = []
        self.lost_reason: str | None = None

    @property
    def where(self) -> str:
        raise NotImplementedError

    def connect(self, t0: float, h: float = 0.0) -> None:
        raise NotImplementedError

    def step(self, t: float, h: float, inputs) -> tuple[float, ...]:
        raise NotImplementedError

    def close(self, t: float = 0.0) -> None:
        raise NotImplementedError

    def _add_rtt(self, rtt: float) -> None:
        self.rtt_last = rtt
        self.rtt_sum += rtt
        self.rtt_n += 1
        if rtt > self.rtt_max:
            self.rtt_max = rtt
        self.rtt_hist.add(rtt)

    @property
    def rtt_mean(self) -> float:
        return self.rtt_sum / self.rtt_n if self.rtt_n else 0.0

    def rtt_percentile(self, q: float) -> float:
        """The q-th percentile of the acknowledged commands' round trips [s] (0 before any)."""
        return self.rtt_hist.percentile(q)

    def summary(self) -> str:
        parts = [f"{k} {v}" for k, v in self.counts.items()]
        if self.rtt_n:
            h = self.rtt_hist
            parts.append(f"round trip p50 {format_us(h.percentile(50))}, p99 {format_us(h.percentile(99))}, "
                         f"max {format_us(self.rtt_max)}, mean {format_us(self.rtt_mean)}")
        return ", ".join(parts)

    def take_messages(self) -> list[tuple[str, str]]:
        out, self.messages = self.messages, []
        return out

    # -- FMU state: what can be restored (the hardware itself cannot be rewound) -------------
    def get_state(self) -> dict:
        return {"measurement": list(self.measurement), "hw_time": self.hw_time, "counts": dict(self.counts)}

    def set_state(self, s: dict) -> None:
        self.measurement = tuple(float(v) for v in s["measurement"])
        self.hw_time = float(s["hw_time"])
        self.counts.update({k: int(v) for k, v in s["counts"].items()})
