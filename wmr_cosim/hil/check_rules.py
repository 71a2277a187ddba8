"""The rules of ``wmr-cosim check-hardware`` (:mod:`.check`; the client: :mod:`.check_client`): one function per row of the table.

Each rule opens a session of its own (:meth:`~.check_client.Checker.fresh`), drives the robot and
raises :class:`~.check_client.Observed` with what it saw when the robot broke the rule; otherwise it
returns what it saw. Lockstep rules read the reply to each message; real-time rules watch the
stream for a few periods.
"""
from __future__ import annotations

import secrets
import time

from wmr_cosim.components import hil_wire as w

from .check_client import T1, T2, Observed, Session, describe, need, tau, torques_are

NAN, INF = float("nan"), float("inf")


# -- helpers of both modes ---------------------------------------------------------------------
def wait_s(chk, periods: int = 20) -> float:
    return periods * chk.period + chk.reply_timeout


def take(chk, s: Session, torques=T1, **kw):
    """A COMMAND the robot must take: lockstep, its reply (ack = seq, code 0, time + h); real
    time, the stream acknowledges it and reports its torques. Returns that measurement."""
    if chk.lockstep:
        t, seq = s.t, kw.get("seq", w.seq_next(s.seq))
        m = s.step(torques, **kw)
        need(m is not None, f"no reply to COMMAND seq {seq}")
        need(m.code == w.OK and m.ack == seq and abs(m.time - (t + s.h)) <= 1e-9,
             f"reply {describe(m)} (expected ack {seq}, code 0, t {t + s.h:.6g})")
        return m
    seq = s.send_command(torques, **kw)
    s.taken_at = time.perf_counter()
    m = s.until(lambda m: m.ack == seq, wait_s(chk))
    need(m is not None, f"no MEASUREMENT acknowledged COMMAND seq {seq} within {wait_s(chk):.3g} s")
    need(m.code == w.OK, f"COMMAND seq {seq} refused: {describe(m)}")
    s.seq = seq
    m2 = m if torques_are(m, torques) else s.until(lambda m: torques_are(m, torques), wait_s(chk, 5))
    need(m2 is not None, f"acknowledged, but tau_meas {tau(m)} is not the command's {torques[:2]}")
    return m2


def refused(chk, s: Session, torques, code: int, **kw):
    """A COMMAND the robot must refuse with ``code`` (ack = its seq); returns the measurement."""
    seq = s.send_command(torques, **kw)
    if chk.lockstep:
        m = s.reply()
    else:
        m = s.until(lambda m: m.ack == seq, wait_s(chk))
    need(m is not None and m.ack == seq, f"no MEASUREMENT acknowledging COMMAND seq {seq} ({describe(m)})")
    need(m.code == code, f"COMMAND seq {seq}: {describe(m)} (expected code {code})")
    s.seq = seq
    return m


def unaffected(chk, s: Session, ack: int, torques=T1, clock=None) -> str:
    """The session goes on as it was: lockstep, a QUERY answers ack and the clock unchanged;
    real time, the stream keeps acknowledging ``ack`` with ``torques`` held."""
    if chk.lockstep:
        q = s.query()
        need(q is not None, "the session's QUERY was not answered afterwards")
        clk = s.t if clock is None else clock
        need(q.ack == ack and abs(q.time - clk) <= 1e-9,
             f"afterwards QUERY: {describe(q)} (expected ack {ack}, t {clk:.6g}, not stepped)")
        return f"QUERY after: ack {q.ack}, t {q.time:.6g}"
    # watch before the watchdog can zero the torques of the last COMMAND taken
    left = s.taken_at + 0.8 * chk.limits["watchdog"] - time.perf_counter()
    ms = [m for m in s.peer.collect(max(5 * chk.period, min(wait_s(chk, 10), left)), w.MEASUREMENT)
          if m.session == s.id]
    need(ms, "the stream stopped")
    bad = [m for m in ms if m.ack != ack or not torques_are(m, torques)]
    if bad:
        raise Observed(f"stream: {describe(bad[0])} (expected ack {ack}, tau_meas {torques[:2]})")
    return f"stream after: {len(ms)} measurements, ack {ack}, tau_meas {tau(ms[-1])}"


