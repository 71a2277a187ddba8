"""The pieces of a study's expansion that need no FMU (issue 30, mutation testing of the sweeps):
grids, distributions and their checks, the seeded draws, a run's dict and id, the shipped
files, the table's formats and the metrics of a result (:mod:`wmr_cosim.sweep.expand`,
``run_ids``, ``table``, ``metrics``)."""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from wmr_cosim.master.errors import UserError
from wmr_cosim.sweep import expand as ex
from wmr_cosim.sweep import metrics as mt
from wmr_cosim.sweep import run_ids, table
from wmr_cosim.sweep.model import Parameter, Study

W = "s.toml: [parameters.p]"


# -- grids ----------------------------------------------------------------------------------------
def test_linspace_and_logspace_include_both_ends():
    assert ex.grid_values(W, "linspace", [0, 12, 5]) == [0.0, 3.0, 6.0, 9.0, 12.0]
    assert ex.grid_values(W, "linspace", [2.5, 2.5, 1]) == [2.5]
    v = ex.grid_values(W, "logspace", [0.1, 1000.0, 5])
    assert v == pytest.approx([0.1, 1.0, 10.0, 100.0, 1000.0], rel=1e-12)
    assert all(type(x) is float for x in v + ex.grid_values(W, "linspace", [0, 1, 2]))


@pytest.mark.parametrize("kind, rng, text", [
    ("linspace", [0, 1], "linspace = [0, 1] must be [start, stop, count] with an integer count"),
    ("linspace", (0, 1, 2), "linspace = (0, 1, 2) must be [start, stop, count] with an integer count"),
    ("linspace", [0, 1, 2, 3], "linspace = [0, 1, 2, 3] must be [start, stop, count] with an integer count"),
    ("linspace", [0, 1, 2.0], "linspace = [0, 1, 2.0] must be [start, stop, count] with an integer count"),
    ("logspace", [True, 1, 2], "logspace = [True, 1, 2] must be [start, stop, count] with an integer count"),
    ("linspace", ["0", 1, 2], "linspace = ['0', 1, 2] must be [start, stop, count] with an integer count"),
    ("linspace", [0, 1, 0], "linspace = [0, 1, 0] is an empty range (count 0); give a count >= 1"),
    ("logspace", [1, 2, -1], "logspace = [1, 2, -1] is an empty range (count -1); give a count >= 1"),
    ("logspace", [0, 1, 2], "logspace = [0, 1, 2] needs start and stop > 0"),
    ("logspace", [1, -1, 2], "logspace = [1, -1, 2] needs start and stop > 0"),
])
def test_a_bad_grid_is_named(kind, rng, text):
    with pytest.raises(UserError) as e:
        ex.grid_values(W, kind, rng)
    assert str(e.value) == f"{W}: {text}"


def test_a_linspace_may_start_at_zero_or_below():
    assert ex.grid_values(W, "linspace", [-1, 1, 3]) == [-1.0, 0.0, 1.0]


# -- distributions --------------------------------------------------------------------------------
@pytest.mark.parametrize("dist, spec, args", [
    ("uniform", {"low": 0, "high": 1, "set": "a.b"}, {"low": 0, "high": 1}),
    ("uniform", {"low": 1.5, "high": 1.5}, {"low": 1.5, "high": 1.5}),
    ("normal", {"mean": -1, "std": 0}, {"mean": -1, "std": 0}),
    ("lognormal", {"mean": 0, "sigma": 0.0}, {"mean": 0, "sigma": 0.0}),
    ("loguniform", {"low": 0.1, "high": 10}, {"low": 0.1, "high": 10}),
    ("integers", {"low": -2, "high": 3}, {"low": -2, "high": 3}),
    ("integers", {"low": 3, "high": 3}, {"low": 3, "high": 3}),
    ("choice", {"values": ["a"]}, {"values": ["a"]}),
])
def test_a_distribution_takes_exactly_its_keys(dist, spec, args):
    assert ex.distribution_args(W, dist, spec) == args


