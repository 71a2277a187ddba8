"""Build the Modelica Association's Reference FMUs (FMI 2.0 and 3.0) and fmusim into a cache folder.

The sources are read from ``$WMR_COSIM_REFERENCE_FMUS`` or ``../shared/third_party/Reference-FMUs-0.0.39``
(never written to: they are copied into the cache folder first). The result, under
``build/reference_fmus/`` (or ``--out``)::

    fmi2/*.fmu   FMI 2.0 FMUs, co-simulation and Model Exchange in each
    fmi3/*.fmu   FMI 3.0 FMUs, likewise
    fmusim       the reference simulator (needs libsundials-dev, libminizip-dev, libxml2-dev)

A second call is a no-op when the outputs exist (a stamp file records the source folder).
``python tools/reference_fmus.py [--out DIR]`` prints the folder; the tests call :func:`build`.
Every failure is one line (:class:`BuildError`) saying what is missing.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SOURCE = ROOT.parent / "shared" / "third_party" / "Reference-FMUs-0.0.39"
DEFAULT_OUT = ROOT / "build" / "reference_fmus"
VERSION = "0.0.39"
MODELS = ("BouncingBall", "Dahlquist", "Feedthrough", "Resource", "Stair", "VanDerPol")
#: the models of each FMI version (StateSpace, with array variables, and Clocks are FMI 3.0 only)
MODELS_OF = {2: MODELS, 3: MODELS + ("StateSpace", "Clocks")}


class BuildError(RuntimeError):
    """A one-line reason the Reference FMUs or fmusim could not be built."""


def source_dir() -> Path:
    return Path(os.environ.get("WMR_COSIM_REFERENCE_FMUS") or DEFAULT_SOURCE)


def _run(cmd: list[str], cwd: Path, what: str) -> None:
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        tail = " ".join((r.stderr or r.stdout).strip().splitlines()[-3:])
        raise BuildError(f"{what} failed ({' '.join(cmd[:3])} ...): {tail}")


def _copy_sources(src: Path, out: Path) -> Path:
    dst = out / "src"
    if not dst.exists():
        tmp = out / "src.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(src, tmp, ignore=shutil.ignore_patterns("b2", "b3", ".git"))
        tmp.rename(dst)
    return dst


def _cmake() -> str:
    for c in (shutil.which("cmake"), str(Path(sys.executable).with_name("cmake"))):
        if c and Path(c).exists():
            return c
    raise BuildError("cmake not found: install it (apt-get install cmake, or pip install cmake)")


def build_fmus(src: Path, out: Path, fmi: int) -> Path:
    target = out / f"fmi{fmi}"
    if target.is_dir() and all((target / f"{m}.fmu").is_file() for m in MODELS_OF[fmi]):
        return target
    b = src / f"b{fmi}"
    cmake = _cmake()
    args = [cmake, "-B", str(b), f"-DFMI_VERSION={fmi}", "-DCMAKE_BUILD_TYPE=Release"]
    if fmi == 3:
        args.append("-DCMAKE_C_FLAGS=-Wno-error=stringop-truncation")
    _run(args + ["."], src, f"cmake configure (FMI {fmi})")
    _run([cmake, "--build", str(b), "--parallel", "2"], src, f"cmake build (FMI {fmi})")
    tmp = out / f"fmi{fmi}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    for m in MODELS_OF[fmi]:
        shutil.copy2(b / "fmus" / f"{m}.fmu", tmp / f"{m}.fmu")
    shutil.rmtree(target, ignore_errors=True)
    tmp.rename(target)
    return target


def build_fmusim(src: Path, out: Path) -> Path:
    exe = out / "fmusim"
    if exe.is_file():
        return exe
    if shutil.which("gcc") is None:
        raise BuildError("gcc not found: install it (apt-get install gcc)")
    flags = []
    for tool, what in ((["xml2-config", "--cflags"], "libxml2-dev"),
                       (["pkg-config", "--cflags", "minizip"], "libminizip-dev")):
        r = subprocess.run(tool, capture_output=True, text=True) if shutil.which(tool[0]) else None
        if r is None or r.returncode != 0:
            raise BuildError(f"fmusim needs {what} ({' '.join(tool)} failed): apt-get install "
                             f"libsundials-dev libminizip-dev libxml2-dev")
        flags += r.stdout.split()
    if not Path("/usr/include/cvode/cvode.h").exists():
        raise BuildError("fmusim needs libsundials-dev (no cvode/cvode.h): apt-get install libsundials-dev")
    srcs = [f"src/FMI{s}.c" for s in ("", "1", "2", "3")] + sorted(
        str(p.relative_to(src)) for p in (src / "fmusim").glob("*.c")) + [
        "src/structured_variable_name.yy.c", "src/structured_variable_name.tab.c"]
    tmp = out / "fmusim.tmp"
    cmd = ["gcc", "-O2", "-o", str(tmp), f'-DFMUSIM_VERSION="{VERSION}"', "-DSUN_COMM_NULL=NULL",
           "-Ifmusim", "-Iinclude", *flags, *srcs, "-lxml2", "-lminizip", "-lz", "-lsundials_cvode",
           "-lsundials_nvecserial", "-lsundials_sunmatrixdense", "-lsundials_sunlinsoldense", "-ldl",
           "-lm"]
    _run(cmd, src, "compiling fmusim")
    tmp.rename(exe)
    return exe


def build(out: Path = DEFAULT_OUT, fmusim: bool = True) -> Path:
    """Build everything (module docstring) into ``out``; returns ``out``."""
    src = source_dir()
    if not (src / "CMakeLists.txt").is_file():
        raise BuildError(f"the Reference FMUs' sources are not at {src}: set WMR_COSIM_REFERENCE_FMUS "
                         f"to a Reference-FMUs-{VERSION} folder")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    copy = _copy_sources(src, out)
    for fmi in (2, 3):
        build_fmus(copy, out, fmi)
    if fmusim:
        build_fmusim(copy, out)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    p.add_argument("--no-fmusim", action="store_true")
    a = p.parse_args(argv)
    try:
        print(build(a.out, fmusim=not a.no_fmusim))
    except BuildError as e:
        print(f"reference_fmus: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
