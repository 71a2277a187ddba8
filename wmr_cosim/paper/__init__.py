"""The paper reproduction (an application: ``wmr-cosim paper``, mounted by ``wmr_cosim.cli.paper``).

Writes Table 1, Figures 5-8 (and the figures beyond the paper) and a report into one folder:

* :mod:`.reproduction`: the whole run (:func:`run_paper`): the six Table 1 runs through the
  co-simulation master (``wmr_cosim.master``) and the studies (ablation, sensor latency, beyond
  the paper, convergence in the step, readings of the paper) through the in-process loop of
  ``wmr_cosim.components.closed_loop``; table1.csv and timings.csv;
* :mod:`.figures`: the figures, in the shared style of ``wmr_cosim.figures.style``;
* :mod:`.report`: report.md, one function per section, and report.html built from it;
* :mod:`.browser`: report.html rendered in headless Chromium (report_screenshot.png).
"""
from .reproduction import PAPER_TABLE1, main_paper, run_paper, run_table1, write_table1

__all__ = ["PAPER_TABLE1", "main_paper", "run_paper", "run_table1", "write_table1"]
