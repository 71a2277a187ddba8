"""A tqdm progress bar over the macro steps (after 1 s; by default only on a terminal)."""
from __future__ import annotations

import sys

from .base import Observer


class Progress(Observer):
    @classmethod
    def create(cls, ex):
        progress = ex.progress
        if progress is None:
            progress = sys.stderr.isatty()
        return cls(ex) if progress else None

    def started(self) -> None:
        from tqdm import tqdm

        # delay=1: runs shorter than about a second never show a bar.
        self.bar = tqdm(total=self.ex.n_steps, unit="step", delay=1.0, file=sys.stderr, leave=False,
                        mininterval=0.25)

    def block(self, rows: int, final: bool = False) -> None:
        self.bar.update(rows - 1 - self.bar.n)

    def finished(self) -> None:
        bar = getattr(self, "bar", None)
        if bar is not None:
            bar.close()
