"""The co-simulation master: system files, stepping over fmpy, results, plots and the CLI.

Python API::

    from wmr_cosim import master
    system = master.load_system("systems/iafc_circle.toml")
    results = system.run(stop_time=5.0)     # numpy structured array, CSV written
    print(system.stats.summary())
"""
from .errors import SimulationError, SystemWarning, UserError
from .system import System, load_system
from .results import read_results, read_units

__all__ = ["load_system", "System", "UserError", "SimulationError", "SystemWarning",
           "read_results", "read_units"]
