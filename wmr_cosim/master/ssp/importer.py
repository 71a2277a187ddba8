"""``import_ssp``: an SSP 1.0/2.0 archive (or an unpacked folder) as the engine-neutral dict.

The steps: read the SSD hierarchy (:mod:`.ssd`), the FMUs (:mod:`.fmus`), the experiment
(below), the decimation, the bindings (:mod:`.parameters`), the flow of values and signals and
the flat system (:mod:`.flatten`). What ``import-ssp`` honours and what it refuses, feature by
feature, is in ``docs/interop.md`` (section SSP import); each file's docstring has its part.

The experiment:

- **step size**: the ``step`` argument (``import-ssp --step``), else libcosim's
  ``osp:FixedStepAlgorithm@baseStepSize``, else OMSimulator's ``oms:FixedStepMaster@stepSize``
  in the root system's ``org.openmodelica`` annotation (with or without the ``oms:Annotations``
  wrapper), else ``default_step``; otherwise, or for OMSimulator's variable-step master, an
  error that names ``--step``;
- **start/stop**: ``ssd:DefaultExperiment`` ``startTime`` (default 0) and ``stopTime``;
  ``stop_time`` (``--stop-time``) wins; without either, :data:`DEFAULT_STOP_TIME` (a note says
  so). ``stop - start`` must be a whole number of steps.

An archive we exported carries our timing (``=>`` connections, sampling, algorithm, order,
solver settings) in its ``org.wmr-cosim`` annotation, which is read back (:mod:`.timing`), so
export then import gives the same system.
"""
from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

from .archive import Archive
from .common import DEFAULT_STOP_TIME, OSP_ANNOTATION_TYPE, SSD_NAME, SspError, annotations_of, float_attr, q
from .flatten import Flow, decimate, flat_system
from .fmus import read_component_fmus
from .model import ImportState, System
from .parameters import apply_bindings
from .ssd import parse_ssd, system
from .timing import read_annotation


def import_ssp(ssp_path: str | os.PathLike, out_dir: str | os.PathLike, *,
               step: float | None = None, stop_time: float | None = None,
               parameter_set: str | None = None, default_step: float | None = None,
               notes: list | None = None) -> dict:
    """Read an SSP 1.0/2.0 archive (or a folder holding SystemStructure.ssd) into the neutral
    dict; what is honoured and what refused is in ``docs/interop.md`` (SSP import).

    The FMUs are extracted to ``out_dir`` under their archive paths and the returned
    ``"fmu"`` paths point there (so ``import_ssp(export_ssp(x))`` equals ``x`` except for
    those paths, whose files are byte-identical).

    Parameters
    ----------
    ssp_path : path-like
        ``.ssp`` zip or a folder with ``SystemStructure.ssd``.
    out_dir : path-like
        Where to extract the resources (created if missing).
    step : float, optional
        The base step [s], whatever the archive says (``import-ssp --step``).
    stop_time : float, optional
        The stop time [s], whatever the archive says (``import-ssp --stop-time``).
    parameter_set : str, optional
        Apply only the parameter sets of this name (default: every binding, as SSP says).
    default_step : float, optional
        The step when the archive gives none (neither libcosim's nor OMSimulator's annotation).
    notes : list, optional
        Receives one line per thing worth knowing that is not an error (the default stop
        time used, start values superseded by connections, values that reach no FMU).

    Raises
    ------
    SspError
        On anything the import cannot honour, with one line naming the archive, the element
        and the SSP feature.
    """
    ssp_path = Path(ssp_path)
    out_dir = Path(out_dir)
    notes = [] if notes is None else notes
    archive = Archive(ssp_path, out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        return _import(ImportState(ssp_path, archive, parameter_set, notes), out_dir, step,
                       stop_time, default_step)
    finally:
        archive.close()


def _import(state: ImportState, out_dir: Path, step_arg, stop_arg, default_step) -> dict:
    err = state.err(SSD_NAME)
    root = parse_ssd(state, state.archive.read(SSD_NAME, err), SSD_NAME, SSD_NAME)
    state.ssds_open.append(SSD_NAME)
    sysel = root.find(q("ssd", "System"))
    if sysel is None:
        raise state.refuse(SSD_NAME, "no ssd:System")
    top = system(state, sysel, (), SSD_NAME, "")
    if not state.components:
        raise state.refuse(top.where, "no FMU component anywhere in the system (only systems, "
                                      "connectors or parameters): nothing to simulate")
    read_component_fmus(state)
    start, stop, step = _experiment(state, root, top, step_arg, stop_arg, default_step)
    decimate(state, top, top, step)
    apply_bindings(state, top)
    spec = flat_system(state, Flow(state), out_dir, start, stop, step)
    read_annotation(state, sysel, spec)   # our own timing, when we wrote the archive
    return spec


def _experiment(state: ImportState, root: ET.Element, top: System, step_arg, stop_arg,
                default_step) -> tuple[float, float, float]:
    """(start, stop, step) of the import (module docstring)."""
    path = state.path
    start, stop, osp_step = 0.0, None, None
    exp = root.find(q("ssd", "DefaultExperiment"))
    if exp is not None:
        xerr = state.err("ssd:DefaultExperiment")
        start = float_attr(exp, "startTime", 0.0, xerr)
        stop = float_attr(exp, "stopTime", None, xerr)
        for ann in annotations_of(exp):
            if ann.get("type") == OSP_ANNOTATION_TYPE:
                fs = ann.find(f"{q('osp', 'Algorithm')}/{q('osp', 'FixedStepAlgorithm')}")
                if fs is not None:
                    osp_step = float_attr(fs, "baseStepSize", None,
                                          state.err("ssd:DefaultExperiment osp:FixedStepAlgorithm"))
    step = _step(path, top, step_arg, osp_step, default_step)
    if stop_arg is not None:
        stop = float(stop_arg)
    elif stop is None:
        stop = start + DEFAULT_STOP_TIME
        state.notes.append(f"{path}: ssd:DefaultExperiment gives no stopTime; stop = {stop:g} s "
                           f"(start + {DEFAULT_STOP_TIME:g} s; --stop-time T to change it)")
    if not stop > start:
        raise SspError(f"{path}: stop time {stop:g} s is not after the start time {start:g} s")
    n = round((stop - start) / step)
    if n < 1 or abs((stop - start) - n * step) > 1e-9 * step:
        raise SspError(f"{path}: stop - start = {stop - start:g} s is not a whole number of steps "
                       f"of {step:g} s; pass --stop-time T or --step H")
    return start, stop, step


def _step(path: Path, top: System, step_arg, osp_step, default_step) -> float:
    """The base step: the argument, libcosim's, OMSimulator's, the default (module docstring)."""
    if step_arg is not None:
        step = float(step_arg)
    elif osp_step is not None:
        step = osp_step
    elif top.oms_step is not None:
        step = top.oms_step
    elif top.oms_variable and default_step is None:
        raise SspError(f"{path}: {top.where}: OMSimulator's variable-step master "
                       "(oms:VariableStepMaster) cannot be honoured by a fixed-step master; pass "
                       "--step H (import_ssp(step=H)) to run it with a fixed step")
    elif default_step is not None:
        step = float(default_step)
    else:
        raise SspError(f"{path}: no step size in the archive (neither libcosim's "
                       "osp:FixedStepAlgorithm@baseStepSize nor OMSimulator's "
                       "oms:FixedStepMaster@stepSize); pass --step H (import_ssp(step=H))")
    if not (math.isfinite(step) and step > 0):
        raise SspError(f"{path}: step {step!r} s must be a positive number")
    return step
