"""Where a run's rows go (wmr_cosim.master.results, "Where a run's rows go"; cli/run.py): a run
writes NAME.partial.csv and renames it to NAME.csv when it finishes; a failed run leaves the last
good CSV as it was; a system file's output outside the current folder, or replacing the CSV of
another system, is announced before the run."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from wmr_cosim.cli import main
from wmr_cosim.cli.run import output_notes
from wmr_cosim.master import read_results

FAULTY = ('[system]\nstop = 2.0\nstep = 0.1\noutput = "{out}"\n[instances.f]\nfmu = "{fmus}/MsTestFaulty.fmu"\n'
          'parameters = { mode = 0, t_fail = 1.0 }\n')


def test_a_failed_run_keeps_the_last_good_csv_and_its_rows_in_partial(make_system, tmp_path, capsys):
    out = tmp_path / "res" / "f.csv"
    p = make_system(FAULTY.replace("{out}", out.as_posix()))
    assert main(["run", str(p), "--quiet"]) == 0
    good = out.read_bytes()
    assert len(read_results(out)) == 21 and not (tmp_path / "res" / "f.partial.csv").exists()
    assert main(["run", str(p), "--quiet", "--set", "f.mode=1"]) == 2
    err = capsys.readouterr().err
    partial = tmp_path / "res" / "f.partial.csv"
    assert f"results up to t = 0.9 s are in {partial}" in err, err
    assert out.read_bytes() == good                      # the good results untouched
    np.testing.assert_allclose(read_results(partial)["f.y"], np.arange(10) * 0.1, atol=1e-15)
    assert main(["run", str(p), "--quiet"]) == 0          # a finished run replaces both
    assert out.read_bytes() == good and not partial.exists()


def test_notes_for_an_output_outside_the_folder_or_of_another_system(tmp_path):
    here = tmp_path / "mine"
    here.mkdir()
    other = tmp_path / "results" / "iafc_circle.csv"
    system = here / "my_afc.toml"
    (note,) = output_notes(system, other, cwd=here)
    assert note == (f"note: {system}: the results go to {other}, outside the current folder "
                    f"([system] output); pass --out FILE to write elsewhere")
    other.parent.mkdir()
    other.write_text("time [s]\n0.0\n")
    notes = output_notes(system, other, cwd=tmp_path)
    assert notes == [f"note: {system}: [system] output {other} is there and named after another system; "
                     f"this run replaces it when it finishes (pass --out FILE to keep it)"]
    assert output_notes(system, here / "results" / "my_afc.csv", cwd=here) == []
    assert output_notes(system, None, cwd=here) == []       # --out: the user chose it
    assert output_notes(here / "iafc_circle.toml", other, cwd=tmp_path) == []   # its own CSV


def test_cli_run_prints_the_note_before_the_run(make_system, tmp_path, capsys, monkeypatch):
    out = tmp_path / "elsewhere" / "f.csv"
    p = make_system(FAULTY.replace("{out}", out.as_posix()))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["run", str(p)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith(f"note: {p}: the results go to {out}, outside the current folder"), err
    assert err[-1] == f"results: {out}"
    assert sorted(x.name for x in Path(out.parent).iterdir()) == ["f.csv"]


def test_an_output_that_is_a_folder_fails_before_the_run(make_system, tmp_path, capsys):
    folder = tmp_path / "out"
    folder.mkdir()
    p = make_system(FAULTY.replace("{out}", folder.as_posix()))
    assert main(["run", str(p), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"wmr-cosim: error: {folder}: is a folder where a file is needed; give a file path"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out", "system.toml"]
