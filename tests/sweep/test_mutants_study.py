"""The study file's checks and defaults (:mod:`wmr_cosim.sweep.study`), each with its exact message
(issue 30, mutation testing of the sweeps).

No FMU is built here: a study's errors in its own keys come before its systems are loaded, and
where a study must load, the expansion (which loads the systems) is replaced by one that records
the study it was given."""
from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from wmr_cosim.master.errors import UserError
from wmr_cosim.sweep import study as study_mod
from wmr_cosim.sweep.metrics import METRICS


@pytest.fixture
def parsed(tmp_path, monkeypatch):
    """load(text) -> the Study load_study builds from it, without loading its systems."""
    monkeypatch.setattr(study_mod, "expand", lambda s: ["expanded"])
    monkeypatch.setattr(study_mod, "default_suffix", lambda: ".parquet")

    def load(text: str, name: str = "s.toml", fmu_dirs=()):
        path = tmp_path / name
        path.write_text(textwrap.dedent(text))
        return study_mod.load_study(path, fmu_dirs=fmu_dirs)

    return load


SYS = '[systems]\nA = "a.toml"\n'


def error(tmp_path, text: str) -> str:
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(text))
    with pytest.raises(UserError) as e:
        study_mod.load_study(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}: ")
    return msg[len(f"{path}: "):]


