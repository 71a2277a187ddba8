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
                          output_interval=e.step, output=names, **options)
    return on_grid(r["time"], {n: r[n] for n in names}, grid(e))


def run_fmusim(exe: Path, fmu: Path, interface: str, e: Experiment, names: list[str],
               tmp: Path) -> dict:
    out = tmp / f"{fmu.stem}_{interface}_fmusim.csv"
    cmd = [str(exe), "--interface-type", "me" if interface == "ModelExchange" else "cs",
           "--start-time", repr(e.start), "--stop-time", repr(e.stop), "--output-interval",
           repr(e.step), "--output-file", str(out)]
    if interface == "ModelExchange":
        cmd += ["--solver", "cvode"]
    for n in names:
        cmd += ["--output-variable", n]
    r = subprocess.run(cmd + [str(fmu)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"fmusim failed: {r.stderr.strip()[-500:]}"
    with out.open() as f:
        rows = list(csv.reader(f))
    head = [h.strip('"') for h in rows[0]]
    conv = lambda s: 1.0 if s == "true" else 0.0 if s == "false" else float(s)  # noqa: E731
    data = {h: np.array([conv(r[i]) for r in rows[1:]]) for i, h in enumerate(head)}
    # fmusim writes no column for an FMI 3.0 Alias (BouncingBall's h_ft): compared by the others
    return on_grid(data["time"], {n: data[n] for n in names if n in data}, grid(e))
