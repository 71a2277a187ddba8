"""The one connection checker: the rules every connection obeys, for system files and SSP export.

A connection starts at an output, ends at an input of the same type, and no input is fed by
two connections. :class:`ConnectionChecker` checks these rules in that order, connection by
connection; its subclasses word the errors in their callers' terms (a system file's
:class:`~wmr_cosim.master.errors.UserError` in :mod:`wmr_cosim.master.system`, an
:class:`~wmr_cosim.master.ssp.SspError` in the SSP export) and may add rules of their own after
the type rule (:meth:`ConnectionChecker.check_types`) and after the feeding rule
(:meth:`ConnectionChecker.check_feed`).
"""
from __future__ import annotations

from typing import Any, Hashable


class ConnectionChecker:
    """Checks connections one by one; remembers which inputs are fed (:attr:`fed`).

    ``c`` is the caller's connection object, passed back to its messages; ``src`` and ``dst``
    are the variables at its ends, read through :meth:`causality` and :meth:`type`.
    """

    def __init__(self):
        #: ``{target key: the first connection feeding it}``.
        self.fed: dict[Hashable, Any] = {}

    def check(self, c, src, dst) -> None:
        """Every rule, in order: source, target, types, feeding."""
        self.check_source(c, src)
        self.check_target(c, dst)
        self.check_types(c, src, dst)
        self.check_feed(c, dst)

    def check_source(self, c, src) -> None:
        if self.causality(src) != "output":
            raise self.not_from_output(c, src)

    def check_target(self, c, dst) -> None:
        if self.causality(dst) != "input":
            raise self.not_into_input(c, dst)

    def check_types(self, c, src, dst) -> None:
        if self.type(src) != self.type(dst):
            raise self.type_mismatch(c, src, dst)

    def check_feed(self, c, dst) -> None:
        key = self.target(c)
        if key in self.fed:
            raise self.fed_twice(c, self.fed[key])
        self.fed[key] = c

    # -- how a caller's variables and connections are read ------------------------------

    def causality(self, variable) -> str:
        return variable.causality

    def type(self, variable) -> str:
        return variable.type

    def target(self, c) -> Hashable:
        """What identifies the input ``c`` feeds."""
        raise NotImplementedError

    # -- the caller's messages: each returns the exception to raise ------------------------

    def not_from_output(self, c, src) -> Exception:
        raise NotImplementedError

    def not_into_input(self, c, dst) -> Exception:
        raise NotImplementedError

    def type_mismatch(self, c, src, dst) -> Exception:
        raise NotImplementedError

    def fed_twice(self, c, first) -> Exception:
        raise NotImplementedError


def in_step_cycle_message(system, cycle: list, marked: list) -> str:
    """The one-line error for connections passed within the macro step that form a cycle of
    instances (``cycle``: ``[(a, b), ...]`` edges; ``marked``: the in-step connections): each
    connection of it with why it is passed within the step (written ``=>``, or its output
    depends on the producer's inputs at the same instant, as its FMU's ModelStructure declares),
    and what to do."""
    from wmr_cosim.fmi import feedthrough

    parts, written = [], False
    for a, b in cycle:
        for c in (c for c in marked if c.src_instance == a and c.dst_instance == b):
            if c.same_step:
                written = True
                parts.append(f"{c} (written '=>')")
                continue
            inputs = [i for i, outs in feedthrough(system.instances[a].model_description).items()
                      if c.src_variable in outs]
            parts.append(f"{c} ('{c.src_variable}' depends on {a}'s input"
                         f"{'s' if len(inputs) > 1 else ''} {', '.join(inputs)} at the same "
                         f"instant: the FMU's ModelStructure)")
    chain = " => ".join([a for a, _ in cycle] + [cycle[0][0]])
    advice = ["write '->' (the value at t_k) on a '=>' of it"] if written else []
    if system.sampling == "sampled":
        advice.append("use --sampling newest ([system] sampling = \"newest\": each input takes "
                      "the newest value when its instance steps)")
    advice.append("put a block with state in the cycle")
    return (f"{system.path}: with sampling = \"{system.sampling}\" these connections pass their "
            f"value within the macro step and form a cycle {chain}, so no instance can step "
            f"first: {'; '.join(parts)}; {', or '.join(advice)}")