@pytest.mark.parametrize("dist, spec, text", [
    ("uniform", {"low": 0}, "distribution 'uniform' needs low and high"),
    ("normal", {"std": 1}, "distribution 'normal' needs mean and std"),
    ("choice", {}, "distribution 'choice' needs values"),
    ("choice", {"values": []}, "distribution 'choice' needs a non-empty values list"),
    ("choice", {"values": "ab"}, "distribution 'choice' needs a non-empty values list"),
    ("uniform", {"low": True, "high": 1}, "low = True must be a finite number"),
    ("uniform", {"low": 0, "high": "1"}, "high = '1' must be a finite number"),
    ("normal", {"mean": math.nan, "std": 1}, "mean = nan must be a finite number"),
    ("normal", {"mean": 0, "std": math.inf}, "std = inf must be a finite number"),
    ("uniform", {"low": 2, "high": 1}, "low = 2 > high = 1: an empty range"),
    ("loguniform", {"low": 2.0, "high": 1.0}, "low = 2.0 > high = 1.0: an empty range"),
    ("integers", {"low": 5, "high": 1}, "low = 5 > high = 1: an empty range"),
    ("loguniform", {"low": 0, "high": 1}, "loguniform needs low > 0"),
    ("loguniform", {"low": -1, "high": 1}, "loguniform needs low > 0"),
    ("integers", {"low": 0.5, "high": 1}, "integers needs integer low and high"),
    ("integers", {"low": 0, "high": 1.0}, "integers needs integer low and high"),
    ("normal", {"mean": 0, "std": -0.1}, "the spread must be >= 0"),
    ("lognormal", {"mean": 0, "sigma": -1}, "the spread must be >= 0"),
])
def test_a_bad_distribution_is_named(dist, spec, text):
    with pytest.raises(UserError) as e:
        ex.distribution_args(W, dist, spec)
    assert str(e.value) == f"{W}: {text}"


def test_a_normal_mean_and_a_uniform_range_may_be_negative():
    assert ex.distribution_args(W, "normal", {"mean": -5, "std": 1}) == {"mean": -5, "std": 1}
    assert ex.distribution_args(W, "lognormal", {"mean": -5, "sigma": 1})["mean"] == -5
    assert ex.distribution_args(W, "uniform", {"low": -3, "high": -1}) == {"low": -3, "high": -1}


def p_of(dist, **args):
    return Parameter(name="p", targets=["a.b"], distribution=dist, args=args)


@pytest.mark.parametrize("dist, args, expect", [
    ("uniform", {"low": 1.0, "high": 2.0}, lambda r, n: r.uniform(1.0, 2.0, n)),
    ("normal", {"mean": 3.0, "std": 0.5}, lambda r, n: r.normal(3.0, 0.5, n)),
    ("lognormal", {"mean": 0.1, "sigma": 0.2}, lambda r, n: r.lognormal(0.1, 0.2, n)),
    ("loguniform", {"low": 0.01, "high": 100.0}, lambda r, n: np.exp(r.uniform(math.log(0.01), math.log(100.0), n))),
    ("integers", {"low": 1, "high": 4}, lambda r, n: r.integers(1, 4, n, endpoint=True)),
])
def test_draws_are_numpys_seeded_draws_as_plain_numbers(dist, args, expect):
    got = ex.draw(np.random.default_rng(7), p_of(dist, **args), 50)
    want = expect(np.random.default_rng(7), 50)
    assert got == pytest.approx([float(v) for v in want], rel=1e-12)
    kind = int if dist == "integers" else float
    assert all(type(v) is kind for v in got)


def test_draws_stay_in_their_ranges():
    rng = np.random.default_rng(0)
    u = ex.draw(rng, p_of("loguniform", low=0.5, high=2.0), 200)
    assert min(u) >= 0.5 and max(u) <= 2.0 and min(u) < 0.6 and max(u) > 1.8
    i = ex.draw(rng, p_of("integers", low=1, high=3), 200)
    assert set(i) == {1, 2, 3}     # both ends included
    c = ex.draw(rng, p_of("choice", values=["a", "b", "c"]), 200)
    assert set(c) == {"a", "b", "c"}
    n = ex.draw(rng, p_of("normal", mean=10.0, std=1e-9), 5)
    assert n == pytest.approx([10.0] * 5, abs=1e-6)


# -- a run ----------------------------------------------------------------------------------------
def a_study(tmp_path, parameters, **kw) -> Study:
    base = dict(path=tmp_path / "s.toml", name="s", systems={}, parameters=parameters, stop=2.0, step=0.01,
                metrics_from=1.0, samples=1, seed=0, output=tmp_path / "t.csv", figure=tmp_path / "t.png",
                metrics=["rms_torque"], roles={"plant": "p", "trajectory": "t", "controller": "c"})
    base.update(kw)
    return Study(**base)


