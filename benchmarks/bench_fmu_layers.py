"""Benchmark: where an FMU call's time goes, layer by layer, for the four FMUs of the paper loop.

For each FMU (Trajectory, Disturbance, IafcController, WmrPlant), with the inputs it sees in
the closed loop (taken after 2 s of the loop), CPU time (``time.process_time``) per call of:

- ``component``: the component's own work of one step (what ``step_outputs`` calls: the
  trajectory or disturbance at t + h, the controller's ``step``, the plant's ``step`` and
  ``outputs``), without any FMI layer;
- ``slave``: the slave class called from Python, no pythonfmu: ``set_real`` (all inputs, a
  new list per call as pythonfmu passes), ``do_step``, ``get_real`` (all outputs), each alone
  and the three together;
- ``fmpy``: the built FMU through fmpy's ctypes functions (pythonfmu 0.7.0's export library
  and its Python calls into the same slave class): ``fmi2SetReal``, ``fmi2DoStep``,
  ``fmi2GetReal``, alone and together;
- ``null``: a pythonfmu FMU whose ``set_real``/``do_step``/``get_real`` do nothing (built here),
  called through fmpy with the same numbers of values: what pythonfmu and ctypes cost alone.

Then per FMU: our slave layer's own cost per step (slave - component) and pythonfmu's crossing
(fmpy - slave). The least of ``--repeat`` loops of ``--calls`` calls; compare only numbers of one
session (write ``uptime`` beside them). Asserts nothing.

Usage: .venv/bin/python benchmarks/bench_fmu_layers.py [--calls N] [--repeat R] [--json]
"""
from __future__ import annotations

import argparse
import ctypes
import json
import sys
import tempfile
import time
from pathlib import Path

FMUS = ("Trajectory", "Disturbance", "IafcController", "WmrPlant")
H = 1e-3

NULL_SCRIPT = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class NullFmu(Fmi2Slave):
    """Does nothing: what pythonfmu's crossing costs alone."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._in = [0.0] * 32
        self._out = [0.0] * 32
        for i in range(32):
            self.register_variable(Real(f"u{i}", causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous,
                                        getter=lambda i=i: self._in[i], setter=lambda v: None))
        for i in range(32):
            self.register_variable(Real(f"y{i}", causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous,
                                        getter=lambda i=i: self._out[i]))

    def set_real(self, vrs, values):
        self._in = values

    def get_real(self, vrs):
        return self._out

    def do_step(self, current_time, step_size):
        return True
'''


def slaves_in_loop(warm_steps: int):
    """The four slave classes (from this checkout) stepped ``warm_steps`` in the closed loop;
    returns {name: (slave, its inputs now)}."""
    from wmr_cosim.components.closed_loop import plant_params_on_reference
    from wmr_cosim.components.disturbances import paper_disturbance_params
    from wmr_cosim.components.trajectories import TrajectoryParams
    from wmr_cosim.fmus.controller_fmu import IafcController
    from wmr_cosim.fmus.disturbance_fmu import Disturbance
    from wmr_cosim.fmus.plant_fmu import WmrPlant
    from wmr_cosim.fmus.trajectory_fmu import Trajectory

    p0 = plant_params_on_reference(TrajectoryParams().build())
    params = {"WmrPlant": {k: getattr(p0, k) for k in ("x0", "y0", "phi0")},
              "Disturbance": paper_disturbance_params().as_dict()}
    slaves = {}
    for cls in (Trajectory, Disturbance, IafcController, WmrPlant):
        s = cls(instance_name=cls.__name__)
        for k, v in params.get(cls.__name__, {}).items():
            s._values[k] = v
        s.setup_experiment(0.0)
        s.enter_initialization_mode()
        s.exit_initialization_mode()
        slaves[cls.__name__] = s
    tr, di, co, pl = (slaves[n] for n in FMUS)
    inputs = {}
    for k in range(warm_steps):
        t = k * H
        inputs["IafcController"] = list(tr._out) + list(pl._out)
        co.set_real(co._in_vrs, inputs["IafcController"])
        for s in (tr, di, co):
            s.do_step(t, H)
        inputs["WmrPlant"] = list(co._out[:2]) + list(di._out)
        pl.set_real(pl._in_vrs, inputs["WmrPlant"])
        pl.do_step(t, H)
    inputs["Trajectory"] = inputs["Disturbance"] = []
    return {n: (slaves[n], inputs[n]) for n in FMUS}, warm_steps * H


def component_call(name: str, slave):
    """The component's own work of one step, as ``step_outputs`` does it: f(t, inputs)."""
    c = slave.component
    if name in ("Trajectory", "Disturbance"):
        return lambda t, u: c(t + H)
    if name == "WmrPlant":
        def plant(t, u):
            c.step(t, H, *u)
            return c.outputs()
        return plant
    from wmr_cosim.components.plant import PlantOutputs
    from wmr_cosim.components.trajectories import Reference

    n = len(Reference._fields)
    return lambda t, u: c.step(tuple.__new__(Reference, u[:n]), tuple.__new__(PlantOutputs, u[n:]), H)


