"""``wmr-cosim emulate-hardware``: serve the plant behind the RemotePlant UDP protocol, with fault
injection (:mod:`wmr_cosim.hil.emulator`, imported when it runs)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wmr_cosim.master.errors import UserError

from .common import add_debug


def register(sub) -> None:
    """Add ``emulate-hardware`` to the subparsers ``sub``."""
    eh = sub.add_parser("emulate-hardware", help="serve the plant behind the RemotePlant UDP protocol "
                        "(docs/hil.md), with fault injection")
    eh.add_argument("--transport", choices=("udp", "ros2"), default="udp",
                    help="udp: wmr-cosim's protocol 2 (default); ros2: a ROS 2 node with a ros2_control "
                    "robot's topics (docs/hil.md, Pointing RemotePlant at a ROS 2 robot)")
    eh.add_argument("--port", type=_port, default=None, metavar="P",
                    help="UDP port (0: any free port; printed); required with --transport udp")
    eh.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, loopback only)")
    eh.add_argument("--lockstep", action="store_true", help="step once per command (default: real time)")
    eh.add_argument("--period", type=float, default=1e-3, metavar="S", help="real-time plant step [s] (default 0.001)")
    eh.add_argument("--loss", type=float, default=0.0, metavar="PCT", help="percent of datagrams dropped, each way")
    eh.add_argument("--delay", type=float, default=0.0, metavar="S", help="delay of every reply [s]")
    eh.add_argument("--jitter", type=float, default=0.0, metavar="S", help="extra uniform random delay [s]")
    eh.add_argument("--disconnect-at", type=float, default=None, metavar="T",
                    help="emulator time [s] from which the link is dead")
    eh.add_argument("--seed", type=int, default=0, help="seed of the fault generator")
    eh.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S s of wall clock")
    eh.add_argument("--params-from", type=Path, default=None, metavar="SYSTEM.toml",
                    help="take the plant parameters of instance 'plant' from a system file")
    eh.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="set a WmrPlant parameter (repeatable; after --params-from)")
    eh.add_argument("--priority", type=int, default=10, metavar="P",
                    help="SCHED_FIFO priority while serving, when the OS allows it (0: normal; default 10)")
    eh.add_argument("--cpu", type=int, default=None, metavar="N", help="pin the emulator to CPU N")
    eh.add_argument("--spin", type=float, default=2.5e-4, metavar="S",
                    help="spin (poll without sleeping) this long before each tick or expected command "
                         "[s] (default 0.00025; 0: always sleep)")
    eh.add_argument("--summary", type=Path, metavar="FILE.json", help="write the emulator's counters and "
                    "timing as JSON when it stops")
    add_robot_options(eh)
    add_ros2_options(eh)
    add_debug(eh)
    eh.set_defaults(handler=_cmd_emulate_hardware)


def add_robot_options(p) -> None:
    """The robot side's limits and key (docs/hil.md, protocol version 2)."""
    from wmr_cosim.hil.robot import RobotConfig

    d = RobotConfig()
    for name, unit, what in (("tau_max", "N m", "largest |torque| per wheel taken"),
                             ("max_step", "s", "largest step h taken"),
                             ("max_time_jump", "s", "lockstep: largest catch-up ahead of the robot's clock"),
                             ("watchdog", "s", "real time: no COMMAND for this long -> zero torque"),
                             ("session_timeout", "s", "nothing from the host for this long ends its session")):
        p.add_argument("--" + name.replace("_", "-"), type=float, default=getattr(d, name), metavar="X",
                       help=f"{what} [{unit}] (default {getattr(d, name):g})")
    p.add_argument("--key-file", type=Path, default=None, metavar="FILE",
                   help="a key shared with the host (at least 16 bytes): every datagram authenticated")
    p.add_argument("--allow-unauthenticated", action="store_true",
                   help="allow binding beyond loopback without a key")


def add_ros2_options(p) -> None:
    """--transport ros2: the topics, joints and domain, named and defaulted as RemotePlant's."""
    from wmr_cosim.components.hil_link import HilParams

    d = HilParams()
    g = p.add_argument_group("--transport ros2 (defaults: RemotePlant's ros_* parameters)")
    g.add_argument("--step", type=float, default=1e-3, metavar="S",
                   help="lockstep: the plant's step per command [s] (the system's step; default 0.001)")
    for name in ("ros_domain_id", "ros_namespace", "ros_command_topic", "ros_joint_state_topic",
                 "ros_pose_topic", "ros_pose_type", "ros_joints", "ros_profile", "ros_sim_state_topic"):
        g.add_argument("--" + name.replace("_", "-"), type=type(getattr(d, name)), default=getattr(d, name),
                       metavar="X", help=f"as RemotePlant's {name} (default {getattr(d, name)!r})")
    g.add_argument("--no-effort", action="store_true",
                   help="publish JointState without efforts (a robot without torque sensing)")


