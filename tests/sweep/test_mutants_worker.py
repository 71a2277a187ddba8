"""What runs one run and what orchestrates a study, without FMUs (issue 30, mutation testing of
the sweeps): a run's row for a system that succeeds or fails, the worker's cache of loaded
systems and its key, the rows of runs that returned none, the worker code's probe and files
plugin, and :func:`wmr_cosim.sweep.run_study` over a recording backend (:mod:`wmr_cosim.sweep.worker`,
``runner``)."""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from wmr_cosim.master.errors import UserError
from wmr_cosim.sweep import runner, worker
from wmr_cosim.sweep.metrics import METRIC_COLUMNS
from wmr_cosim.sweep.model import Parameter, Study

ROLES = {"plant": "p", "trajectory": "t", "controller": "c"}


def result():
    t = np.linspace(0.0, 1.0, 11)
    one = np.ones_like(t)
    return {"time": t, "p.x": one, "p.y": 0 * t, "p.phi": 0 * t, "t.x_r": one, "t.y_r": 0 * t, "t.phi_r": 0 * t,
            "c.tau_r": 2 * one, "c.tau_l": 2 * one, "c.time_saturated": np.float64(0.25) * one}


class FakeSystem:
    def __init__(self, fail: Exception | None = None):
        self.fail = fail
        self.calls = []
        self.stats = SimpleNamespace(setup_time=np.float64(0.125), loop_time=0.5)

    def run(self, **kw):
        self.calls.append(kw)
        if self.fail is not None:
            raise self.fail
        return result()


def a_run(**kw):
    run = {"run_id": "r1", "system": "A", "sample": -1, "params": {"k": 1.5}, "files": {"aa": "sys.toml"},
           "stop": 1.0, "step": 0.01, "values": {"d.k": 1.5}, "metrics": ["rms_torque", "time_saturated"],
           "roles": ROLES, "metrics_from": 0.5, "system_sha": "aa", "system_file": "sys.toml",
           "instance_fmus": {"p": "bb"}, "fmus": {}}
    run.update(kw)
    return run


def state_for(system, **kw):
    st = worker.WorkerState(session="the session", locate=lambda sha, name: Path("/shipped") / sha / name, **kw)
    return st


@pytest.fixture
def system_of(monkeypatch):
    calls = []

    def fake(run, files, state, reuse):
        calls.append((run, files, state, reuse))
        return fake.system

    fake.system = FakeSystem()
    fake.calls = calls
    monkeypatch.setattr(worker, "_system_of", fake)
    return fake


@pytest.mark.parametrize("reuse", [True, False])
def test_a_run_becomes_a_row_of_its_metrics_and_times(system_of, reuse):
    st = state_for(system_of.system)
    row = worker.execute_run(a_run(), reuse=reuse, state=st)
    assert list(row)[:4] == ["run_id", "system", "sample", "k"]
    assert {k: row[k] for k in ("run_id", "system", "sample", "k", "status", "message")} == \
        {"run_id": "r1", "system": "A", "sample": -1, "k": 1.5, "status": "ok", "message": ""}
    assert row["rms_torque"] == pytest.approx(2.0, rel=1e-12) and row["time_saturated"] == 0.25
    assert type(row["time_saturated"]) is float and type(row["setup_time"]) is float
    assert (row["setup_time"], row["loop_time"]) == (0.125, 0.5)
    assert row["wall_time"] >= 0.0 and row["worker"] == f"{os.uname().nodename}:{os.getpid()}"
    assert st.runs == 1
    (kw,) = system_of.system.calls
    assert kw == {"stop_time": 1.0, "step": 0.01, "values": {"d.k": 1.5}, "out": False, "progress": False,
                  "session": "the session" if reuse else None}
    (run, files, state, r), = system_of.calls
    assert files == {"aa": Path("/shipped/aa/sys.toml")} and state is st and r is reuse


@pytest.mark.parametrize("exc, message", [
    (UserError("sys.toml: instance 'p':\n  bad   value"), "sys.toml: instance 'p': bad value"),
    (ValueError("x is NaN"), "ValueError: x is NaN"),
    (RuntimeError("y" * 600), "RuntimeError: " + "y" * 486),
])
def test_a_failing_run_is_a_row_with_its_message_and_nan_metrics(system_of, exc, message):
    system_of.system = FakeSystem(fail=exc)
    st = state_for(None)
    row = worker.execute_run(a_run(metrics=["table1", "rms_torque"]), state=st)
    assert row["status"] == "error" and row["message"] == message and len(row["message"]) <= 500
    for c in METRIC_COLUMNS["table1"] + METRIC_COLUMNS["rms_torque"]:
        assert math.isnan(row[c])
    assert "time_saturated" not in row
    assert math.isnan(row["setup_time"]) and math.isnan(row["loop_time"]) and row["wall_time"] >= 0.0
    assert st.runs == 1


