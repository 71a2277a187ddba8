"""The paper reproduction: ``wmr-cosim paper`` writes Table 1, Figures 5-8 and a report.

See :mod:`.reproduction`. It uses the co-simulation master (``wmr_cosim.master``) for the six
Table 1 runs and the in-process loop of ``wmr_cosim.components.closed_loop`` for the studies.
"""
from .reproduction import PAPER_TABLE1, main_paper, run_paper, run_table1, write_table1

__all__ = ["PAPER_TABLE1", "main_paper", "run_paper", "run_table1", "write_table1"]