def silent(chk, s: Session, what: str) -> None:
    """Lockstep: nothing came back to ``s``'s peer (real time: no message of another kind or
    with another session id than the stream's)."""
    if chk.lockstep:     # (a late WELCOME of this session's HELLO resent is no answer)
        got = [m for m in s.peer.collect(chk.reply_timeout) if not (m.kind == w.WELCOME and m.session == s.id)]
        if got:
            raise Observed(f"{what}: answered with {describe(got[0])}")


def other_id(s: Session) -> int:
    return (s.id + 1) % w.SEQ_MOD or 1


# -- the session -------------------------------------------------------------------------------
def handshake(chk) -> None:
    def fn():
        s = chk.fresh()
        m = s.welcome
        need(bool(m.flags & w.FLAG_LOCKSTEP) == chk.lockstep, f"WELCOME flags 0x{m.flags:04x} differ from the probe's")
        period, *limits = m.values
        need(period == 0.0 if chk.lockstep else period > 0.0, f"period {period:g} s")
        need(all(v > 0.0 for v in limits), f"limits {limits}")
        return (f"code 0, session {s.id:08x}, " + ("lockstep" if chk.lockstep else f"period {period:g} s")
                + ", " + ", ".join(f"{k} {v:g}" for k, v in zip(w.WELCOME_VALUES[1:], limits)))
    chk.row("HELLO / WELCOME", "WELCOME code 0 with the HELLO's session id, the robot's LOCKSTEP flag, its "
            "period (0 in lockstep) and limits > 0", fn)


def first_measurement(chk) -> None:
    def fn():
        s = chk.fresh()
        m = s.query() if chk.lockstep else s.reply(wait_s(chk))
        need(m is not None, "no MEASUREMENT after the WELCOME")
        need(m.seq == 1 and m.ack == 0 and m.code == 0, describe(m))
        if chk.lockstep:
            need(m.time == 0.0, f"{describe(m)} (RESET at t = 0: expected t 0)")
        return describe(m)
    chk.row("first MEASUREMENT", "the session's first MEASUREMENT (the QUERY's answer in lockstep) has seq 1, "
            "ack 0, code 0" + (", t = the HELLO's time" if chk.lockstep else ""), fn)


def command(chk) -> None:
    def fn():
        s = chk.fresh()
        m1 = take(chk, s)
        if chk.lockstep:
            need(torques_are(m1, T1), f"tau_meas {tau(m1)} is not the command's {T1[:2]}")
            m2 = take(chk, s)
            need(m2.seq == w.seq_next(m1.seq), f"measurement seq {m1.seq} then {m2.seq}")
            return f"replies ack 1, 2, t {m1.time:.6g}, {m2.time:.6g}, tau_meas {tau(m2)}"
        return f"acknowledged: {describe(m1)}"
    chk.row("COMMAND taken", ("one reply per COMMAND: ack = seq, code 0, t = time + h, seq +1, tau_meas = "
                              "the torques") if chk.lockstep else
            "the stream acknowledges it (ack = seq) within 20 periods, tau_meas = its torques", fn)


def resent_hello(chk) -> None:
    def fn():
        s = chk.fresh()
        take(chk, s)
        m = s.hello()     # the same session id: its WELCOME was lost
        need(m is not None and m.code == 0, f"resent HELLO answered with {describe(m)}")
        if chk.lockstep:
            s.t = chk.h   # the HELLO set the host's time back to 0: the robot's clock is at h
        return "WELCOME code 0; " + unaffected(chk, s, 1)
    chk.row("resent HELLO", "WELCOME again, nothing reset (ack, clock and torques kept)", fn)


def duplicate(chk) -> None:
    def fn():
        s = chk.fresh()
        m1 = take(chk, s)
        raw = s.peer.raw
        s.peer.drain()
        s.send_command(T2, seq=1, t=0.0)   # the same seq, other torques: must not be taken
        if chk.lockstep:
            m = s.reply()
            need(m is not None, "no reply to the resent COMMAND (lockstep: the cached reply again)")
            need(s.peer.raw == raw, f"resent COMMAND answered with {describe(m)}, not the cached {describe(m1)}")
        return ("the cached reply again; " if chk.lockstep else "") + unaffected(chk, s, 1)
    chk.row("duplicate COMMAND", ("the same seq again: the cached reply byte for byte, not stepped"
                                  if chk.lockstep else "the same seq again: ignored") +
            " (other torques in it not taken)", fn)


