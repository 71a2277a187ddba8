"""Fuzzy estimation of the AFC inertia IN (section 4.2 of the paper): the IAFC's intelligent part.

A Mamdani system with one input, sin(phi_error) on [-1, 1] with the sets NB NS ZE PS PB, and two
outputs IN_R and IN_L on [IN_min, IN_max] (paper: 0.12-0.36 kg m^2) with the sets VS S M L VL.
Rule k maps the k-th input set to the k-th IN_R set and the (6-k)-th IN_L set. The paper's
Fig. 4 (the membership functions) is missing from the text, so the sets are evenly spaced
triangles with shoulders at the ends (model-notes §4); min implication, max aggregation,
centroid defuzzification.

:func:`reference_system` defines the system with scikit-fuzzy's control API: that is the
reference definition. ``ControlSystemSimulation.compute()`` costs milliseconds per call, too
slow for a 1 kHz controller, so :class:`FuzzyInertia` evaluates the same rule base on a fast
path: the same min-max-centroid algorithm as scikit-fuzzy (same universes, same cut points,
same piecewise-linear centroid), vectorised with numpy and tabulated once at ``table_nodes``
inputs; a call is then a clip and a linear interpolation in plain Python (about 1 us). The fast
path needs numpy only (:func:`trimf` is scikit-fuzzy's arithmetic, bit for bit), so the FMUs do
too; an FMU ships the table of its default parameters (``save_table``, ``TABLE_DIRS``), so it
starts without computing it.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .parameters import Params, param

INPUT_TERMS = ("NB", "NS", "ZE", "PS", "PB")
OUTPUT_TERMS = ("VS", "S", "M", "L", "VL")


@dataclass(frozen=True)
class FuzzyInertiaParams(Params):
    """Parameters of the fuzzy IN estimator."""

    IN_min: float = param(0.12, "kg.m2", "lower end of the IN output band (paper: 0.12)", gt=0.0)
    IN_max: float = param(0.36, "kg.m2", "upper end of the IN output band (paper: 0.36)", gt=0.0)
    input_scale: float = param(1.0, "1", "gain on sin(phi_error) before the fuzzy input (clipped to [-1, 1])", gt=0.0)
    input_points: int = param(201, "", "points of the discretised input universe [-1, 1]", ge=5)
    output_points: int = param(241, "", "points of the discretised output universe", ge=5)
    table_nodes: int = param(4001, "", "inputs tabulated for the fast path (linear interpolation between)", ge=3)

    def _validate(self) -> None:
        if not self.IN_max > self.IN_min:
            raise ValueError(f"FuzzyInertiaParams.IN_max: must exceed IN_min = {self.IN_min}, got {self.IN_max}")
        # Set vertices must fall on universe points, as in scikit-fuzzy's discretisation.
        if (self.input_points - 1) % 4:
            raise ValueError(f"FuzzyInertiaParams.input_points: must be 4 k + 1, got {self.input_points}")
        if (self.output_points - 1) % 4:
            raise ValueError(f"FuzzyInertiaParams.output_points: must be 4 k + 1, got {self.output_points}")


def _universes(p: FuzzyInertiaParams):
    x = np.linspace(-1.0, 1.0, p.input_points)
    y = np.linspace(p.IN_min, p.IN_max, p.output_points)
    return x, y


def trimf(x: np.ndarray, abc) -> np.ndarray:
    """Triangular membership function: the arithmetic of ``skfuzzy.trimf``, bit for bit (tested),
    so the fast path and the FMUs need numpy only; scikit-fuzzy stays the reference."""
    a, b, c = (float(v) for v in abc)
    if not a <= b <= c:
        raise ValueError(f"trimf needs a <= b <= c, got {a}, {b}, {c}")
    y = np.zeros(len(x))
    if a != b:
        idx = np.nonzero(np.logical_and(a < x, x < b))[0]
        y[idx] = (x[idx] - a) / float(b - a)
    if b != c:
        idx = np.nonzero(np.logical_and(b < x, x < c))[0]
        y[idx] = (c - x[idx]) / float(c - b)
    y[np.nonzero(x == b)] = 1
    return y


def _even_triangles(u: np.ndarray, mf=trimf) -> list[np.ndarray]:
    """Five evenly spaced triangles over universe u, shoulders (half triangles) at the ends."""
    lo, hi = float(u[0]), float(u[-1])
    c = np.linspace(lo, hi, 5)
    w = c[1] - c[0]
    return [mf(u, [max(lo, ck - w), ck, min(hi, ck + w)]) for ck in c]


def reference_system(p: FuzzyInertiaParams | None = None):
    """The rule base as a scikit-fuzzy ControlSystem (the reference definition)."""
    import skfuzzy
    from skfuzzy import control as ctrl

    p = p or FuzzyInertiaParams()
    x, y = _universes(p)
    e = ctrl.Antecedent(x, "sin_phi_error")
    in_r = ctrl.Consequent(y, "IN_R", defuzzify_method="centroid")
    in_l = ctrl.Consequent(y, "IN_L", defuzzify_method="centroid")
    for name, mf in zip(INPUT_TERMS, _even_triangles(x, skfuzzy.trimf)):
        e[name] = mf
    for var in (in_r, in_l):
        for name, mf in zip(OUTPUT_TERMS, _even_triangles(y, skfuzzy.trimf)):
            var[name] = mf
    rules = [ctrl.Rule(e[INPUT_TERMS[k]], (in_r[OUTPUT_TERMS[k]], in_l[OUTPUT_TERMS[4 - k]])) for k in range(5)]
    return ctrl.ControlSystem(rules)


def reference_simulation(p: FuzzyInertiaParams | None = None):
    from skfuzzy import control as ctrl

    return ctrl.ControlSystemSimulation(reference_system(p), clip_to_bounds=True)


def _centroid_rows(x: np.ndarray, mf: np.ndarray) -> np.ndarray:
    """Row-wise exact centroid of piecewise-linear membership functions.

    The formula of skfuzzy.defuzzify.centroid (trapezoid areas and their moments), vectorised:
    ``x`` and ``mf`` have shape (n, m), each row sorted in x.
    """
    x1, x2, y1, y2 = x[:, :-1], x[:, 1:], mf[:, :-1], mf[:, 1:]
    dx = x2 - x1
    s = y1 + y2
    area = 0.5 * dx * s
    safe = np.where(s > 0, s, 1.0)
    moment = np.where(s > 0, 2.0 / 3.0 * dx * (y2 + 0.5 * y1) / safe + x1, 0.0)
    tot = area.sum(axis=1)
    return (moment * area).sum(axis=1) / np.maximum(tot, np.finfo(float).eps)


def _mamdani_rows(u_out: np.ndarray, vertices: np.ndarray, out_mfs, firing: np.ndarray) -> np.ndarray:
    """Min implication, max aggregation and centroid for n firing vectors (n, 5) at once.

    As scikit-fuzzy does, the output universe is refined with the points where each output set
    crosses its firing level, so the aggregate is piecewise linear between the refined points.
    """
    lo, c, hi = vertices[:, 0], vertices[:, 1], vertices[:, 2]
    # Where a triangle (lo, c, hi) equals level a: lo + a (c - lo) and hi - a (hi - c).
    cuts = np.concatenate([lo + firing * (c - lo), hi - firing * (hi - c)], axis=1)
    grid = np.concatenate([np.broadcast_to(u_out, (len(firing), len(u_out))), cuts], axis=1)
    grid.sort(axis=1)
    agg = np.zeros_like(grid)
    flat = grid.ravel()
    for k, mf in enumerate(out_mfs):
        np.maximum(agg, np.minimum(firing[:, k:k + 1], np.interp(flat, u_out, mf).reshape(grid.shape)), out=agg)
    return _centroid_rows(grid, agg)


def _vertices(u: np.ndarray) -> np.ndarray:
    lo, hi = float(u[0]), float(u[-1])
    c = np.linspace(lo, hi, 5)
    w = c[1] - c[0]
    return np.stack([np.maximum(lo, c - w), c, np.minimum(hi, c + w)], axis=1)


def evaluate_exact(p: FuzzyInertiaParams, inputs) -> np.ndarray:
    """(IN_R, IN_L) for each input in [-1, 1] by the full min-max-centroid algorithm, shape (n, 2)."""
    x, y = _universes(p)
    in_mfs = _even_triangles(x)
    out_mfs = _even_triangles(y)
    vals = np.clip(np.asarray(inputs, dtype=float).ravel(), -1.0, 1.0)
    firing = np.stack([np.interp(vals, x, mf) for mf in in_mfs], axis=1)
    verts = _vertices(y)
    return np.stack([_mamdani_rows(y, verts, out_mfs, firing),
                     _mamdani_rows(y, verts, out_mfs, firing[:, ::-1])], axis=1)


#: Folders searched for precomputed tables (``save_table``) before computing one. An FMU
#: ships the table of its default parameters and adds its folder here: computing it costs
#: about 0.15 s plus 0.2-0.4 s to import scikit-fuzzy, most of an FMU's start-up otherwise.
TABLE_DIRS: list[Path] = []
TABLE_FORMAT = "wmr-fuzzy-table-1"
#: The parameters a table depends on (not input_scale, which scales the input before the look-up).
TABLE_FIELDS = ("IN_min", "IN_max", "input_points", "output_points", "table_nodes")


def table_key(p: FuzzyInertiaParams) -> str:
    """The name of p's table: a digest of the fields the table depends on (not input_scale,
    which scales the input before the look-up) and of the table format."""
    fields = {k: getattr(p, k) for k in TABLE_FIELDS}
    text = json.dumps({"format": TABLE_FORMAT, **fields}, sort_keys=True)
    return "fuzzy_table_" + hashlib.sha256(text.encode()).hexdigest()[:20]


def save_table(p: FuzzyInertiaParams, directory: Path) -> Path:
    """Compute p's table and write it to ``directory`` as .npy (float64, exact); returns the path."""
    path = Path(directory) / f"{table_key(p)}.npy"
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, evaluate_exact(p, np.linspace(-1.0, 1.0, p.table_nodes)).T)
    return path


