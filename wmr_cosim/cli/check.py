"""``wmr-cosim check-hardware``: drive a robot side through every rule of protocol v2 and print a
pass/fail table (:mod:`wmr_cosim.hil.check`, imported when it runs). Exit 0 when every rule
passes, 1 when one fails, 2 on a user error (no reply, a bad key file: one line)."""
from __future__ import annotations

from pathlib import Path

from wmr_cosim.master.errors import UserError

from .common import add_debug
from .hil import _port


def register(sub) -> None:
    """Add ``check-hardware`` to the subparsers ``sub``."""
    ch = sub.add_parser("check-hardware", help="check a robot side against protocol v2 (docs/hil.md): "
                        "a pass/fail table, one row per rule")
    ch.add_argument("--host", default="127.0.0.1", help="the robot's address (default 127.0.0.1)")
    ch.add_argument("--port", type=_port, required=True, metavar="P", help="the robot's UDP port")
    ch.add_argument("--key-file", type=Path, default=None, metavar="FILE",
                    help="the key shared with the robot (at least 16 bytes)")
    ch.add_argument("--mode", choices=("lockstep", "realtime", "both"), default="both",
                    help="the mode the robot must run (default both: either, the rules of the one its "
                         "WELCOME names)")
    ch.add_argument("--reply-timeout", type=float, default=0.1, metavar="S",
                    help="how long to wait for an answer before calling it none [s] (default 0.1)")
    add_debug(ch)
    ch.set_defaults(handler=_cmd_check_hardware)


def _cmd_check_hardware(args) -> int:
    from wmr_cosim.components.hil import read_key
    from wmr_cosim.hil.check import check_hardware, table

    if args.port == 0:
        raise UserError("check-hardware: --port 0 names no robot; give the port it listens on")
    if not 0.0 < args.reply_timeout <= 10.0:
        raise UserError(f"check-hardware: --reply-timeout must be in (0, 10] s, got {args.reply_timeout:g}")
    try:
        key = read_key(str(args.key_file), "--key-file") if args.key_file is not None else None
    except ValueError as e:
        raise UserError(str(e)) from None
    mode, rows = check_hardware(args.host, args.port, key=key, mode=args.mode, reply_timeout=args.reply_timeout)
    print(f"wmr-cosim check-hardware: udp://{args.host}:{args.port}, {mode}, protocol v2"
          f"{', key' if key else ''}", flush=True)
    print(table(rows))
    failed = [r.rule for r in rows if not r.ok]
    print(f"{len(rows) - len(failed)} of {len(rows)} rules passed" + (f"; failed: {', '.join(failed)}" if failed else ""),
          flush=True)
    return 1 if failed else 0
