"""Studies on real Dask clusters whose workers need nothing by hand.

The scheduler and workers are separate processes started from venvs made for the test
session (``tests/sweep/cluster.py``): workers from a venv holding only the wheel built
from this checkout, in a working folder of their own; the scheduler from a venv holding
only dask, distributed and numpy (it needs nothing of wmr-cosim).  Shown here:

- a study completes on two such workers and equals the serial run value for value, with
  the client's FMU and system folder renamed away before it starts (a worker uses the
  files shipped to it, never a client path);
- a worker killed mid-study (nanny and worker, for good) loses no run and runs none twice
  in the table, and a worker that joins mid-study gets the files and runs its share;
- a worker without wmr-cosim, or with another version of it, fails the study within
  seconds with one line naming it (exit 2 from the CLI) and stays alive; so does one that
  joins a running study.
"""
from __future__ import annotations

import os
import shutil
import socket
import time
from pathlib import Path

import pytest

from wmr_cosim import __version__
from wmr_cosim.sweep import load_study, read_table, run_study

from .conftest import ROOT, STUDY_20, SYSTEMS, same_rows, study_text

pytestmark = pytest.mark.slow


def _client_files(tmp_path: Path, sweep_dirs, output: str) -> Path:
    """A copy of the FMUs and systems in tmp_path/client and a STUDY_20 file using them."""
    fmus_src, _ = sweep_dirs
    client = tmp_path / "client"
    fmus = client / "fmus"
    shutil.copytree(fmus_src, fmus, ignore=shutil.ignore_patterns("*.stamp"))
    systems = client / "systems"
    systems.mkdir()
    for name in SYSTEMS:
        text = (ROOT / "systems" / f"{name}.toml").read_text()
        (systems / f"{name}.toml").write_text(text.replace("../build/fmus/", fmus.as_posix() + "/"))
    study = client / "study.toml"
    (tmp_path / "out").mkdir(exist_ok=True)
    study.write_text(study_text(STUDY_20 % output, tmp_path / "out", systems))
    return study


def test_two_wheel_workers_equal_serial_runs_without_the_clients_files(
        cluster_venvs, dask_cluster, serial_reference, sweep_dirs, tmp_path, capsys):
    dask_cluster.start_scheduler(cluster_venvs["bare"])
    for name in ("a", "b"):
        dask_cluster.start_worker(cluster_venvs["wheel"], name)
    dask_cluster.wait_for_workers(2)

    study = load_study(_client_files(tmp_path, sweep_dirs, "two.parquet"))
    # Nothing the client has on disk is there any more: a worker using a client path fails.
    (tmp_path / "client").rename(tmp_path / "client-gone")
    t = time.perf_counter()
    res = run_study(study, scheduler=dask_cluster.address, figure=False)
    wall = time.perf_counter() - t
    assert res.executed == 20 and res.failed == 0
    rows = read_table(res.table)   # two.parquet, or two.csv without pyarrow
    same_rows(rows, serial_reference)
    host = socket.gethostname()
    assert len({r["worker"] for r in rows}) == 2 and f"{host}:{os.getpid()}" not in {r["worker"] for r in rows}
    # The files went to each worker's own local directory, keyed by content hash.
    shipped = {p.name for p in (tmp_path / "cluster").glob("local-*/**/wmr-cosim-files/*/*")}
    assert {"WmrPlant.fmu", "IafcController.fmu", "FlController.fmu", "iafc_circle.toml"} <= shipped
    with capsys.disabled():
        print(f"\n  two-worker cluster (wheel venvs): 20 runs of 1 s in {wall:.2f} s "
              f"(venvs: {', '.join(f'{k} {v:.1f} s' for k, v in cluster_venvs['times'].items())})")


def test_a_worker_killed_mid_study_loses_no_run_and_a_new_one_gets_the_files(
        cluster_venvs, dask_cluster, serial_reference, sweep_dirs, tmp_path):
    dask_cluster.start_scheduler(cluster_venvs["bare"])
    for name in ("a", "b"):
        dask_cluster.start_worker(cluster_venvs["wheel"], name)
    dask_cluster.wait_for_workers(2)
    study = load_study(_client_files(tmp_path, sweep_dirs, "killed.csv"))
    seen = {}

    def on_result(row, n_done, client):
        if n_done == 3 and not seen:
            seen["before"] = set(client.run(os.getpid).values())
            # A third worker joins the running study (the files plugin reaches it on joining) ...
            dask_cluster.start_worker(cluster_venvs["wheel"], "c")
            client.wait_for_workers(3, timeout=90)
            # ... and worker a goes away for good while it runs a task.
            dask_cluster.kill_worker("a")
            seen["in_table"] = len(read_table(tmp_path / "out" / "killed.csv"))

    res = run_study(study, scheduler=dask_cluster.address, on_result=on_result, figure=False)
    assert seen["in_table"] == 3 and res.executed == 20 and res.failed == 0
    rows = read_table(tmp_path / "out" / "killed.csv")
    same_rows(rows, serial_reference)          # every run once, none lost, none twice
    pids = {int(r["worker"].rsplit(":", 1)[1]) for r in rows}
    assert pids - seen["before"], "the worker that joined mid-study ran nothing"


