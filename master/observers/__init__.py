"""Observers: what the execution calls around the macro steps (recording, checks, timing, pacing).

Adding one: a module here with an :class:`~.base.Observer` subclass, and one entry in
:data:`OBSERVERS` (the order is the order of their hooks within a step and a block).
"""
from __future__ import annotations

from .base import Observer
from .finiteness import FinitenessWatch
from .pacing import Pacer
from .progress import Progress
from .recorder import RowRecorder
from .timing import FmuTimer

#: In hook order: NaN/inf is found before a row is recorded or flushed.
OBSERVERS: list[type[Observer]] = [FmuTimer, FinitenessWatch, RowRecorder, Progress, Pacer]

__all__ = ["OBSERVERS", "Observer", "FinitenessWatch", "FmuTimer", "Pacer", "Progress", "RowRecorder"]
