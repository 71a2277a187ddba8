"""SSP 1.0/2.0 export and import of a co-simulation system, independent of the master engine.

The system is a plain, engine-neutral dict::

    {
        "instances": {name: {"fmu": path, "parameters": {var: value}, "decimation": n}},
        "connections": [("a.out", "b.in"), ...],
        "start": float, "stop": float, "step": float,
    }

(``decimation`` is optional: the instance steps every ``n`` base steps). One file per concern:

- ``export.py``: :func:`export_ssp`, the dict as an archive libcosim and ecos load;
- ``importer.py``: :func:`import_ssp`, an archive as the dict, and its experiment (step, times);
- ``archive.py``: the files of an .ssp zip or unpacked folder, relative sources;
- ``ssd.py``: systems, components, connectors and connections of the SSDs;
- ``ssv.py``: parameter sets; ``ssm.py``: parameter mappings; ``parameters.py``: bindings;
- ``units.py``: unit definitions and conversions;
- ``flatten.py``: nested systems flattened, connections followed, values landed, decimation;
- ``model.py``: what an import has read (the hierarchy's nodes and edges) and its shared state;
- ``fmus.py``: the FMUs, read through :mod:`wmr_cosim.fmi`, and checked against components;
- ``linear_transformation.py``: the built-in FMU carrying a connection's transformation;
- ``timing.py``: our timing annotation (``=>``, sampling), OMSimulator's fixed-step master, and
  the note on what other hosts do with the timing;
- ``names.py``: SSP names as identifiers and back; ``common.py``: the error, namespaces, XML helpers.

What the import honours and refuses, feature by feature, is in ``docs/interop.md``. Only the
standard library is used, plus :mod:`wmr_cosim.fmi` and pythonfmu (to build the transformation
FMU when an archive needs it).
"""

from .common import (DEFAULT_STOP_TIME, FMU_TYPE, NS, NS_READ, OMS_ANNOTATION_TYPE,
                     OSP_ANNOTATION_TYPE, PARAMETER_MAPPING_TYPE, PARAMETER_SET_NAME,
                     PARAMETER_SET_TYPE, SSD_NAME, SSD_TYPE, SSP_TYPE, SspError)
from .export import export_ssp
from .fmus import read_model_variables
from .importer import import_ssp
from .linear_transformation import LINEAR_TRANSFORMATION_FMU, linear_transformation_fmu
from .names import HIERARCHY_SEPARATOR, safe_name, ssp_name

__all__ = ["SspError", "export_ssp", "import_ssp", "read_model_variables", "safe_name",
           "ssp_name", "PARAMETER_SET_NAME", "DEFAULT_STOP_TIME", "LINEAR_TRANSFORMATION_FMU",
           "linear_transformation_fmu", "HIERARCHY_SEPARATOR", "NS", "NS_READ", "SSD_NAME",
           "OSP_ANNOTATION_TYPE", "OMS_ANNOTATION_TYPE", "FMU_TYPE", "SSD_TYPE", "SSP_TYPE",
           "PARAMETER_SET_TYPE", "PARAMETER_MAPPING_TYPE"]
