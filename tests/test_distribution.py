"""The wheel as a user gets it: built from the checkout, installed into a fresh venv, used from an
empty folder outside the checkout (the CI check of the issue "Take it anywhere", point 5).

Slow (a venv and the project's dependencies, about 30 s with pip's cache), so marked; CI runs it.
"""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

import wmr_cosim

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _run(cmd, cwd, timeout=600, env=None, check=True):
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)
    if check:
        assert proc.returncode == 0, f"{cmd} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", out, ROOT], cwd=out)
    (whl,) = out.glob("wmr_cosim-*.whl")
    return whl


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh venv (no access to the checkout) with the wheel and its dependencies."""
    env_dir = tmp_path_factory.mktemp("venv") / "v"
    _run([sys.executable, "-m", "venv", env_dir], cwd=env_dir.parent)
    t0 = time.perf_counter()
    _run([env_dir / "bin" / "python", "-m", "pip", "install", "-q", wheel], cwd=env_dir.parent)
    print(f"wheel {wheel.stat().st_size / 1024:.0f} KiB; install {time.perf_counter() - t0:.1f} s")
    return env_dir


@pytest.fixture
def user_dir(tmp_path) -> Path:
    """An empty working folder whose own master.py and components/ would shadow a top-level
    package of the same name (ours are all under wmr_cosim)."""
    d = tmp_path / "work"
    d.mkdir()
    for shadow in ("master.py", "fmus.py"):
        (d / shadow).write_text("raise ImportError('the user\\'s own module was imported')\n")
    (d / "components").mkdir()
    (d / "components" / "__init__.py").write_text("raise ImportError('the user\\'s own package')\n")
    return d


def _site_files(venv: Path) -> set[str]:
    site = next((venv / "lib").glob("python3*/site-packages"))
    return {str(p.relative_to(site)) for p in site.rglob("*") if "__pycache__" not in p.parts}


def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "WMR_COSIM"))}
    env.pop("VIRTUAL_ENV", None)
    return env


def test_wheel_holds_one_namespace_and_the_run_time_data(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert top == {"wmr_cosim"}
    for needed in ("wmr_cosim/fmus/build.py", "wmr_cosim/systems/iafc_circle.toml",
                   "wmr_cosim/studies/disturbance_sweep.toml", "wmr_cosim/components/plant.py",
                   "wmr_cosim/cli/__init__.py", "wmr_cosim/master/errors.py"):
        assert needed in names, needed
    shipped = {n.rsplit("/", 1)[1] for n in names if n.startswith("wmr_cosim/systems/") and n.endswith(".toml")}
    assert shipped == {p.name for p in (ROOT / "systems").glob("*.toml")}
    docs = {n.rsplit("/", 1)[1] for n in names if n.startswith("wmr_cosim/docs/") and n.endswith(".md")}
    assert docs == {p.name for p in (ROOT / "docs").glob("*.md")}   # what --help and errors name


def test_every_command_works_from_the_wheel_in_any_folder(venv, user_dir):
    bin_ = venv / "bin"
    env = _clean_env()
    before = _site_files(venv)

    assert _run([bin_ / "wmr-cosim", "--version"], user_dir, env=env).stdout.strip() == \
        f"wmr-cosim {wmr_cosim.__version__}"

    built = _run([bin_ / "wmr-cosim", "build", "--out", "fm"], user_dir, env=env).stdout.split()
    assert len(built) == 12 and all((user_dir / "fm").joinpath(Path(p).name).is_file() for p in built)

    t0 = time.perf_counter()
    _run([bin_ / "wmr-cosim", "paper", "--quick", "--out", "pq"], user_dir, env=env)
    print(f"paper --quick from the wheel: {time.perf_counter() - t0:.1f} s")
    with (user_dir / "pq" / "table1.csv").open() as f:
        got = {(r["controller"], r["condition"]): float(r["avg_pct"]) for r in csv.DictReader(f)}
    with (ROOT / "tests" / "data" / "table1_quick_reference.csv").open() as f:
        want = {(r["controller"], r["condition"]): float(r["avg_pct"]) for r in csv.DictReader(f)}
    assert got == pytest.approx(want, rel=1e-6)
    assert len(list((user_dir / "pq" / "fmus").glob("*.fmu"))) == 12  # built under --out

    _run([bin_ / "wmr-cosim", "examples", "ex"], user_dir, env=env)
    system = user_dir / "ex" / "systems" / "iafc_circle.toml"
    _run([bin_ / "wmr-cosim", "validate", system], user_dir, env=env)
    _run([bin_ / "wmr-cosim", "run", system, "--stop-time", "0.5", "--quiet"], user_dir, env=env)
    assert (user_dir / "ex" / "results" / "iafc_circle.csv").stat().st_size > 0  # the file's output

    # A system file copied away from its FMUs finds them through --fmus or WMR_COSIM_FMU_PATH.
    moved = user_dir / "moved.toml"
    moved.write_text(system.read_text())
    _run([bin_ / "wmr-cosim", "run", moved, "--stop-time", "0.1", "--quiet", "--fmus", "fm",
          "--out", "moved.csv"], user_dir, env=env)
    bad = _run([bin_ / "wmr-cosim", "run", moved, "--stop-time", "0.1"], user_dir, env=env, check=False)
    assert bad.returncode == 2 and "--fmus DIR" in bad.stderr and "Traceback" not in bad.stderr
    _run([bin_ / "wmr-cosim", "run", moved, "--stop-time", "0.1", "--quiet", "--out", "moved.csv"],
         user_dir, env={**env, "WMR_COSIM_FMU_PATH": str(user_dir / "fm")})

    # The other subcommands, from the same folder.
    figs = _run([bin_ / "wmr-cosim", "plot", "moved.csv", "--out", "figs"], user_dir, env=env).stdout.split()
    assert figs and all(Path(user_dir, f).stat().st_size > 10_000 for f in figs)
    _run([bin_ / "wmr-cosim", "export-ssp", system, "iafc.ssp"], user_dir, env=env)
    _run([bin_ / "wmr-cosim", "import-ssp", "iafc.ssp", "imported/iafc.toml"], user_dir, env=env)
    _run([bin_ / "wmr-cosim", "validate", "imported/iafc.toml"], user_dir, env=env)
    assert "LD_PRELOAD" in _run([bin_ / "wmr-cosim", "host-env"], user_dir, env=env).stdout
    page = Path(_run([bin_ / "wmr-cosim", "docs", "hil"], user_dir, env=env).stdout.strip())
    assert page.is_file() and venv in page.parents
    emu = _run([bin_ / "wmr-cosim", "emulate-hardware", "--port", "0", "--lockstep", "--duration", "0.3",
                "--params-from", system], user_dir, env=env)
    assert "emulator stopped" in emu.stdout

    # Nothing was written into site-packages.
    assert _site_files(venv) == before


def test_an_editable_install_in_compat_mode_imports_every_module(tmp_path):
    """setuptools' compat editable mode only puts the checkout's root on sys.path: every module
    must be the file its import path names (no package-dir mapping of code), and the shipped
    data is still found. The venv borrows this environment's dependencies (a .pth file)."""
    env_dir = tmp_path / "compat"
    _run([sys.executable, "-m", "venv", "--without-pip", env_dir], cwd=tmp_path)
    site = next((env_dir / "lib").glob("python3*/site-packages"))
    deps = next(p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir())
    (site / "zz_deps.pth").write_text(deps + "\n")
    _run([sys.executable, "-m", "pip", "--python", env_dir / "bin" / "python", "install", "-q",
          "--no-deps", "-e", ROOT, "--config-settings", "editable_mode=compat"], cwd=tmp_path,
         env=_clean_env())
    code = ("import pkgutil, wmr_cosim, importlib;"
            "mods = [m.name for m in pkgutil.walk_packages(wmr_cosim.__path__, 'wmr_cosim.')];"
            "[importlib.import_module(m) for m in mods if not m.startswith(('wmr_cosim.systems', 'wmr_cosim.studies')) and not m.endswith('__main__')];"
            "from wmr_cosim.master.examples import shipped_files;"
            "print(len(mods), len(shipped_files('systems')), len(shipped_files('studies')), wmr_cosim.__file__)")
    out = _run([env_dir / "bin" / "python", "-c", code], cwd=tmp_path, env=_clean_env()).stdout.split()
    n_modules, n_systems, n_studies, origin = int(out[0]), int(out[1]), int(out[2]), out[3]
    assert n_modules > 40
    assert (n_systems, n_studies) == (len(list((ROOT / "systems").glob("*.toml"))), 1)
    assert Path(origin).resolve() == ROOT / "wmr_cosim" / "__init__.py"


