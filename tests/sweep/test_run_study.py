"""Running studies: a LocalCluster equals serial runs value for value, a killed worker
loses nothing, an interrupted study resumes, a finished one is skipped.

The serial reference instantiates every FMU per run (``reuse=False``, as ``wmr-cosim
run`` does); the cluster's workers reset and reuse theirs, so equality also checks that
fmi2Reset restores every FMU completely.
"""
from __future__ import annotations

import os
import signal
import time

import pytest

from wmr_cosim.sweep import read_table, run_study

from .conftest import LOOPBACK_HTTP, STUDY_20, needs_pyarrow, same_rows

@pytest.mark.slow
@needs_pyarrow
def test_local_cluster_equals_serial_runs(write_study, serial_reference, tmp_path):
    path = write_study(STUDY_20 % "cluster.parquet")
    res = run_study(path, workers=2, progress=False)
    assert res.executed == 20 and res.skipped == 0 and res.failed == 0
    same_rows(read_table(tmp_path / "cluster.parquet"), serial_reference)
    assert len({r["worker"] for r in res.rows}) == 2
    assert res.figure is not None and res.figure.stat().st_size > 0
    # Finished: a rerun starts no cluster and runs nothing.
    again = run_study(path, workers=2, figure=False)
    assert again.executed == 0 and again.skipped == 20


@pytest.mark.slow
def test_killed_worker_loses_no_finished_run(write_study, serial_reference, tmp_path):
    # Either table format: without pyarrow the study writes killed.csv.
    path = write_study(STUDY_20 % "killed.parquet")
    from wmr_cosim.sweep import load_study

    table = load_study(path).output
    killed = []

    def kill_one_worker(row, n_done, client):
        if n_done == 3 and not killed:
            pids = client.run(os.getpid)
            pid = sorted(pids.values())[0]
            killed.append(pid)
            os.kill(pid, signal.SIGKILL)
            # Everything finished so far is in the table already.
            assert len(read_table(table)) == 3

    res = run_study(path, workers=2, on_result=kill_one_worker, figure=False)
    assert killed and res.executed == 20 and res.failed == 0
    same_rows(read_table(res.table), serial_reference)


def test_interrupted_study_resumes(write_study, serial_reference, tmp_path):
    path = write_study(STUDY_20 % "resumed.csv")

    def interrupt(row, n_done, client):
        if n_done == 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(path, workers=0, on_result=interrupt, figure=False)
    assert len(read_table(tmp_path / "resumed.csv")) == 6
    res = run_study(path, workers=0, figure=False)
    assert res.executed == 14 and res.skipped == 6
    rows = read_table(tmp_path / "resumed.csv")
    # CSV round trip: floats written with repr, so values are exact.
    same_rows(rows, serial_reference)


def test_random_study_runs_and_draws_a_box_plot(write_study, tmp_path):
    path = write_study("""
        [study]
        stop = 1.0
        metrics_from = 0.5
        samples = 2
        seed = 3
        output = "{out}/random.csv"
        [systems]
        IAFC = "{systems}/iafc_circle.toml"
        "F&L" = "{systems}/fl_circle.toml"
        [parameters.payload]
        set = "plant.payload_mass"
        distribution = "uniform"
        low = 0.0
        high = 10.0
    """)
    res = run_study(path, workers=0)
    assert res.executed == 4 and res.failed == 0
    assert res.figure == tmp_path / "random.png" and res.figure.stat().st_size > 0
    payloads = {r["system"]: [] for r in res.rows}
    for r in res.rows:
        payloads[r["system"]].append(r["payload"])
    assert payloads["IAFC"] == payloads["F&L"]


@pytest.mark.slow
def test_existing_scheduler(write_study, tmp_path):
    from distributed import LocalCluster

    path = write_study(STUDY_20 % "remote.parquet")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      **LOOPBACK_HTTP) as cluster:
        from wmr_cosim.sweep import load_study

        study = load_study(path)
        study.runs = study.runs[:4]
        res = run_study(study, scheduler=cluster.scheduler_address, figure=False)
    assert res.executed == 4 and res.failed == 0


def test_a_failing_run_is_an_error_row_and_the_study_goes_on(write_study, tmp_path):
    path = write_study("""
        [study]
        stop = 1.0
        metrics_from = 0.5
        output = "{out}/failing.csv"
        [systems]
        IAFC = "{systems}/iafc_circle.toml"
        [parameters.in_min]
        set = "controller.IN_min"
        values = [0.5, 0.12]
    """)
    # IN_min = 0.5 is inside its own FMI range but above IN_max = 0.36: the FMU refuses it
    res = run_study(path, workers=0, figure=False)
    bad, good = res.rows
    assert bad["status"] == "error" and res.failed == 1
    assert "controller" in bad["message"] and "must exceed IN_min = 0.5" in bad["message"]
    assert good["status"] == "ok" and good["avg_pct"] > 0
    # an error row is finished too: a rerun does not retry it
    assert run_study(path, workers=0, figure=False).executed == 0


@pytest.mark.slow
def test_a_cluster_left_without_workers_stops_the_study_with_a_message(write_study, tmp_path, monkeypatch):
    from distributed import LocalCluster

    from wmr_cosim.sweep.backends import dask_backend
    from wmr_cosim.master.errors import UserError

    monkeypatch.setattr(dask_backend, "NO_WORKERS_TIMEOUT", 1.0)
    # 8 s runs (about 0.3 s each): the 18 left cannot all be done before the retirement lands
    path = write_study((STUDY_20 % "orphan.csv").replace("stop = 1.0", "stop = 8.0"))

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      **LOOPBACK_HTTP) as cluster:
        def retire_all(row, n_done, client):
            # Scaled to no workers, and waited for: retire_workers refuses now and then to retire
            # a worker that holds a result no other worker can take (then the study finished
            # all 20 runs, and this test failed in CI).
            if n_done == 2:
                cluster.scale(0)
                deadline = time.monotonic() + 20.0
                while client.nthreads() and time.monotonic() < deadline:
                    time.sleep(0.02)
                assert not client.nthreads(), "the worker did not go"

        with pytest.raises(UserError, match=r"^no Dask worker on the scheduler for 1 s \(\d+ runs "
                                            r"not done\); start workers and rerun"):
            run_study(path, scheduler=cluster.scheduler_address, on_result=retire_all, figure=False)
    assert 2 <= len(read_table(tmp_path / "orphan.csv")) < 20


@pytest.mark.slow
def test_a_studys_own_cluster_serves_http_on_loopback_at_a_port_the_os_chose(write_study):
    # Not on 8787 of every interface (distributed's default): a second study, a notebook's
    # cluster or a test run beside it holding 8787 would make distributed warn (an error under
    # pytest), and the scheduler's metrics would be open beyond this machine.
    from wmr_cosim.sweep import load_study

    study = load_study(write_study(STUDY_20 % "http.csv"))
    study.runs = study.runs[:2]
    seen = []

    def where(row, n_done, client):
        server = client.cluster.scheduler.http_server
        seen.append((server.address, server.port))

    res = run_study(study, workers=1, figure=False, on_result=where)
    assert res.executed == 2 and res.failed == 0
    (address, port), _ = seen
    assert address == "127.0.0.1" and port != 8787
