"""The hardware emulator as a ROS 2 node: ``WmrPlant`` behind the topics of a ros2_control
differential-drive robot (``wmr-cosim emulate-hardware --transport ros2``).

It subscribes and publishes what such a robot does with the controllers of
``examples/ros2/diff_drive_effort_controllers.yaml``: an ``effort_controllers/
JointGroupEffortController`` takes ``std_msgs/Float64MultiArray`` torques on
``effort_controller/commands`` (data: right wheel, left wheel, N m); the
``joint_state_broadcaster`` publishes ``sensor_msgs/JointState`` on ``joint_states`` (position
rad, velocity rad/s and effort N m of both wheels); the pose of the axle midpoint (``base_link``
in ``odom``) comes as ``nav_msgs/Odometry`` on ``odom`` (or ``geometry_msgs/PoseStamped``, as a
motion-capture system publishes), with the twist (v, omega) in ``base_link``.

* **lockstep** (``--lockstep``): every command steps the plant once by ``step`` seconds with its
  torques and publishes the state stamped with the plant's clock (simulation time, from 0);
  while no command comes for 0.1 s it republishes the state unchanged (same stamp), so a host
  that starts later gets its first state. Beside the standard messages it publishes, with the
  same stamp, the outputs they cannot carry bit for bit (``SIM_STATE_OUTPUTS``: the heading, P_c
  and the wheel accelerations) on ``ros_sim_state_topic``, a ``sensor_msgs/JointState`` whose
  names are output names (wmr-cosim's test-rig extension; docs/hil.md, "Lockstep bit for bit").
* **real time** (default): the plant steps every ``period`` seconds of the wall clock with the
  newest torques and publishes the state after every step, stamped with the system clock
  (ROS time); no command for ``watchdog`` seconds -> zero torque.

A command with other than two values, or a non-finite one, is ignored and counted (as the
JointGroupEffortController does); one beyond ``tau_max`` is applied as zero torque and counted.
The node's DDS traffic stays on loopback (:func:`~wmr_cosim.components.hil_ros2.configure_dds`),
checked at start like the host's.
"""
from __future__ import annotations

import math
import os
import struct
import threading
import time
from dataclasses import dataclass, field, fields

from wmr_cosim.components import hil_ros2 as r2
from wmr_cosim.components.hil_link import HilParams, LatencyHistogram
from wmr_cosim.components.plant import WmrParams, WmrPlant

#: lockstep: republish the unchanged state after this long without a command [s]
IDLE_REPUBLISH = 0.1
#: lockstep: after a command, take the next from the subscription directly (polling) for this
#: long before blocking in the wait set [s] (``spin``, the CLI's --spin, as the UDP emulator's):
#: an unpaced host sends its next command within this; one paced at 1 kHz does not, and a 1.5 ms
#: poll kept a core busy that the DDS threads of both processes needed on a 2-core machine
COMMAND_POLL = 2.5e-4


@dataclass
class Ros2EmulatorStats:
    """What the node did: commands taken, ignored (wrong size or non-finite), beyond tau_max;
    steps; states published; watchdog trips; sessions (hosts served: a new host's publisher
    restarts the plant from its initial state). Timing: ``turnaround`` (lockstep: a command
    taken -> its state published), ``command_age`` (a command's source timestamp -> taken)."""

    commands: int = 0
    ignored: int = 0
    over_limit: int = 0
    steps: int = 0
    published: int = 0
    watchdog: int = 0
    sessions: int = 0
    turnaround: LatencyHistogram = field(default_factory=LatencyHistogram, repr=False)
    command_age: LatencyHistogram = field(default_factory=LatencyHistogram, repr=False)

    def counters(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.type in (int, "int")}

    def summary(self) -> str:
        text = ", ".join(f"{k} {v}" for k, v in self.counters().items())
        if self.turnaround.n:
            f = self.turnaround.figures()
            text += (f"; lockstep turnaround p50 {1e6 * f['p50']:.0f}, p99 {1e6 * f['p99']:.0f}, "
                     f"max {1e6 * f['max']:.0f} us")
        return text


