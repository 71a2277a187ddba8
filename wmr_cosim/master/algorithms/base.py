"""The interface of a master algorithm: which order the instances step in, and one macro step."""
from __future__ import annotations

from typing import Callable, ClassVar


class Algorithm:
    """A fixed-step master algorithm.

    The execution calls :meth:`order` once, then :meth:`prepare` once after every instance is
    initialized, and then the function it returns once per macro step ``k`` (from ``t_k`` to
    ``t_{k+1}``). That function sets inputs, steps and reads outputs of the instances due at
    ``k`` (``k % decimation == 0``) through the adapters' transfer calls, keeps
    ``ex.current`` = [instance, FMI call] up to date for error messages, and lets
    :class:`~wmr_cosim.master.instance.FmuCallRaised` and fmpy's ``FMICallException`` through.
    It samples the time inside FMU calls into ``ex.timer``.
    """

    #: the name in system files
    name: ClassVar[str] = ""
    #: True if the step tests each instance's outputs for NaN/inf itself (after its getReal);
    #: else the execution's finiteness watch does it per step or per block of recorded rows.
    checks_outputs_itself: ClassVar[bool] = False

    def order(self, system) -> list[str]:
        """The instances in the order they step in."""
        raise NotImplementedError

    def prepare(self, ex) -> Callable[[int], None]:
        """The macro-step function over execution ``ex`` (see the class docstring)."""
        raise NotImplementedError


def step_plan(ex) -> list[tuple]:
    """Per instance in stepping order, everything a macro step touches, bound once:
    (adapter, name, decimation, decimation * h, setters, getters, component, fmi2DoStep,
    start and end of its real outputs in the global array)."""
    h = ex.h
    return [(a, a.name, a.decimation, a.decimation * h, a.setters, a.getters, a.comp,
             a.do_step_function(), a.real_slice[0], a.real_slice[1]) for a in ex.ordered]