def _readme_blocks(section: str) -> list[str]:
    """The ```bash blocks of one README section, as written."""
    text = (ROOT / "README.md").read_text()
    body = text.split(f"\n## {section}\n", 1)[1].split("\n## ", 1)[0]
    return [b.split("\n", 1)[1].rsplit("```", 1)[0] for b in body.split("```bash")[1:]]


def test_the_readme_tour_works_as_written_from_the_wheel(venv, tmp_path):
    """Every command of the README's tour, exactly as written, in one bash script from an empty
    folder with the wheel's venv on PATH (a changed README cannot drift from what works)."""
    blocks = _readme_blocks("What you can do with it")
    assert len(blocks) == 3 and "examples my_study" in blocks[0]
    script = "set -euo pipefail\n" + "\n".join(blocks)
    env = {**_clean_env(), "PATH": f"{venv / 'bin'}{os.pathsep}{os.environ['PATH']}"}
    work = tmp_path / "empty"
    work.mkdir()
    proc = subprocess.run(["bash", "-c", script], cwd=work, capture_output=True, text=True,
                          timeout=600, env=env)
    assert proc.returncode == 0, f"exit {proc.returncode}:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    study = work / "my_study"
    assert (study / "results" / "run.csv").stat().st_size > 1_000_000    # 20 s at 1 kHz
    assert any(study.glob("results/*.png"))
    summary = json.loads((study / "results" / "hil.json").read_text())
    assert summary["ended"] == "completed", summary
