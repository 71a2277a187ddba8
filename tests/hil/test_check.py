"""``wmr-cosim check-hardware`` (issue 31): the emulator passes every rule in both modes; robots
that break one rule fail that rule's row (and only it) and the command exits 1; a robot that
does not answer is a one-line user error (exit 2)."""
from __future__ import annotations

import re
import socket

import pytest

from wmr_cosim.cli import main
from wmr_cosim.components import hil_wire as w
from wmr_cosim.hil.emulator import HardwareEmulator
from wmr_cosim.hil.robot import Robot

LOCKSTEP_RULES = {"HELLO / WELCOME", "first MEASUREMENT", "COMMAND taken", "resent HELLO", "duplicate COMMAND",
                  "older COMMAND", "seq wrap at 2^32", "torque above tau_max", "non-finite values",
                  "h <= 0 or h > max_step", "QUERY", "RESET", "time jumps", "mode mismatch", "HELLO step",
                  "second session refused", "second sender", "wrong session id", "malformed datagrams",
                  "STOP replayed", "STOP", "new session, same peer", "replayed HELLO", "key: tagged HELLO",
                  "session timeout"}
REALTIME_RULES = LOCKSTEP_RULES - {"QUERY", "RESET", "time jumps"} | {"first COMMAND's h", "streaming", "watchdog"}
ROW = re.compile(r"^(\S.*?)\s{2,}.*\s(PASS|FAIL)$")


def check(capsys, port: int, *extra: str) -> tuple[int, dict[str, str], str]:
    """Run check-hardware in this process: (exit status, {rule: PASS/FAIL}, stdout)."""
    status = main(["check-hardware", "--port", str(port), *extra])
    out = capsys.readouterr().out
    rows = dict(m.groups() for line in out.splitlines() if (m := ROW.match(line)))
    return status, rows, out


def test_the_emulator_passes_every_rule_in_lockstep(capsys, emulator):
    emu = emulator(lockstep=True, session_timeout=0.3)
    status, rows, out = check(capsys, emu.address[1], "--mode", "lockstep")
    print(out)
    assert set(rows) == LOCKSTEP_RULES
    assert status == 0 and set(rows.values()) == {"PASS"}
    assert f"{len(LOCKSTEP_RULES)} of {len(LOCKSTEP_RULES)} rules passed" in out


@pytest.mark.slow
def test_the_emulator_passes_every_rule_in_real_time(capsys, emulator_process):
    _, port = emulator_process("--session-timeout", "0.3")
    status, rows, out = check(capsys, port)      # --mode both: the robot's own mode
    print(out)
    assert "realtime" in out.splitlines()[0]
    assert set(rows) == REALTIME_RULES
    assert status == 0 and set(rows.values()) == {"PASS"}


@pytest.mark.slow
def test_the_emulator_passes_with_a_key(capsys, emulator, tmp_path):
    key = tmp_path / "key"
    key.write_bytes(b"0123456789abcdef0123456789abcdef")
    emu = emulator(lockstep=True, session_timeout=0.3, key=key.read_bytes())
    status, rows, out = check(capsys, emu.address[1], "--key-file", str(key))
    assert status == 0 and set(rows.values()) == {"PASS"}, out
    assert {"key: untagged HELLO", "key: wrong tag"} <= set(rows) and "key: tagged HELLO" not in rows


# -- robots that break a rule ------------------------------------------------------------------
class OverLimit(Robot):
    """Applies any torque (its WELCOME still says tau_max)."""

    def _command_refusal(self, m):
        code = super()._command_refusal(m)
        return w.OK if code == w.REFUSED_TORQUE else code


class IgnoresSessionId(Robot):
    """Takes a message from the peer's address and port whatever its session id."""

    def receive(self, data, addr, now):
        if self.state == "SESSION" and addr == self.peer and len(data) >= 12 and data[5] != w.HELLO:
            data = data[:8] + self.session.to_bytes(4, "little") + data[12:]
        return super().receive(data, addr, now)


class TakesStrangers(Robot):
    """Takes a message with the session's id from any address and port."""

    def receive(self, data, addr, now):
        if self.state == "SESSION" and addr != self.peer and data[5:6] != bytes([w.HELLO]):
            addr = self.peer
        return super().receive(data, addr, now)


class NoWatchdog(Robot):
    """Real time: holds the last torques for ever."""

    def tick(self, now):
        self.last_cmd_at = now
        return super().tick(now)


@pytest.mark.parametrize("robot, lockstep, broken", [
    (OverLimit, True, {"torque above tau_max"}),
    pytest.param(IgnoresSessionId, True, {"wrong session id", "new session, same peer"},   # the old id too
                 marks=pytest.mark.slow),
    pytest.param(TakesStrangers, True, {"second sender"}, marks=pytest.mark.slow),
    pytest.param(NoWatchdog, False, {"watchdog"}, marks=pytest.mark.slow),
])
def test_a_robot_that_breaks_a_rule_fails_that_row(capsys, robot, lockstep, broken):
    emu = HardwareEmulator(host="127.0.0.1", port=0, lockstep=lockstep, session_timeout=0.3)
    emu.robot = robot(emu._make_plant, emu.robot.config, emu.stats)
    emu.start_thread()
    try:
        status, rows, out = check(capsys, emu.address[1])
    finally:
        emu.stop()
        emu.join(5.0)
        emu.close()
    print(out)
    assert status == 1
    assert {rule for rule, result in rows.items() if result == "FAIL"} == broken
    assert f"{len(rows) - len(broken)} of {len(rows)} rules passed; failed: " in out


def test_a_robot_in_the_other_mode_fails_the_mode_row(capsys, emulator):
    emu = emulator(lockstep=True)
    status, rows, out = check(capsys, emu.address[1], "--mode", "realtime")
    assert status == 1 and rows == {"mode": "FAIL"}, out


def test_a_robot_that_does_not_answer_is_a_one_line_user_error(capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as mute:
        mute.bind(("127.0.0.1", 0))
        status = main(["check-hardware", "--port", str(mute.getsockname()[1])])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1
    assert "no reply from the robot at udp://127.0.0.1:" in err and "protocol 2" in err


@pytest.mark.parametrize("args, words", [
    (["--port", "0"], r"--port 0 names no robot"),
    (["--port", "1", "--reply-timeout", "0"], r"--reply-timeout must be in \(0, 10\] s"),
    (["--port", "1", "--key-file", "MISSING"], r"--key-file: cannot read the key file .*MISSING"),
    (["--port", "1", "--key-file", "SHORT"], r"--key-file: the key in .*SHORT has 5 bytes; give at least 16"),
])
def test_user_errors_are_one_line_exit_2(capsys, tmp_path, args, words):
    (tmp_path / "SHORT").write_text("short")
    args = [str(tmp_path / a) if a in ("MISSING", "SHORT") else a for a in args]
    status = main(["check-hardware", *args])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and re.search(words, err), err


def test_a_robot_with_a_key_tells_a_checker_without_one(capsys, emulator):
    emu = emulator(lockstep=True, key=b"k" * 32)
    status = main(["check-hardware", "--port", str(emu.address[1])])
    err = capsys.readouterr().err
    assert status == 2 and "requires a key: give --key-file" in err and len(err.strip().splitlines()) == 1
