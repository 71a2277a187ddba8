"""Every observer's ``finished`` runs at a run's end even when one before it fails: the pacer
gives the stepping thread's real-time priority and the frozen collector back after a recorder
or FMU timer that raised. Before, the first failing observer skipped the rest, and the
process (a user's Python session, a sweep worker) stayed at SCHED_FIFO."""
from __future__ import annotations

import gc
import os

import pytest

from wmr_cosim.master.observers import FmuTimer, RowRecorder
from wmr_cosim.master.system import load_system


@pytest.mark.parametrize("observer", [FmuTimer, RowRecorder])
def test_the_pacer_undoes_its_changes_after_an_observer_before_it_failed(mass_spring, monkeypatch, observer):
    real = observer.finished

    def fail(self):
        real(self)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(observer, "finished", fail)
    before = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    s = load_system(mass_spring(stop=0.1, step=0.005))
    with pytest.raises(OSError, match="No space left"):
        s.run(out=False, progress=False, realtime=4.0)
    assert gc.isenabled() and gc.get_freeze_count() == 0
    if before is not None:
        assert os.sched_getscheduler(0) == before
    assert s.stats.pacing["releases"] == 20   # the pacer's own report was made too