def clock(fn, calls: int, repeat: int, t0: float) -> float:
    """CPU microseconds per call of fn(t): the least of ``repeat`` loops of ``calls`` (on a
    shared machine the other loops measure the neighbours too)."""
    runs = []
    n0 = round(t0 / H)   # times (n0 + k) * H: the grid points as our master passes them
    for _ in range(repeat):
        a = time.process_time()
        for k in range(calls):
            fn((n0 + k) * H)
        runs.append(1e6 * (time.process_time() - a) / calls)
    return min(runs)


def python_side(calls: int, repeat: int) -> dict:
    """component and slave numbers per FMU."""
    table, t0 = {}, 0.0
    loop, t0 = slaves_in_loop(2000)
    for name, (s, u) in loop.items():
        comp = component_call(name, s)
        ivr, ovr = list(s._in_vrs), list(s._out_vrs)
        row = {"component": clock(lambda t: comp(t, u), calls, repeat, t0)}
        row["set_real"] = clock(lambda t: s.set_real(ivr, list(u)), calls, repeat, t0) if u else 0.0
        row["do_step"] = clock(lambda t: s.do_step(t, H), calls, repeat, t0)
        row["get_real"] = clock(lambda t: s.get_real(ovr), calls, repeat, t0)

        def all3(t):
            if u:
                s.set_real(ivr, list(u))
            s.do_step(t, H)
            s.get_real(ovr)
        row["slave"] = clock(all3, calls, repeat, t0)
        row["n_in"], row["n_out"] = len(u), len(ovr)
        table[name] = row
    return table, loop, t0


