"""wmr-cosim: FMI co-simulation of a wheeled mobile robot under RAC + intelligent AFC.

Installed, everything imports under this one namespace; in the repository the card's
top-level folders are mapped into it by ``pyproject.toml`` (``[tool.setuptools] package-dir``):

- ``wmr_cosim.components`` (``components/``): the maths of every block, pure numpy;
- ``wmr_cosim.fmus`` (``fmus/``): the pythonfmu slaves and the FMU build;
- ``wmr_cosim.master`` (``master/``): the co-simulation master over fmpy and the CLI;
- ``wmr_cosim.paper``, ``wmr_cosim.hil``, ``wmr_cosim.hosts`` (here, ``wmr_cosim/``): the paper
  reproduction, the hardware emulator, the drivers for other FMI hosts;
- ``wmr_cosim.systems``, ``wmr_cosim.studies`` (``systems/``, ``studies/``): the shipped
  system and study files, as package data.
"""
#: The one definition of the version (pyproject.toml reads it; ``wmr-cosim --version`` prints it;
#: a sweep's client and workers compare it).
__version__ = "0.2.0"
