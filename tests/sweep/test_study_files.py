"""Study files: expansion of grids and random draws, and bad files failing before any run."""
from __future__ import annotations

import pytest

from wmr_cosim.master.errors import UserError
from wmr_cosim.sweep import load_study, run_study

from .conftest import STUDY_20

GOOD_HEAD = """
    [study]
    stop = 1.0
    metrics_from = 0.5
    output = "{out}/table.csv"
    [systems]
    IAFC = "{systems}/iafc_circle.toml"
"""


def test_grid_expands_to_every_combination(write_study):
    study = load_study(write_study(STUDY_20 % "t.parquet"))
    assert len(study.runs) == 20
    assert len({r["run_id"] for r in study.runs}) == 20
    assert {r["params"]["constant"] for r in study.runs} == {0.0, 3.0, 6.0, 9.0, 12.0}
    run = study.runs[7]
    assert run["values"]["disturbance.constant_r"] == run["values"]["disturbance.constant_l"]
    assert not study.random and all(r["sample"] == -1 for r in study.runs)


def test_random_draws_are_seeded_and_common_to_the_systems(write_study):
    text = """
        [study]
        stop = 1.0
        metrics_from = 0.5
        samples = 4
        seed = 7
        [systems]
        IAFC = "{systems}/iafc_circle.toml"
        AFC = "{systems}/afc_circle.toml"
        [parameters.noise]
        set = "plant.noise_accel_std"
        distribution = "loguniform"
        low = 0.01
        high = 1.0
        [parameters.seed]
        set = "plant.noise_seed"
        distribution = "integers"
        low = 0
        high = 1000
    """
    a, b = load_study(write_study(text, "a.toml")), load_study(write_study(text, "b.toml"))
    assert study_draws(a) == study_draws(b) and len(a.runs) == 8 and a.random
    by_system = {}
    for r in a.runs:
        by_system.setdefault(r["system"], []).append(r["params"])
    assert by_system["IAFC"] == by_system["AFC"]
    assert all(0.01 <= p["noise"] <= 1.0 and isinstance(p["seed"], int) for p in by_system["AFC"])
    c = load_study(write_study(text.replace("seed = 7", "seed = 8"), "c.toml"))
    assert study_draws(c) != study_draws(a)


def study_draws(study):
    return [(r["system"], r["params"]) for r in study.runs]


def test_fmu_swap_is_a_parameter(write_study):
    study = load_study(write_study(GOOD_HEAD + """
        [parameters.controller]
        set = "controller.fmu"
        values = ["{fmus}/AfcController.fmu", "{fmus}/FlController.fmu"]
    """))
    assert [r["params"]["controller"] for r in study.runs] == ["AfcController.fmu", "FlController.fmu"]


@pytest.mark.parametrize("entry, needle", [
    ('[parameters.mass]\nset = "plant.mass"\nvalues = [1.0]', "[parameters.mass]"),
    ('[parameters.bogus]\nset = "nobody.x"\nvalues = [1.0]', "[parameters.bogus]"),
    ('[parameters.amp]\nset = "disturbance.constant_r"\nlinspace = [0.0, 12.0, 0]', "empty range"),
    ('[parameters.amp]\nset = "disturbance.constant_r"\nvalues = []', "values is empty"),
    ('[parameters.amp]\nset = "disturbance.constant_r"\ndistribution = "uniform"\nlow = 2\nhigh = 1',
     "empty range"),
    ('[parameters.amp]\nset = "disturbance.constant_r"\ndistribution = "gauss"\nmean = 0\nstd = 1',
     "unknown distribution 'gauss'"),
    ('[parameters.amp]\nset = "disturbance.constant_r"\nvalues = ["high"]', "[parameters.amp]"),
    ('[parameters.amp]\nset = "disturbance.constant_r"\nvalues = [1.0]\nstep = 2', "unknown key 'step'"),
    ('[parameters.ctrl]\nset = "controller.fmu"\nvalues = ["{out}/missing.fmu"]', "[parameters.ctrl]"),
])
def test_bad_study_fails_before_any_run_naming_the_entry(write_study, tmp_path, entry, needle):
    path = write_study(GOOD_HEAD + "\n" + entry.replace("{out}", tmp_path.as_posix()) + "\n")
    with pytest.raises(UserError) as e:
        run_study(path, workers=0, figure=False)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg and needle in msg, msg
    if needle.startswith("empty") or needle.startswith("unknown dist") or "values is" in needle:
        assert "[parameters.amp]" in msg, msg
    assert not (tmp_path / "table.csv").exists()