def older(chk) -> None:
    def fn():
        s = chk.fresh()
        take(chk, s)
        take(chk, s)
        s.peer.drain()
        for seq in (1, 0):
            s.send_command(T2, seq=seq, t=s.t)
        silent(chk, s, "COMMAND seq 1 or 0")
        return "dropped; " + unaffected(chk, s, 2)
    chk.row("older COMMAND", "seq older than the last taken, or 0: dropped (no reply, not applied)", fn)


def wrap(chk) -> None:
    def fn():
        s = chk.fresh()
        chain = (1, 0x7FFFFFFF, 0xFFFFFFFE, 0xFFFFFFFF, 1, 2)
        for seq in chain:
            take(chk, s, seq=seq)
        s.peer.drain()
        s.send_command(T2, seq=0xFFFFFFFF, t=s.t)
        silent(chk, s, "COMMAND seq 2^32 - 1 after the wrap")
        return "taken: " + ", ".join(map(str, chain)) + "; 4294967295 after 2 dropped; " + unaffected(chk, s, 2)
    chk.row("seq wrap at 2^32", "seq 1, 2^31 - 1, 2^32 - 2, 2^32 - 1, 1, 2 all taken (serial-number order); "
            "2^32 - 1 after them dropped", fn)


def query(chk) -> None:
    def fn():
        s = chk.fresh()
        m1 = take(chk, s)
        raw = s.peer.raw
        q = s.query()
        need(q is not None, "no answer to QUERY")
        need(q.ack == 1 and q.time == m1.time and q.seq == w.seq_next(m1.seq), f"QUERY: {describe(q)}")
        s.peer.drain()
        s.send_command(T1, seq=1, t=0.0)
        m = s.reply()
        need(m is not None and s.peer.raw == raw, f"the resent COMMAND after the QUERY: {describe(m)}")
        return f"QUERY: {describe(q)}; the cached reply unchanged"
    chk.row("QUERY", "a MEASUREMENT of the current state: ack = last seq, not stepped, seq +1; the cached "
            "reply unchanged", fn)


def reset(chk) -> None:
    def fn():
        s = chk.fresh()
        m0 = s.query()
        need(m0 is not None, "no answer to QUERY")
        for _ in range(5):
            last = take(chk, s, (20.0, 10.0, 0.0, 0.0))
        s2 = Session(chk, chk.a, True)
        m = s2.hello(reset=False, t=0.0)
        need(m is not None and m.code == 0, f"HELLO without RESET: {describe(m)}")
        chk.current = s2
        q = s2.query()
        need(q is not None and q.time == last.time and q.values == last.values,
             f"without RESET: {describe(q)} (expected the state at t {last.time:.6g} kept)")
        s3 = Session(chk, chk.a, True)
        need(s3.hello(reset=True, t=7.5) is not None, "no WELCOME to a HELLO with RESET at t = 7.5")
        chk.current = s3
        q3 = s3.query()
        need(q3 is not None and q3.time == 7.5 and q3.values == m0.values,
             f"RESET at t = 7.5: {describe(q3)} (expected the initial state at t 7.5)")
        return "without RESET the state and clock kept; with RESET the initial state at t = 7.5"
    chk.row("RESET", "HELLO with RESET: the initial state, the clock at the HELLO's time; without: the "
            "state and clock kept", fn)


# -- limits ------------------------------------------------------------------------------------
def torque_limit(chk) -> None:
    tm = chk.limits["tau_max"]

    def fn():
        s = chk.fresh()
        take(chk, s)
        for torques in ((1.5 * tm, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, -1.5 * tm)):
            m = refused(chk, s, torques, w.REFUSED_TORQUE)
            need(max(map(abs, tau(m))) <= tm, f"over-limit torque applied: {describe(m)}")
            if chk.lockstep:
                need(m.time == s.t, f"refused but stepped: {describe(m)}")
        after = unaffected(chk, s, s.seq, (0.0, 0.0)) if not chk.lockstep else ""
        take(chk, s)
        return "code 16 twice; " + (after or "then a COMMAND in limits taken")
    chk.row("torque above tau_max", f"|tau_r| or |tau_d_l| = 1.5 tau_max ({1.5 * tm:g} N m): MEASUREMENT code "
            "16, ack = seq, " + ("not stepped" if chk.lockstep else "zero torque held") + "; the session goes on",
            fn)


