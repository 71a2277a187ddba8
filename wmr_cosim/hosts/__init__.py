"""Other FMI hosts (an application: ``wmr-cosim host-env``, mounted by ``wmr_cosim.cli.fmus``).

* :mod:`.drivers`: run our FMUs and SSP archives in libcosim (libcosimpy) and ecos (ecospy),
  each run in a subprocess by default; used by the interoperability tests and benchmarks;
* :mod:`.env`: the environment a native C/C++ host needs to load a pythonfmu FMU
  (``LD_PRELOAD``, ``PYTHONHOME``, ``PYTHONPATH``), printed by ``wmr-cosim host-env``.
"""
