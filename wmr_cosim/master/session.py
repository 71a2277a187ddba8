"""FMU instances kept alive across runs (:class:`Session`), for many runs of similar systems."""
from __future__ import annotations

from pathlib import Path

from .instance import Callbacks, InstanceAdapter, fmu_key


class Session:
    """FMU instances kept alive across runs, for many runs of similar systems (studies).

    ``run(system, session=s)`` takes, for every instance, a slave this session kept
    from an earlier run of an instance of the same name and FMU file (path, size and
    modification time), calls ``fmi2Reset`` on it and sets it up as a new instance
    would be (setupExperiment, the run's values, initialization); only when there is
    none is the FMU instantiated.  After a run that completed, its instances are
    terminated and kept; after a failed or interrupted run they are freed (a slave in
    an error state is never reused).  A different FMU under the same instance name
    (a controller swap) is a different slave; both are kept.

    Not thread-safe: one run at a time per session.  :meth:`close` frees every slave
    (also on ``with Session() as s:`` exit).

    Attributes
    ----------
    instantiated, reused : int
        How many instances were created and how many reused, over the session's life.
    """

    def __init__(self, debug: bool = False):
        self.debug = debug
        self.callbacks = Callbacks(debug)
        self.log_targets: dict[str, InstanceAdapter] = self.callbacks.targets
        self._pool: dict[tuple, list] = {}
        self.instantiated = 0
        self.reused = 0

    def take(self, name: str, fmu: Path):
        """A kept slave for instance ``name`` of ``fmu``, or None (then one is made)."""
        pool = self._pool.get((name, fmu_key(fmu)))
        if pool:
            self.reused += 1
            return pool.pop()
        self.instantiated += 1
        return None

    def give_back(self, adapters: dict[str, InstanceAdapter], ok: bool) -> None:
        """After a run: keep its slaves (terminated) if it completed, else free them."""
        for adapter in adapters.values():
            keep = ok and adapter.initialized and not adapter.fatal
            if keep:
                try:
                    adapter.slave.terminate()
                except Exception:
                    keep = False
            if keep:
                self._pool.setdefault((adapter.name, adapter.fmu_key), []).append(adapter.slave)
            else:
                adapter.free()

    def close(self) -> None:
        """Free every kept slave."""
        for slaves in self._pool.values():
            for slave in slaves:
                try:
                    slave.freeInstance()
                except Exception:
                    pass
        self._pool.clear()

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