def nonfinite(chk) -> None:
    def fn():
        s = chk.fresh()
        take(chk, s)
        s.peer.drain()
        seq = s.seq
        for values, t in (((s.h, NAN, 0.0, 0.0, 0.0), None), ((INF, 1.0, 1.0, 0.0, 0.0), None),
                          ((s.h, *T2), NAN)):
            seq = w.seq_next(seq)
            s.peer.send(s.pack(w.COMMAND, seq, t, values))
        silent(chk, s, "a non-finite COMMAND")
        return "dropped; " + unaffected(chk, s, 1)
    chk.row("non-finite values", "COMMAND with a NaN torque, h = inf, or time NaN: dropped (no reply, not "
            "taken)", fn)


def step_limit(chk) -> None:
    ms = chk.limits["max_step"]

    def fn():
        s = chk.fresh()
        take(chk, s)
        clock = s.t
        for h in (0.0, -s.h, 2.0 * ms):
            refused(chk, s, T2, w.REFUSED_H, h=h)
        return "code 17 three times; " + unaffected(chk, s, s.seq, (0.0, 0.0), clock=clock)
    chk.row("h <= 0 or h > max_step", f"COMMAND h = 0, -h, 2 max_step ({2 * ms:g} s): code 17, "
            + ("not stepped" if chk.lockstep else "zero torque held"), fn)


def time_limits(chk) -> None:
    jump = min(chk.limits["max_time_jump"], 10000 * chk.h)

    def fn():
        s = chk.fresh()
        take(chk, s)
        clock = s.t
        refused(chk, s, T1, w.REFUSED_TIME_JUMP, t=clock + jump + 10 * s.h)
        refused(chk, s, T1, w.REFUSED_TIME_BACKWARDS, t=clock - 3 * s.h)
        s.t = clock + 3 * s.h       # commands lost: the robot catches up with the last torques
        m = take(chk, s)
        return f"code 18, code 19; catch-up over 3 h: {describe(m)}"
    chk.row("time jumps", f"COMMAND time > max_time_jump ahead ({jump + 10 * chk.h:g} s): code 18; 3 h before "
            "the clock: code 19; 3 h ahead: caught up, t = time + h", fn)


def first_h(chk) -> None:
    def fn():
        s = Session(chk, chk.a, False)
        if chk.current is not None:
            chk.current.stop()
        m = s.hello(h=0.0)
        need(m is not None and m.code == 0, f"HELLO with h = 0: {describe(m)}")
        chk.current = s
        bad = 2 * chk.period if 2 * chk.period <= chk.limits["max_step"] else 0.5 * chk.period
        m = refused(chk, s, T1, w.REFUSED_STEP, h=bad)
        return f"{describe(m)}; " + unaffected(chk, s, 1, (0.0, 0.0))
    chk.row("first COMMAND's h", "HELLO h = 0, then a first COMMAND whose h is not the period: code 2, "
            "not applied", fn)


# -- the handshake's refusals ------------------------------------------------------------------
def refused_hello(chk, rule: str, expected: str, code: int, **hello) -> None:
    def fn():
        if chk.current is not None:
            chk.current.stop()
            chk.current = None
        time.sleep(0.002)
        s = Session(chk, chk.a, hello.pop("lockstep", chk.lockstep))
        m = s.hello(**hello)
        need(m is not None, "no WELCOME")
        need(m.code == code, f"WELCOME code {m.code} (expected {code})")
        need(bool(m.flags & w.FLAG_LOCKSTEP) == chk.lockstep, f"WELCOME flags 0x{m.flags:04x}: not the robot's mode")
        b = chk.fresh(chk.second())      # the refused HELLO opened no session: another host is served
        return f"WELCOME code {m.code}; then another host's HELLO accepted (session {b.id:08x})"
    chk.row(rule, expected, fn)


