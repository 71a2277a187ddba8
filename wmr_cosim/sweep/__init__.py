"""Robustness studies: parameter sweeps and Monte Carlo runs of system files on Dask (``wmr-cosim sweep``).

It runs systems through the co-simulation master (``wmr_cosim.master``).  One file per role:

- ``study.py``: the study file: its schema (the module docstring), :func:`load_study` and the
  checks of every table and key;
- ``model.py``: the loaded study's data, :class:`Study` and :class:`Parameter`;
- ``expand.py``: grids, distributions (checks, seeded draws), the expansion into runs and the
  check of every run before the first starts; :func:`with_fmus` (an FMU swap);
- ``run_ids.py``: run ids (contents, never paths) and the files shipped to workers, by SHA-256;
- ``metrics.py``: :func:`compute_metrics` and the recorded variables each metric needs;
- ``worker.py``: one run on a worker or in process (:func:`execute_run`, :class:`WorkerState`),
  and the code shipped to Dask workers pickled by value (probe, task, files plugin);
- ``table.py``: :func:`read_table` and :func:`write_table` (Parquet or CSV);
- ``figure.py``: :func:`summary_figure` (heat maps, lines or box plots);
- ``runner.py``: :func:`run_study`, orchestration only (what is left to run, the table as
  runs finish, the figure);
- ``backends/``: where runs execute, behind one interface (``base.py``: :class:`Backend`;
  ``__init__.py``: the registry :data:`BACKENDS`): ``serial.py`` (in process) and
  ``dask_backend.py`` (a LocalCluster or an existing scheduler; the worker checks).

Everything below is the package's API; names that tests, benchmarks, the CLI and the worker
code imported from the single ``study.py`` this package once was are among them.
"""
from .backends import BACKENDS, Backend, Options
from .backends.dask_backend import NO_WORKERS_TIMEOUT, WORKER_WAIT_TIMEOUT, _check_pythons, check_workers
from .expand import DISTRIBUTIONS, with_fmus
from .figure import METRIC_NAMES, summary_figure
from .metrics import COLUMN_UNITS, METRIC_COLUMNS, METRICS, compute_metrics
from .model import Parameter, Study
from .runner import StudyResult, run_study
from .study import load_study
from .table import TEXT_COLUMNS, _have_pyarrow, read_table, write_table
from .worker import (SHIPPED_DIR, WORKER_MODULES, WorkerState, _files_plugin, _worker_code,
                     _worker_functions, execute_run, worker_problem)

__all__ = ["BACKENDS", "Backend", "COLUMN_UNITS", "DISTRIBUTIONS", "METRICS", "METRIC_COLUMNS",
           "METRIC_NAMES", "NO_WORKERS_TIMEOUT", "Options", "Parameter", "SHIPPED_DIR", "Study",
           "StudyResult", "TEXT_COLUMNS", "WORKER_MODULES", "WORKER_WAIT_TIMEOUT", "WorkerState",
           "check_workers", "compute_metrics", "execute_run", "load_study", "read_table",
           "run_study", "summary_figure", "with_fmus", "worker_problem", "write_table"]
