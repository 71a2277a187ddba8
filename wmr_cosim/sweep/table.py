"""The study table: one row per run, read and written as Parquet (with pyarrow) or CSV.

It is rewritten atomically after every finished run (a temporary file renamed over it), so
a killed study loses nothing that finished.  CSV floats are written with ``repr``: a value
read back is the value written.
"""
from __future__ import annotations

import os
from pathlib import Path

from wmr_cosim.master.errors import UserError

#: Columns that are text whatever they look like: a run id is 16 hex digits, and one such as
#: "906907571952e141" reads as a float (then a resumed study would not recognise the run).
TEXT_COLUMNS = frozenset({"run_id", "system", "status", "message"})


def _have_pyarrow() -> bool:
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


def default_suffix() -> str:
    """The table format of a study that does not choose: Parquet if pyarrow is installed."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return ".csv"
    return ".parquet"


def read_table(path: str | Path) -> list[dict]:
    """The rows of a study table (Parquet or CSV) as dicts.

    A missing file, or a Parquet table without pyarrow, raises UserError naming the file and
    what to do: an empty list would read as "no runs finished" (and did, in tests that looked
    for a .parquet table a study without pyarrow had written as .csv)."""
    path = Path(path)
    if not path.is_file():
        other = [q.name for q in (path.with_suffix(".csv"), path.with_suffix(".parquet")) if q != path and q.is_file()]
        hint = f" (there is {other[0]} beside it)" if other else ""
        raise UserError(f"{path}: no such study table{hint}; run the study first (wmr-cosim sweep STUDY.toml), "
                        "or give the table's path")
    if path.suffix == ".parquet":
        if not _have_pyarrow():
            raise UserError(f"{path}: reading a Parquet study table needs pyarrow: pip install 'wmr-cosim[parquet]'")
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pylist()
    import csv

    with path.open(newline="") as f:
        return [{k: v if k in TEXT_COLUMNS else _from_text(v) for k, v in r.items()}
                for r in csv.DictReader(f)]


def _from_text(v: str):
    for conv in (int, float):
        try:
            return conv(v)
        except ValueError:
            pass
    return v


def write_table(path: Path, rows: list[dict], columns: list[str]) -> None:
    """Write all rows atomically (a temporary file renamed over the table)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        cols = {c: [r.get(c) for r in rows] for c in columns}
        for c, v in cols.items():   # ints and floats in one column -> floats
            if any(isinstance(x, float) for x in v) and any(type(x) is int for x in v):
                cols[c] = [float(x) if type(x) is int else x for x in v]
        pq.write_table(pa.table(cols), tmp)
    else:
        import csv

        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)
