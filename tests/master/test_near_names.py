"""A name an FMU lacks is reported with the near names it has (``--set controller.Kp=5``)."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from wmr_cosim.master.near_names import did_you_mean, near_names

GAINS = [SimpleNamespace(name=n, causality=c) for n, c in
         [("Kpx", "parameter"), ("Kpy", "parameter"), ("Kpphi", "parameter"), ("Kdx", "parameter"),
          ("x", "input"), ("tau_r", "output"), ("k", "parameter")]]


def test_near_names_are_the_prefixed_then_the_close_ones_among_settable_variables():
    assert near_names("Kp", GAINS, "value") == ["Kpx", "Kpy", "Kpphi"]
    assert near_names("Kdy", GAINS, "value") == ["Kpy", "Kdx"]   # difflib's order
    assert near_names("K", GAINS, "value") == ["k"]          # another case first
    assert near_names("tau_r", GAINS, "value") == []          # an output cannot take a value
    assert near_names("tau", GAINS, "output") == ["tau_r"]
    assert near_names("zzz", GAINS) == []


def test_did_you_mean_lists_the_names():
    assert did_you_mean(["a"]) == "did you mean 'a'?"
    assert did_you_mean(["a", "b", "c"]) == "did you mean 'a', 'b' or 'c'?"


@pytest.mark.slow
def test_cli_set_of_a_missing_gain_suggests_the_gains(tmp_path, capsys):
    from wmr_cosim.cli import main
    from wmr_cosim.fmus.build import build_all
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    build_all(tmp_path / "fmus", names=["Trajectory", "WmrPlant", "Disturbance", "IafcController"])
    status = main(["run", str(root / "systems" / "iafc_circle.toml"), "--fmus", str(tmp_path / "fmus"),
                   "--set", "controller.Kp=5", "--out", str(tmp_path / "r.csv")])
    err = capsys.readouterr().err.strip()
    assert status == 2 and "\n" not in err and not (tmp_path / "r.csv").exists()
    assert err.endswith("iafc_circle.toml: instance 'controller', variable 'Kp' is given a value but "
                        "IafcController.fmu has no such variable; did you mean 'Kpx', 'Kpy' or 'Kpphi'? "
                        "(`wmr-cosim info IafcController.fmu` lists its variables)"), err