def _load_table(p: FuzzyInertiaParams):
    name = f"{table_key(p)}.npy"
    for d in TABLE_DIRS:
        path = Path(d) / name
        if not path.is_file():
            continue
        try:
            table = np.load(path, allow_pickle=False)
        except (OSError, ValueError):
            continue  # unreadable: compute instead
        if table.shape == (2, p.table_nodes) and table.dtype == np.float64 and np.isfinite(table).all():
            return table
    return None


@functools.lru_cache(maxsize=16)
def _cached_table(key: tuple) -> tuple[tuple[float, ...], tuple[float, ...]]:
    p = FuzzyInertiaParams(**dict(key))
    table = _load_table(p)
    if table is None:
        table = evaluate_exact(p, np.linspace(-1.0, 1.0, p.table_nodes)).T
    return tuple(table[0].tolist()), tuple(table[1].tolist())


def _table(p: FuzzyInertiaParams) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(IN_R, IN_L) at the table nodes: a shipped table (TABLE_DIRS) or computed, then cached,
    as every controller instance (and an FMU, once with defaults and once with its
    parameters) needs the same table."""
    return _cached_table(tuple((k, getattr(p, k)) for k in TABLE_FIELDS))


class FuzzyInertia:
    """Fast fuzzy IN estimator: ``estimate(e_phi) -> (IN_r, IN_l)`` in kg m^2.

    The input is clip(input_scale * sin(e_phi), -1, 1) with e_phi = phi_r - phi.
    """

    def __init__(self, params: FuzzyInertiaParams | None = None):
        self.params = p = params or FuzzyInertiaParams()
        self._n = p.table_nodes - 1
        self._r, self._l = _table(p)

    def from_input(self, s: float) -> tuple[float, float]:
        """(IN_r, IN_l) for a fuzzy input s (clipped to [-1, 1])."""
        if s != s:  # NaN
            raise ValueError("fuzzy input sin(phi_error) is NaN")
        s = -1.0 if s < -1.0 else (1.0 if s > 1.0 else s)
        pos = (s + 1.0) * 0.5 * self._n
        i = int(pos)
        if i >= self._n:
            return self._r[-1], self._l[-1]
        f = pos - i
        r, l = self._r, self._l
        return r[i] + f * (r[i + 1] - r[i]), l[i] + f * (l[i + 1] - l[i])

    def estimate(self, e_phi: float) -> tuple[float, float]:
        return self.from_input(self.params.input_scale * math.sin(e_phi))