def test_samples_required_for_random_studies(write_study):
    path = write_study(GOOD_HEAD + """
        [parameters.amp]
        set = "disturbance.constant_r"
        distribution = "normal"
        mean = 6.0
        std = 1.0
    """)
    with pytest.raises(UserError, match="samples"):
        load_study(path)


def test_cli_reports_a_bad_study_in_one_line(write_study, capsys):
    from wmr_cosim.cli import main

    path = write_study(GOOD_HEAD + '[parameters.mass]\nset = "plant.mass"\nvalues = [1.0]\n')
    assert main(["sweep", str(path), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "[parameters.mass]" in err and str(path) in err


def test_shipped_study_loads(sweep_dirs, tmp_path):
    """studies/disturbance_sweep.toml: 3 controllers x 7 amplitudes x 6 frequencies."""
    from .conftest import ROOT

    text = (ROOT / "studies" / "disturbance_sweep.toml").read_text()
    text = text.replace('"../systems/', f'"{sweep_dirs[1].as_posix()}/')
    path = tmp_path / "disturbance_sweep.toml"
    path.write_text(text)
    study = load_study(path)
    assert list(study.systems) == ["IAFC", "AFC", "F&L"] and len(study.runs) == 126
    amps = sorted({r["params"]["constant"] for r in study.runs})
    freqs = sorted({r["params"]["frequency"] for r in study.runs})
    assert amps[0] == 0.0 and amps[-1] == 12.0 and freqs[0] == 0.1 and freqs[-1] == 5.0


def test_csv_table_keeps_text_columns_that_look_like_numbers(tmp_path):
    # Run ids are 16 hex digits: "906907571952e141" parses as a float and "1234567890123456"
    # as an int. Read back as numbers, a resumed study would not find its finished runs.
    from wmr_cosim.sweep import read_table, write_table

    rows = [{"run_id": "906907571952e141", "system": "1", "constant": 6.0, "status": "ok", "message": "12"},
            {"run_id": "1234567890123456", "system": "IAFC", "constant": 3, "status": "error", "message": "x"}]
    path = tmp_path / "t.csv"
    write_table(path, rows, ["run_id", "system", "constant", "status", "message"])
    assert read_table(path) == rows


def test_a_value_outside_the_fmus_range_is_refused_before_any_run(write_study):
    path = write_study("""
        [study]
        stop = 1.0
        metrics_from = 0.5
        [systems]
        IAFC = "{systems}/iafc_circle.toml"
        [parameters.substeps]
        set = "plant.substeps"
        values = [0, 1]
    """)
    with pytest.raises(UserError, match=r"\[parameters.substeps\] sets plant.substeps = 0 .*out of its range >= 1"):
        load_study(path)


def test_reading_a_missing_table_names_it_and_what_to_do(tmp_path):
    from wmr_cosim.master.errors import UserError
    from wmr_cosim.sweep import read_table, write_table

    with pytest.raises(UserError, match=r"nothere\.csv: no such study table; run the study first"):
        read_table(tmp_path / "nothere.csv")
    # A study without pyarrow writes .csv where .parquet was asked for: the message points to it.
    write_table(tmp_path / "t.csv", [{"run_id": "a", "status": "ok"}], ["run_id", "status"])
    with pytest.raises(UserError, match=r"t\.parquet: no such study table \(there is t\.csv beside it\)"):
        read_table(tmp_path / "t.parquet")


def test_reading_parquet_without_pyarrow_says_how_to_install_it(tmp_path, monkeypatch):
    from wmr_cosim.master.errors import UserError
    from wmr_cosim.sweep import table

    (tmp_path / "t.parquet").write_bytes(b"PAR1")
    monkeypatch.setattr(table, "_have_pyarrow", lambda: False)
    with pytest.raises(UserError, match=r"t\.parquet: reading a Parquet study table needs pyarrow: "
                                        r"pip install 'wmr-cosim\[parquet\]'"):
        table.read_table(tmp_path / "t.parquet")