def test_a_state_given_as_a_dict_is_taken(system_of):
    st = {"session": "s", "locate": lambda sha, name: Path(name), "systems": {}, "runs": 4}
    row = worker.execute_run(a_run(), state=st)
    assert row["status"] == "ok"
    assert isinstance(system_of.calls[0][2], worker.WorkerState) and system_of.calls[0][2].runs == 5


def test_a_file_not_shipped_is_raised_not_a_row(system_of):
    def locate(sha, name):
        raise RuntimeError(f"{name} was not shipped")

    with pytest.raises(RuntimeError, match="sys.toml was not shipped"):
        worker.execute_run(a_run(), state=worker.WorkerState(session=None, locate=locate))


def test_without_a_state_the_process_keeps_one(system_of, monkeypatch):
    monkeypatch.setattr(worker, "_STATE", None)
    monkeypatch.setattr(worker, "_shipped_file", lambda sha, name: Path(name))
    worker.execute_run(a_run())
    first = worker._STATE
    assert first is not None and first.runs == 1 and first.locate is worker._shipped_file
    worker.execute_run(a_run())
    assert worker._STATE is first and first.runs == 2


# -- the cache of loaded systems -------------------------------------------------------------------
@pytest.fixture
def loads(monkeypatch, tmp_path):
    import wmr_cosim.master.system as system_mod

    made = []

    def load_text(text, name, fmus):
        made.append(("load", text, name, dict(fmus)))
        return SimpleNamespace(tag=len(made))

    def swap(system, fmus):
        made.append(("swap", system.tag, dict(fmus)))
        return SimpleNamespace(tag=system.tag, fmus=dict(fmus))

    monkeypatch.setattr(system_mod, "load_system_text", load_text)
    monkeypatch.setattr(worker, "with_fmus", swap)
    (tmp_path / "sys.toml").write_text("the system text", encoding="utf-8")
    files = {"aa": tmp_path / "sys.toml", "bb": tmp_path / "P.fmu", "c1": tmp_path / "A.fmu",
             "c2": tmp_path / "F.fmu"}
    return made, files


def test_a_system_is_loaded_once_per_system_and_fmus_with_reuse(loads):
    made, files = loads
    st = state_for(None)
    a = worker._system_of(a_run(fmus={"c": "c1"}), files, st, True)
    assert made == [("load", "the system text", "sys.toml", {"p": files["bb"]}), ("swap", 1, {"c": files["c1"]})]
    assert worker._system_of(a_run(fmus={"c": "c1"}, values={"x": 2}), files, st, True) is a
    b = worker._system_of(a_run(fmus={"c": "c2"}), files, st, True)      # the bug: the swapped FMU
    assert b is not a and b.fmus == {"c": files["c2"]}
    c = worker._system_of(a_run(fmus={"c": "c1"}, instance_fmus={"p": "c2"}), files, st, True)
    assert c is not a and c.tag != a.tag
    d = worker._system_of(a_run(fmus={"c": "c1"}, system_sha="c2"), files | {"c2": files["aa"]}, st, True)
    assert d is not a
    assert len(st.systems) == 4
    assert st.systems[("aa", (("p", "bb"),), (("c", "c1"),))] is a


def test_without_reuse_every_run_loads_its_system(loads):
    made, files = loads
    st = state_for(None)
    a = worker._system_of(a_run(), files, st, False)
    b = worker._system_of(a_run(), files, st, False)
    assert a is not b and st.systems == {} and len([m for m in made if m[0] == "load"]) == 2


def test_the_rows_of_runs_that_returned_none():
    row = worker.error_row(a_run(metrics=["max_position_error", "time_saturated"]), "the workers kept dying")
    assert {k: row[k] for k in ("run_id", "system", "sample", "k", "status", "message", "worker")} == \
        {"run_id": "r1", "system": "A", "sample": -1, "k": 1.5, "status": "error",
         "message": "the workers kept dying", "worker": ""}
    for c in ("max_position_error", "time_saturated", "wall_time", "setup_time", "loop_time"):
        assert math.isnan(row[c])
    assert "rms_torque" not in row and "x_pct" not in row