def test_a_run_names_its_values_targets_and_fmu_swaps(tmp_path):
    params = [Parameter("k", ["d.a", "d.b"], values=[1.0]), Parameter("ctl", ["c.fmu"], values=["/x/F.fmu"]),
              Parameter("n", ["p.noise"], distribution="uniform", args={})]
    study = a_study(tmp_path, params)
    run = ex._make_run(study, "A", tmp_path / "sys.toml", 3, {"k": 1.5, "ctl": "/x/F.fmu", "n": 0.25})
    assert run == {"system": "A", "system_file": "sys.toml", "sample": 3,
                   "params": {"k": 1.5, "ctl": "F.fmu", "n": 0.25},
                   "values": {"d.a": 1.5, "d.b": 1.5, "p.noise": 0.25}, "fmus": {"c": "/x/F.fmu"},
                   "stop": 2.0, "step": 0.01, "metrics_from": 1.0, "metrics": ["rms_torque"],
                   "roles": {"plant": "p", "trajectory": "t", "controller": "c"}}


def test_entry_of_names_the_parameter_that_sets_a_target(tmp_path):
    study = a_study(tmp_path, [Parameter("k", ["d.a", "d.b"], values=[1]), Parameter("c", ["c.fmu"], values=["x"])])
    assert ex.entry_of(study, "d.b") == "[parameters.k]" and ex.entry_of(study, "c.fmu") == "[parameters.c]"
    assert ex.entry_of(study, "k") == "[parameters.k]" and ex.entry_of(study, "e.f") == "[study]"


def test_a_run_names_its_files_by_hash_and_its_id_by_content(tmp_path):
    fmu = tmp_path / "F.fmu"
    fmu.write_bytes(b"fmu bytes")
    study = a_study(tmp_path, [])
    shas: dict = {}
    run = {"system": "A", "values": {"d.a": 1.0}, "fmus": {"c": str(fmu)}, "stop": 2.0, "step": None,
           "metrics_from": 1.0, "sample": -1}
    shipped = {"system_sha": "s" * 64, "system_digest": "d", "instance_fmus": {"p": "i" * 64}}
    study.files.update({"s" * 64: ("sys.toml", b""), "i" * 64: ("P.fmu", b"")})
    ex._name_files_by_hash(study, run, shipped, shas)
    sha = hashlib.sha256(b"fmu bytes").hexdigest()
    assert run["fmus"] == {"c": sha} and run["system_sha"] == "s" * 64 and run["instance_fmus"] == {"p": "i" * 64}
    assert run["files"] == {"s" * 64: "sys.toml", "i" * 64: "P.fmu", sha: "F.fmu"}
    assert run["run_id"] == run_ids.run_id(run) and len(run["run_id"]) == 16


def test_the_run_id_hashes_what_defines_the_run_and_nothing_else():
    run = {"system": "A", "system_digest": "d", "instance_fmus": {"p": "1"}, "fmus": {}, "values": {"x": 1.0},
           "stop": 1.0, "step": None, "metrics_from": 0.5, "sample": -1}
    ident = json.dumps(run, sort_keys=True, default=str)
    assert run_ids.run_id(run) == hashlib.sha1(ident.encode()).hexdigest()[:16]
    assert run_ids.run_id({**run, "system_file": "elsewhere.toml", "files": {"a": "b"}}) == run_ids.run_id(run)
    for k, v in [("system", "B"), ("system_digest", "e"), ("instance_fmus", {"p": "2"}), ("fmus", {"c": "3"}),
                 ("values", {"x": 2.0}), ("stop", 2.0), ("step", 0.1), ("metrics_from", 0.0), ("sample", 0)]:
        assert run_ids.run_id({**run, k: v}) != run_ids.run_id(run), k


def test_a_file_is_shipped_once_by_its_content(tmp_path):
    study = a_study(tmp_path, [])
    a = tmp_path / "a.fmu"
    a.write_bytes(b"same")
    (tmp_path / "d").mkdir()
    b = tmp_path / "d" / "b.fmu"
    b.write_bytes(b"same")
    shas: dict = {}
    sha = hashlib.sha256(b"same").hexdigest()
    assert run_ids.ship(study, a, shas) == sha and shas == {a.resolve(): sha}
    a.write_bytes(b"changed")                       # read once: the path's hash is kept
    assert run_ids.ship(study, tmp_path / "d" / ".." / "a.fmu", shas) == sha
    assert run_ids.ship(study, b, shas) == sha
    assert study.files == {sha: ("a.fmu", b"same")} and study.file_paths == {sha: a.resolve()}