def load_fmu(path: Path, name: str):
    """An FMU2Slave set up and initialised, and its raw ctypes calls."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate()
    return s, md


def fmpy_calls(s, md, values, n_in: int | None = None, n_out: int | None = None):
    """(set, step, get) as functions of t over prebuilt ctypes arguments."""
    from fmpy.fmi2 import fmi2Real, fmi2ValueReference

    ins = [v.valueReference for v in md.modelVariables if v.causality == "input"][:n_in]
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"][:n_out]
    from wmr_cosim.master.instance import raw, raw_untyped

    # As our master calls them: through ctypes.PyDLL (the GIL kept), the transfer calls
    # without argtypes over ctypes arguments built once.
    c, cc = s.component, ctypes.c_void_p(s.component)
    do = raw(s, "fmi2DoStep", hold_gil=True)
    gr, sr = raw_untyped(s, "fmi2GetReal", hold_gil=True), raw_untyped(s, "fmi2SetReal", hold_gil=True)
    ia, iv = (fmi2ValueReference * max(1, len(ins)))(*ins), (fmi2Real * max(1, len(ins)))(*values)
    oa, ov = (fmi2ValueReference * len(outs))(*outs), (fmi2Real * len(outs))()
    ni, no = ctypes.c_size_t(len(ins)), ctypes.c_size_t(len(outs))
    return (lambda t: sr(cc, ia, ni, iv)), (lambda t: do(c, t, H, 1)), (lambda t: gr(cc, oa, no, ov))


def set_start(s, md, params: dict) -> None:
    """Parameters by name (any FMI type), then initialisation."""
    by_name = {v.name: v for v in md.modelVariables}
    for k, v in params.items():
        var = by_name[k]
        setter = {"Real": s.setReal, "Integer": s.setInteger, "Boolean": s.setBoolean,
                  "String": s.setString}[var.type]
        setter([var.valueReference], [v.encode() if var.type == "String" else v])
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()


def build_null(folder: Path) -> Path:
    from pythonfmu.builder import FmuBuilder

    script = folder / "null_src" / "NullFmu.py"
    script.parent.mkdir(parents=True)
    script.write_text(NULL_SCRIPT)
    FmuBuilder.build_FMU(script, dest=folder)
    return folder / "NullFmu.fmu"


def fmpy_side(calls: int, repeat: int, loop: dict, t0: float) -> dict:
    """fmpy and null numbers per FMU, with the inputs of the Python side's loop."""
    from wmr_cosim.fmus.build import build_all

    table = {}
    with tempfile.TemporaryDirectory(prefix="bench_fmu_layers_") as tmp:
        tmp = Path(tmp)
        paths = {p.stem: p for p in build_all(tmp / "fmus", names=list(FMUS))}
        null, null_md = load_fmu(build_null(tmp), "null")
        set_start(null, null_md, {})
        for name in FMUS:
            slave, u = loop[name]
            s, md = load_fmu(paths[name], name)
            set_start(s, md, {k: slave._values[k] for k in slave._values
                              if slave._values[k] != type(slave).params_class().as_dict().get(k)}
                      if slave.params_class is not None else {})
            sr, do, gr = fmpy_calls(s, md, u)
            sr(0.0)
            do(0.0)   # the controllers' first step ends their initial-output path
            row = {"fmi2SetReal": clock(sr, calls, repeat, t0) if u else 0.0,
                   "fmi2DoStep": clock(do, calls, repeat, t0), "fmi2GetReal": clock(gr, calls, repeat, t0)}

            def all3(t, sr=sr, do=do, gr=gr, u=u):
                if u:
                    sr(t)
                do(t)
                gr(t)
            row["fmpy"] = clock(all3, calls, repeat, t0)
            nsr, ndo, ngr = fmpy_calls(null, null_md, u or [0.0], len(u), len(slave._out_vrs))

            def null3(t, nsr=nsr, ndo=ndo, ngr=ngr, u=u):
                if u:
                    nsr(t)
                ndo(t)
                ngr(t)
            row["null"] = clock(null3, calls, repeat, t0)
            table[name] = row
            s.terminate()
            s.freeInstance()
        null.terminate()
        null.freeInstance()
    return table


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true", help="print the table as JSON too")
    args = ap.parse_args()
    py, loop, t0 = python_side(args.calls, args.repeat)
    fm = fmpy_side(args.calls, args.repeat, loop, t0)
    print(f"CPU us per call, least of {args.repeat} x {args.calls} calls (python {sys.version.split()[0]})")
    head = ("FMU", "in/out", "component", "set_real", "do_step", "get_real", "slave", "slave-comp",
            "fmi2Set", "fmi2DoStep", "fmi2Get", "fmpy", "fmpy-slave", "null")
    print(" | ".join(head))
    total = {k: 0.0 for k in ("component", "slave", "fmpy", "null")}
    for name in FMUS:
        p, f = py[name], fm[name]
        print(" | ".join([name, f"{p['n_in']}/{p['n_out']}"] + [f"{v:.2f}" for v in (
            p["component"], p["set_real"], p["do_step"], p["get_real"], p["slave"], p["slave"] - p["component"],
            f["fmi2SetReal"], f["fmi2DoStep"], f["fmi2GetReal"], f["fmpy"], f["fmpy"] - p["slave"], f["null"])]))
        for k in total:
            total[k] += (p | f)[k]
    print(" | ".join(["sum", ""] + [f"{total['component']:.2f}", "", "", "", f"{total['slave']:.2f}",
                                    f"{total['slave'] - total['component']:.2f}", "", "", "",
                                    f"{total['fmpy']:.2f}", f"{total['fmpy'] - total['slave']:.2f}",
                                    f"{total['null']:.2f}"]))
    if args.json:
        print(json.dumps({"python": py, "fmpy": fm}))


if __name__ == "__main__":
    main()
