"""A metric needs only the variables it reads: a controller without ``time_saturated`` runs a
study of the other metrics, and a study that asks for it is refused naming the FMU."""
from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest

from wmr_cosim.master.errors import UserError
from wmr_cosim.sweep import load_study, run_study
from wmr_cosim.sweep.metrics import needed_variables

HEAD = """
    [study]
    stop = 0.2
    metrics_from = 0.1
    output = "{out}/table.csv"
    metrics = %s
    [systems]
    IAFC = "{systems}/iafc_circle.toml"
    [parameters.controller]
    set = "controller.fmu"
    values = ["{out}/NoSaturation.fmu"]
"""


def _without_time_saturated(src: Path, dst: Path) -> None:
    """``src`` with its last variable (``time_saturated``) taken out of the model description."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                xml = data.decode()
                xml, n = re.subn(r'\s*<ScalarVariable name="time_saturated".*?</ScalarVariable>', "",
                                 xml, flags=re.S)
                assert n == 1
                last = xml.count("<ScalarVariable ") + 1
                xml = xml.replace(f'\n\t\t\t<Unknown index="{last}" dependencies=""/>', "")
                data = xml.encode()
            zout.writestr(item, data)


@pytest.fixture
def no_saturation(sweep_dirs, tmp_path) -> Path:
    fmus, _ = sweep_dirs
    (tmp_path / "IafcController.fmu").write_bytes((fmus / "IafcController.fmu").read_bytes())
    _without_time_saturated(fmus / "IafcController.fmu", tmp_path / "NoSaturation.fmu")
    return tmp_path / "NoSaturation.fmu"


def test_each_metric_needs_only_what_it_reads():
    roles = {"plant": "p", "trajectory": "t", "controller": "c"}
    assert needed_variables(["rms_torque"], roles) == {"p": ("x", "y", "phi"), "t": ("x_r", "y_r", "phi_r"),
                                                       "c": ("tau_r", "tau_l")}
    assert needed_variables(["time_saturated"], roles)["c"] == ("time_saturated",)
    assert "c" not in needed_variables(["table1", "max_position_error"], roles)


def test_a_controller_without_time_saturated_runs_the_other_metrics(write_study, no_saturation):
    path = write_study(HEAD % '["table1", "rms_torque"]')
    path.write_text(path.read_text().replace('NoSaturation.fmu"]', 'NoSaturation.fmu", "%s"]'
                                             % (no_saturation.parent / "IafcController.fmu").as_posix()))
    rows = run_study(path, workers=0, figure=False, progress=False).rows
    assert [r["status"] for r in rows] == ["ok", "ok"], rows
    mine, stock = sorted(rows, key=lambda r: r["controller"] != "NoSaturation.fmu")
    assert mine["controller"] == "NoSaturation.fmu" and "time_saturated" not in mine
    for column in ("avg_pct", "x_pct", "rms_torque"):   # the same controller, one output fewer
        assert mine[column] == pytest.approx(stock[column], rel=1e-12, abs=1e-15)
    assert 0.0 < mine["rms_torque"] < 100.0


def test_asking_for_time_saturated_names_the_fmu_and_what_to_do(write_study, no_saturation):
    path = write_study(HEAD % '["table1", "time_saturated"]')
    with pytest.raises(UserError) as e:
        load_study(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg, msg
    assert ("metric 'time_saturated' reads controller.time_saturated but NoSaturation.fmu "
            "(instance 'controller') has no output 'time_saturated'; drop 'time_saturated' "
            "from [study] metrics or use an FMU with that output") in msg, msg


def test_an_unrecorded_variable_says_which_record_to_extend(write_study, sweep_dirs, tmp_path):
    _, systems = sweep_dirs
    text = (systems / "iafc_circle.toml").read_text().replace(
        '[instances.controller]\n', '[instances.controller]\nrecord = ["tau_r"]\n')
    (tmp_path / "short.toml").write_text(text)
    path = write_study(HEAD.replace("{systems}/iafc_circle.toml", "{out}/short.toml")
                       .split("[parameters.controller]")[0] % '["rms_torque"]')
    with pytest.raises(UserError, match=r"metric 'rms_torque' reads controller\.tau_l but .*short\.toml "
                                        r"does not record it; add 'tau_l' to \[instances\.controller\] record"):
        load_study(path)
