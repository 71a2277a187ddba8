"""The results rows: one row per macro step into the recorder, handed on a block at a time."""
from __future__ import annotations

from .base import Observer


class RowRecorder(Observer):
    """Copies the recorded values of ``t_{k+1}`` into row ``k + 1`` after each macro step and
    flushes the recorder (CSV writer or memory) after each block."""

    def started(self) -> None:
        ex = self.ex
        layout, data, stats, recorder = ex.layout, ex.recorder.data, ex.stats, ex.recorder
        t0, h = ex.t0, ex.h
        vreal, values = layout.values["r"], layout.values
        rec_take, rec_cols, rec_other = layout.rec_take, layout.rec_cols, layout.rec_other
        n_take = len(rec_take)
        one_copy = layout.real_identity and not rec_other
        real_block = layout.real_block

        def on_step(k: int) -> None:
            t_next = t0 + (k + 1) * h
            if one_copy:
                data[k + 1, 0] = t_next
                data[k + 1, 1:] = vreal
            else:
                row = data[k + 1]
                row[0] = t_next
                if real_block:
                    vreal.take(rec_take, out=row[1:1 + n_take])
                else:
                    row[rec_cols] = vreal[rec_take]
                for col, kind, j in rec_other:
                    row[col] = values[kind][j]
            recorder.rows = k + 2
            stats.steps = k + 1
            stats.t_end = t_next

        self.on_step = on_step

    def block(self, rows: int, final: bool = False) -> None:
        if not final:   # the last rows go to disk when the recorder closes
            self.ex.recorder.flush()