def mode_mismatch(chk) -> None:
    other = "real time" if chk.lockstep else "lockstep"
    refused_hello(chk, "mode mismatch", f"a HELLO in {other}: WELCOME code 1 with the robot's LOCKSTEP flag; "
                  "no session opened", w.REFUSED_MODE, lockstep=not chk.lockstep, h=0.0)


def hello_step(chk) -> None:
    h = 2 * chk.limits["max_step"] if chk.lockstep else 2 * chk.period
    refused_hello(chk, "HELLO step", f"a HELLO with h = {h:g} s (" + ("> max_step" if chk.lockstep else
                  "not the period") + "): WELCOME code 2; no session opened", w.REFUSED_STEP, h=h)


# -- strangers ---------------------------------------------------------------------------------
def busy(chk) -> None:
    def fn():
        s = chk.fresh()
        take(chk, s)
        b = Session(chk, chk.second(), chk.lockstep)
        m = b.hello()
        need(m is not None, "the second host's HELLO got no WELCOME")
        need(m.code == w.REFUSED_BUSY, f"the second host's HELLO: WELCOME code {m.code} (expected 3, busy)")
        return f"WELCOME code 3 to {b.peer.sock.getsockname()[0]}; " + unaffected(chk, s, 1)
    chk.row("second session refused", "while a session is open, another host's HELLO: WELCOME code 3 (busy) "
            "with its id; the session goes on", fn)


def second_sender(chk) -> None:
    def fn():
        s = chk.fresh()
        take(chk, s)
        b = chk.second()
        for data in (s.pack(w.COMMAND, 2, s.t, (s.h, *T2)), s.pack(w.COMMAND, 60, s.t, (s.h, *T2)),
                     s.pack(w.QUERY), s.pack(w.STOP, 2)):
            b.send(data)
        after = unaffected(chk, s, 1)
        got = b.recv(chk.reply_timeout if chk.lockstep else 0.0)
        need(got is None, f"the stranger got {describe(got)}")
        if chk.lockstep:
            m = take(chk, s)     # seq 2: not taken from the stranger, so new, and stepped now
            need(torques_are(m, T1), f"seq 2 after the stranger's: {describe(m)}")
        return f"nothing to {b.sock.getsockname()[0]}:{b.sock.getsockname()[1]}; {after}"
    chk.row("second sender", "COMMAND, QUERY, STOP with the session's id from another address or port: "
            "dropped, no reply, the session unaffected", fn)


def wrong_session(chk) -> None:
    def fn():
        s = chk.fresh()
        take(chk, s)
        s.peer.drain()
        bad = other_id(s)
        for data in (s.pack(w.COMMAND, 2, s.t, (s.h, *T2), session=bad), s.pack(w.QUERY, session=bad),
                     s.pack(w.STOP, 2, session=bad)):
            s.peer.send(data)
        if chk.lockstep:
            silent(chk, s, "a message with another session id")
        after = unaffected(chk, s, 1)
        return f"dropped; {after}"
    chk.row("wrong session id", "COMMAND, QUERY, STOP from the peer's address and port with another id: "
            "dropped, the session unaffected", fn)


def malformed(chk) -> None:
    def fn():
        s = chk.fresh()
        take(chk, s)
        s.peer.drain()
        good = s.pack(w.COMMAND, 2, s.t, (s.h, *T2), key=None)
        bad = [b"XMRH" + good[4:], good[:4] + bytes([3]) + good[5:], good[:4] + bytes([1]) + good[5:],
               good + b"\0", good[:-8], good[:6] + (0x0100 | s.mode_flag).to_bytes(2, "little") + good[8:],
               bytes(good[:5]) + bytes([9]) + good[6:],
               w.pack_measurement(s.id, 1, 0, 0.0, [0.0] * 16), w.pack(w.WELCOME, s.id, 0, 0.0, [1.0] * 6)]
        for data in bad:
            s.peer.send(data)
        if chk.lockstep:
            silent(chk, s, "a malformed datagram")
        return f"{len(bad)} dropped; " + unaffected(chk, s, 1)
    chk.row("malformed datagrams", "bad magic, version 3 or 1, a byte more or 8 less, an unknown flag, kind 9, "
            "a MEASUREMENT or WELCOME from the host: dropped, the session unaffected", fn)


