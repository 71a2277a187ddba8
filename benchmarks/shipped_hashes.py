"""The sha256 of every shipped system's CSV, each run by ``wmr-cosim run`` in a fresh process.

For changes that must keep every result bit for bit (issue 29: the FMU layer's hot path):
run it before and after and compare the lines. The systems are ``systems/*.toml`` copied
into a scratch folder with their FMU paths pointed at FMUs built from the sources in use
(``--fmus DIR`` to take a build given instead); ``iafc_circle_hil.toml`` needs a robot and is
left out. Extra ``--option`` arguments after ``--`` go to every ``wmr-cosim run`` (e.g.
``-- --algorithm jacobi`` is not an option: use ``--sampling newest`` or ``--output-interval``).
Prints ``<sha256>  <system>`` lines; asserts nothing.

Usage: .venv/bin/python benchmarks/shipped_hashes.py [--fmus DIR] [--stop-time T] [-- RUN-ARGS...]
"""
from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: systems that need more than the FMUs (a robot on the network)
LEFT_OUT = ("iafc_circle_hil",)


def prepared_systems(folder: Path, fmus: Path) -> list[Path]:
    """systems/*.toml copied into ``folder`` with their FMU paths pointed at ``fmus``."""
    out = []
    for f in sorted((ROOT / "systems").glob("*.toml")):
        if f.stem in LEFT_OUT:
            continue
        text = f.read_text().replace('"../build/fmus/', f'"{fmus.as_posix()}/')
        (folder / f.name).write_text(text)
        out.append(folder / f.name)
    return out


def run_hash(system: Path, csv: Path, extra: list[str], stop_time: float | None) -> str:
    """Run ``system`` through the CLI of this interpreter's wmr_cosim; the CSV's sha256."""
    cmd = [sys.executable, "-m", "wmr_cosim.cli", "run", str(system), "--out", str(csv), "--quiet", *extra]
    if stop_time is not None:
        cmd += ["--stop-time", repr(stop_time)]
    subprocess.run(cmd, check=True, cwd=system.parent)
    return hashlib.sha256(csv.read_bytes()).hexdigest()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fmus", type=Path, help="FMUs to use (default: built now from the sources in use)")
    ap.add_argument("--stop-time", type=float)
    ap.add_argument("run_args", nargs="*", help="after --: more arguments of wmr-cosim run")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="shipped_hashes_") as tmp:
        tmp = Path(tmp)
        fmus = args.fmus
        if fmus is None:
            from wmr_cosim.fmus.build import build_all

            fmus = tmp / "fmus"
            build_all(fmus)
        for system in prepared_systems(tmp, fmus.resolve()):
            digest = run_hash(system, tmp / f"{system.stem}.csv", args.run_args, args.stop_time)
            print(f"{digest}  {system.stem}", flush=True)


if __name__ == "__main__":
    main()
