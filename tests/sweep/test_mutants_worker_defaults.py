"""The defaults and times of a run and a study (issue 30: the last survivors of the sweep's
worker and runner): a run reuses the systems its worker loaded unless told not to (the Dask task
calls ``execute_run(run)``), a study does so by default, a study's figure is drawn from the
study itself, and the wall times are the time the call took (never more). FMU-free, with the
stand-ins of test_mutants_worker."""
from __future__ import annotations

import time

from wmr_cosim.sweep import runner, worker

from .test_mutants_worker import a_run, a_study, recording, state_for, system_of  # noqa: F401 (fixtures)


def test_a_run_reuses_its_workers_systems_by_default(system_of):
    worker.execute_run(a_run(), state=state_for(system_of.system))
    assert [c[3] for c in system_of.calls] == [True]
    worker.execute_run(a_run(), reuse=False, state=state_for(system_of.system))
    assert [c[3] for c in system_of.calls] == [True, False]


def test_a_runs_wall_time_is_the_time_it_took(system_of):
    t0 = time.perf_counter()
    row = worker.execute_run(a_run(), state=state_for(system_of.system))
    took = time.perf_counter() - t0
    assert row["status"] == "ok" and 0.0 <= row["wall_time"] <= took


def test_a_study_reuses_by_default_and_draws_its_figure_from_the_study(tmp_path, recording, monkeypatch):
    drawn = []
    monkeypatch.setattr(runner, "summary_figure",
                        lambda study, rows: drawn.append((study, len(rows))) or tmp_path / "f.png")
    study = a_study(tmp_path)
    t0 = time.perf_counter()
    res = runner.run_study(study, workers=0, progress=False)
    took = time.perf_counter() - t0
    assert drawn == [(study, 3)] and res.figure == tmp_path / "f.png"
    assert recording[1].options.reuse is True
    assert 0.0 <= res.wall_time <= took