def test_a_file_that_cannot_be_read_is_named(tmp_path):
    study = a_study(tmp_path, [])
    with pytest.raises(UserError) as e:
        run_ids.ship(study, tmp_path / "none.fmu", {})
    assert str(e.value) == f"{tmp_path / 's.toml'}: cannot read {tmp_path / 'none.fmu'} (No such file or directory)"


def test_the_system_digest_leaves_out_fmu_paths_and_output():
    a = b'[system]\nstop = 1.0\noutput = "a.csv"\n[instances.p]\nfmu = "/x/P.fmu"\nrecord = ["x"]\n'
    b = b'[system]\nstop = 1.0\noutput = "b.csv"\n[instances.p]\nfmu = "/y/P.fmu"\nrecord = ["x"]\n'
    c = b'[system]\nstop = 2.0\n[instances.p]\nfmu = "/x/P.fmu"\nrecord = ["x"]\n'
    assert run_ids.system_digest(a) == run_ids.system_digest(b) != run_ids.system_digest(c)
    want = json.dumps({"system": {"stop": 1.0}, "instances": {"p": {"record": ["x"]}}}, sort_keys=True)
    assert run_ids.system_digest(a) == hashlib.sha256(want.encode()).hexdigest()
    assert run_ids.system_digest(b"[instances]\np = 1\n") == hashlib.sha256(
        json.dumps({"instances": {"p": 1}}).encode()).hexdigest()


# -- the table ------------------------------------------------------------------------------------
ROWS = [{"run_id": "906907571952e141", "system": "1", "sample": -1, "k": 0.1, "n": 3, "status": "ok",
         "message": "", "extra": "left out"},
        {"run_id": "00000000000000ab", "system": "F&L", "sample": 2, "k": 1e-17, "n": 4.5, "status": "error",
         "message": "a, b"}]
COLS = ["run_id", "system", "sample", "k", "n", "status", "message"]


def test_a_csv_table_reads_back_what_was_written(tmp_path):
    path = tmp_path / "sub" / "t.csv"
    table.write_table(path, ROWS, COLS)
    back = table.read_table(path)
    assert back == [{k: r.get(k) for k in COLS} for r in ROWS]
    assert type(back[0]["sample"]) is int and type(back[0]["k"]) is float and back[0]["system"] == "1"
    assert path.read_text().splitlines()[0] == ",".join(COLS)
    assert [p.name for p in path.parent.iterdir()] == ["t.csv"]     # the temporary file renamed over it


def test_text_that_is_no_number_stays_text():
    assert table._from_text("12") == 12 and table._from_text("1.5") == 1.5 and table._from_text("nan") != 0
    assert table._from_text("abc") == "abc" and table._from_text("") == ""


@pytest.mark.skipif(not table._have_pyarrow(), reason="needs pyarrow")
def test_a_parquet_table_reads_back_with_mixed_numbers_as_floats(tmp_path):
    path = tmp_path / "t.parquet"
    table.write_table(path, ROWS, COLS)
    back = table.read_table(path)
    assert [r["n"] for r in back] == [3.0, 4.5] and type(back[0]["n"]) is float
    assert [r["sample"] for r in back] == [-1, 2] and type(back[0]["sample"]) is int
    assert [r["run_id"] for r in back] == [r["run_id"] for r in ROWS] and "extra" not in back[0]
    assert [p.name for p in tmp_path.iterdir()] == ["t.parquet"]
    assert table.default_suffix() == ".parquet"


def test_a_missing_table_names_the_other_format_beside_it(tmp_path):
    with pytest.raises(UserError) as e:
        table.read_table(tmp_path / "t.parquet")
    assert str(e.value) == (f"{tmp_path / 't.parquet'}: no such study table; run the study first (wmr-cosim sweep "
                            f"STUDY.toml), or give the table's path")
    (tmp_path / "t.csv").write_text("run_id\n")
    with pytest.raises(UserError, match=r"no such study table \(there is t.csv beside it\); run the study first"):
        table.read_table(tmp_path / "t.parquet")