# -- the code shipped to workers ------------------------------------------------------------------
def test_the_probe_answers_the_version_or_the_first_module_that_failed():
    probe, _ = worker._worker_functions()
    import wmr_cosim

    ok = probe(["math", "wmr_cosim"])
    assert ok["version"] == wmr_cosim.__version__ and ok["missing"] is None and ok["module"] is None
    assert ok["pid"] == os.getpid() and ok["python"] == sys.version.split()[0] and ok["error"] is None
    bad = probe(["math", "no_such_module_x", "also_missing_y"])
    assert (bad["module"], bad["missing"], bad["version"]) == ("no_such_module_x", "no_such_module_x", None)
    assert bad["error"] == "ModuleNotFoundError: No module named 'no_such_module_x'"


def test_the_files_plugin_writes_each_file_once_by_hash(tmp_path):
    plugin = worker._files_plugin({"s1": ("a.fmu", b"abc"), "s2": ("b.toml", b"xy")})
    w = SimpleNamespace(local_directory=str(tmp_path))
    plugin.setup(w)
    root = tmp_path / worker.SHIPPED_DIR
    assert (root / "s1" / "a.fmu").read_bytes() == b"abc" and (root / "s2" / "b.toml").read_bytes() == b"xy"
    assert plugin.files is None and sorted(p.name for p in (root / "s1").iterdir()) == ["a.fmu"]
    again = worker._files_plugin({"s1": ("a.fmu", b"ABC"), "s3": ("c", b"1")})
    again.setup(w)
    assert (root / "s1" / "a.fmu").read_bytes() == b"abc"   # there already with that size: kept
    assert (root / "s3" / "c").read_bytes() == b"1"
    worker._files_plugin({"s1": ("a.fmu", b"abcd")}).setup(w)
    assert (root / "s1" / "a.fmu").read_bytes() == b"abcd"  # another size: rewritten
    worker._files_plugin(None).setup(w)                      # a restarted worker after the bytes went


def test_a_file_not_shipped_to_a_worker_is_named(monkeypatch, tmp_path):
    import distributed

    monkeypatch.setattr(distributed, "get_worker", lambda: SimpleNamespace(local_directory=str(tmp_path)))
    target = tmp_path / worker.SHIPPED_DIR / ("ab" * 32) / "P.fmu"
    with pytest.raises(RuntimeError) as e:
        worker._shipped_file("ab" * 32, "P.fmu")
    assert str(e.value) == f"P.fmu (sha256 abababababab) was not shipped to this worker ({target} is missing)"
    target.parent.mkdir(parents=True)
    target.write_bytes(b"x")
    assert worker._shipped_file("ab" * 32, "P.fmu") == target
    assert worker._in_dask_worker() is True


def test_outside_a_worker_there_is_no_worker():
    assert worker._in_dask_worker() is False


def test_worker_problems_name_the_worker_and_what_to_install():
    info = {"host": "h", "pid": 3, "python": "3.11.7", "version": "0.2.0", "missing": None}
    assert worker.worker_problem("tcp://w:1", info, "0.2.0") is None
    msg = worker.worker_problem("tcp://w:1", {**info, "version": "0.1.0"}, "0.2.0")
    assert msg == ("Dask worker tcp://w:1 (host h, pid 3, Python 3.11.7) runs wmr-cosim 0.1.0 but this client runs "
                   f"wmr-cosim 0.2.0; install the client's on every worker: {worker.install_advice('0.2.0')}")
    assert worker.worker_problem("tcp://w:1", {}, "0.2.0").startswith(
        "Dask worker tcp://w:1 (host None, pid None, Python None) runs wmr-cosim None but")
    assert worker.wheel_name("1.2.3") == "wmr_cosim-1.2.3-py3-none-any.whl"


def test_install_advice_without_a_record_names_the_wheel():
    assert worker.install_advice("0.2.0", None if False else "{}") == (
        "copy the wheel this client was installed from (wmr_cosim-0.2.0-py3-none-any.whl) to the worker and run "
        "`pip install wmr_cosim-0.2.0-py3-none-any.whl` there")
    assert worker.install_advice("0.2.0", '{"url": "file:///a/b.whl"}').startswith("copy /a/b.whl to the worker")
    # this installation's own record (an editable install of the checkout, or none)
    assert "wmr_cosim-9.9-py3-none-any.whl" in worker.install_advice("9.9")