def stop_replay(chk) -> None:
    def fn():
        s = chk.fresh()
        take(chk, s)
        take(chk, s)
        s.peer.drain()
        s.peer.send(s.pack(w.STOP, 1))
        silent(chk, s, "STOP seq 1")
        return "dropped; " + unaffected(chk, s, 2)
    chk.row("STOP replayed", "a STOP whose seq is not newer than the last COMMAND: dropped, the session "
            "goes on", fn)


def stop(chk) -> None:
    def fn():
        s = chk.fresh()
        take(chk, s)
        s.stop()
        chk.current = None
        time.sleep(2 * chk.period + 0.01)
        s.peer.drain()
        s.peer.send(s.pack(w.QUERY))
        s.peer.send(s.pack(w.COMMAND, 2, s.t, (s.h, *T2)))
        got = s.peer.recv(wait_s(chk, 10))
        need(got is None, f"after STOP: {describe(got)} (expected nothing)")
        b = chk.fresh(chk.second())
        return f"no reply, nothing after it (QUERY, COMMAND unanswered); another host then served ({b.id:08x})"
    chk.row("STOP", "no reply; the session ends (zero torque" + ("" if chk.lockstep else ", streaming stops")
            + "): its QUERY and COMMAND unanswered, another host's HELLO accepted", fn)


def new_session_same_peer(chk) -> None:
    def fn():
        s = chk.fresh()
        take(chk, s)
        s2 = Session(chk, chk.a, chk.lockstep)     # the host restarted: the same address and port
        m = s2.hello()
        need(m is not None and m.code == 0, f"a new id from the peer: {describe(m)}")
        chk.current = s2
        s.peer.drain()
        s.peer.send(s.pack(w.COMMAND, 2, s.t, (s.h, *T2)))
        if chk.lockstep:
            silent(chk, s, "a COMMAND of the ended session")
            q = s2.query()
            need(q is not None and q.ack == 0 and q.seq == 1, f"the new session's QUERY: {describe(q)}")
            return f"WELCOME code 0; the old id dropped; new session: {describe(q)}"
        m = s2.reply(wait_s(chk))
        need(m is not None and m.ack == 0, f"the new session's stream: {describe(m)}")
        late = [x for x in s.peer.collect(wait_s(chk, 5), w.MEASUREMENT) if x.session == s.id]
        if late:
            raise Observed(f"the old session still streams: {describe(late[0])}")
        return f"WELCOME code 0; stream of the new session from {describe(m)}; the old one stopped"
    chk.row("new session, same peer", "a HELLO with a new id from the peer's address and port ends the old "
            "session and opens one (seq and ack from scratch)", fn)


def replayed_hello(chk) -> None:
    def fn():
        s = chk.fresh()
        s.stop()
        chk.current = None
        time.sleep(0.005)
        s.peer.drain()
        m = s.hello()
        if m is not None and m.code == 0:
            chk.current = s
        need(m is None or m.code != 0, "a replayed HELLO reopened the ended session (WELCOME code 0)")
        return "no WELCOME" if m is None else f"refused: WELCOME code {m.code}"
    chk.row("replayed HELLO", "a HELLO with the id of a session that ended: no WELCOME code 0", fn)


# -- real time ---------------------------------------------------------------------------------
def streaming(chk) -> None:
    dur = max(0.2, 100 * chk.period)

    def fn():
        s = chk.fresh()
        b = Session(chk, chk.second(), chk.lockstep)
        b.hello()    # busy: the stranger is known to the robot now
        ms = [m for m in s.peer.collect(dur, w.MEASUREMENT) if m.session == s.id]
        n = dur / chk.period
        need(0.5 * n <= len(ms) <= 1.5 * n, f"{len(ms)} measurements in {dur:g} s (period {chk.period:g} s)")
        gaps = [(a.seq, c.seq) for a, c in zip(ms, ms[1:]) if c.seq != w.seq_next(a.seq)]
        if gaps:
            raise Observed(f"seq {gaps[0][0]} then {gaps[0][1]}")
        got = [m for m in b.peer.collect(0.0) if m.kind == w.MEASUREMENT]
        if got:
            raise Observed(f"the stranger got {describe(got[0])}")
        return f"{len(ms)} in {dur:g} s, seq +1 each, none to the stranger"
    chk.row("streaming", "a MEASUREMENT after every period (0.5-1.5 x the count), seq +1 each, to the peer "
            "only", fn)


