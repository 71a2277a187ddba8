"""The paper reproduction: ``wmr-cosim paper`` writes Table 1, Figures 5-8 and a report.

:mod:`.reproduction` runs it (the six Table 1 runs through the co-simulation master,
``wmr_cosim.master``; the studies through the in-process loop of
``wmr_cosim.components.closed_loop``), :mod:`.figures` draws the figures in the shared style of
``wmr_cosim.figures.style``, :mod:`.report` writes report.md and report.html, and
:mod:`.browser` renders the page in headless Chromium.
"""
from .reproduction import PAPER_TABLE1, main_paper, run_paper, run_table1, write_table1

__all__ = ["PAPER_TABLE1", "main_paper", "run_paper", "run_table1", "write_table1"]
