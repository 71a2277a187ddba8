"""What a study sends to its workers: file contents by hash, never a client path; run ids
over contents; the worker checks and their one-line messages (fast: no worker processes)."""
from __future__ import annotations

import json
import pickle
import shutil
import time
import zipfile

import cloudpickle
import pytest

from wmr_cosim import __version__
from wmr_cosim.master.errors import UserError
from wmr_cosim.sweep import (WORKER_MODULES, WorkerState, _files_plugin, _worker_functions, execute_run,
                             load_study, run_study, worker_problem)

from .conftest import LOOPBACK_HTTP, ROOT, STUDY_20, SYSTEMS, study_text

SWAP = """
    [parameters.controller]
    set = "controller.fmu"
    values = ["{fmus}/AfcController.fmu", "{fmus}/FlController.fmu"]
"""


def _copy_of(sweep_dirs, dest):
    """FMUs and systems copied to dest (same bytes, other paths); returns (fmus, systems)."""
    fmus_src, _ = sweep_dirs
    fmus = dest / "fmus"
    shutil.copytree(fmus_src, fmus)
    systems = dest / "systems"
    systems.mkdir()
    for name in SYSTEMS:
        text = (ROOT / "systems" / f"{name}.toml").read_text()
        (systems / f"{name}.toml").write_text(text.replace("../build/fmus/", fmus.as_posix() + "/"))
    return fmus, systems


def test_no_client_path_is_in_what_a_worker_gets(sweep_dirs, tmp_path):
    fmus, systems = _copy_of(sweep_dirs, tmp_path / "client")
    path = tmp_path / "client" / "study.toml"
    path.write_text(study_text(STUDY_20 % "t.csv" + SWAP, tmp_path, systems, fmus))
    study = load_study(path)
    assert len(study.runs) == 40
    _, task = _worker_functions()
    client_paths = [str(tmp_path), str(sweep_dirs[0]), str(ROOT)]
    for run in study.runs:
        text = json.dumps(run) + repr(pickle.loads(pickle.dumps(run)))
        assert not any(p in text for p in client_paths), text
        assert set(run["files"]) == {run["system_sha"], *run["instance_fmus"].values(), *run["fmus"].values()}
    blob = cloudpickle.dumps((task, study.runs[0]))
    assert not any(p.encode() in blob for p in client_paths)
    # What is shipped: each distinct file once, by content hash, with its file name only.
    names = sorted(name for name, _ in study.files.values())
    assert names == sorted(["AfcController.fmu", "Disturbance.fmu", "FlController.fmu",
                            "IafcController.fmu", "Trajectory.fmu", "WmrPlant.fmu",
                            "fl_circle.toml", "iafc_circle.toml"])
    plugin = cloudpickle.loads(cloudpickle.dumps(_files_plugin(study.files)))
    assert set(plugin.files) == set(study.files)


def test_run_ids_hash_contents_not_paths(sweep_dirs, tmp_path):
    def ids(folder, extra=""):
        fmus, systems = (folder / "fmus", folder / "systems")
        path = folder / "study.toml"
        path.write_text(study_text(STUDY_20 % "t.csv" + extra, folder, systems, fmus))
        return [r["run_id"] for r in load_study(path).runs]

    _copy_of(sweep_dirs, tmp_path / "one")
    _copy_of(sweep_dirs, tmp_path / "two")
    assert ids(tmp_path / "one") == ids(tmp_path / "two")          # moved: same runs
    assert ids(tmp_path / "one", SWAP) == ids(tmp_path / "two", SWAP)
    system = tmp_path / "two" / "systems" / "iafc_circle.toml"
    system.write_text("# a comment changes nothing simulated\n" + system.read_text())
    assert ids(tmp_path / "two") == ids(tmp_path / "one")
    system.write_text(system.read_text().replace("[instances.plant.parameters]",
                                                 "[instances.plant.parameters]\nsubsteps = 2", 1))
    changed = ids(tmp_path / "two")
    assert changed[:10] != ids(tmp_path / "one")[:10] and changed[10:] == ids(tmp_path / "one")[10:]
    with zipfile.ZipFile(tmp_path / "two" / "fmus" / "FlController.fmu", "a") as z:
        z.writestr("documentation/rebuilt.txt", "other bytes")      # another FMU build: rerun
    assert ids(tmp_path / "two")[10:] != ids(tmp_path / "one")[10:]
    assert all(len(i) == 16 and int(i, 16) >= 0 for i in changed)


def test_a_worker_run_uses_the_shipped_files_only(sweep_dirs, tmp_path):
    """execute_run with a locate() over a folder laid out as the plugin lays it, the client's
    folder gone: the row equals the serial one."""
    from wmr_cosim.master.engine import Session

    fmus, systems = _copy_of(sweep_dirs, tmp_path / "client")
    path = tmp_path / "client" / "study.toml"
    path.write_text(study_text(STUDY_20 % "t.csv" + SWAP, tmp_path, systems, fmus))
    study = load_study(path)
    run = study.runs[-1]
    shipped = tmp_path / "worker"

    class FakeWorker:
        local_directory = str(shipped)

    plugin = _files_plugin(study.files)
    plugin.setup(FakeWorker())
    assert plugin.files is None
    (tmp_path / "client").rename(tmp_path / "gone")
    with Session() as session:
        state = WorkerState(session=session,
                            locate=lambda sha, name: shipped / "wmr-cosim-files" / sha / name)
        row = execute_run(run, state=state)
    assert state.runs == 1 and len(state.systems) == 1
    assert row["status"] == "ok", row["message"]
    assert row["controller"] == "FlController.fmu" and row["avg_pct"] > 0


