"""The one interface of the execution backends: :class:`Backend`, what it is made from
(:class:`Options`) and how it reports a finished run (:data:`Finished`)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol

from wmr_cosim.sweep.model import Study

#: ``finished(row, handle)``: called in this process, once per finished run, in the order
#: the runs finish; ``handle`` is what ``run_study``'s ``on_result`` gets as its third
#: argument (the Dask ``Client``; None for a backend with nothing to hand over).
Finished = Callable[[dict, Any], None]


@dataclass(frozen=True)
class Options:
    """What :func:`wmr_cosim.sweep.run_study` was asked for; each backend uses its part."""

    #: Worker processes of a local cluster (None: the CPU count)
    workers: int | None = None
    #: Address of an existing Dask scheduler (``tcp://HOST:PORT``)
    scheduler: str | None = None
    #: Keep FMU instances across runs in process (Dask workers always do)
    reuse: bool = True


class Backend(Protocol):
    """Executes runs.  A backend class is made as ``cls(study, options)`` and registered by
    name in :data:`wmr_cosim.sweep.backends.BACKENDS`."""

    def run(self, todo: list[dict], finished: Finished) -> None:
        """Execute every run of ``todo`` (:func:`wmr_cosim.sweep.execute_run` makes its
        row) and hand each row to ``finished`` as it comes.  Return when all are done; raise
        a :class:`wmr_cosim.master.errors.UserError` when the study cannot go on (the rows
        handed over so far are in the table)."""
        ...


#: What the registry holds: a class made as ``cls(study, options)``
BackendClass = Callable[[Study, Options], Backend]
