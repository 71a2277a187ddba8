"""The NaN/inf watch: a run stops at the first non-finite output, naming instance and variable.

With every real value recorded (the default) and an algorithm that does not test outputs
itself, NaN/inf outputs are looked for in the recorded rows, a block at a time before the
block goes to the CSV, instead of once per macro step (a dot product per step costs 0.6 us,
a block test 0.02 us per row). The first bad row is reported exactly as the per-step test
would have done it (the first instance in execution order, its time) and the rows from it on
are dropped, so the results on disk are the same. In between, the FMUs may have stepped on
with the bad value: ours refuse a non-finite input at once, and then the failed call is
attributed back to the output (:meth:`FinitenessWatch.explain_failure`).
"""
from __future__ import annotations

import math

import numpy as np

from .base import Observer


class FinitenessWatch(Observer):
    def __init__(self, ex):
        super().__init__(ex)
        ex.finiteness = self
        self.by_rows = ex.layout.real_identity and not ex.algorithm.checks_outputs_itself
        self.checked = 1   # rows before this one are known finite

    def check_instance(self, adapter, when: float, vals=None) -> None:
        """Raise for the instance's first non-finite real output in ``vals`` (default: the
        current outputs)."""
        from ..errors import nonfinite_output

        vals = self.ex.layout.values["r"] if vals is None else vals
        a, b = adapter.real_slice
        if b > a:
            bad = [nm for nm, v in zip(adapter.real_names, vals[a:b]) if not math.isfinite(v)]
            if bad:
                self.ex.stats.stopped_by = "error"
                raise nonfinite_output(self.ex, adapter.name, bad[0],
                                       vals[a + adapter.real_names.index(bad[0])], when,
                                       adapter.last_error())

    def started(self) -> None:
        if self.by_rows or self.ex.algorithm.checks_outputs_itself:
            return
        ex = self.ex
        vreal, ordered, check = ex.layout.values["r"], ex.ordered, self.check_instance
        t0, h = ex.t0, ex.h
        isfinite = math.isfinite

        def on_step(k: int) -> None:
            # One cheap test per macro step over every output (a NaN or inf makes the dot
            # product non-finite); the per-instance check, in execution order, then names the
            # first instance that produced it.
            if not isfinite(vreal @ vreal):
                t = t0 + k * h
                for adapter in ordered:
                    check(adapter, t + h)

        self.on_step = on_step

    def check_rows(self, end: int) -> None:
        ex = self.ex
        start = self.checked
        if end <= start:
            return
        data, n_real = ex.recorder.data, ex.layout.n_real
        ok = np.isfinite(data[start:end, 1:1 + n_real]).all(axis=1)
        if ok.all():
            self.checked = end
            return
        bad = start + int(np.argmin(ok))
        ex.recorder.rows = bad
        ex.stats.steps, ex.stats.t_end = bad - 1, ex.t0 + (bad - 1) * ex.h
        for adapter in ex.ordered:
            self.check_instance(adapter, ex.t0 + bad * ex.h, data[bad, 1:1 + n_real])

    def block(self, rows: int, final: bool = False) -> None:
        if self.by_rows:
            self.check_rows(rows)

    def explain_failure(self, t: float, interrupted: bool = False) -> None:
        """Before a failed call or an interrupt is reported: raise instead for a NaN/inf output
        that explains it (in a row not yet checked, or among this macro step's outputs)."""
        ex = self.ex
        if not ex.ordered:
            return
        if self.by_rows:
            self.check_rows(ex.recorder.rows)
        if interrupted:
            return
        vreal = ex.layout.values["r"]
        with np.errstate(over="ignore"):
            energy = float(vreal @ vreal)
        if not math.isfinite(energy):
            for adapter in ex.ordered:
                self.check_instance(adapter, t + ex.h)
