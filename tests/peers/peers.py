"""Run one Reference FMU through our master, fmpy.simulate_fmu and fmusim, on its DefaultExperiment,
and give every recorded output on the output grid (the helpers of tests/peers)."""
from __future__ import annotations

import csv
import subprocess
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Output interval for models whose DefaultExperiment gives no stepSize: (stop - start) / this.
DEFAULT_POINTS = 100


@dataclass(frozen=True)
class Experiment:
    start: float
    stop: float
    step: float


def experiment(fmu: Path) -> Experiment:
    import fmpy

    de = fmpy.read_model_description(str(fmu)).defaultExperiment
    start = float(de.startTime or 0.0)
    stop = float(de.stopTime)
    step = float(de.stepSize) if de.stepSize else (stop - start) / DEFAULT_POINTS
    return Experiment(start, stop, step)


def grid(e: Experiment) -> np.ndarray:
    n = round((e.stop - e.start) / e.step)
    return e.start + np.arange(n + 1) * e.step


def on_grid(times: np.ndarray, columns: dict[str, np.ndarray], points: np.ndarray) -> dict:
    """Per column, the value of the last row at each grid time (after the events there), up to
    the last row (a model that ends the run early has fewer points); ``"time"``: the points."""
    idx = []
    times = np.asarray(times, dtype=float)
    for g in points[points <= times[-1] + 1e-9 * max(1.0, abs(times[-1]))]:
        hits = np.nonzero(np.abs(times - g) <= 1e-9 * max(1.0, abs(g)))[0]
        if len(hits) == 0:
            raise AssertionError(f"no result row at t = {g}")
        idx.append(hits[-1])
    out = {k: np.asarray(v, dtype=float)[idx] for k, v in columns.items()}
    out["time"] = points[:len(idx)]
    return out


def _column(data, name: str):
    """``data[name]``, or for an array element ``y[2]`` (flattened by our master) the column of
    the array ``y`` (fmpy: one column of shape (rows, n); fmusim: its values in one cell)."""
    keys = data.dtype.names if hasattr(data, "dtype") else data.keys()
    if name in keys:
        return data[name]
    base, _, index = name.partition("[")
    if not index or base not in keys:
        return None
    return np.asarray(data[base])[:, int(index.rstrip("]")) - 1]


def run_master(fmu: Path, interface: str, e: Experiment, tmp: Path, solver: str = "") -> dict:
    from wmr_cosim.master import SystemWarning, load_system

    text = (f'[system]\nname = "peer"\nstart = {e.start!r}\nstop = {e.stop!r}\nstep = {e.step!r}\n'
            f'[instances.m]\nfmu = "{fmu}"\ninterface = "{interface}"\n{solver}')
    path = tmp / f"{fmu.stem}_{interface}.toml"
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SystemWarning)   # unconnected inputs: their start values
        system = load_system(path)
    rows = system.run(out=False)
    cols = {n.split(".", 1)[1]: rows[n] for n in rows.dtype.names if n != "time"}
    return on_grid(rows["time"], cols, grid(e))


def run_fmpy(fmu: Path, interface: str, e: Experiment, names: list[str], **options) -> dict:
    import fmpy

    r = fmpy.simulate_fmu(str(fmu), fmi_type=interface, start_time=e.start, stop_time=e.stop,
                          output_interval=e.step,
                          output=list(dict.fromkeys(n.partition("[")[0] for n in names)), **options)
    return on_grid(r["time"], {n: _column(r, n) for n in names}, grid(e))


def run_fmusim(exe: Path, fmu: Path, interface: str, e: Experiment, names: list[str],
               tmp: Path) -> dict:
    out = tmp / f"{fmu.stem}_{interface}_fmusim.csv"
    cmd = [str(exe), "--interface-type", "me" if interface == "ModelExchange" else "cs",
           "--start-time", repr(e.start), "--stop-time", repr(e.stop), "--output-interval",
           repr(e.step), "--output-file", str(out)]
    if interface == "ModelExchange":
        cmd += ["--solver", "cvode"]
    for n in dict.fromkeys(n.partition("[")[0] for n in names):
        cmd += ["--output-variable", n]
    r = subprocess.run(cmd + [str(fmu)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"fmusim failed: {r.stderr.strip()[-500:]}"
    with out.open() as f:
        rows = list(csv.reader(f))
    head = [h.strip('"') for h in rows[0]]
    def conv(cell: str):
        values = [1.0 if v == "true" else 0.0 if v == "false" else float(v) for v in cell.split()]
        return values[0] if len(values) == 1 else values   # an array: its values in one cell

    data = {h: np.array([conv(r[i]) for r in rows[1:]]) for i, h in enumerate(head)}
    columns = {n: _column(data, n) for n in names}
    # fmusim writes no column for an FMI 3.0 Alias (BouncingBall's h_ft): compared by the others
    return on_grid(data["time"], {n: c for n, c in columns.items() if c is not None}, grid(e))
