"""Observers: what the execution calls around the macro steps (recording, checks, timing, pacing).

Adding one: a module here with an :class:`~.base.Observer` subclass, and one entry in
:data:`OBSERVERS` (the order is the order of their hooks within a step and a block).
"""
from __future__ import annotations

from .base import Observer
from .finiteness import FinitenessWatch
from .links import LinkCounters
from .pacing import Pacer
from .progress import Progress
from .recorder import RowRecorder
from .timing import FmuTimer

#: In hook order: NaN/inf is found before a row is recorded or flushed; the pacer's wait comes
#: after every observer's block work (see Execution._loop).
OBSERVERS: list[type[Observer]] = [FmuTimer, FinitenessWatch, RowRecorder, Progress, Pacer, LinkCounters]

__all__ = ["OBSERVERS", "Observer", "FinitenessWatch", "FmuTimer", "LinkCounters", "Pacer", "Progress",
           "RowRecorder"]
