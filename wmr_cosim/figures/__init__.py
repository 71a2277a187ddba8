"""Figures: the shared style of every plot (``style``: controllers' colours and line styles,
units on axes, PNG at 200 dpi with a PDF beside it) and ``wmr-cosim plot`` (``plot``: x-y
against the reference, errors, torques and IN from a run's CSV). The paper's figures
(``wmr_cosim.paper.figures``) and the sweep's summary figure use the same style."""