def test_the_defaults_of_a_minimal_study(parsed, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    s = parsed(SYS, name="my_study.toml")
    assert s.name == "my_study" and s.systems == {"A": (tmp_path / "a.toml").resolve()}
    assert (s.stop, s.step, s.metrics_from, s.seed, s.samples) == (None, None, 5.0, 0, 1)
    assert s.metrics == list(METRICS) and s.roles == {"plant": "plant", "trajectory": "trajectory",
                                                      "controller": "controller"}
    assert s.parameters == [] and s.runs == ["expanded"] and s.fmu_dirs == []
    assert s.output == Path("results") / "my_study.parquet" and s.figure == Path("results") / "my_study.png"
    assert s.path == tmp_path / "my_study.toml"


def test_every_key_of_the_study_table_is_read(parsed, tmp_path):
    s = parsed(f"""
        [study]
        name = "n"
        stop = 2
        step = 0.01
        metrics_from = 0
        seed = 3
        samples = 4
        output = "out/t.csv"
        figure = "fig/f.png"
        metrics = ["rms_torque"]
        instances = {{ plant = "p", controller = "c" }}
        {SYS}
        [parameters.k]
        set = "p.k"
        distribution = "normal"
        mean = 1.0
        std = 0.5
        """, fmu_dirs=[tmp_path / "x" / ".." / "f"])
    assert (s.name, s.stop, s.step, s.metrics_from, s.seed, s.samples) == ("n", 2.0, 0.01, 0.0, 3, 4)
    assert type(s.stop) is float and type(s.metrics_from) is float
    assert s.output == tmp_path / "out" / "t.csv" and s.figure == tmp_path / "fig" / "f.png"
    assert s.metrics == ["rms_torque"] and s.roles == {"plant": "p", "trajectory": "trajectory", "controller": "c"}
    assert s.fmu_dirs == [(tmp_path / "f").resolve()]
    (p,) = s.parameters
    assert (p.name, p.targets, p.distribution, p.args, p.values) == ("k", ["p.k"], "normal",
                                                                     {"mean": 1.0, "std": 0.5}, None)


def test_a_parquet_output_becomes_csv_without_pyarrow(parsed, monkeypatch, tmp_path):
    monkeypatch.setattr(study_mod, "default_suffix", lambda: ".csv")
    s = parsed('[study]\noutput = "t.parquet"\n' + SYS)
    assert s.output == tmp_path / "t.csv" and s.figure == tmp_path / "t.png"
    s = parsed('[study]\noutput = "t.csv"\n' + SYS)
    assert s.output == tmp_path / "t.csv"
    s = parsed('[study]\nname = "q"\n' + SYS)
    assert s.output == Path("results") / "q.csv"


def test_a_parquet_output_stays_with_pyarrow(parsed, tmp_path):
    assert parsed('[study]\noutput = "t.parquet"\n' + SYS).output == tmp_path / "t.parquet"


@pytest.mark.parametrize("entry, text", [
    ('[study]\nstop = 0\n', "[study] stop = 0 must be a positive number of seconds"),
    ('[study]\nstop = -1.5\n', "[study] stop = -1.5 must be a positive number of seconds"),
    ('[study]\nstep = true\n', "[study] step = True must be a positive number of seconds"),
    ('[study]\nstep = "1"\n', "[study] step = '1' must be a positive number of seconds"),
    ('[study]\nstop = inf\n', "[study] stop = inf must be a positive number of seconds"),
    ('[study]\nmetrics_from = nan\n', "[study] metrics_from = nan must be a number of seconds"),
    ('[study]\nseed = -1\n', "[study] seed = -1 must be an integer >= 0"),
    ('[study]\nseed = 1.0\n', "[study] seed = 1.0 must be an integer >= 0"),
    ('[study]\nseed = true\n', "[study] seed = True must be an integer >= 0"),
    ('[study]\nmetrics = []\n', "[study] metrics must be a non-empty list of " + ", ".join(METRICS)),
    ('[study]\nmetrics = "table1"\n', "[study] metrics must be a non-empty list of " + ", ".join(METRICS)),
    ('[study]\nmetrics = ["table1", "rms"]\n', "[study] metrics: unknown metric 'rms'; the metrics are "
                                               + ", ".join(METRICS)),
    ('[study]\ninstances = "plant"\n', "[study] instances must be a table, e.g. {plant = \"plant\"}"),
    ('[study]\ninstances = { robot = "plant" }\n', "[study] instances: 'robot' = 'plant'; the keys are plant, "
                                                   "trajectory, controller, each an instance name"),
    ('[study]\ninstances = { plant = 1 }\n', "[study] instances: 'plant' = 1; the keys are plant, trajectory, "
                                             "controller, each an instance name"),
    ('[study]\noutput = "t.txt"\n', "[study] output = 't.txt' must end in .parquet or .csv"),
    ('[study]\noutput = ""\n', "[study] output must be a file name string"),
    ('[study]\noutput = 3\n', "[study] output must be a file name string"),
    ('[study]\nsamples = 3\n', "[study] samples is only for studies with distribution parameters; remove it or "
                               "give a parameter a distribution"),
])
def test_each_bad_study_key_is_named(tmp_path, entry, text):
    assert error(tmp_path, entry + SYS) == text


def test_a_zero_stop_is_refused_but_a_zero_metrics_from_is_not(parsed):
    assert parsed('[study]\nmetrics_from = 0\n' + SYS).metrics_from == 0.0
    assert parsed('[study]\nmetrics_from = -1\n' + SYS).metrics_from == -1.0
    assert parsed('[study]\nseed = 0\n' + SYS).seed == 0


@pytest.mark.parametrize("text, msg", [
    ("", 'no [systems] table; add one, e.g. IAFC = "../systems/iafc_circle.toml"'),
    ("[systems]\n", 'no [systems] table; add one, e.g. IAFC = "../systems/iafc_circle.toml"'),
    ('systems = "a.toml"\n', 'no [systems] table; add one, e.g. IAFC = "../systems/iafc_circle.toml"'),
    ("[systems]\nA = 1\n", "[systems] A: must be a system file path string"),
    ("parameters = 1\n" + SYS, "'parameters' must hold tables [parameters.NAME]"),
])
def test_systems_and_parameters_must_be_tables(tmp_path, text, msg):
    assert error(tmp_path, text) == msg


SAMPLES = "a study with distribution parameters needs samples = N (an integer >= 1)"


@pytest.mark.parametrize("samples, msg", [
    (None, f"[study] samples = None: {SAMPLES}"), ("0", f"[study] samples = 0: {SAMPLES}"),
    ("true", f"[study] samples = True: {SAMPLES}"), ("2.0", f"[study] samples = 2.0: {SAMPLES}"),
])
def test_a_random_study_needs_a_count_of_samples(tmp_path, samples, msg):
    head = f"[study]\nsamples = {samples}\n" if samples is not None else ""
    param = '[parameters.k]\nset = "p.k"\ndistribution = "uniform"\nlow = 0\nhigh = 1\n'
    assert error(tmp_path, head + SYS + param) == msg


def test_one_sample_is_enough(parsed):
    s = parsed("[study]\nsamples = 1\n" + SYS + '[parameters.k]\nset = "p.k"\ndistribution = "integers"\n'
               'low = 1\nhigh = 2\n')
    assert s.samples == 1 and s.parameters[0].args == {"low": 1, "high": 2} and s.random


def test_a_choice_distribution_takes_its_values(parsed):
    # was refused: choice's own key `values` counted as a second grid kind
    s = parsed("[study]\nsamples = 2\n" + SYS + '[parameters.k]\nset = "p.k"\ndistribution = "choice"\n'
               'values = [1, 2]\n')
    assert s.parameters[0].distribution == "choice" and s.parameters[0].args == {"values": [1, 2]}


W = "[parameters.p]"


@pytest.mark.parametrize("param, msg", [
    ("p = 1", f"{W}: must be a table with set = \"instance.variable\" and values"),
    ('[parameters.p]\nset = "a.b"\ndistribution = "beta"\n', f"{W}: unknown distribution 'beta'; use one of "
                                                             "uniform, normal, lognormal, loguniform, integers, choice"),
    ('[parameters.p]\nset = "a.b"\nvalues = [1]\nlow = 0\n', "unknown key 'low' in [parameters.p]; the keys are "
                                                             "distribution, linspace, logspace, set, values"),
    ('[parameters.p]\nset = "a.b"\ndistribution = "uniform"\nlow = 0\nhigh = 1\nstd = 1\n',
     "unknown key 'std' in [parameters.p]; the keys are distribution, high, linspace, logspace, low, set, values"),
    ('[parameters.p]\nvalues = [1]\n', f"{W}: set = None must name \"instance.variable\" (or a list of them)"),
    ('[parameters.p]\nset = "ab"\nvalues = [1]\n', f"{W}: set = 'ab' must name \"instance.variable\" (or a list "
                                                   "of them)"),
    ('[parameters.p]\nset = []\nvalues = [1]\n', f"{W}: set = [] must name \"instance.variable\" (or a list of "
                                                 "them)"),
    ('[parameters.p]\nset = ["a.b", 3]\nvalues = [1]\n', f"{W}: set = ['a.b', 3] must name \"instance.variable\" "
                                                         "(or a list of them)"),
    ('[parameters.p]\nset = ["c.fmu", "a.b"]\nvalues = ["x.fmu"]\n', f"{W}: an FMU swap (c.fmu) must be the only "
                                                                     "target"),
    ('[parameters.p]\nset = "a.b"\n', f"{W}: give exactly one of values, linspace, logspace or distribution "
                                      "(found none)"),
    ('[parameters.p]\nset = "a.b"\nvalues = [1]\nlinspace = [0, 1, 2]\n',
     f"{W}: give exactly one of values, linspace, logspace or distribution (found values, linspace)"),
    ('[parameters.p]\nset = "a.b"\nlogspace = [1, 2, 2]\ndistribution = "choice"\nvalues = [1]\n',
     f"{W}: give exactly one of values, linspace, logspace or distribution (found logspace, distribution)"),
    ('[parameters.p]\nset = "c.fmu"\ndistribution = "choice"\nvalues = ["x.fmu"]\n',
     f"{W}: an FMU swap takes values = [...], not a distribution"),
    ('[parameters.p]\nset = "c.fmu"\ndistribution = "uniform"\nlow = 0\nhigh = 1\n',
     f"{W}: an FMU swap takes values = [...], not a distribution"),
    ('[parameters.p]\nset = "a.b"\nvalues = 1\n', f"{W}: values must be a list"),
    ('[parameters.p]\nset = "a.b"\nvalues = []\n', f"{W}: values is empty; give at least one value"),
    ('[parameters.p]\nset = "c.fmu"\nvalues = ["x.fmu", 2]\n', f"{W}: the values of an FMU swap are FMU file paths"),
    ('[parameters.p]\nset = "a.b"\nlinspace = [0, 1]\n', f"{W}: linspace = [0, 1] must be [start, stop, count] "
                                                         "with an integer count"),
])
def test_each_bad_parameter_is_named(tmp_path, param, msg):
    text = SYS + param if param.startswith("[") else SYS + "[parameters]\n" + param + "\n"
    assert error(tmp_path, text) == msg


def test_parameters_keep_their_order_targets_and_values(parsed, tmp_path):
    s = parsed(SYS + """
        [parameters.b]
        set = ["d.x", "d.y"]
        values = [1, 2.5, 3]
        [parameters.a]
        set = "c.fmu"
        values = ["f/A.fmu", "../B.fmu"]
        [parameters.c]
        set = "d.z"
        linspace = [0.0, 1.0, 3]
        [parameters.d]
        set = "d.w"
        logspace = [1.0, 100.0, 3]
        """)
    b, a, c, d = s.parameters
    assert [p.name for p in s.parameters] == ["b", "a", "c", "d"]
    assert b.targets == ["d.x", "d.y"] and b.values == [1, 2.5, 3] and b.distribution is None
    assert a.targets == ["c.fmu"] and a.is_fmu and not b.is_fmu
    assert a.values == [str((tmp_path / "f/A.fmu").resolve()), str((tmp_path / "../B.fmu").resolve())]
    assert c.values == [0.0, 0.5, 1.0] and d.values == pytest.approx([1.0, 10.0, 100.0], rel=1e-12)
    assert s.columns[:7] == ["run_id", "system", "sample", "b", "a", "c", "d"]
    assert not s.random


def test_a_top_level_key_or_a_study_key_unknown_is_named(tmp_path):
    assert error(tmp_path, "extra = 1\n" + SYS) == ("unknown key 'extra' in the top level; the keys are parameters, "
                                                    "study, systems")
    assert error(tmp_path, "[study]\nnmae = 'x'\n" + SYS).startswith("unknown key 'nmae' in [study]; the keys are ")


def test_a_missing_study_file_is_named(tmp_path):
    with pytest.raises(UserError, match="study file not found"):
        study_mod.load_study(tmp_path / "none.toml")
