"""Hardware-link diagnostics: the ``hil_*`` variables of every instance that has them, read from
the FMU when the run ends (also after a failure or an interrupt), into ``stats.links``.

``RemotePlant`` (``wmr_cosim.fmus.remote_plant_fmu``) exposes its link's counters and round-trip
figures as local variables named ``hil_<name>``; any FMU that follows the convention is
reported the same way, so every HIL run's summary shows how its link did without the counters
being recorded: Integer ``hil_<counter>`` -> ``counters`` (``hil_local_port`` -> ``local_port``),
Real ``hil_rtt_<figure>`` -> ``rtt`` (``hil_rtt``, the last one, -> ``rtt["last"]``), any other
Real ``hil_<name>`` -> ``<name>``. The endpoint comes from the instance's ``host``, ``port``
and ``mode`` (its values in the system file, else the model description's start values).
"""
from __future__ import annotations

from .base import Observer

PREFIX = "hil_"
#: the integer and real types of both FMI versions, with the call that reads them (FMI 3.0: our
#: RemotePlant's counters are UInt64, its port Int64, its round trips Float64)
_INTS = {"Integer": "getInteger", "Int64": "getInt64", "UInt64": "getUInt64", "Int32": "getInt32"}
_REALS = {"Real": "getReal", "Float64": "getFloat64"}


class LinkCounters(Observer):
    @classmethod
    def create(cls, ex):
        found = {}
        for name, inst in ex.system.instances.items():
            hil = {v: sv for v, sv in inst.variables.items()
                   if v.startswith(PREFIX) and (sv.type in _INTS or sv.type in _REALS)}
            if hil:
                found[name] = hil
        if not found:
            return None
        obs = cls(ex)
        obs.found = found
        return obs

    def finished(self) -> None:
        ex = self.ex
        links = {}
        for name, variables in self.found.items():
            adapter = ex.adapters.get(name)
            if adapter is None or not adapter.initialized or adapter.fatal:
                continue
            try:
                links[name] = self._read(name, adapter, variables)
            except Exception:   # noqa: BLE001 - a failed FMU may refuse; the summary then lacks it
                continue
        ex.stats.links = links

    def _read(self, name, adapter, variables) -> dict:
        ints = [(v, sv) for v, sv in variables.items() if sv.type in _INTS]
        reals = [(v, sv) for v, sv in variables.items() if sv.type in _REALS]
        slave = adapter.slave
        ivals = [getattr(slave, _INTS[sv.type])([sv.valueReference])[0] for _, sv in ints]
        rvals = [getattr(slave, _REALS[sv.type])([sv.valueReference])[0] for _, sv in reals]
        inst = self.ex.system.instances[name]
        link: dict = {}

        def value(var):
            if var in inst.parameters:
                return inst.parameters[var]
            sv = inst.variables.get(var)
            return None if sv is None else sv.start

        host, port, mode = value("host"), value("port"), value("mode")
        if value("transport") == "ros2":   # RemotePlant on ROS 2 topics: its domain and namespace
            link["endpoint"] = f"ros2://{value('ros_domain_id')}/{str(value('ros_namespace') or '').strip('/')}"
        elif host is not None and port is not None:
            link["endpoint"] = f"udp://{host}:{port}"
        if mode is not None:
            link["mode"] = str(mode)
        steps = -(-self.ex.stats.steps // adapter.decimation)
        link["steps"] = steps
        counters = {}
        for (v, _), x in zip(ints, ivals):
            key = v[len(PREFIX):]
            if key == "local_port":
                link["local_port"] = int(x)
            else:
                counters[key] = int(x)
        link["counters"] = counters
        if "stale" in counters:
            link["stale_fraction"] = counters["stale"] / steps if steps else 0.0
        rtt = {}
        for (v, _), x in zip(reals, rvals):
            key = v[len(PREFIX):]
            if key == "rtt":
                rtt["last"] = float(x)
            elif key.startswith("rtt_"):
                rtt[key[4:].replace("p999", "p99.9")] = float(x)
            else:
                link[key] = float(x)
        if rtt:
            link["rtt"] = rtt
        return link