def watchdog(chk) -> None:
    wd = chk.limits["watchdog"]

    def fn():
        s = chk.fresh()
        take(chk, s)
        sent = time.perf_counter()
        b = chk.second()
        end = sent + wd + max(0.05, 20 * chk.period) + chk.reply_timeout
        zero = None
        while zero is None and time.perf_counter() < end:
            b.send(s.pack(w.COMMAND, 2, 0.0, (s.h, *T1)))   # a stranger's commands must not refresh it
            m = s.reply(0.005)
            if m is not None and torques_are(m, (0.0, 0.0)):
                zero = time.perf_counter() - sent
        need(zero is not None, f"torques still held {end - sent:.3g} s after the last COMMAND (watchdog {wd:g} s)")
        need(zero >= 0.5 * wd, f"zeroed after {1e3 * zero:.1f} ms, before half the watchdog ({1e3 * wd:g} ms)")
        need(s.reply(wait_s(chk)) is not None, "the stream stopped with the watchdog")
        return f"zero torque {1e3 * zero:.1f} ms after the last COMMAND, streaming goes on"
    chk.row("watchdog", f"no COMMAND for watchdog ({1e3 * wd:g} ms; a stranger's do not count): zero torque "
            f"within max(50 ms, 20 periods) + {1e3 * chk.reply_timeout:g} ms after it, the stream goes on", fn)


def session_timeout(chk) -> None:
    st = chk.limits["session_timeout"]

    def fn():
        need(st <= 30.0, f"session_timeout {st:g} s: too long to check here")
        s = chk.fresh()
        take(chk, s)
        chk.current = None
        time.sleep(st + 0.3)
        if not chk.lockstep:
            s.peer.drain()
            late = [m for m in s.peer.collect(wait_s(chk, 10), w.MEASUREMENT) if m.session == s.id]
            need(not late, f"still streaming {st + 0.3:g} s after the host went silent")
        b = chk.fresh(chk.second())
        return f"after {st + 0.3:g} s of silence another host was served ({b.id:08x})"
    chk.row("session timeout", f"a host silent for session_timeout ({st:g} s): the session ends"
            + ("" if chk.lockstep else ", the stream stops"), fn)


# -- the key -----------------------------------------------------------------------------------
def auth(chk) -> None:
    if chk.key is None:
        other = secrets.token_bytes(32)
        refused_hello(chk, "key: tagged HELLO", "the robot has no key: a tagged HELLO gets the untagged WELCOME "
                      "code 5", w.REFUSED_AUTH_UNSUPPORTED, key=other)
        return
    refused_hello(chk, "key: untagged HELLO", "the robot has a key: an untagged HELLO gets the untagged WELCOME "
                  "code 4", w.REFUSED_AUTH_REQUIRED, key=None)

    def fn():
        s = chk.fresh()
        take(chk, s)
        s.peer.drain()
        s.peer.send(s.pack(w.COMMAND, 2, s.t, (s.h, *T2), key=secrets.token_bytes(32)))
        silent(chk, s, "a COMMAND with a wrong tag")
        return "dropped; " + unaffected(chk, s, 1)
    chk.row("key: wrong tag", "a COMMAND of the session with a wrong tag: dropped, the session unaffected", fn)


COMMON = (handshake, first_measurement, command, resent_hello, duplicate, older, wrap, torque_limit, nonfinite,
          step_limit, mode_mismatch, hello_step, busy, second_sender, wrong_session, malformed, stop_replay, stop,
          new_session_same_peer, replayed_hello, auth)
LOCKSTEP = (query, reset, time_limits)
REALTIME = (first_h, streaming, watchdog)


def rules(chk) -> list:
    """The rules for the robot's mode, in the order of the table (the session timeout last)."""
    extra = LOCKSTEP if chk.lockstep else REALTIME
    return [lambda r=r: r(chk) for r in (*COMMON[:10], *extra, *COMMON[10:], session_timeout)]

