"""Benchmark: the memory a long run's results take in the master's process.

Writes ``--minutes`` of 1 kHz rows with the paper loop's 41 columns through the engine's CSV
recorder, the way the engine does (a row copy per step, a flush every 512 steps), once with
the rows in ordinary memory and once in the memory-mapped scratch file that
``wmr_cosim.master.results.row_store`` uses above ``ROWS_IN_MEMORY_MAX``. Prints the growth of the
process's anonymous memory (RssAnon, Linux), its file-backed resident pages (RssFile:
page cache the kernel may write out and drop) and the rows per second until the CSV is
complete, which here is the pace of the CSV writer process (the engine's loop is slower than
that); then that pace for the writer of before (``repr`` per value) and today's
(``float_text.csv_lines``), three interleaved rounds. Asserts nothing.

With ``--runs N``, also the cost of recording in a whole run (issue 29): the shipped IAFC circle
(20 s at 1 ms, 41 columns) in fresh processes, N interleaved rounds of: every row to the CSV
(the writer process formatting with ``float_text.csv_lines``), the same with the writer of
before (``repr`` per value), ``--output-interval 0.01`` and no CSV (``out=False``: rows in
memory only). Prints the medians of wall time and CPU time (process_time of the run's process
and of its writer process) with the load average.

Usage: .venv/bin/python benchmarks/bench_recorder.py [--minutes M] [--runs N]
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
    after = rss_kib()
    rec.close()   # the writer has formatted every row
    loop = time.perf_counter() - t0
    rec.commit()
    r = rec.structured()
    assert len(r) == n_rows and r["time"][-1] == (n_rows - 1) * 1e-3
    return loop, before, after


#: the writer process of before issue 29's change: repr per value
REPR_WRITER = r"""
import array, signal, sys
signal.signal(signal.SIGINT, signal.SIG_IGN)
path, ncols = sys.argv[1], int(sys.argv[2])
fmt = ",".join(["%r"] * ncols) + "\n"
rowbytes = 8 * ncols
inp = sys.stdin.buffer
pending = b""
with open(path, "a", newline="") as f:
    while True:
        chunk = inp.read1(1 << 20)
        if not chunk:
            break
        pending += chunk
        n = len(pending) // rowbytes
        if n:
            a = array.array("d")
            a.frombytes(pending[:n * rowbytes])
            pending = pending[n * rowbytes:]
            v = a.tolist()
            f.write("".join(fmt % tuple(v[i * ncols:(i + 1) * ncols]) for i in range(n)))
            f.flush()
"""

RUN = r"""
import json, resource, sys, time
t0, c0 = time.perf_counter(), time.process_time()
from wmr_cosim.master import load_system, results
mode, system, out = sys.argv[1:4]
if mode == "repr writer":
    results._WRITER_CODE = REPR_WRITER
kw = {"out": False} if mode == "no CSV" else {"out": out}
if mode == "interval 0.01":
    kw["output_interval"] = 0.01
load_system(system).run(progress=False, **kw)
child = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0,
                  "writer": child.ru_utime + child.ru_stime}))
"""
MODES = ("all rows", "repr writer", "interval 0.01", "no CSV")


def whole_runs(rounds: int, folder: Path) -> None:
    import json
    import statistics
    import subprocess

    from wmr_cosim.fmus.build import build_all

    build_all(folder / "fmus", names=["Trajectory", "WmrPlant", "Disturbance", "IafcController"])
    system = folder / "iafc_circle.toml"
    system.write_text((ROOT / "systems" / "iafc_circle.toml").read_text().replace(
        '"../build/fmus/', f'"{(folder / "fmus").as_posix()}/'))
    code = RUN.replace("REPR_WRITER", repr(REPR_WRITER))
    got: dict[str, list[dict]] = {m: [] for m in MODES}
    loads = []
    for r in range(rounds):
        for mode in MODES:
            p = subprocess.run([sys.executable, "-c", code, mode, str(system), str(folder / "out.csv")],
                               capture_output=True, text=True, check=True)
            got[mode].append(json.loads(p.stdout.splitlines()[-1]))
        loads.append(Path("/proc/loadavg").read_text().split()[0])
        print(f"  round {r + 1}/{rounds}, load {loads[-1]}", flush=True)
    base = {k: statistics.median(x[k] for x in got["no CSV"]) for k in ("wall", "cpu", "writer")}
    print(f"the IAFC circle, 20 s at 1 ms, 41 columns; medians of {rounds} fresh processes, interleaved "
          f"(load {min(loads)}-{max(loads)}):")
    for mode in MODES:
        med = {k: statistics.median(x[k] for x in got[mode]) for k in ("wall", "cpu", "writer")}
        cpu = med["cpu"] + med["writer"]
        print(f"  {mode:14s} wall {med['wall']:6.2f} s ({100 * (med['wall'] / base['wall'] - 1):+5.1f} %)  "
              f"CPU {med['cpu']:5.2f} s + writer {med['writer']:5.2f} s = {cpu:5.2f} s "
              f"({100 * (cpu / (base['cpu'] + base['writer']) - 1):+5.1f} %)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=2.0)
    ap.add_argument("--runs", type=int, default=0, help="rounds of whole runs (0: none)")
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
        for r in range(3):   # the writer of before against today's, interleaved
            paces = []
            for code in (REPR_WRITER, results._WRITER_CODE):
                saved, results._WRITER_CODE = results._WRITER_CODE, code
                try:
                    paces.append(n_rows / record(Path(tmp), n_rows, n_cols, False)[0])
                finally:
                    results._WRITER_CODE = saved
            print(f"  writer process pace, round {r + 1}: repr per value {paces[0] / 1e3:.0f}k rows/s, "
                  f"float_text.csv_lines {paces[1] / 1e3:.0f}k rows/s (load {Path('/proc/loadavg').read_text().split()[0]})")
        if args.runs:
            whole_runs(args.runs, Path(tmp))


if __name__ == "__main__":
    main()
