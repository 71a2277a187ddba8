"""Every recording path writes the rows the full recording writes (issue 29): the CSV of
``--output-interval`` is every n-th line of the full CSV, the CSV of ``--output-variables`` holds
the full CSV's text of those columns, a run without a CSV returns the same values, and all of
them with the CSV formatted by the writer process (a run of more than
``results.BACKGROUND_MIN_VALUES`` values) and in-process alike."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wmr_cosim.fmus.build import build_all
from wmr_cosim.master import load_system
from wmr_cosim.master import results as results_module

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def iafc(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("recording_paths")
    build_all(out / "fmus", names=["Trajectory", "WmrPlant", "Disturbance", "IafcController"])
    text = (ROOT / "systems" / "iafc_circle.toml").read_text()
    path = out / "iafc_circle.toml"
    path.write_text(text.replace('"../build/fmus/', f'"{(out / "fmus").as_posix()}/'))
    return path


def lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


@pytest.mark.parametrize("background", [True, False])
def test_every_recording_mode_writes_the_full_runs_rows(iafc, tmp_path, monkeypatch, background):
    # 1.5 s of the paper loop: 1501 rows x 41 columns, above the writer process's threshold.
    monkeypatch.setattr(results_module, "BACKGROUND_MIN_VALUES", 1 if background else 10**12)
    stop = 1.5
    full = load_system(iafc).run(stop_time=stop, out=tmp_path / "full.csv", progress=False)
    assert len(full) == 1501
    want = lines(tmp_path / "full.csv")
    # --output-interval 0.01: rows 0, 10, 20, ...; the returned results keep every step
    every = load_system(iafc).run(stop_time=stop, out=tmp_path / "every.csv", progress=False,
                                  output_interval=0.01)
    assert lines(tmp_path / "every.csv") == [want[0]] + want[1::10]
    assert every.tobytes() == full.tobytes()
    # --output-variables: those columns (in the instances' order), their text as in the full CSV
    from wmr_cosim.cli.run import with_output_variables

    names = ["plant.phi", "controller.tau_r", "trajectory.x_r"]
    some = with_output_variables(load_system(iafc), ",".join(names)).run(
        stop_time=stop, out=tmp_path / "some.csv", progress=False)
    got = lines(tmp_path / "some.csv")
    header, got_header = want[0].split(","), got[0].split(",")
    assert sorted(h.split(" [")[0] for h in got_header) == sorted(["time", *names])
    cols = [header.index(h) for h in got_header]
    assert len(got) == len(want)
    assert [r.split(",") for r in got] == [[r.split(",")[c] for c in cols] for r in want]
    for n in names:
        assert some[n].tobytes() == full[n].tobytes()
    # no CSV at all (a study's runs): the same values
    memory = load_system(iafc).run(stop_time=stop, out=False, progress=False)
    assert memory.tobytes() == full.tobytes()
    np.testing.assert_array_equal(memory["time"], 1e-3 * np.arange(1501))
