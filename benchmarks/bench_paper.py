"""Benchmark: the whole paper reproduction (`make paper` after set-up), time of each part.

Prints seconds per part; the issue's target is under 60 s in all on this machine.
"""
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from wmr_cosim.paper import run_paper  # noqa: E402


def main():
    with tempfile.TemporaryDirectory() as tmp:
        _, timings = run_paper(Path(tmp))
    for part, seconds in timings.items():
        print(f"{part:40s} {seconds:7.2f} s")


if __name__ == "__main__":
    main()
