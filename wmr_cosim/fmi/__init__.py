"""FMUs as files: the one reader of .fmu archives and the one place that knows FMI versions.

A layer below :mod:`wmr_cosim.fmus` and :mod:`wmr_cosim.master`: it imports only the standard
library, fmpy, numpy and :mod:`wmr_cosim.errors`.

- ``kinds.py``: the FMI versions and interface types the project runs (FMI 2.0 and 3.0,
  co-simulation and Model Exchange), in one table, and :func:`identify`, which says which one a model description is or raises a
  one-line error naming the file and saying what is supported;
- ``archive.py``: the zip archive (modelDescription.xml, members, CRCs, the platform binary);
- ``reader.py``: :func:`read_fmu` (an FMU about to run here: every check, fmpy's model
  description) and :func:`describe_fmu` (an FMU's interface only, for SSP); both give an :class:`Fmu`;
- ``variables.py``: units and direct feedthrough over fmpy's model description, and the
  interface (variables, base units, enumerations) over the XML;
- ``slaves.py``: the fmpy slave object for an FMU of a supported kind.
"""
from .archive import FmuError
from .kinds import (INTERFACES, KINDS, SUPPORTED, Kind, UnsupportedFeature, UnsupportedFmu, identify,
                    kind_of, refused_feature)
from .reader import Fmu, describe_fmu, read_fmu
from .slaves import new_slave
from .variables import (Interface, base_unit, feedthrough, feedthrough_outputs, interface, transfer_type,
                        variable_unit)

__all__ = ["FmuError", "INTERFACES", "KINDS", "SUPPORTED", "Kind", "UnsupportedFeature", "UnsupportedFmu",
           "identify", "kind_of", "refused_feature", "Fmu",
           "describe_fmu", "read_fmu", "new_slave", "Interface", "base_unit", "feedthrough",
           "feedthrough_outputs", "interface", "transfer_type", "variable_unit"]
