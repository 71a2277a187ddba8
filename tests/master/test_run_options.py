"""``wmr-cosim run --start-time, --output-interval, --output-variables`` (as fmpy and OMSimulator
have them): each checked in one line, the CSV holding what they ask for."""
from __future__ import annotations

import numpy as np
import pytest

from wmr_cosim.cli import main
from wmr_cosim.master import read_results


def _run(mass_spring, tmp_path, *extra, name="r.csv"):
    out = tmp_path / name
    status = main(["run", str(mass_spring(stop=1.0, step=0.01)), "--quiet", "--out", str(out), *extra])
    return status, out


def test_output_interval_writes_every_nth_row(mass_spring, tmp_path):
    status, out = _run(mass_spring, tmp_path, "--output-interval", "0.1")
    assert status == 0
    full_status, full = _run(mass_spring, tmp_path, name="full.csv")
    assert full_status == 0
    r, every = read_results(out), read_results(full)
    np.testing.assert_allclose(r["time"], np.arange(11) * 0.1, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(r["mass.x"], every["mass.x"][::10])   # the same values, not resampled


def test_output_variables_records_only_those(mass_spring, tmp_path):
    status, out = _run(mass_spring, tmp_path, "--output-variables", "spring.F, mass.x")
    assert status == 0
    assert out.read_text().splitlines()[0] == "time [s],mass.x [m],spring.F [N]"


def test_start_time_moves_the_first_row(mass_spring, tmp_path):
    status, out = _run(mass_spring, tmp_path, "--start-time", "0.5", "--output-variables", "mass.x")
    r = read_results(out)
    assert status == 0 and r["time"][0] == 0.5 and r["time"][-1] == pytest.approx(1.0, abs=1e-12)
    assert len(r) == 51


@pytest.mark.parametrize("extra, message", [
    (["--output-interval", "0.015"], r"--output-interval 0.015 s is not a whole multiple of the step 0.01 s; "
                                     r"give k times the step, e.g. 0.01 or 0.02"),
    (["--output-interval", "0"], r"--output-interval 0 s is not a whole multiple of the step 0.01 s"),
    (["--output-variables", "mass.xx"], r"--output-variables 'mass.xx': MsTestMass.fmu \(instance 'mass'\) "
                                        r"has no variable 'xx' to record; did you mean 'x'\?"),
    (["--output-variables", "mas.x"], r"--output-variables 'mas.x': unknown instance 'mas'; did you mean "
                                      r"'mass'\? the instances are mass, spring"),
    (["--output-variables", "x"], r"--output-variables 'x': expected INSTANCE.VARIABLE names"),
    (["--start-time", "2"], r"system\.toml"),
])
def test_bad_values_are_one_line_errors_naming_the_option(mass_spring, tmp_path, capsys, extra, message):
    import re

    status, out = _run(mass_spring, tmp_path, *extra)
    err = capsys.readouterr().err.strip()
    assert status == 2 and "\n" not in err and re.search(message, err), err
    assert err.startswith("wmr-cosim: error: ") and "system.toml" in err
    assert not out.exists()
