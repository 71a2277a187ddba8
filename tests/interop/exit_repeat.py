"""Run a short simulation many times in fresh processes and count the exits that are not clean.

pythonfmu 0.7.0's export library can corrupt the heap when a process that loaded it exits
(docs/interop.md, "Aborts at exit"). The fault is intermittent, so one clean run proves
nothing; this script repeats a run and reports every exit status it saw::

    python tests/interop/exit_repeat.py cli  [-n 200]   # wmr-cosim run, a 0.2 s IAFC loop
    python tests/interop/exit_repeat.py chost [-n 20]   # the C host of c_host/host.c, WmrPlant + IafcController

It exits 0 if every run exited 0 and printed its results (and, for ``chost``, the probe of host.c
found pythonfmu's shared_ptr empty after the static destructors), 1 otherwise. The FMUs come from
``--fmus`` (default ``build/fmus``, built with ``wmr-cosim build``); nothing is rebuilt here.
"""
from __future__ import annotations

import argparse
import collections
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SYSTEM = ROOT / "systems" / "iafc_circle.toml"


def _wmr_cosim() -> list[str]:
    exe = Path(sys.executable).with_name("wmr-cosim")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "wmr_cosim.cli"]


def run_cli(n: int, fmus: Path, system: Path = SYSTEM, stop_time: float = 0.2) -> collections.Counter:
    """``wmr-cosim run SYSTEM --stop-time T --quiet`` ``n`` times; Counter of outcomes (a run is
    complete when its CSV ends at ``stop_time``)."""
    seen: collections.Counter = collections.Counter()
    with tempfile.TemporaryDirectory(prefix="wmr_exit_repeat_") as tmp:
        out = Path(tmp) / "run.csv"
        for _ in range(n):
            out.unlink(missing_ok=True)
            p = subprocess.run(_wmr_cosim() + ["run", str(system), "--stop-time", str(stop_time),
                                               "--quiet", "--fmus", str(fmus), "--out", str(out)],
                               capture_output=True, text=True, timeout=300)
            seen[_outcome(p.returncode, p.stderr, complete=_last_time(out) == stop_time)] += 1
    return seen


def _last_time(csv: Path) -> float | None:
    try:
        return float(csv.read_text().rstrip("\n").rsplit("\n", 1)[-1].split(",", 1)[0])
    except (OSError, ValueError):
        return None


def run_chost(n: int, fmus: Path, exe: Path | None = None) -> collections.Counter:
    """The C host on WmrPlant and IafcController ``n`` times each; Counter of outcomes."""
    from tests.interop import c_host

    seen: collections.Counter = collections.Counter()
    with tempfile.TemporaryDirectory(prefix="wmr_exit_repeat_") as tmp:
        exe = exe or c_host.compile_host(Path(tmp))
        for name in ("WmrPlant", "IafcController"):
            unpacked = c_host.unpack(fmus / f"{name}.fmu", Path(tmp) / name)
            library = unpacked / "binaries" / "linux64" / f"{name}.so"
            probe = c_host.pystate_offset(library) is not None
            for _ in range(n):
                p = c_host.run_host(exe, unpacked, name, probe=probe)
                complete = "freed" in p.stdout
                state = ("" if not probe else ", pyState emptied before exit"
                         if c_host.PROBE_EMPTY in p.stderr else ", pyState released twice")
                seen[f"{name}{state}: " + _outcome(p.returncode, p.stderr, complete)] += 1
    return seen


def _outcome(code: int, stderr: str, complete: bool) -> str:
    if code == 0 and complete:
        return "exit 0"
    last = next((line for line in reversed(stderr.splitlines()) if line.strip()), "")
    return f"exit {code}{'' if complete else ' (results incomplete)'}: {last[:120]}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("cli", "chost"))
    ap.add_argument("-n", type=int, default=None, help="runs (default 200 for cli, 20 for chost)")
    ap.add_argument("--fmus", type=Path, default=ROOT / "build" / "fmus")
    ap.add_argument("--system", type=Path, default=SYSTEM, help="system file for `cli`")
    ap.add_argument("--stop-time", type=float, default=0.2, help="stop time for `cli` [s] (default 0.2)")
    args = ap.parse_args(argv)
    if args.what == "cli":
        seen = run_cli(args.n or 200, args.fmus, args.system, args.stop_time)
    else:
        sys.path.insert(0, str(ROOT))
        seen = run_chost(args.n or 20, args.fmus)
    total = sum(seen.values())
    for outcome, count in sorted(seen.items()):
        print(f"{count:5d} / {total}  {outcome}")
    return 0 if all(o.endswith("exit 0") and "twice" not in o for o in seen) else 1


if __name__ == "__main__":
    sys.exit(main())
