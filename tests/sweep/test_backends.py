"""The execution backends behind one interface: a backend registered by name runs a study
through the public API and writes the serial backend's table."""
from __future__ import annotations

import pytest

from wmr_cosim.master.errors import UserError
from wmr_cosim.sweep import BACKENDS, read_table, run_study

from .threads_backend import ThreadPoolBackend

#: 2 systems x 3 constant amplitudes = 6 runs of 1 s
STUDY_6 = """
    [study]
    stop = 1.0
    metrics_from = 0.5
    output = "{out}/%s"

    [systems]
    IAFC = "{systems}/iafc_circle.toml"
    "F&L" = "{systems}/fl_circle.toml"

    [parameters.constant]
    set = ["disturbance.constant_r", "disturbance.constant_l"]
    linspace = [0.0, 12.0, 3]
"""
#: What differs between two executions of the same run
TIMES = ("wall_time", "setup_time", "loop_time", "worker")


def _without_times(rows):
    return [{k: v for k, v in r.items() if k not in TIMES} for r in rows]


def test_a_registered_backend_writes_the_serial_backends_table(write_study, monkeypatch):
    monkeypatch.setitem(BACKENDS, "threads", ThreadPoolBackend)
    serial = run_study(write_study(STUDY_6 % "serial.csv", "serial.toml"), backend="serial", figure=False)
    seen = []
    path = write_study(STUDY_6 % "threads.csv", "threads.toml")
    threads = run_study(path, backend="threads", workers=3, figure=False,
                        on_result=lambda row, n, handle: seen.append(n))
    assert threads.executed == serial.executed == 6 and threads.failed == 0
    assert seen == [1, 2, 3, 4, 5, 6]
    rows = read_table(threads.table)
    assert [list(r) for r in rows] == [list(r) for r in read_table(serial.table)]   # column order
    assert _without_times(rows) == _without_times(read_table(serial.table))
    assert all(r["status"] == "ok" for r in rows)
    # Resumed like any other: a rerun through the same backend runs nothing.
    assert run_study(path, backend="threads", figure=False).skipped == 6


def test_workers_0_without_a_scheduler_is_the_serial_backend(write_study, monkeypatch):
    made = []

    class Recording:
        def __init__(self, study, options):
            made.append(options)

        def run(self, todo, finished):
            made.append(len(todo))

    monkeypatch.setitem(BACKENDS, "serial", Recording)
    res = run_study(write_study(STUDY_6 % "t.csv"), workers=0, reuse=False, figure=False)
    assert made[0].workers == 0 and made[0].scheduler is None and made[0].reuse is False
    assert made[1] == 6 and res.executed == 0


def test_an_unknown_backend_is_a_user_error(write_study):
    with pytest.raises(UserError, match=r"^unknown sweep backend 'ray'; the backends are serial, dask"):
        run_study(write_study(STUDY_6 % "t.csv"), backend="ray", figure=False)
