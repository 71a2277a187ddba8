"""Results: an incrementally written, flushed CSV file with units in its header, an
optional MATLAB .mat copy, and a reader that returns a numpy structured array.

CSV format
----------
One header row, then one row per recorded time, comma separated, numbers written with
``repr`` (the shortest text that reads back to the same float64, so a result read back
is bit-identical to the one computed)::

    time [s],plant.x [m],plant.phi [rad],controller.IN_r [kg.m2],gain.n
    0.0,0.0,0.0,0.5,0
    0.001,1.2e-07,...

A column is named ``instance.variable``; its unit, when the FMU declares one, follows
after a space in square brackets.  Integer and Boolean variables are written as numbers
(``1``/``0`` for Booleans).  The file is written in chunks and flushed after every
chunk, so after a failed or interrupted run it holds every completed step; a process
killed mid-write leaves at most one partial last line, which :func:`read_results` skips.

Where a run's rows go
---------------------
A run writes ``NAME.partial.csv`` beside its CSV ``NAME.csv`` (:func:`partial_path`) and
renames it to ``NAME.csv`` when it has finished (:meth:`CsvRecorder.commit`, an atomic
``os.replace``). So:

* a run that finishes replaces ``NAME.csv``, at its end and never half-way;
* a run that fails or is interrupted leaves ``NAME.csv`` (the last good results) untouched
  and keeps every step it simulated in ``NAME.partial.csv``; its message names that file.
  The next run of the same output replaces the ``.partial.csv``, and removes it when it
  finishes.
"""
from __future__ import annotations

import csv
import errno
import io
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Sequence

import numpy as np

from . import float_text
from .errors import UserError

_HEADER_RE = re.compile(r"^(.*?) \[([^\[\]]*)\]$")

#: Formatting floats as text costs about 1 us per value with ``repr`` on a loaded 2-core machine,
#: which for a few dozen columns is as much as the FMUs' own work per step. Long runs therefore
#: hand the raw float64 rows through a pipe to a small child process that formats them with
#: :func:`.float_text.csv_lines` (the text of ``repr``, computed in numpy: about 2.4x fewer
#: instructions) and appends them, on the other core; blocks of fewer than 4096 values before the
#: first larger one (``--output-interval``'s few rows a flush) it formats with ``repr`` and so never
#: imports numpy (0.13 s of CPU). It loads float_text by its path (numpy only, not the package),
#: ignores Ctrl-C (the parent flushes and then closes the pipe) and
#: writes whatever it received when the pipe closes, even if the parent died.
_WRITER_CODE = r"""
import array, importlib.util, signal, sys
signal.signal(signal.SIGINT, signal.SIG_IGN)
path, ncols, module = sys.argv[1], int(sys.argv[2]), sys.argv[3]
fmt = ",".join(["%r"] * ncols) + "\n"
rowbytes = 8 * ncols
text = None


def lines(data, n):
    global text
    if text is None and n * ncols < SMALL:   # a few rows (--output-interval): repr, no numpy
        a = array.array("d")
        a.frombytes(data[:n * rowbytes])
        v = a.tolist()
        return "".join(fmt % tuple(v[i * ncols:(i + 1) * ncols]) for i in range(n)).encode()
    if text is None:
        spec = importlib.util.spec_from_file_location("_wmr_cosim_float_text", module)
        text = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(text)
    return text.csv_lines(text.np.frombuffer(data, dtype=text.np.float64, count=n * ncols).reshape(n, ncols))


inp = sys.stdin.buffer
pending = b""
with open(path, "ab") as f:
    while True:
        chunk = inp.read1(1 << 20)
        if not chunk:
            break
        pending += chunk
        n = len(pending) // rowbytes
        if n:
            f.write(lines(pending, n))
            pending = pending[n * rowbytes:]
            f.flush()
""".replace("SMALL", "4096")

#: Runs with fewer values than this (rows x columns) are formatted in-process: starting
#: the writer costs more than it saves.
BACKGROUND_MIN_VALUES = 50_000

#: A run's rows take at most this many bytes of process memory: above it they live in a
#: memory-mapped scratch file (see :func:`row_store`). 256 MiB is 13 minutes at 1 kHz with
#: the paper loop's 41 columns; a 1-hour hardware-in-the-loop run would otherwise need 1.2 GB.
ROWS_IN_MEMORY_MAX = 256 * 2**20


