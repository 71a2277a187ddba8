"""Where the runs of a study execute: the backends behind one interface, and their registry.

:class:`~.base.Backend` (``backends/base.py``) is the interface: a class made as
``cls(study, options)`` whose ``run(todo, finished)`` executes the runs and hands each row to
``finished``.  :data:`BACKENDS` maps a name to the class; :func:`wmr_cosim.sweep.run_study`
picks ``"serial"`` for ``workers=0`` without a scheduler, ``"dask"`` otherwise, or the one
its ``backend`` argument names.

- ``serial.py``: :class:`~.serial.SerialBackend`, every run in this process, one after another;
- ``dask_backend.py``: :class:`~.dask_backend.DaskBackend`, a ``LocalCluster`` or an existing
  scheduler, the study's files shipped to the workers (named so that it cannot be mistaken
  for the ``dask`` package).

A new backend (Ray, a batch scheduler) is one file with its class plus one entry here.
"""
from __future__ import annotations

from wmr_cosim.master.errors import UserError

from .base import Backend, BackendClass, Finished, Options
from .dask_backend import DaskBackend
from .serial import SerialBackend

__all__ = ["BACKENDS", "Backend", "Finished", "Options", "backend_class"]

#: name -> backend class
BACKENDS: dict[str, BackendClass] = {
    "serial": SerialBackend,
    "dask": DaskBackend,
}


def backend_class(name: str) -> BackendClass:
    """The class registered as ``name``."""
    try:
        return BACKENDS[name]
    except KeyError:
        raise UserError(f"unknown sweep backend {name!r}; the backends are "
                        f"{', '.join(BACKENDS)}") from None