def test_without_pyarrow_the_default_is_csv(monkeypatch):
    import builtins

    real = builtins.__import__

    def no_pyarrow(name, *a, **kw):
        if name.startswith("pyarrow"):
            raise ImportError(name)
        return real(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    assert table.default_suffix() == ".csv" and table._have_pyarrow() is False


# -- metrics --------------------------------------------------------------------------------------
ROLES = {"plant": "p", "trajectory": "t", "controller": "c"}


def test_each_metric_reads_what_it_needs_poses_first():
    assert mt.metric_reads(["rms_torque"], ROLES) == {
        "p": [("x", "every metric"), ("y", "every metric"), ("phi", "every metric")],
        "t": [("x_r", "every metric"), ("y_r", "every metric"), ("phi_r", "every metric")],
        "c": [("tau_r", "rms_torque"), ("tau_l", "rms_torque")]}
    assert mt.needed_variables(["time_saturated", "table1"], {**ROLES, "controller": "p"}) == {
        "p": ("x", "y", "phi", "time_saturated"), "t": ("x_r", "y_r", "phi_r")}


def result(n=11):
    t = np.linspace(0.0, 1.0, n)
    return {"time": t, "p.x": t * 0.0 + 1.0, "p.y": t * 0.0, "p.phi": t * 0.0 + 0.1,
            "t.x_r": t * 0.0 + 1.1, "t.y_r": t * 0.0 + 0.2, "t.phi_r": t * 0.0 + 0.1,
            "c.tau_r": np.where(t < 0.5 - 1e-9, 100.0, 3.0), "c.tau_l": np.where(t < 0.5 - 1e-9, 100.0, 4.0),
            "c.time_saturated": t * 0.5}


def test_the_metrics_of_a_result_over_the_window():
    from wmr_cosim.components.metrics import max_position_error, table1_row

    res = result()
    out = mt.compute_metrics(res, list(mt.METRICS), ROLES, 0.5)
    assert list(out) == ["x_pct", "y_pct", "phi_pct", "avg_pct", "max_position_error", "rms_torque",
                         "time_saturated"]
    want = table1_row(res["time"], res["p.x"], res["p.y"], res["p.phi"], res["t.x_r"], res["t.y_r"], res["t.phi_r"],
                      t_start=0.5)
    assert {k: out[k] for k in want} == want
    assert out["max_position_error"] == pytest.approx(math.hypot(0.1, 0.2), rel=1e-12)
    assert out["max_position_error"] == max_position_error(res["time"], res["p.x"], res["p.y"], res["t.x_r"],
                                                           res["t.y_r"], t_start=0.5)
    assert out["rms_torque"] == pytest.approx(math.sqrt(12.5), rel=1e-12)   # 100 N m before 0.5 s left out
    assert out["time_saturated"] == 0.5 and type(out["rms_torque"]) is float
    assert mt.compute_metrics(res, ["rms_torque"], ROLES, 0.5) == {"rms_torque": out["rms_torque"]}
    assert mt.compute_metrics(res, [], ROLES, 0.5) == {}


def test_the_torque_window_starts_at_the_first_sample_at_t_start():
    res = result()
    res["c.tau_r"] = np.where(res["time"] < 0.5 - 1e-9, 0.0, 2.0)
    res["c.tau_l"] = res["c.tau_r"]
    res["time"] = res["time"] - 1e-13    # 0.5 - 1e-13 is inside the window's tolerance
    assert mt.compute_metrics(res, ["rms_torque"], ROLES, 0.5)["rms_torque"] == pytest.approx(2.0, rel=1e-12)


def test_a_missing_csv_table_names_the_parquet_one_beside_it(tmp_path):
    (tmp_path / "t.parquet").write_bytes(b"")
    with pytest.raises(UserError, match=r"t.csv: no such study table \(there is t.parquet beside it\); run the study"):
        table.read_table(tmp_path / "t.csv")


def test_a_message_with_line_breaks_reads_back_as_written(tmp_path):
    rows = [{"run_id": "a", "message": "line one\r\nline two\rthree\nfour", "k": 1.5}]
    table.write_table(tmp_path / "t.csv", rows, ["run_id", "message", "k"])
    assert table.read_table(tmp_path / "t.csv") == rows


def test_a_table_is_written_into_folders_that_do_not_exist_yet(tmp_path):
    path = tmp_path / "a" / "b" / "t.csv"
    table.write_table(path, ROWS, COLS)
    assert table.read_table(path)[0]["run_id"] == ROWS[0]["run_id"]


@pytest.mark.skipif(not table._have_pyarrow(), reason="needs pyarrow")
def test_a_parquet_column_of_ints_floats_and_gaps_is_floats_with_gaps(tmp_path):
    rows = [{"run_id": "a", "n": 3}, {"run_id": "b", "n": 4.5}, {"run_id": "c", "n": None}, {"run_id": "d"}]
    table.write_table(tmp_path / "t.parquet", rows, ["run_id", "n"])
    back = table.read_table(tmp_path / "t.parquet")
    assert [r["n"] for r in back] == [3.0, 4.5, None, None] and type(back[0]["n"]) is float
