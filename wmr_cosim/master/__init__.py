"""The co-simulation master: system files, stepping over fmpy, results, plots and the CLI.

Python API::

    from wmr_cosim import master
    system = master.load_system("systems/iafc_circle.toml")
    results = system.run(stop_time=5.0)     # numpy structured array, CSV written
    print(system.stats.summary())
"""

# The top-level master/ of a checkout is a symlink into wmr_cosim/: imported as "master" from the
# checkout's root it would be a second copy of every module (its own UserError class, ...).
if __name__ == "master":
    raise ImportError("import wmr_cosim.master, not master: the top-level master/ is a view of "
                      "wmr_cosim/master/ (README, Layout)")

from .errors import SimulationError, SystemWarning, UserError
from .system import System, load_system
from .results import read_results, read_units

__all__ = ["load_system", "System", "UserError", "SimulationError", "SystemWarning",
           "read_results", "read_units"]
