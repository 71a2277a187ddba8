"""wmr-cosim: FMI co-simulation of a wheeled mobile robot under RAC + intelligent AFC.

One package, and every module is the file its import path names (``wmr_cosim.master.errors``
is ``wmr_cosim/master/errors.py``). In a checkout the card's top-level ``components/``,
``fmus/`` and ``master/`` are symlinks into this folder. By layer, each importing only its own
layer and lower ones (``tests/test_structure.py`` checks it):

- ``wmr_cosim.errors``: the one-line user errors every layer raises;
- ``wmr_cosim.components``: the maths of every block, pure numpy;
  ``wmr_cosim.fmi``: reading FMUs (the FMI versions and interface types the master takes);
- ``wmr_cosim.fmus``: our blocks as pythonfmu slaves, and the FMU build;
- ``wmr_cosim.master``: the co-simulation master over fmpy (system files, stepping, results, SSP);
- ``wmr_cosim.figures``: plots and the figure style;
- ``wmr_cosim.paper``, ``wmr_cosim.sweep``, ``wmr_cosim.hil``, ``wmr_cosim.hosts``: the
  applications (the paper reproduction, parameter sweeps, the hardware emulator, other FMI hosts);
- ``wmr_cosim.cli``: the ``wmr-cosim`` command line, mounting the applications.

``wmr_cosim.systems`` and ``wmr_cosim.studies`` are the shipped system and study files: data
kept at the checkout's top level (``systems/``, ``studies/``) and mapped into the package by
``pyproject.toml``.
"""
#: The one definition of the version (pyproject.toml reads it; ``wmr-cosim --version`` prints it;
#: a sweep's client and workers compare it).
__version__ = "0.2.0"
