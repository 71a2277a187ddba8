"""Benchmark: the memory a long run's results take in the master's process.

Writes ``--minutes`` of 1 kHz rows with the paper loop's 41 columns through the engine's CSV
recorder, the way the engine does (a row copy per step, a flush every 512 steps), once with
the rows in ordinary memory and once in the memory-mapped scratch file that
``wmr_cosim.master.results.row_store`` uses above ``ROWS_IN_MEMORY_MAX``. Prints the growth of the
process's anonymous memory (RssAnon, Linux), its file-backed resident pages (RssFile:
page cache the kernel may write out and drop) and the rows per second, which here is the pace
of the CSV writer process (the engine's loop is slower than that). Asserts nothing.

Usage: .venv/bin/python benchmarks/bench_recorder.py [--minutes M]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


import wmr_cosim.master.results as results  # noqa: E402


def rss_kib() -> dict[str, int]:
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("RssAnon", "RssFile"):
            out[key] = int(value.split()[0])
    return out


def record(folder: Path, n_rows: int, n_cols: int, mapped: bool) -> tuple[float, dict, dict]:
    results.ROWS_IN_MEMORY_MAX = 0 if mapped else 1 << 62
    values = np.random.default_rng(0).normal(size=n_cols - 1)
    before = rss_kib()
    rec = results.CsvRecorder(folder / f"{'mapped' if mapped else 'memory'}.csv",
                              ["time"] + [f"c{i}" for i in range(n_cols - 1)], ["s"] + [None] * (n_cols - 1),
                              n_rows)
    data = rec.data
    t0 = time.perf_counter()
    for k in range(n_rows):
        data[k, 0] = k * 1e-3
        data[k, 1:] = values
        rec.rows = k + 1
        if (k + 1) % 512 == 0:
            rec.flush()
    loop = time.perf_counter() - t0
    after = rss_kib()
    rec.close()
    rec.commit()
    r = rec.structured()
    assert len(r) == n_rows and r["time"][-1] == (n_rows - 1) * 1e-3
    return loop, before, after


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=2.0)
    args = ap.parse_args()
    n_rows, n_cols = int(args.minutes * 60_000), 41
    print(f"{args.minutes:g} min at 1 kHz, {n_cols} columns: {n_rows} rows, "
          f"{n_rows * n_cols * 8 / 2**20:.0f} MiB of float64")
    with tempfile.TemporaryDirectory(prefix="bench_recorder_", dir=ROOT) as tmp:
        for mapped in (False, True):
            loop, before, after = record(Path(tmp), n_rows, n_cols, mapped)
            print(f"  {'memory-mapped scratch file' if mapped else 'ordinary memory':27s} "
                  f"RssAnon +{(after['RssAnon'] - before['RssAnon']) / 1024:6.0f} MiB, "
                  f"RssFile +{(after['RssFile'] - before['RssFile']) / 1024:6.0f} MiB, "
                  f"{n_rows / loop / 1e3:.0f}k rows/s (the pace of the CSV writer process)")


if __name__ == "__main__":
    main()