def test_a_worker_without_wmr_cosim_fails_the_study_in_seconds(
        cluster_venvs, dask_cluster, write_study, tmp_path, capsys):
    from distributed import Client

    from wmr_cosim.cli import main

    dask_cluster.start_scheduler(cluster_venvs["bare"])
    dask_cluster.start_worker(cluster_venvs["wheel"], "good")
    dask_cluster.start_worker(cluster_venvs["bare"], "nopkg")
    dask_cluster.wait_for_workers(2)
    with Client(dask_cluster.address, timeout=30) as c:
        names = {w["name"]: a for a, w in c.scheduler_info(n_workers=-1)["workers"].items()}
    path = write_study(STUDY_20 % "bare.csv")
    t = time.perf_counter()
    rc = main(["sweep", str(path), "--scheduler", dask_cluster.address, "--quiet"])
    elapsed = time.perf_counter() - t
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0, err
    assert f"Dask worker {names['nopkg']} " in err and "No module named 'wmr_cosim'" in err, err
    assert names["good"] not in err and f"install this client's wmr-cosim {__version__}" in err, err
    assert "pip install" in err and "==" not in err, err    # no index has wmr-cosim: the wheel
    assert elapsed < 15, elapsed
    assert not (tmp_path / "bare.csv").exists()          # no run started
    time.sleep(0.5)
    assert dask_cluster.workers["nopkg"].poll() is None  # it answered; it did not die
    with capsys.disabled():
        print(f"\n  worker without wmr-cosim: one-line error after {elapsed:.2f} s: {err}")


def test_a_worker_without_wmr_cosim_that_joins_a_running_study_fails_it(
        cluster_venvs, dask_cluster, write_study, tmp_path):
    from wmr_cosim.master.errors import UserError

    dask_cluster.start_scheduler(cluster_venvs["bare"])
    dask_cluster.start_worker(cluster_venvs["wheel"], "good")
    dask_cluster.wait_for_workers(1)
    path = write_study(STUDY_20 % "late.csv")

    def on_result(row, n_done, client):
        if n_done == 1:   # the runs left can only go to a worker that joins now
            dask_cluster.start_worker(cluster_venvs["bare"], "late")
            dask_cluster.kill_worker("good")

    t = time.perf_counter()
    with pytest.raises(UserError) as e:
        run_study(path, scheduler=dask_cluster.address, on_result=on_result, figure=False)
    msg = str(e.value)
    assert "\n" not in msg and "No module named 'wmr_cosim'" in msg and "Dask worker tcp://127.0.0.1:" in msg
    assert time.perf_counter() - t < 60
    assert 1 <= len(read_table(tmp_path / "late.csv")) < 20   # what finished is kept
    assert dask_cluster.workers["late"].poll() is None


def test_a_worker_with_another_version_fails_the_study_naming_both(
        cluster_venvs, dask_cluster, write_study, tmp_path):
    from wmr_cosim.master.errors import UserError

    preload = tmp_path / "other_version.py"
    preload.write_text("import wmr_cosim\nwmr_cosim.__version__ = '0.0.1'\n")
    dask_cluster.start_scheduler(cluster_venvs["bare"])
    dask_cluster.start_worker(cluster_venvs["wheel"], "old", "--preload", str(preload))
    dask_cluster.wait_for_workers(1)
    path = write_study(STUDY_20 % "version.csv")
    t = time.perf_counter()
    with pytest.raises(UserError) as e:
        run_study(path, scheduler=dask_cluster.address, figure=False)
    msg = str(e.value)
    assert "\n" not in msg and "Dask worker tcp://127.0.0.1:" in msg
    assert f"runs wmr-cosim 0.0.1 but this client runs wmr-cosim {__version__}" in msg, msg
    assert time.perf_counter() - t < 15
    assert not (tmp_path / "version.csv").exists()
