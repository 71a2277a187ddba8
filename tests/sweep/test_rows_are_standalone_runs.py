"""Every row of a study equals a standalone run of its own configuration: the system file with
the row's FMU and parameter values written into it, loaded and run fresh (no session, no
cache), its metrics computed from the results. Under the default reuse the worker keeps loaded
systems and FMU instances across runs; a cache keyed without the swapped FMU (issue 30: the
F&L row got AFC's result) or an instance not reset between runs shows here."""
from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
import tomli_w
import tomllib
from hypothesis import example, given, settings, strategies as st

from wmr_cosim.master.system import load_system
from wmr_cosim.sweep import load_study, run_study
from wmr_cosim.sweep.metrics import compute_metrics

from .conftest import study_text

STOP, FROM = 0.4, 0.1
CONTROLLERS = ["AfcController.fmu", "FlController.fmu", "IafcController.fmu"]
SYSTEMS = {"AFC": "afc_circle", "IAFC": "iafc_circle", "F&L": "fl_circle"}
STUDY = """
    [study]
    stop = %(stop)r
    metrics_from = %(from)r
    output = "{out}/study.csv"

    [systems]
    %(systems)s

    [parameters.c]
    set = "controller.fmu"
    values = %(controllers)s

    [parameters.constant]
    set = ["disturbance.constant_r", "disturbance.constant_l"]
    values = %(constants)s
"""


def _standalone(systems: Path, fmus: Path, folder: Path, label: str, row: dict, study) -> dict:
    """The row's configuration as a system file of its own, run fresh: its metrics."""
    doc = tomllib.loads((systems / f"{SYSTEMS[label]}.toml").read_text())
    doc["instances"]["controller"]["fmu"] = (fmus / row["c"]).as_posix()
    params = doc["instances"]["disturbance"].setdefault("parameters", {})
    params["constant_r"] = params["constant_l"] = row["constant"]
    doc["system"]["output"] = (folder / "standalone.csv").as_posix()
    path = folder / f"{row['run_id']}.toml"
    path.write_text(tomli_w.dumps(doc))
    res = load_system(path).run(stop_time=STOP, out=False, progress=False)
    return compute_metrics(res, study.metrics, study.roles, FROM)


def _study_rows_equal_standalone_runs(sweep_dirs, labels, controllers, constants, reuse=True):
    fmus, systems = sweep_dirs
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        text = STUDY % {
            "stop": STOP, "from": FROM,
            "systems": "\n    ".join(f'"{lb}" = "{{systems}}/{SYSTEMS[lb]}.toml"' for lb in labels),
            "controllers": "[" + ", ".join(f'"{{fmus}}/{c}"' for c in controllers) + "]",
            "constants": repr(list(constants))}
        path = folder / "study.toml"
        path.write_text(study_text(text, folder, systems, fmus))
        study = load_study(path)
        res = run_study(study, workers=0, reuse=reuse, figure=False)
        assert res.executed == len(labels) * len(controllers) * len(constants) and res.failed == 0
        assert len({r["run_id"] for r in res.rows}) == len(res.rows)
        for row in res.rows:
            want = _standalone(systems, fmus, folder, row["system"], row, study)
            for metric, value in want.items():
                assert row[metric] == pytest.approx(value, rel=1e-12, abs=1e-12), (
                    row["system"], row["c"], row["constant"], metric)


def test_each_swapped_controller_row_is_its_own_controllers_run(sweep_dirs):
    # The example: AFC's and F&L's FMUs swapped into one system under the default
    # reuse; each row must be that controller's, not the first one's (5.852 vs 4.631 there).
    _study_rows_equal_standalone_runs(sweep_dirs, ["AFC"], CONTROLLERS[:2], [6.0])


@pytest.mark.slow
@settings(max_examples=6, deadline=None)
@given(labels=st.lists(st.sampled_from(sorted(SYSTEMS)), min_size=1, max_size=2, unique=True),
       controllers=st.permutations(CONTROLLERS).flatmap(
           lambda p: st.integers(1, len(p)).map(lambda n: list(p[:n]))),
       constants=st.lists(st.sampled_from([0.0, 3.0, 6.0, 12.0]), min_size=1, max_size=2, unique=True),
       reuse=st.booleans())
@example(labels=["AFC", "F&L"], controllers=["FlController.fmu", "AfcController.fmu"],
         constants=[6.0, 0.0], reuse=True)
def test_every_row_of_a_study_is_a_standalone_run_of_its_configuration(
        sweep_dirs, labels, controllers, constants, reuse):
    _study_rows_equal_standalone_runs(sweep_dirs, labels, controllers, constants, reuse)