class Ros2Emulator:
    """``WmrPlant`` as a ROS 2 node; see the module docstring. ``topics`` takes the names and
    the joint names from a :class:`HilParams` (its ``ros_*`` fields), so the emulator and a
    RemotePlant with the same parameters match."""

    def __init__(self, params: WmrParams | None = None, *, lockstep: bool = False, period: float = 1e-3,
                 step: float = 1e-3, topics: HilParams | None = None, effort: bool = True,
                 tau_max: float = 200.0, watchdog: float = 0.1, priority: int = 0, cpu: int | None = None,
                 spin: float = COMMAND_POLL):
        if not (period > 0.0 and step > 0.0):
            raise ValueError(f"period and step must be > 0 s, got {period!r}, {step!r}")
        self.params = params if params is not None else WmrParams()
        self.topics_from = topics if topics is not None else HilParams(transport="ros2")
        self.lockstep, self.period, self.h = lockstep, period, step
        self.effort, self.tau_max, self.watchdog = effort, tau_max, watchdog
        self.spin = max(float(spin), 0.0)
        self.stats = Ros2EmulatorStats()
        self.plant = WmrPlant(self.params)
        self.torques = (0.0, 0.0)
        self._last_command = -math.inf   # perf_counter of the last command taken
        self._in_session = False         # a host's commands came since the start or the last reset
        self._last_seq = 0               # the publication sequence number of the last command
        self._stop = threading.Event()
        self._scheduling = None
        # Real-time settings first: the DDS threads the node starts (Fast DDS's receivers) inherit
        # them from this thread.
        from wmr_cosim.master.observers.pacing import RealtimeThread

        self.rt = RealtimeThread(priority, cpu).apply() if priority or cpu is not None else None
        try:
            self._make_node()
        except BaseException:
            # (no rclpy, a bad profile): the thread gets its scheduling back, as close() gives it
            if self.rt is not None:
                self.rt.restore()
                self.rt = None
            raise

    def _make_node(self) -> None:
        rclpy = r2.import_rclpy("emulate-hardware --transport ros2")
        p = self.topics_from
        r2.configure_dds(p.ros_profile)
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.joints = tuple(j.strip() for j in p.ros_joints.split(",") if j.strip())
        self.names = {"commands": r2.topic_name(p.ros_namespace, p.ros_command_topic),
                      "joint_states": r2.topic_name(p.ros_namespace, p.ros_joint_state_topic),
                      "pose": r2.topic_name(p.ros_namespace, p.ros_pose_topic)}
        before = r2.socket_inodes()
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=p.ros_domain_id)
        self.node = rclpy.create_node("wmr_cosim_robot_emulator", context=self.context)
        cmd_qos, _ = r2.qos_profiles("reliable", True)
        # what joint_state_broadcaster does: reliable, so both best-effort and reliable readers match
        _, state_qos = r2.qos_profiles("reliable", True)
        self._pose_type = self._make_pose_type(p.ros_pose_type)
        self._odometry = p.ros_pose_type == "odometry"
        # lockstep: the exact values the standard messages round (docs/hil.md), published first
        # (created before the others: a host that matched them knows of this one, Ros2Link._sim_ready)
        self.pub_sim = None
        if self.lockstep and p.ros_sim_state_topic:
            self.names["sim_state"] = r2.topic_name(p.ros_namespace, p.ros_sim_state_topic)
            self.pub_sim = self.node.create_publisher(JointState, self.names["sim_state"], state_qos)
        self.pub_js = self.node.create_publisher(JointState, self.names["joint_states"], state_qos)
        self.pub_pose = self.node.create_publisher(self._pose_type, self.names["pose"], state_qos)
        # raw: the commands are read from their CDR here (rclpy's conversion costs ~40 us a step)
        # and taken with their message info (the publisher's sequence number)
        self.sub = self.node.create_subscription(Float64MultiArray, self.names["commands"], self._on_command,
                                                 cmd_qos, raw=True)
        self.waiter = r2.Waiter(self.context, [self.sub])
        if not p.ros_profile:
            bad = r2.off_loopback(r2.bound_addresses(r2.socket_inodes() - before))
            if bad:
                self.close()
                raise ValueError(f"the DDS participant opened sockets beyond loopback ({', '.join(bad)})")

    @staticmethod
    def _make_pose_type(kind: str):
        if kind == "pose_stamped":
            from geometry_msgs.msg import PoseStamped

            return PoseStamped
        from nav_msgs.msg import Odometry

        return Odometry

    def describe(self) -> str:
        p = self.topics_from
        mode = f"lockstep, step {self.h:g} s" if self.lockstep else f"real time, period {self.period:g} s"
        return (f"ROS 2 robot emulator at ros2://{p.ros_domain_id}/{p.ros_namespace.strip('/')} ({mode}; pid "
                f"{os.getpid()}): commands {self.names['commands']}, state {self.names['joint_states']}, pose "
                f"{self.names['pose']} ({self._pose_type.__name__}), joints {', '.join(self.joints)}")

    # -- sessions ------------------------------------------------------------------------------
    def reset(self) -> None:
        """The plant back to its initial state, torques zero (a new host starts from there)."""
        self.plant = WmrPlant(self.params)
        self.torques = (0.0, 0.0)
        self._in_session = False
        self._last_seq = 0

    def _check_session(self) -> None:
        """The host of the session left (no publisher of the commands any more): reset, and
        publish the initial state at once (a lockstep host that connects next starts from it)."""
        if self._in_session and self.sub.get_publisher_count() == 0:
            self.reset()
            if self.lockstep:
                self._publish(int(round(self.plant.t * 1e9)))

    # -- commands ------------------------------------------------------------------------------
    def _take_commands(self) -> int:
        """Take every queued command (bounded); how many."""
        take, kind = self.sub.handle.take_message, self.sub.msg_type
        n = 0
        for _ in range(1000):
            got = take(kind, True)
            if got is None:
                break
            self._on_command(*got)
            n += 1
        return n

    def _on_command(self, raw: bytes, info: dict) -> None:
        taken = time.perf_counter()
        seq = info.get("publication_sequence_number") or 0
        if seq and seq <= self._last_seq:
            # a publisher numbering from 1 again: a new host whose arrival was not seen (it
            # started before the last one's departure was): it starts from the initial state
            self.reset()
        self._last_seq = max(seq, self._last_seq)
        source = info.get("source_timestamp") or 0
        if source:
            self.stats.command_age.add(max(time.time_ns() - source, 0) * 1e-9)
        try:
            data = r2.read_float64_array(raw)
        except (ValueError, struct.error, IndexError):
            data = ()
        if len(data) != 2 or not all(map(math.isfinite, data)):
            self.stats.ignored += 1
            return
        if not self._in_session:
            self._in_session = True
            self.stats.sessions += 1
        self.stats.commands += 1
        if max(abs(data[0]), abs(data[1])) > self.tau_max:
            self.stats.over_limit += 1
            data = (0.0, 0.0)
        self.torques = (float(data[0]), float(data[1]))
        self._last_command = taken
        if self.lockstep:
            self.plant.step(self.plant.t, self.h, self.torques[0], self.torques[1], 0.0, 0.0)
            self.stats.steps += 1
            self._publish(int(round(self.plant.t * 1e9)))
            self.stats.turnaround.add(time.perf_counter() - taken)

    # -- state ---------------------------------------------------------------------------------
    def _publish(self, stamp: int) -> None:
        """The state as joint_state_broadcaster and an odometry source publish it, packed here
        (r2.write_*: rclpy's message objects cost ~160 us per step to fill and convert)."""
        o = self.plant.outputs()
        if self.pub_sim is not None:
            self.pub_sim.publish(r2.write_joint_state(stamp, r2.SIM_STATE_OUTPUTS,
                                                      tuple(getattr(o, n) for n in r2.SIM_STATE_OUTPUTS), (), ()))
        effort = (o.tau_meas_r, o.tau_meas_l) if self.effort else ()
        self.pub_js.publish(r2.write_joint_state(stamp, self.joints, (o.theta_r, o.theta_l),
                                                 (o.dtheta_r, o.dtheta_l), effort))
        d, phi = self.params.d, o.phi
        # the axle midpoint (base_link's origin), heading as a quaternion
        pose7 = (o.x - d * math.cos(phi), o.y - d * math.sin(phi), 0.0, *r2.quaternion_of(phi))
        if self._odometry:
            data = r2.write_pose(stamp, "odom", pose7, child="base_link", twist6=(o.v, 0.0, 0.0, 0.0, 0.0, o.omega))
        else:
            data = r2.write_pose(stamp, "odom", pose7)
        self.pub_pose.publish(data)
        self.stats.published += 1

    # -- serving -------------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()

    def serve(self, duration: float | None = None) -> Ros2EmulatorStats:
        """Serve until :meth:`stop` or ``duration`` seconds of wall clock."""
        perf = time.perf_counter
        end = math.inf if duration is None else perf() + duration
        take, wait = self._take_commands, self.waiter.wait
        next_tick = perf() + self.period
        last_idle = -math.inf
        while not self._stop.is_set():
            now = perf()
            if now >= end:
                break
            if now - max(self._last_command, last_idle) >= IDLE_REPUBLISH:
                self._check_session()
                if self.lockstep:
                    self._publish(int(round(self.plant.t * 1e9)))
                last_idle = now
            if self.lockstep:
                if not take() and now - self._last_command >= self.spin:
                    wait(0.01)
                continue
            if now >= next_tick:
                self._tick(now)
                next_tick += self.period
                if now - next_tick > 0.1:   # fell far behind (suspended): do not burst
                    next_tick = now + self.period
                continue
            if not take():
                wait(next_tick - now)
        return self.stats

    def _tick(self, now: float) -> None:
        if now - self._last_command > self.watchdog and self.torques != (0.0, 0.0):
            self.torques = (0.0, 0.0)
            self.stats.watchdog += 1
        self.plant.step(self.plant.t, self.period, self.torques[0], self.torques[1], 0.0, 0.0)
        self.stats.steps += 1
        self._publish(time.time_ns())

    def to_dict(self, stopped_by: str | None = None) -> dict:
        """The counters and timing figures as plain JSON types (times in seconds), in the UDP
        emulator's summary format."""
        p, st = self.topics_from, self.stats
        return {"format": "wmr-cosim-emulator-summary", "version": 1,
                "address": f"ros2://{p.ros_domain_id}/{p.ros_namespace.strip('/')}", "transport": "ros2",
                "mode": "lockstep" if self.lockstep else "realtime",
                "period": self.h if self.lockstep else self.period, "stopped_by": stopped_by,
                "counters": st.counters(), "turnaround": st.turnaround.figures(),
                "command_age": st.command_age.figures(),
                "scheduling": self.rt.describe() if self.rt is not None else self._scheduling}

    def write_summary(self, path, stopped_by: str | None = None):
        import json
        from pathlib import Path

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(stopped_by), indent=2) + "\n")
        return path

    def realtime_text(self) -> str:
        """The real-time settings it got, in words."""
        if self.rt is None:
            return "normal scheduling"
        return "; ".join([self.rt.text()] + self.rt.notes)

    def close(self) -> None:
        import rclpy

        if self.rt is not None:
            self._scheduling = self.rt.describe()   # for the summary written after close
            self.rt.restore()
            self.rt = None

        node, self.node = getattr(self, "node", None), None
        if node is not None:
            node.destroy_node()
        if self.context.ok():
            rclpy.shutdown(context=self.context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
