"""Hardware in the loop, host side: the link a ``RemotePlant`` FMU drives, and its parameters.

The transport interface and the parameters of every transport are :mod:`.hil_link`; one file
per transport: :mod:`.hil_udp` (:class:`HilLink`, wmr-cosim's UDP protocol 2; its wire is
:mod:`.hil_wire`) and :mod:`.hil_ros2` (:class:`~.hil_ros2.Ros2Link`, the topics of a ROS 2
ros2_control robot; rclpy is imported only when such a link is made). :func:`open_link` makes
the link ``HilParams.transport`` names. Everything is re-exported here, so
``wmr_cosim.components.hil`` stays the one place to import the HIL host side from; what a robot
must do is ``docs/hil.md``.
"""
from __future__ import annotations

from . import hil_ros2
from .hil_link import (COUNTER_DESCRIPTIONS, COUNTERS, MODES, TRANSPORTS, HardwareLink,  # noqa: F401
                       HardwareLinkLost, HilParams, LatencyHistogram, RequirementMissing, format_us, is_loopback,
                       read_key)
from .hil_udp import REPLY_SPIN, HilLink, new_session_id  # noqa: F401
from .hil_wire import (COMMAND, FLAG_AUTH, FLAG_LOCKSTEP, FLAG_RESET, HELLO, KIND_NAMES,  # noqa: F401
                       MAX_SIZE, MEASUREMENT, MEASUREMENT_VALUES, COMMAND_VALUES, OK, QUERY, REFUSALS,
                       REFUSED_AUTH_REQUIRED, REFUSED_AUTH_UNSUPPORTED, REFUSED_BUSY, REFUSED_H, REFUSED_MODE,
                       REFUSED_STEP, REFUSED_TIME_BACKWARDS, REFUSED_TIME_JUMP, REFUSED_TORQUE, SEQ_MOD, SIZES,
                       STOP, TAG_SIZE, V1_HEADER, VERSION, WELCOME, WELCOME_VALUES, HEADER, Message, PacketError, pack,
                       pack_command, pack_measurement, pack_v1_query, peek_v1, seq_newer, seq_next, unpack)


def open_link(params: HilParams, initial) -> HardwareLink:
    """The link of ``params.transport`` (not yet connected): UDP binds its socket here; ROS 2
    imports rclpy and creates its node here (a missing rclpy: one line saying what to install)."""
    if params.transport == "ros2":
        return hil_ros2.Ros2Link(params, initial)
    return HilLink(params, initial)
