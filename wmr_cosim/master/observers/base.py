"""The interface of an observer of a run."""
from __future__ import annotations

from typing import Callable


class Observer:
    """Hooks an execution calls; a subclass overrides the ones it needs.

    :meth:`create` decides whether the observer takes part in a run (None: it does not);
    :meth:`started` runs after the row at ``t0``, just before the first macro step;
    :attr:`on_step` (None, or a function of the step index ``k``) after every macro step,
    so it must be cheap; :meth:`block` after every block of ``ex.block_steps`` steps and
    at the end with ``final=True``; :meth:`finished` always, also after a failure.
    """

    #: after every macro step k: a function of k (bound once, the loop calls it directly)
    on_step: Callable[[int], None] | None = None

    def __init__(self, ex):
        self.ex = ex

    @classmethod
    def create(cls, ex) -> "Observer | None":
        return cls(ex)

    def started(self) -> None:
        pass

    def block(self, rows: int, final: bool = False) -> None:
        """``rows``: results rows recorded so far."""

    def finished(self) -> None:
        pass
