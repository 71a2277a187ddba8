"""Robustness studies: parameter sweeps and Monte Carlo runs of system files on Dask (``wmr-cosim sweep``).

See :mod:`.study` (the study file schema, expansion, execution on a cluster, the results table
and its figure). It runs systems through the co-simulation master (``wmr_cosim.master``).
"""
from .study import StudyResult, Study, execute_run, load_study, read_table, run_study, summary_figure, write_table

__all__ = ["Study", "StudyResult", "execute_run", "load_study", "read_table", "run_study", "summary_figure",
           "write_table"]
