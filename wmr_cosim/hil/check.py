"""A conformance check of a robot side of protocol v2 (``wmr-cosim check-hardware``, docs/hil.md).

:func:`check_hardware` drives the robot through every rule of the spec with a client of its own
(:mod:`.check_client`: the codec of :mod:`wmr_cosim.components.hil_wire` on UDP sockets of the
checker) and the rules of :mod:`.check_rules`, and returns one :class:`~.check_client.Row` per
rule (rule, expected, observed, pass); :func:`table` formats them.
"""
from __future__ import annotations

import socket

from wmr_cosim.errors import UserError

from . import check_rules
from .check_client import Checker, Row

__all__ = ["check_hardware", "table", "Row"]


def check_hardware(host: str, port: int, *, key: bytes | None = None, mode: str = "both",
                   reply_timeout: float = 0.1) -> tuple[str, list[Row]]:
    """Check the robot at ``host``:``port``; returns (its mode, the rows). ``mode``: the mode
    the robot must run ("lockstep", "realtime"), or "both": either (the rows of its own)."""
    try:
        infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except OSError as e:
        raise UserError(f"check-hardware: cannot resolve the host {host!r} ({e})") from None
    chk = Checker(infos[0][4], key=key, reply_timeout=reply_timeout)
    try:
        chk.probe()
        robot_mode = "lockstep" if chk.lockstep else "realtime"
        if mode not in ("both", robot_mode):
            chk.rows.append(Row("mode", f"the robot runs in {mode} (--mode {mode})",
                                f"its WELCOME says {robot_mode}", False))
            return robot_mode, chk.rows
        for rule in check_rules.rules(chk):
            rule()
        return robot_mode, chk.rows
    finally:
        chk.close()


def table(rows: list[Row], width: int = 44) -> str:
    """The rows as a text table (expected and observed wrapped to ``width`` characters)."""
    import textwrap

    rw = max([len("rule")] + [len(r.rule) for r in rows])
    lines = [f"{'rule':<{rw}}  {'expected':<{width}}  {'observed':<{width}}  result",
             f"{'-' * rw}  {'-' * width}  {'-' * width}  ------"]
    for r in rows:
        e = textwrap.wrap(r.expected, width) or [""]
        o = textwrap.wrap(r.observed, width) or [""]
        for i in range(max(len(e), len(o))):
            lines.append(f"{r.rule if i == 0 else '':<{rw}}  {e[i] if i < len(e) else '':<{width}}  "
                         f"{o[i] if i < len(o) else '':<{width}}  {('PASS' if r.ok else 'FAIL') if i == 0 else ''}".rstrip())
    return "\n".join(lines)

