"""Real Dask clusters for the study tests: a scheduler and workers as separate processes,
started from virtual environments made for the test session (never from the test's own).

- ``wheel``: a venv with only the wmr-cosim wheel built from this checkout (and its
  dependencies), as a user's worker machine has after ``pip install wmr_cosim-VERSION-py3-none-any.whl``;
- ``bare``: a venv with only dask, distributed and numpy (no wmr-cosim).

Both pin dask and distributed to the versions of the test's environment, as a cluster must.
Every process is started in its own session (process group) in a working folder of its
own, and :meth:`Cluster.close` ends each group it started by its id, however a test ends.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PIP_TIMEOUT = 900
#: Even with --no-dashboard a scheduler serves HTTP (health, metrics) on 0.0.0.0:8787:
#: loopback and a free port instead.
LOOPBACK_HTTP = ("--no-dashboard", "--dashboard-address", "127.0.0.1:0")


def _copy_sources(dest: Path) -> Path:
    """The files a wheel is built from, copied out of the checkout (a build in the checkout
    leaves build/lib behind, whose stale files would go into later wheels)."""
    with (ROOT / "pyproject.toml").open("rb") as f:
        # the package itself, and the data folders pyproject maps into it
        folders = {"wmr_cosim", *tomllib.load(f)["tool"]["setuptools"]["package-dir"].values()}
    dest.mkdir(parents=True)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, dest / name)
    for folder in sorted(folders):
        shutil.copytree(ROOT / folder, dest / folder,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.fmu", "*.stamp"))
    return dest


def _pip_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    return env


def _venv(path: Path, packages: list[str]) -> tuple[Path, float]:
    """A venv without pip of its own, filled by this environment's pip (``--python``) and
    without compiling bytecode at install (about 3x faster; imports compile what they use)."""
    t = time.perf_counter()
    _check([sys.executable, "-m", "venv", "--without-pip", str(path)], f"python -m venv {path}")
    _check([sys.executable, "-m", "pip", "--python", str(path / "bin" / "python"), "install",
            "--quiet", "--no-compile", *packages], f"pip install {' '.join(packages)} into {path}")
    return path, time.perf_counter() - t


def _check(cmd: list[str], what: str) -> None:
    p = subprocess.run(cmd, capture_output=True, text=True, env=_pip_env(), timeout=PIP_TIMEOUT)
    if p.returncode != 0:
        tail = "\n".join((p.stdout + p.stderr).strip().splitlines()[-15:])
        raise RuntimeError(f"{what} failed (exit {p.returncode}):\n{tail}")


def make_venvs(base: Path) -> dict:
    """Build the wheel and create both venvs (in parallel); returns their paths, the wheel
    and how long each step took [s]."""
    import dask
    import distributed
    import numpy

    t = time.perf_counter()
    src = _copy_sources(base / "src")
    dist = base / "dist"
    _check([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
            "-w", str(dist), str(src)], "pip wheel")
    wheel = next(dist.glob("wmr_cosim-*.whl"))
    t_wheel = time.perf_counter() - t
    pins = [f"dask=={dask.__version__}", f"distributed=={distributed.__version__}"]
    with ThreadPoolExecutor(2) as ex:
        wheel_job = ex.submit(_venv, base / "venv-wheel", [str(wheel), *pins])
        bare_job = ex.submit(_venv, base / "venv-bare", [*pins, f"numpy=={numpy.__version__}"])
        (wheel_venv, t_w), (bare_venv, t_b) = wheel_job.result(), bare_job.result()
    return {"wheel": wheel_venv, "bare": bare_venv, "wheel_file": wheel,
            "times": {"wheel build": t_wheel, "wheel venv": t_w, "bare venv": t_b}}


class Cluster:
    """``dask scheduler`` and ``dask worker`` processes on 127.0.0.1 (free ports chosen by
    the processes themselves, the address read from the scheduler file)."""

    def __init__(self, base: Path):
        self.base = base
        self.procs: list[subprocess.Popen] = []
        self.workers: dict[str, subprocess.Popen] = {}
        self.address: str | None = None
        self.scheduler_file = base / "scheduler.json"
        self.home = base / "home"     # the processes' working folder: not the client's
        self.home.mkdir(parents=True, exist_ok=True)

    def _spawn(self, venv: Path, args: list[str], log: str) -> subprocess.Popen:
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
        out = (self.base / log).open("w")
        p = subprocess.Popen([str(venv / "bin" / "dask"), *args], cwd=self.home, env=env,
                             stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                             start_new_session=True)
        out.close()
        self.procs.append(p)
        return p

    def start_scheduler(self, venv: Path, timeout: float = 60.0) -> str:
        p = self._spawn(venv, ["scheduler", "--host", "127.0.0.1", "--port", "0", *LOOPBACK_HTTP,
                               "--scheduler-file", str(self.scheduler_file)], "scheduler.log")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if p.poll() is not None:
                raise RuntimeError(f"dask scheduler exited ({p.returncode}):\n{self.log('scheduler.log')}")
            try:
                self.address = json.loads(self.scheduler_file.read_text())["address"]
                return self.address
            except (OSError, ValueError, KeyError):
                time.sleep(0.1)
        raise RuntimeError(f"dask scheduler did not start in {timeout} s:\n{self.log('scheduler.log')}")

    def start_worker(self, venv: Path, name: str, *extra: str) -> subprocess.Popen:
        p = self._spawn(venv, ["worker", self.address, "--host", "127.0.0.1", "--name", name,
                               "--nworkers", "1", "--nthreads", "1", *LOOPBACK_HTTP,
                               "--local-directory", str(self.base / f"local-{name}"), *extra],
                        f"worker-{name}.log")
        self.workers[name] = p
        return p

    def wait_for_workers(self, n: int, timeout: float = 90.0) -> None:
        from distributed import Client

        with Client(self.address, timeout=30) as c:
            c.wait_for_workers(n, timeout=timeout)

    def kill_worker(self, name: str) -> None:
        """SIGKILL a ``dask worker`` process group: its nanny and worker process, for good."""
        p = self.workers[name]
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)

    def log(self, name: str) -> str:
        try:
            return "\n".join((self.base / name).read_text().splitlines()[-30:])
        except OSError:
            return ""

    def close(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    continue
        for p in reversed(self.procs):
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=10)
        # a nanny's worker child is in the same group; make sure none outlives its nanny
        for p in self.procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
