"""SIGTERM stops a study as Ctrl-C does: one line "interrupted; finished runs are in TABLE (rerun
to resume)", the finished runs kept, exit status 143 (128 + SIGTERM; Ctrl-C gives 130); a rerun
resumes."""
from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time

import pytest

STUDY = """
    [study]
    stop = 1.0
    metrics_from = 0.5
    output = "{out}/table.csv"
    [systems]
    IAFC = "{systems}/iafc_circle.toml"
    [parameters.constant]
    set = "disturbance.constant_r"
    linspace = [0.0, 12.0, 40]
"""


def _rows(path) -> list[dict]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
@pytest.mark.parametrize("sig, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_stops_the_study_keeping_its_finished_runs(write_study, tmp_path, sig, status):
    path = write_study(STUDY)
    table = tmp_path / "table.csv"
    env = dict(os.environ)
    argv = [sys.executable, "-m", "wmr_cosim.cli", "sweep", str(path), "--workers", "0", "--quiet"]
    # start_new_session: the signal goes to the sweep alone, as `kill PID` sends it
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    deadline = time.monotonic() + 60
    while len(_rows(table)) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if "interrupted" in ln or "error" in ln]
    assert lines == [f"wmr-cosim: interrupted; finished runs are in {table} (rerun to resume)"], err
    done = len(_rows(table))
    assert 2 <= done < 40
    rerun = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert len(_rows(table)) == 40