# -- run_study over a recording backend -----------------------------------------------------------
class Recording:
    made: list = []

    def __init__(self, study, options):
        self.study, self.options = study, options
        Recording.made.append(self)

    def run(self, todo, finished):
        self.todo = [r["run_id"] for r in todo]
        for r in reversed(todo):          # finishing out of order
            finished({"run_id": r["run_id"], "system": "A", "sample": -1, "k": r["k"],
                      "status": "error" if r["k"] == 2 else "ok", "message": ""}, "client")
        finished({"run_id": todo[0]["run_id"], "system": "A", "sample": -1, "k": -1, "status": "ok",
                  "message": "run twice"}, "client")


def a_study(tmp_path, ks=(1, 2, 3)) -> Study:
    s = Study(path=tmp_path / "s.toml", name="s", systems={}, parameters=[Parameter("k", ["d.k"], values=list(ks))],
              stop=1.0, step=None, metrics_from=0.0, samples=1, seed=0, output=tmp_path / "t.csv",
              figure=tmp_path / "t.png", metrics=["rms_torque"], roles=ROLES)
    s.runs = [{"run_id": f"id{k}", "k": k} for k in ks]
    return s


@pytest.fixture
def recording(monkeypatch):
    Recording.made = []
    monkeypatch.setattr(runner, "backend_class", lambda name: (Recording.made.append(name), Recording)[1])
    return Recording.made


def test_a_study_runs_what_is_not_in_its_table_and_writes_rows_in_run_order(tmp_path, recording):
    seen = []
    res = runner.run_study(a_study(tmp_path), workers=0, figure=False, reuse=False, progress=False,
                           on_result=lambda row, n, client: seen.append((row["run_id"], n, client)))
    assert recording[0] == "serial"
    backend = recording[1]
    assert backend.todo == ["id1", "id2", "id3"] and backend.options.reuse is False
    assert backend.options.workers == 0 and backend.options.scheduler is None
    assert [r["run_id"] for r in res.rows] == ["id1", "id2", "id3"]
    assert (res.executed, res.skipped, res.failed, res.figure) == (3, 0, 1, None)
    assert seen == [("id3", 1, "client"), ("id2", 2, "client"), ("id1", 3, "client")]   # the duplicate dropped
    assert res.table == tmp_path / "t.csv" and res.wall_time >= 0.0
    from wmr_cosim.sweep.table import read_table

    assert [(r["run_id"], r["k"], r["status"]) for r in read_table(res.table)] == \
        [("id1", 1, "ok"), ("id2", 2, "error"), ("id3", 3, "ok")]


def test_a_rerun_skips_the_runs_in_the_table_and_drops_rows_of_runs_gone(tmp_path, recording):
    from wmr_cosim.sweep.table import read_table, write_table

    study = a_study(tmp_path)
    write_table(study.output, [{"run_id": "id2", "k": 2, "status": "ok"}, {"run_id": "old", "k": 9, "status": "ok"}],
                study.columns)
    res = runner.run_study(study, workers=2, figure=False, progress=False)
    assert recording[0] == "dask" and recording[1].todo == ["id1", "id3"] and recording[1].options.workers == 2
    assert (res.executed, res.skipped, res.failed) == (2, 1, 0)
    assert [r["run_id"] for r in read_table(study.output)] == ["id1", "id2", "id3"]


def test_a_study_with_nothing_left_rewrites_its_table_without_a_backend(tmp_path, recording):
    from wmr_cosim.sweep.table import read_table, write_table

    study = a_study(tmp_path, ks=(1,))
    write_table(study.output, [{"run_id": "old", "k": 9}, {"run_id": "id1", "k": 1, "status": "ok"}], study.columns)
    res = runner.run_study(study, workers=0, figure=False, progress=False)
    assert len(recording) == 1 and (res.executed, res.skipped) == (0, 1)   # the class looked up, never made
    assert [r["run_id"] for r in read_table(study.output)] == ["id1"]


def test_a_scheduler_or_workers_mean_dask_and_a_backend_can_be_named(tmp_path, recording):
    runner.run_study(a_study(tmp_path), workers=0, scheduler="tcp://h:1", figure=False, progress=False)
    runner.run_study(a_study(tmp_path / "x" if (tmp_path / "x").mkdir() is None else tmp_path), backend="serial",
                     workers=3, figure=False, progress=False)
    assert [m for m in recording if isinstance(m, str)] == ["dask", "serial"]
    assert recording[1].options.scheduler == "tcp://h:1"