def test_load_system_text_equals_load_system(sweep_dirs, tmp_path):
    from wmr_cosim.master.system import load_system, load_system_text

    fmus, systems = sweep_dirs
    ref = load_system(systems / "iafc_circle.toml")
    other = tmp_path / "elsewhere"
    shutil.copytree(fmus, other)
    got = load_system_text((systems / "iafc_circle.toml").read_text(), "iafc_circle.toml",
                           {n: other / i.fmu.name for n, i in ref.instances.items()})
    assert list(got.instances) == list(ref.instances) and got.connections == ref.connections
    assert all(got.instances[n].fmu == other / i.fmu.name for n, i in ref.instances.items())
    assert {n: i.parameters for n, i in got.instances.items()} == \
        {n: i.parameters for n, i in ref.instances.items()}
    with pytest.raises(UserError, match="^bad.toml: not valid TOML"):
        load_system_text("[system", "bad.toml", {})


def test_the_probe_names_a_missing_module_and_the_version():
    probe, task = _worker_functions()
    ok = probe(list(WORKER_MODULES))
    assert ok["missing"] is None and ok["version"] == __version__
    assert worker_problem("tcp://w:1", ok, __version__) is None
    bad = probe(["wmr_cosim", "wmr_cosim_no_such_module"])
    assert bad["missing"] == "wmr_cosim_no_such_module" and bad["version"] is None
    msg = worker_problem("tcp://10.0.0.7:4000", bad, __version__)
    assert msg.startswith("Dask worker tcp://10.0.0.7:4000 (host ") and "\n" not in msg
    assert "No module named 'wmr_cosim_no_such_module'" in msg
    assert f"install this client's wmr-cosim {__version__}" in msg and "pip install wmr_cosim-" in msg
    old = dict(ok, version="0.0.1")
    assert f"runs wmr-cosim 0.0.1 but this client runs wmr-cosim {__version__}" in \
        worker_problem("tcp://w:1", old, __version__)


def test_a_scheduler_without_workers_fails_with_a_message(write_study, monkeypatch):
    from distributed import LocalCluster

    from wmr_cosim.sweep.backends import dask_backend

    monkeypatch.setattr(dask_backend, "WORKER_WAIT_TIMEOUT", 1.0)
    path = write_study(STUDY_20 % "none.csv")
    with LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1",
                      **LOOPBACK_HTTP) as cluster:
        t = time.perf_counter()
        with pytest.raises(UserError, match="no Dask worker connected within 1 s; start one with "
                                            "`dask worker tcp://"):
            run_study(path, scheduler=cluster.scheduler_address, figure=False)
        assert time.perf_counter() - t < 10


class _FakeClient:
    """What check_workers asks of a distributed.Client."""

    def __init__(self, pythons: dict, answers: dict):
        self.pythons, self.answers = pythons, answers

    def get_versions(self, check=False):
        host = {w: {"host": {"python": f"{v}.final.0"}} for w, v in self.pythons.items()}
        return {"scheduler": host.pop("scheduler"), "workers": host, "client": {}}

    def run(self, function, *args, **kwargs):
        return self.answers


def test_another_python_minor_version_fails_before_any_code_is_shipped():
    import sys

    from wmr_cosim.sweep import check_workers

    here = sys.version.split()[0]
    major, minor = sys.version_info[:2]
    other = f"{major}.{minor + 1}.0"
    probe, _ = _worker_functions()
    good = probe(list(WORKER_MODULES))
    same = f"{major}.{minor}.99"     # another micro version is fine
    assert check_workers(_FakeClient({"scheduler": same, "tcp://w:1": here}, {"tcp://w:1": good}))
    with pytest.raises(UserError, match=rf"^Dask worker tcp://w:2 runs Python {other} but this "
                                        rf"client runs Python {here}; use the same Python {major}.{minor} "):
        check_workers(_FakeClient({"scheduler": here, "tcp://w:1": here, "tcp://w:2": other}, {}))
    with pytest.raises(UserError, match=rf"^the Dask scheduler runs Python {other}"):
        check_workers(_FakeClient({"scheduler": other, "tcp://w:1": here}, {}))
    bad = dict(good, version=None, module="wmr_cosim", missing="wmr_cosim",
               error="ModuleNotFoundError: No module named 'wmr_cosim'")
    with pytest.raises(UserError) as e:
        check_workers(_FakeClient({"scheduler": here, "tcp://w:1": here, "tcp://w:2": here, "tcp://w:3": here},
                                  {"tcp://w:1": good, "tcp://w:2": bad, "tcp://w:3": bad}))
    assert str(e.value).startswith("Dask worker tcp://w:2 ") and str(e.value).endswith("(and 1 more workers)")
