"""An independent reference for Table 1 (issue 18): a plain second implementation of the loop and
the metric (:mod:`.plain`) and the test comparing it with the shipped code."""