def row_store(n_rows: int, n_cols: int, folder: str | Path | None = None) -> np.ndarray:
    """A zeroed float64 array (n_rows, n_cols) for a run's rows.

    Small: ordinary memory. Larger than :data:`ROWS_IN_MEMORY_MAX`: a ``numpy.memmap`` of a
    scratch file in ``folder`` (the system's temporary folder if None), its blocks reserved
    up front (a full disk is a :class:`UserError` now, not a crash mid-run) and unlinked at
    once, so it takes no name and its disk space is returned when the array is freed. The
    kernel writes its pages out and can drop them, so a long run does not grow the process:
    the rows written so far are page cache, not anonymous memory.
    """
    nbytes = n_rows * n_cols * 8
    if nbytes <= ROWS_IN_MEMORY_MAX:
        return np.zeros((n_rows, n_cols))
    fd, name = tempfile.mkstemp(prefix=".wmr-cosim-rows-", suffix=".f64", dir=folder)
    try:
        # Reserve the blocks now: a full disk under a sparse mapping would kill the process
        # with SIGBUS mid-run; here it is a message before the first step.
        if hasattr(os, "posix_fallocate"):
            try:
                os.posix_fallocate(fd, 0, nbytes)
            except OSError as e:
                if e.errno == errno.ENOSPC:
                    os.unlink(name)
                    raise UserError(
                        f"{Path(name).parent}: not enough disk space for the run's "
                        f"{nbytes / 2**20:.0f} MiB of rows (its CSV needs about three times "
                        f"that); free space there, shorten the run or record fewer variables") from None
                # Not supported by this file system: the mapping stays sparse.
    finally:
        os.close(fd)
    try:
        # r+ keeps the reserved blocks (w+ would truncate the file first).
        data = np.memmap(name, dtype=np.float64, mode="r+", shape=(n_rows, n_cols))
    finally:
        try:
            os.unlink(name)
        except OSError:  # cannot unlink a mapped file here (Windows): remove it at exit
            import atexit

            atexit.register(lambda: os.path.exists(name) and os.unlink(name))
    return data.view(np.ndarray)


def column_header(name: str, unit: str | None) -> str:
    """The CSV header cell of a column: ``"plant.x [m]"`` or ``"gain.n"``."""
    return f"{name} [{unit}]" if unit else name


def parse_header(cell: str) -> tuple[str, str | None]:
    """Split a header cell into ``(name, unit)``; the unit is None when absent."""
    m = _HEADER_RE.match(cell)
    return (m.group(1), m.group(2)) if m else (cell, None)


PARTIAL = ".partial"


def partial_path(path: str | Path) -> Path:
    """Where a run writes its rows until it finishes: ``results/x.csv`` -> ``results/x.partial.csv``."""
    path = Path(path)
    return path.with_name(f"{path.stem}{PARTIAL}{path.suffix}")


class CsvRecorder:
    """Keeps every recorded row in a preallocated array and appends new rows to a CSV.

    The rows go to :func:`partial_path` of ``path`` (:attr:`path` while the run lasts);
    :meth:`commit`, after :meth:`close` of a finished run, renames that file to ``path``.

    The engine writes row ``i`` directly into ``data[i]`` (no per-step allocation) and
    calls :meth:`flush` every few steps; :meth:`flush` formats only the rows not yet
    written and flushes the file.

    Parameters
    ----------
    path : Path
        The CSV file (its folder is created).
    names, units : sequence of str
        Column names (``"time"`` first) and units (None for none).
    n_rows : int
        The number of rows the run will produce at most.
    background : bool or None
        Format rows in a child process (see ``_WRITER_CODE``); None: for long runs only.
    """

    def __init__(self, path: Path, names: Sequence[str], units: Sequence[str | None], n_rows: int,
                 background: bool | None = None):
        self.final_path = Path(path)
        if self.final_path.is_dir():   # found now, not when the finished run is renamed to it
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(self.final_path))
        self.path = partial_path(self.final_path)
        self.names = list(names)
        self.units = list(units)
        # first: a long run's rows live in a scratch file in this folder (row_store)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.data = row_store(n_rows, len(self.names), self.path.parent)
        self.rows = 0          # rows filled by the engine
        self._written = 0      # rows already handed to the file
        #: the CSV gets row 0 and every ``every``-th row after it (``--output-interval``);
        #: :attr:`data` and :meth:`structured` keep every row
        self.every = 1
        self._file = self.path.open("w", newline="")
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(
            column_header(n, u) for n, u in zip(self.names, self.units))
        self._file.write(buf.getvalue())
        self._file.flush()
        self._child = None
        if background is None:
            background = n_rows * len(self.names) >= BACKGROUND_MIN_VALUES
        if background:
            self._file.close()
            try:
                self._child = subprocess.Popen(
                    [sys.executable, "-I", "-c", _WRITER_CODE, str(self.path), str(len(self.names)),
                     float_text.__file__],
                    stdin=subprocess.PIPE)
            except OSError:
                self._child = None  # no child process here: format in-process instead
            else:
                _widen_pipe(self._child.stdin)
            if self._child is None:
                self._file = self.path.open("a", newline="")

    @property
    def background(self) -> bool:
        return self._child is not None

    def flush(self) -> None:
        """Append the rows filled since the last flush and flush the file (or the pipe)."""
        if self.rows > self._written:
            block = self.data[self._written:self.rows]
            if self.every > 1:
                block = block[(-self._written) % self.every::self.every]
            if self._child is not None:
                self._child.stdin.write(block.tobytes())
            else:
                self._file.write(float_text.csv_lines(block).decode("ascii"))
            self._written = self.rows
        if self._child is not None:
            self._child.stdin.flush()
        else:
            self._file.flush()

    def close(self) -> None:
        """Write everything recorded and wait until it is in the file."""
        if self._child is not None:
            if not self._child.stdin.closed:
                self.flush()
                self._child.stdin.close()
            if self._child.wait() != 0:
                raise OSError(f"{self.path}: the CSV writer process failed "
                              f"(exit status {self._child.returncode})")
        elif not self._file.closed:
            self.flush()
            self._file.close()

    def structured(self) -> np.ndarray:
        """The rows recorded so far as a structured array (a view, no copy)."""
        return structured_view(self.data[:self.rows], self.names)

    def commit(self) -> Path:
        """The run has finished and its rows are written (:meth:`close`): rename the
        ``.partial.csv`` to the CSV, replacing an older one; returns the CSV's path."""
        os.replace(self.path, self.final_path)
        self.path = self.final_path
        return self.path


