"""host_env(): what a native (C/C++) FMI host needs to run our pythonfmu FMUs.

Verified with a genuinely native host: the ``ecos`` command-line program shipped in the
ecospy wheel, which embeds no Python. Without the environment it crashes on our FMUs;
with it, it reproduces fmpy's results (to the 6 decimals of its CSV output).
"""
from __future__ import annotations

import csv
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from wmr_cosim.hosts.drivers import ecos_executable
from wmr_cosim.hosts.env import host_env, host_env_lines, libpython_path, site_packages
from wmr_cosim.master.ssp import export_ssp
from tests.interop.fmpy_reference import run_jacobi


def test_libpython_is_the_interpreters_shared_library():
    lib = libpython_path()
    assert lib.is_file()
    assert lib.name.startswith(f"libpython{sys.version_info.major}.{sys.version_info.minor}")
    assert sysconfig.get_config_var("Py_ENABLE_SHARED") == 1


def test_host_env_lines_are_shell_exports():
    lines = host_env_lines()
    assert [ln.split("=", 1)[0] for ln in lines] == ["export LD_PRELOAD", "export PYTHONHOME",
                                                     "export PYTHONPATH"]
    assert str(libpython_path()) in lines[0] and "${LD_PRELOAD:+:$LD_PRELOAD}" in lines[0]
    assert sys.base_prefix in lines[1]
    # evaluated by a POSIX shell, the lines give what host_env() gives
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin")}
    out = subprocess.run(["sh", "-c", "\n".join(lines) + '\nprintf "%s\\n%s\\n%s" "$LD_PRELOAD" '
                          '"$PYTHONHOME" "$PYTHONPATH"'], env=env, capture_output=True, text=True,
                         check=True).stdout.splitlines()
    expected = host_env(env)
    assert out == [expected["LD_PRELOAD"], expected["PYTHONHOME"], expected["PYTHONPATH"]]


def test_host_env_keeps_existing_values():
    env = host_env({"LD_PRELOAD": "/x/liba.so", "PYTHONPATH": "/somewhere", "HOME": "/h"})
    assert env["LD_PRELOAD"].split(":") == [str(libpython_path()), "/x/liba.so"]
    assert env["PYTHONPATH"].split(os.pathsep)[-1] == "/somewhere"
    assert env["PYTHONPATH"].split(os.pathsep)[0] == site_packages()[0]
    assert env["HOME"] == "/h"


def test_site_packages_hold_the_fmus_dependencies():
    import numpy
    import skfuzzy
    dirs = [Path(d).resolve() for d in site_packages()]
    for mod in (numpy, skfuzzy):
        assert Path(mod.__file__).resolve().parent.parent in dirs


def _read_ecos_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    header = [h.split("[")[0].replace("::", ".") for h in rows[0]]
    data = np.array([[float(v) for v in r] for r in rows[1:]])
    return {h: data[:, i] for i, h in enumerate(header)}


def test_native_ecos_cli_runs_our_ssp_only_with_host_env(ecospy_host, interop_fmus, tmp_path):
    system = {
        "instances": {
            "counter": {"fmu": str(interop_fmus["counter"]), "parameters": {"k": 2.0, "x0": 0.7}},
            "gain": {"fmu": str(interop_fmus["gain"]), "parameters": {"gain": -1.5, "offset": 0.25}},
        },
        "connections": [("counter.x", "gain.u"), ("gain.y", "counter.u")],
        "start": 0.0, "stop": 0.2, "step": 1e-3,
    }
    ssp = export_ssp(system, tmp_path / "loop.ssp", name="loop")
    ecos = ecos_executable("ecos", tmp_path / "bin")
    # ecos' CLI quirks: it crashes (SIGFPE) below 10 steps, and may stop one step short of
    # stopTime (time is accumulated in floating point); 200 steps avoid the first.
    cmd = [str(ecos), "simulate", "--path", str(ssp), "--stepSize", "0.001", "--stopTime", "0.2",
           "--parameterSet", "initialValues", "-l", "warn"]

    bare = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}
    (tmp_path / "bare").mkdir()
    proc = subprocess.run(cmd, env=bare, cwd=tmp_path / "bare", capture_output=True, timeout=120)
    assert proc.returncode != 0, "a native host without libpython must fail on a pythonfmu FMU"

    (tmp_path / "env").mkdir()
    proc = subprocess.run(cmd, env=host_env(), cwd=tmp_path / "env", capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, f"ecos failed with host_env(): {proc.returncode}\n{proc.stderr[-2000:]}"
    res = _read_ecos_csv(tmp_path / "env" / "loop.csv")
    n = len(res["time"]) - 1
    assert n >= 199
    ref = run_jacobi(system["instances"], system["connections"], start=0.0, step=1e-3, n=n)
    for key in ("counter.x", "counter.t", "counter.n", "gain.y"):
        np.testing.assert_allclose(res[key], ref[key], rtol=0, atol=5.1e-7, err_msg=key)  # %f output