def robot_options(args) -> dict:
    """The keyword arguments of HardwareEmulator for add_robot_options' options."""
    from wmr_cosim.components.hil import read_key

    try:
        key = read_key(str(args.key_file), "--key-file") if args.key_file is not None else None
    except ValueError as e:
        raise UserError(str(e)) from None
    return {"tau_max": args.tau_max, "max_step": args.max_step, "max_time_jump": args.max_time_jump,
            "watchdog": args.watchdog, "session_timeout": args.session_timeout, "key": key,
            "allow_unauthenticated": args.allow_unauthenticated}


def _port(text: str) -> int:
    """A UDP port for argparse: 0-65535."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is not a UDP port; give 1-65535 (0: any free port)")
    return port


def _cmd_emulate_hardware(args) -> int:
    from wmr_cosim.hil.emulator import HardwareEmulator, make_params, plant_params_from

    values = plant_params_from(args.params_from) if args.params_from else {}
    for item in args.set:
        key, eq, value = item.partition("=")
        if not eq:
            raise UserError(f"--set {item!r}: expected NAME=VALUE, e.g. --set phi0=1.54")
        values[key.strip()] = value.strip()
    if args.transport == "ros2":
        return _serve_ros2(args, make_params(values))
    if args.port is None:
        raise UserError("emulate-hardware: give --port P (0: any free port) for --transport udp")
    try:
        emu = HardwareEmulator(make_params(values), host=args.host, port=args.port, lockstep=args.lockstep,
                               period=args.period, loss=args.loss, delay=args.delay, jitter=args.jitter,
                               disconnect_at=args.disconnect_at, seed=args.seed, priority=args.priority,
                               cpu=args.cpu, spin=args.spin, freeze_gc=True, **robot_options(args))
    except OSError as e:
        raise UserError(f"emulate-hardware: cannot bind udp://{args.host}:{args.port} ({e.strerror or e})") from None
    except ValueError as e:
        raise UserError(f"emulate-hardware: {e}") from None
    why = _serve_until_stopped(emu, args.duration, emu.realtime_setup)
    _write_summary(emu, args.summary, why)
    _say(f"wmr-cosim: emulator stopped ({why}): {emu.stats.summary()}")
    return 0


def _write_summary(emu, path, why: str) -> None:
    """--summary FILE.json (UDP or ROS 2 emulator): its counters; a warning if it cannot."""
    if path is None:
        return
    try:
        emu.write_summary(path, stopped_by=why)
    except OSError as e:
        print(f"wmr-cosim: warning: cannot write the summary {path} ({e.strerror or e})", file=sys.stderr)


def _serve_ros2(args, params) -> int:
    """emulate-hardware --transport ros2: the node of wmr_cosim.hil.emulator_ros2 until SIGTERM,
    Ctrl-C or --duration; its counters on the last line."""
    from wmr_cosim.components.hil_link import HilParams, RequirementMissing
    from wmr_cosim.hil.emulator_ros2 import Ros2Emulator

    try:
        topics = HilParams(transport="ros2", **{n: getattr(args, n) for n in (
            "ros_domain_id", "ros_namespace", "ros_command_topic", "ros_joint_state_topic", "ros_pose_topic",
            "ros_pose_type", "ros_joints", "ros_profile", "ros_sim_state_topic")})
        emu = Ros2Emulator(params, lockstep=args.lockstep, period=args.period, step=args.step, topics=topics,
                           effort=not args.no_effort, tau_max=args.tau_max, watchdog=args.watchdog,
                           priority=args.priority, cpu=args.cpu, spin=args.spin)
    except RequirementMissing as e:   # names the command itself
        raise UserError(str(e)) from None
    except ValueError as e:
        raise UserError(f"emulate-hardware --transport ros2: {e}") from None
    why = _serve_until_stopped(emu, args.duration, emu.realtime_text)
    _write_summary(emu, args.summary, why)
    _say(f"wmr-cosim: emulator stopped ({why}): {emu.stats.summary()}")
    return 0


def _serve_until_stopped(emu, duration, timing) -> str:
    """Serve ``emu`` (UDP or ROS 2) after its two start lines until ``duration``, SIGTERM or
    Ctrl-C; returns which of them ended it ("duration", "SIGTERM", "Ctrl-C" or "stop")."""
    import signal

    why = ["duration"] if duration is not None else ["stop"]

    def on_sigterm(signum, frame):
        why[0] = "SIGTERM"
        emu.stop()

    old_term = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        with emu:
            try:
                _say(f"wmr-cosim: {emu.describe()}; Ctrl-C stops")
                _say(f"wmr-cosim: emulator timing: {timing()}")
                emu.serve(duration=duration)
            except KeyboardInterrupt:
                why[0] = "Ctrl-C"
    finally:
        signal.signal(signal.SIGTERM, old_term)
    return why[0]


def _say(line: str) -> None:
    """A line on stdout, flushed; a reader that went away (a closed pipe) is not an error."""
    try:
        print(line, flush=True)
    except (BrokenPipeError, ValueError):
        try:   # no "Exception ignored" when the interpreter flushes stdout at exit
            import os

            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
