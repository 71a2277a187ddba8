"""Running a study (:func:`run_study`): what is left to run, a backend to run it, the table
rewritten as each run finishes, and the figure at the end.  Orchestration only: the runs
execute in :mod:`wmr_cosim.sweep.backends`."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .backends import Options, backend_class
from .figure import summary_figure
from .model import Study
from .study import load_study
from .table import read_table, write_table


@dataclass
class StudyResult:
    """What :func:`run_study` did: the table's path and rows, runs executed now and
    skipped (already in the table), failed runs, the figure and the wall time."""

    table: Path
    rows: list[dict]
    executed: int
    skipped: int
    failed: int
    figure: Path | None
    wall_time: float


@dataclass
class _Table:
    """The table while the study runs: every finished row, rewritten after each one."""

    study: Study
    rows: list[dict]
    done: set[str]
    bar: Any = None
    on_result: Callable[[dict, int, Any], None] | None = None
    #: Runs finished in this call, and how many of them failed
    executed: int = 0
    failed: int = 0
    columns: list[str] = field(init=False)

    def __post_init__(self) -> None:
        self.columns = self.study.columns

    def finished(self, row: dict, client) -> None:
        if row["run_id"] in self.done:   # a run Dask ran twice (its worker died after it) is one row
            return
        self.done.add(row["run_id"])
        self.rows.append(row)
        self.executed += 1
        self.failed += row.get("status") != "ok"
        self.write()
        if self.bar is not None:
            self.bar.update(1)
        if self.on_result is not None:
            self.on_result(row, self.executed, client)

    def write(self) -> None:
        write_table(self.study.output, _ordered(self.rows, self.study), self.columns)


def run_study(study: Study | str | Path, *, workers: int | None = None,
              scheduler: str | None = None, progress: bool | None = None,
              figure: bool = True, reuse: bool = True,
              on_result: Callable[[dict, int, Any], None] | None = None,
              backend: str | None = None) -> StudyResult:
    """Run every run of ``study`` not yet in its table; write the table and the figure.

    Parameters
    ----------
    study : Study or path
    workers : int, optional
        Worker processes of the LocalCluster (default: the CPU count); 0 runs the runs
        in this process, one after another.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://HOST:PORT``) instead.
    progress : bool, optional
        A tqdm bar over the runs; default: only if stderr is a terminal.
    figure : bool
        Write the summary figure at the end.
    reuse : bool
        Keep FMU instances across runs (serial runs only; workers always reuse).
    on_result : callable, optional
        Called as ``on_result(row, n_done, client)`` after each finished run is in the
        table (``client`` is None in serial mode); used by tests to interrupt a study
        or kill a worker in the middle.
    backend : str, optional
        A name in :data:`wmr_cosim.sweep.backends.BACKENDS`; default ``"serial"`` when
        ``workers`` is 0 and there is no ``scheduler``, else ``"dask"``.
    """
    if not isinstance(study, Study):
        study = load_study(study)
    make_backend = backend_class(backend or ("serial" if workers == 0 and scheduler is None else "dask"))
    t_start = time.perf_counter()
    wanted = {r["run_id"] for r in study.runs}
    old = [r for r in read_table(study.output) if r.get("run_id") in wanted] if study.output.is_file() else []
    done = {r["run_id"] for r in old}
    skipped = len(done)
    todo = [r for r in study.runs if r["run_id"] not in done]
    table = _Table(study, rows=list(old), done=done, bar=_bar(len(study.runs), len(done), progress),
                   on_result=on_result)
    try:
        if todo:
            options = Options(workers=workers, scheduler=scheduler, reuse=reuse)
            make_backend(study, options).run(todo, table.finished)
    finally:
        if table.bar is not None:
            table.bar.close()
    if not todo:
        table.write()
    fig_path = summary_figure(study, table.rows) if figure else None
    return StudyResult(table=study.output, rows=_ordered(table.rows, study), executed=table.executed,
                       skipped=skipped, failed=table.failed, figure=fig_path,
                       wall_time=time.perf_counter() - t_start)


def _ordered(rows: list[dict], study: Study) -> list[dict]:
    """Rows in the order of the study's runs (rows of runs it no longer has last)."""
    rank = {r["run_id"]: i for i, r in enumerate(study.runs)}
    return sorted(rows, key=lambda r: rank.get(r["run_id"], len(rank)))


def _bar(total: int, initial: int, progress: bool | None):
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", file=sys.stderr, desc="sweep")