def test_a_figure_is_drawn_when_asked(tmp_path, recording, monkeypatch):
    drawn = []
    monkeypatch.setattr(runner, "summary_figure", lambda study, rows: drawn.append(len(rows)) or tmp_path / "f.png")
    res = runner.run_study(a_study(tmp_path), workers=0, progress=False)
    assert drawn == [3] and res.figure == tmp_path / "f.png"


def test_a_progress_bar_counts_the_runs(tmp_path, recording, monkeypatch, capsys):
    bars = []

    class Bar:
        def __init__(self, **kw):
            self.kw, self.n, self.closed = kw, 0, False
            bars.append(self)

        def update(self, k):
            self.n += k

        def close(self):
            self.closed = True

    import tqdm

    monkeypatch.setattr(tqdm, "tqdm", Bar)
    runner.run_study(a_study(tmp_path), workers=0, figure=False, progress=True)
    (bar,) = bars
    assert bar.n == 3 and bar.closed
    assert bar.kw == {"total": 3, "initial": 0, "unit": "run", "file": sys.stderr, "desc": "sweep"}
    assert runner._bar(3, 0, False) is None
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert runner._bar(3, 0, None) is None
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert isinstance(runner._bar(4, 1, None), Bar) and bars[-1].kw["total"] == 4 and bars[-1].kw["initial"] == 1


def test_rows_of_runs_the_study_no_longer_has_go_last(tmp_path):
    study = a_study(tmp_path)
    rows = [{"run_id": "x"}, {"run_id": "id3"}, {"run_id": "id1"}, {"run_id": "y"}]
    assert [r["run_id"] for r in runner._ordered(rows, study)] == ["id1", "id3", "x", "y"]


def test_install_advice_reads_this_installations_record_of_wmr_cosim(monkeypatch):
    import importlib.metadata as md

    asked = []

    class Dist:
        def __init__(self, files):
            self.files = files

        def read_text(self, name):
            return self.files.get(name)

    record = '{"url": "file:///src/my%20checkout", "dir_info": {"editable": true}}'

    def distributions(name=None):
        asked.append(name)
        return [Dist({}), Dist({"direct_url.json": record})] if name == "wmr-cosim" else [Dist({"direct_url.json": "x"})]

    monkeypatch.setattr(md, "distributions", distributions)
    assert worker.install_advice("0.2.0") == worker.install_advice("0.2.0", record)
    assert "`pip wheel --no-deps /src/my checkout -w dist`" in worker.install_advice("0.2.0")
    assert asked == ["wmr-cosim", "wmr-cosim"]
    monkeypatch.setattr(md, "distributions", lambda name=None: [])
    assert worker.install_advice("0.2.0").startswith("copy the wheel this client was installed from")


def test_a_record_that_is_no_local_file_gives_the_plain_advice():
    plain = worker.install_advice("0.2.0", "{}")
    for record in ('{"url": "https://example.org/wmr_cosim-0.2.0.tar.gz"}', '{"url": "git+https://h/r.git"}',
                   "not json", '{"dir_info": {}}'):
        assert worker.install_advice("0.2.0", record) == plain


def test_the_worker_code_is_its_own_module_without_a_path_of_this_machine():
    probe, task = worker._worker_functions()
    plugin = worker._files_plugin({})
    assert type(plugin).__module__ == "wmr_cosim_worker_code" and probe.__module__ == "wmr_cosim_worker_code"
    assert probe.__code__.co_filename == task.__code__.co_filename == "<wmr-cosim worker code>"


def test_a_process_state_keeps_one_session_for_its_runs(monkeypatch):
    from wmr_cosim.master.session import Session

    monkeypatch.setattr(worker, "_STATE", None)
    st = worker._worker_state()
    assert isinstance(st.session, Session) and worker._worker_state() is st and st.runs == 0


def test_only_system_warnings_are_silenced_while_a_system_loads(loads, monkeypatch):
    import warnings as w

    import wmr_cosim.master.system as system_mod
    from wmr_cosim.master.errors import SystemWarning

    made, files = loads

    def load_text(text, name, fmus):
        w.warn("a system file note", SystemWarning)
        w.warn("something else", UserWarning)
        return SimpleNamespace(tag=0)

    monkeypatch.setattr(system_mod, "load_system_text", load_text)
    with pytest.warns(UserWarning, match="something else") as record:
        worker._system_of(a_run(), files, state_for(None), False)
    assert [type(r.message) for r in record] == [UserWarning]


def test_a_run_without_reuse_never_takes_a_cached_system(loads):
    made, files = loads
    st = state_for(None)
    a = worker._system_of(a_run(), files, st, True)
    assert worker._system_of(a_run(), files, st, False) is not a
