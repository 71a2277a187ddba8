"""The shipped systems with FMI 3.0 blocks in our master: the FMI 2.0 CSV to 1e-12, every column
and every step; a system mixing FMI 2.0 and FMI 3.0 blocks runs to the same rows."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pythonfmu3")

from .test_fmi3 import built3  # noqa: E402,F401 - the session fixture

ROOT = Path(__file__).resolve().parents[2]
#: every shipped system the master runs alone (the HIL one needs the robot emulator)
SYSTEMS = sorted(p.stem for p in (ROOT / "systems").glob("*.toml") if not p.stem.endswith("_hil"))
TOL = 1e-12


def _run(system: Path, out: Path, *args: str) -> np.ndarray:
    p = subprocess.run([sys.executable, "-m", "wmr_cosim.cli", "run", str(system), "--quiet", "--out", str(out),
                        *args], capture_output=True, text=True, timeout=900, cwd=out.parent)
    assert p.returncode == 0, p.stderr[-2000:]
    return np.genfromtxt(out, delimiter=",", names=True)


def _assert_same_rows(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype.names == b.dtype.names and len(a) == len(b) > 1
    for n in a.dtype.names:
        d = np.abs(a[n] - b[n])
        assert np.all((d <= TOL) | (np.isnan(a[n]) & np.isnan(b[n]))), f"{n}: differs by {np.nanmax(d):.3g}"


def _fmi2_dir(built) -> Path:
    return built["dir"]


@pytest.mark.slow  # each system twice, 20 s at 1 ms (about 10 s each)
@pytest.mark.parametrize("name", SYSTEMS)
def test_a_shipped_system_with_fmi3_blocks_gives_the_fmi2_csv(built, built3, tmp_path, name):
    system = ROOT / "systems" / f"{name}.toml"
    fmi2 = _run(system, tmp_path / "fmi2.csv", "--fmus", str(_fmi2_dir(built)))
    fmi3 = _run(system, tmp_path / "fmi3.csv", "--fmus", str(next(iter(built3.values())).parent))
    assert len(fmi2) == 20001
    _assert_same_rows(fmi2, fmi3)


def _mixed(tmp_path: Path, name: str, fmi3_instances: dict[str, Path], fmi2_dir: Path) -> Path:
    """``systems/NAME.toml`` with the FMUs of the instances named in ``fmi3_instances`` (instance
    -> FMI 3.0 folder) as FMI 3.0 and every other one as FMI 2.0 (absolute paths)."""
    text = (ROOT / "systems" / f"{name}.toml").read_text()
    out, instance = [], None
    for line in text.splitlines():
        head = re.match(r"\[instances\.(\w+)\]", line.strip())
        if head:
            instance = head.group(1)
        m = re.match(r'(\s*fmu\s*=\s*)"([^"]+)"(.*)', line)
        if m:
            folder = fmi3_instances.get(instance, fmi2_dir)
            line = f'{m.group(1)}"{(folder / Path(m.group(2)).name).as_posix()}"{m.group(3)}'
        out.append(line)
    path = tmp_path / f"{name}_mixed.toml"
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.mark.parametrize("name, fmi3_instances", [
    ("iafc_circle", ("plant", "trajectory")),
    ("iafc_split_circle", ("rac", "afc", "disturbance")),
])
def test_a_mixed_system_runs_to_the_fmi2_rows(built, built3, tmp_path, name, fmi3_instances):
    """Some blocks FMI 2.0, some FMI 3.0 in one run (and one interpreter): the all-FMI 2.0 rows,
    over the first second."""
    fmi3_dir = next(iter(built3.values())).parent
    system = _mixed(tmp_path, name, dict.fromkeys(fmi3_instances, fmi3_dir), _fmi2_dir(built))
    assert sum(str(fmi3_dir) in line for line in system.read_text().splitlines()) == len(fmi3_instances)
    mixed = _run(system, tmp_path / "mixed.csv", "--stop-time", "1")
    plain = _run(ROOT / "systems" / f"{name}.toml", tmp_path / "plain.csv", "--stop-time", "1",
                 "--fmus", str(_fmi2_dir(built)))
    assert len(plain) == 1001
    _assert_same_rows(plain, mixed)


def test_the_hil_system_with_fmi3_blocks_gives_the_fmi2_rows_and_link_summary(built, built3, tmp_path):
    """iafc_circle_hil.toml against the lockstep robot emulator (in a thread, a port the OS
    chose): all blocks FMI 3.0 (RemotePlant's counters UInt64) give the FMI 2.0 rows and the
    same link counters in the run summary."""
    import tomllib

    from wmr_cosim.hil.emulator import HardwareEmulator, make_params
    from wmr_cosim.master.system import load_system

    with open(ROOT / "systems" / "iafc_circle.toml", "rb") as f:
        plant = tomllib.load(f)["instances"]["plant"]["parameters"]
    results, links = [], []
    for folder in (_fmi2_dir(built), next(iter(built3.values())).parent):
        emu = HardwareEmulator(host="127.0.0.1", port=0, params=make_params(plant), lockstep=True)
        emu.start_thread()
        try:
            path = _mixed(tmp_path, "iafc_circle_hil", {}, folder)
            text = path.read_text().replace("port = 47600", f"port = {emu.address[1]}")
            assert f"port = {emu.address[1]}" in text
            path.write_text(text)
            system = load_system(path)
            results.append(system.run(progress=False, stop_time=1.0, out=tmp_path / f"hil{len(results)}.csv"))
            links.append(system.stats.to_dict()["links"]["plant"])
        finally:
            emu.stop()
            emu.join(5.0)
            emu.close()
    assert len(results[0]) == 1001
    _assert_same_rows(*results)
    counters = [{k: v for k, v in link["counters"].items() if k != "local_port"} for link in links]
    assert counters[0] == counters[1] and counters[0]["stale"] == 0 and len(counters[0]) > 3
