"""``wmr-cosim examples DIR --fmi-version 3``: the shipped systems and studies copied with the FMUs
built as FMI 3.0 into ``DIR/build/fmus3``, where the copied system files point; FMI 2.0 (and
``DIR/build/fmus``, the files as shipped) stays the default."""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from wmr_cosim.fmus.build import REGISTRY
from wmr_cosim.master.examples import copy_examples, examples_fmu_dir, shipped_files


def _cli(*args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "wmr_cosim.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_fmi3_copies_point_the_systems_at_fmus3_and_leave_the_rest_as_shipped(tmp_path):
    v2, v3 = tmp_path / "v2", tmp_path / "v3"
    copy_examples(v2, build=False)
    copy_examples(v3, build=False, fmi_version=3)
    assert examples_fmu_dir(v3, 3) == v3 / "build" / "fmus3" and examples_fmu_dir(v2) == v2 / "build" / "fmus"
    for kind in ("systems", "studies"):
        for src in shipped_files(kind):
            shipped = src.read_text(encoding="utf-8")
            assert (v2 / kind / src.name).read_text(encoding="utf-8") == shipped   # the default: as shipped
            got = (v3 / kind / src.name).read_text(encoding="utf-8")
            # the one difference: the FMU paths' folder
            assert got == shipped.replace('"../build/fmus/', '"../build/fmus3/'), src.name
            assert '"../build/fmus/' not in got
    assert '"../build/fmus3/WmrPlant.fmu"' in (v3 / "systems" / "iafc_circle.toml").read_text()
    with pytest.raises(ValueError, match="FMI 2 or 3"):
        copy_examples(tmp_path / "v4", build=False, fmi_version=4)


def test_the_cli_option_and_its_help(tmp_path):
    p = _cli("examples", str(tmp_path / "ex"), "--no-build", "--fmi-version", "3", timeout=120)
    assert p.returncode == 0, p.stderr
    assert '"../build/fmus3/Trajectory.fmu"' in (tmp_path / "ex" / "systems" / "iafc_circle.toml").read_text()
    assert not (tmp_path / "ex" / "build").exists()
    bad = _cli("examples", str(tmp_path / "ex2"), "--fmi-version", "4", timeout=120)
    assert bad.returncode == 2 and "--fmi-version" in bad.stderr
    assert "build/fmus3" in " ".join(_cli("examples", "--help", timeout=120).stdout.split())


@pytest.mark.slow  # builds the 12 FMUs as FMI 3.0 (about 15 s), then runs 0.05 s of the loop
def test_examples_fmi3_builds_fmi3_fmus_that_the_copied_systems_run(tmp_path):
    pytest.importorskip("pythonfmu3")
    ex = tmp_path / "ex"
    p = _cli("examples", str(ex), "--fmi-version", "3")
    assert p.returncode == 0, p.stderr
    built = sorted(ex.glob("build/fmus3/*.fmu"))
    assert [f.stem for f in built] == sorted(REGISTRY)
    assert not (ex / "build" / "fmus").exists()
    for fmu in built:
        with zipfile.ZipFile(fmu) as z:
            assert 'fmiVersion="3.0"' in z.read("modelDescription.xml").decode(), fmu.name
    out = tmp_path / "run.csv"
    run = _cli("run", str(ex / "systems" / "iafc_circle.toml"), "--stop-time", "0.05", "--quiet",
               "--out", str(out), timeout=300)
    assert run.returncode == 0, run.stderr
    assert out.read_text().rstrip().rsplit("\n", 1)[-1].startswith("0.05,")