def _widen_pipe(stream) -> None:
    """Give the pipe room for a whole chunk of rows (Linux only; 64 KiB by default), so
    the parent never waits while the writer formats the previous chunk."""
    try:
        import fcntl

        fcntl.fcntl(stream.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), 1 << 20)
    except (ImportError, OSError):
        pass  # a smaller pipe only means the parent may wait now and then


def structured_view(data: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """A C-contiguous 2-D float64 array with one column per name as a structured array
    sharing its memory (a run's results are as large as its rows: no second copy)."""
    if not (data.flags.c_contiguous and data.dtype == np.float64):
        return to_structured(data, names)
    return data.view([(n, "f8") for n in names]).reshape(data.shape[0])


def to_structured(data: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """A 2-D float array with one column per name -> a structured array."""
    out = np.empty(data.shape[0], dtype=[(n, "f8") for n in names])
    for i, n in enumerate(names):
        out[n] = data[:, i]
    return out


def read_results(path: str | Path) -> np.ndarray:
    """Read a results CSV into a numpy structured array (one float64 field per column,
    named as in the header without the unit, e.g. ``r["plant.x"]``)."""
    names, _ = _read_header(path)
    raw = Path(path).read_bytes()
    body_start = raw.find(b"\n") + 1
    body = raw[body_start:] if body_start > 0 else b""
    if body and not body.endswith(b"\n"):
        # A run killed mid-write leaves a partial line; every complete line is valid.
        body = body[:body.rfind(b"\n") + 1]
    if not body.strip():
        return np.empty(0, dtype=[(n, "f8") for n in names])
    data = np.loadtxt(io.StringIO(body.decode()), delimiter=",", ndmin=2)
    return to_structured(data, names)


def read_units(path: str | Path) -> dict[str, str | None]:
    """``{column name: unit or None}`` from a results CSV header."""
    names, units = _read_header(path)
    return dict(zip(names, units))


def _read_header(path: str | Path) -> tuple[list[str], list[str | None]]:
    with Path(path).open(newline="") as f:
        header = next(csv.reader(f), None)
    if not header:
        raise ValueError(f"{path}: empty results file (no header row)")
    pairs = [parse_header(c) for c in header]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def write_mat(path: str | Path, results: np.ndarray, units: dict[str, str | None]) -> Path:
    """Write results to a MATLAB .mat file (scipy.io.savemat).

    MATLAB names cannot hold dots, so the file holds ``data`` (rows x columns),
    ``names`` and ``units`` (cell arrays of the CSV column names and units) and, for
    convenience, ``time`` and one struct per instance (``plant.x`` is ``plant.x``).
    """
    from scipy.io import savemat

    names = list(results.dtype.names)
    data = np.column_stack([results[n] for n in names]) if len(results) else np.zeros((0, len(names)))
    content: dict = {
        "data": data,
        "names": np.array(names, dtype=object),
        "units": np.array([units.get(n) or "" for n in names], dtype=object),
    }
    for n in names:
        inst, _, var = n.partition(".")
        if inst in ("data", "names", "units"):
            continue  # an instance with one of these names is only in data/names/units
        if var:
            content.setdefault(inst, {})[var] = results[n]
        else:
            content[inst] = results[n]
    path = Path(path)
    savemat(path, content, long_field_names=True)
    return path


class MemoryRecorder:
    """The recorder of a run without a CSV (``out=False``): rows stay in memory."""

    path = None
    background = False

    def __init__(self, names, n_rows: int):
        self.names = list(names)
        self.data = row_store(n_rows, len(self.names))
        self.rows = 0

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass

    def structured(self):
        return structured_view(self.data[:self.rows], self.names)
