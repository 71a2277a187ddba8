"""The build command: argument checks and idempotence through ``main``."""
from __future__ import annotations

import pytest


def test_build_cli_rejects_an_unknown_name(tmp_path, capsys):
    from wmr_cosim.fmus.build import main
    with pytest.raises(SystemExit) as e:
        main(["--out", str(tmp_path), "NoSuchFmu"])
    assert e.value.code == 2 and "NoSuchFmu" in capsys.readouterr().err


def test_build_cli_builds_then_reports_up_to_date(tmp_path, capsys):
    from wmr_cosim.fmus.build import main
    assert main(["--out", str(tmp_path), "Trajectory"]) == 0
    assert main(["--out", str(tmp_path), "Trajectory"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "built in" in out[0] and out[1].endswith("up to date")
    assert (tmp_path / "Trajectory.fmu").is_file() and (tmp_path / "Trajectory.fmu.stamp").is_file()
