"""What the quick report says and draws, against the runs and against recomputed values.

The tables of report.md (Table 1, the ablation, IN against latency, beyond the paper) are parsed
and checked cell by cell: Table 1 against table1.csv, the in-process studies against runs set
up here from the components directly (their own case definitions, not the report's lists), so a
row or column put in the wrong place, a case with the wrong parameters or a mislabelled header
fails. The figures are checked by what they plot (recorded as each figure is saved,
tests/paper/conftest.py): every curve against the run CSVs, the latency map and the bars
against the tables.
"""
from __future__ import annotations

import csv
import math
import re

import numpy as np
import pytest

from wmr_cosim.master.results import read_results

from .conftest import SAVED

pytestmark = pytest.mark.slow

QUICK_STOP = 8.0   # s, `paper --quick`
#: Prefix factor of an axis unit: the figures scale errors to mm / µm / mrad ...
FACTOR = {"m": 1.0, "mm": 1e3, "µm": 1e6, "rad": 1.0, "mrad": 1e3, "µrad": 1e6, "N·m": 1.0, "mN·m": 1e3}
COND_TITLE = {"without": "without disturbance", "with": "with disturbance"}
SYSTEM = {"IAFC": "iafc", "AFC": "afc", "F&L": "fl"}


@pytest.fixture(scope="module")
def report(quick_report):
    return quick_report[0]


@pytest.fixture(scope="module")
def md(report):
    return (report / "report.md").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def runs(report):
    return {(c, cond): read_results(report / "runs" / f"{SYSTEM[c]}_circle_{cond}.csv")
            for c in SYSTEM for cond in COND_TITLE}


def table_after(md: str, heading: str) -> tuple[list[str], list[list[str]]]:
    """Header cells and body rows of the first Markdown table after the ``## heading`` line."""
    section = md.split(f"\n## {heading}", 1)[1]
    lines = [ln for ln in section.splitlines() if ln.startswith("|")]
    first = section.splitlines().index(lines[0])
    block = []
    for ln in section.splitlines()[first:]:
        if not ln.startswith("|"):
            break
        block.append([c.strip() for c in ln.strip("|").split("|")])
    return block[0], block[2:]


def cell(text: str) -> float:
    return math.inf if text == "diverged" else float(text)


def unit_factor(label: str) -> float:
    return FACTOR[re.search(r"\[([^\]]+)\]$", label).group(1)]


def panel(fig: str, title_start: str) -> dict:
    (found,) = [p for key, ps in SAVED[fig]["data"].items() if key.startswith(title_start) for p in ps]
    return found


def line(p: dict, label: str):
    """The one curve of panel ``p`` with this legend label; unlabelled curves of a controller
    (the x-y paths) are found by the controller's colour."""
    from wmr_cosim.figures.style import CONTROLLERS

    found = [(x, y) for lab, x, y, _ in p["lines"] if lab == label]
    if not found and label in CONTROLLERS:
        found = [(x, y) for lab, x, y, color in p["lines"]
                 if lab.startswith("_") and color == CONTROLLERS[label]["color"]]
    (one,) = found
    return one


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def error(r, kind: str):
    if kind == "phi":
        return wrap(r["trajectory.phi_r"] - r["plant.phi"])
    return r[f"trajectory.{kind}_r"] - r[f"plant.{kind}"]


# -- tables ---------------------------------------------------------------------------------------

def test_table1_in_the_report_is_table1_csv(report, md):
    header, rows = table_after(md, "Table 1")
    assert header[:6] == ["controller", "disturbance", "x [%]", "y [%]", "φ [%]", "average [%]"]
    with (report / "table1.csv").open() as f:
        want = {(r["controller"], r["condition"]): r for r in csv.DictReader(f)}
    assert [(r[0], r[1]) for r in rows] == list(want)
    for r in rows:
        w = want[(r[0], r[1])]
        for text, col in zip(r[2:6], ("x_pct", "y_pct", "phi_pct", "avg_pct")):
            assert float(text) == pytest.approx(float(w[col]), abs=5e-4 + 1e-9), (r[:2], col)   # 3 decimals


def _avg(ctrl, plant_changes=None, traj=None, disturbance=True):
    """Average % of one in-process run, set up here from the components; inf if it diverges."""
    from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate, table1_metrics
    from wmr_cosim.components.disturbances import Constant, Harmonic
    from wmr_cosim.components.plant import WmrParams, WmrPlant
    from wmr_cosim.components.trajectories import TrajectoryParams

    traj = traj or TrajectoryParams().build()
    # the paper's condition: 6 N m on both wheels plus 3 sin(pi t) + 3 N m, the left wheel in antiphase
    dist = Constant(6.0, 6.0, 0.0) + Harmonic(3.0, 0.5, 0.0, math.pi, 3.0, 0.0) if disturbance else None
    plant = WmrPlant(plant_params_on_reference(traj, WmrParams(**(plant_changes or {}))))
    try:
        res = simulate(traj, ctrl, plant, dist, h=1e-3, stop_time=QUICK_STOP)
    except (ValueError, OverflowError):
        return math.inf
    return table1_metrics(res)["avg_pct"] if np.all(np.isfinite(res.x)) else math.inf


def _same(text: str, value: float) -> bool:
    return (text == "diverged") if not math.isfinite(value) else float(text) == pytest.approx(value, abs=5e-4 + 1e-9)


def test_ablation_table_rows_are_their_cases(md):
    from wmr_cosim.components.controllers import AfcController, AfcParams, IafcController, IafcParams

    header, rows = table_after(md, "Ablation")
    assert header == ["condition", "IAFC [%]", "AFC, fixed IN [%]"]
    by = {r[0]: r[1:] for r in rows}
    assert len(by) == len(rows) == 9
    cases = {
        "ideal sensors (the paper's assumption)": (IafcParams(), AfcParams(), {}),
        "IN scaled ×2 (IAFC band 0.24–0.72, AFC 0.48 kg·m²)":
            (IafcParams(IN_min=0.24, IN_max=0.72), AfcParams(IN_fixed=0.48), {}),
        "τ<sub>d</sub><sup>&#42;</sup> filter 100 ms": (IafcParams(afc_filter_tc=0.1), AfcParams(afc_filter_tc=0.1), {}),
        "accel. reading 2 steps (2 ms) late": (IafcParams(), AfcParams(), {"accel_delay_steps": 2}),
    }
    for label, (ip, ap, plant) in cases.items():
        iafc, afc = _avg(IafcController(ip), plant), _avg(AfcController(ap), plant)
        assert _same(by[label][0], iafc) and _same(by[label][1], afc), (label, by[label], iafc, afc)


def test_latency_table_cells_are_their_runs(md):
    from wmr_cosim.components.controllers import AfcController, AfcParams, IafcController

    header, rows = table_after(md, "Where IN matters")
    assert header == ["reading late by [ms]", "IAFC [%]"] + [f"AFC, IN = {v} kg·m² [%]" for v in ("0.06", "0.12", "0.18", "0.24")]
    by = {int(r[0]): r[1:] for r in rows}
    assert sorted(by) == [0, 1, 2, 3, 5]
    for delay, col, ctrl in ((0, 0, IafcController()), (2, 0, IafcController()), (2, 1, AfcController(AfcParams(IN_fixed=0.06))),
                             (3, 3, AfcController(AfcParams(IN_fixed=0.18))), (5, 2, AfcController(AfcParams(IN_fixed=0.12)))):
        v = _avg(ctrl, {"accel_delay_steps": delay})
        assert _same(by[delay][col], v), (delay, header[col + 1], by[delay][col], v)
    # what the section says: a smaller fixed IN survives a longer latency
    assert by[5][1] != "diverged" and by[5][4] == "diverged" and by[0][4] != "diverged"


def test_beyond_the_paper_cells_are_their_runs(md):
    from wmr_cosim.components.controllers import CONTROLLERS
    from wmr_cosim.components.trajectories import TrajectoryParams

    header, rows = table_after(md, "Beyond the paper")
    assert header == ["condition"] + [f"{n} [%]" for n in CONTROLLERS]
    by = {r[0]: r[1:] for r in rows}
    checks = [("no disturbance", {}, None, False), ("+ friction 0.05 N·m·s/rad, 0.5 N·m",
               {"friction_viscous": 0.05, "friction_coulomb": 0.5}, None, True),
              ("figure-eight + paper disturbance", {}, TrajectoryParams(shape="figure8").build(), True)]
    for label, plant, traj, dist in checks:
        for i, (name, cls) in enumerate(CONTROLLERS.items()):
            v = _avg(cls(), plant, traj, dist)
            assert _same(by[label][i], v), (label, name, by[label][i], v)


# -- figures ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("cond", list(COND_TITLE))
def test_fig5_draws_each_runs_path_and_distance(report, runs, cond):
    p = panel("fig5_trajectory.png", f"({'ab'[cond == 'with']}) x-y path")
    for c in SYSTEM:
        x, y = line(p, c)
        np.testing.assert_array_equal(x, runs[(c, cond)]["plant.x"])
        np.testing.assert_array_equal(y, runs[(c, cond)]["plant.y"])
    x, y = line(p, "reference")
    np.testing.assert_array_equal(x, runs[("IAFC", cond)]["trajectory.x_r"])
    p = panel("fig5_trajectory.png", f"({'cd'[cond == 'with']}) position error |e|")
    f = unit_factor(p["ylabel"])
    for c in SYSTEM:
        r = runs[(c, cond)]
        t, d = line(p, c)
        np.testing.assert_array_equal(t, r["time"][1:])
        np.testing.assert_allclose(d, np.hypot(error(r, "x"), error(r, "y"))[1:] * f, rtol=1e-12, atol=0)


@pytest.mark.parametrize("fig, kind", [("fig6_x_error.png", "x"), ("fig7_y_error.png", "y"),
                                       ("fig8_heading_error.png", "phi")])
def test_error_figures_draw_reference_minus_actual_and_the_difference(runs, fig, kind):
    for j, cond in enumerate(COND_TITLE):
        top = panel(fig, f"({'ad'[j]}) {COND_TITLE[cond]}: all controllers")
        f = unit_factor(top["ylabel"])
        for c in SYSTEM:
            t, e = line(top, c)
            np.testing.assert_array_equal(t, runs[(c, cond)]["time"])
            np.testing.assert_allclose(e, error(runs[(c, cond)], kind) * f, rtol=1e-12, atol=1e-15)
        diff = panel(fig, f"({'cf'[j]}) IAFC − AFC")
        want = error(runs[("IAFC", cond)], kind) - error(runs[("AFC", cond)], kind)
        _, d = line(diff, "IAFC − AFC")
        np.testing.assert_allclose(d, want * unit_factor(diff["ylabel"]), rtol=1e-12, atol=1e-15)
        # the title states the largest difference the panel shows
        shown = float(re.search(r"difference\| ([-0-9.e+]+)", [k for k in SAVED[fig]["data"] if k.startswith(f"({'cf'[j]})")][0]).group(1))
        assert shown == pytest.approx(np.max(np.abs(want)) * unit_factor(diff["ylabel"]), rel=5e-3)


def test_fig9_draws_iafcs_fuzzy_in_and_afcs_fixed_in(runs):
    for j, cond in enumerate(COND_TITLE):
        p = panel("fig9_inertia.png", f"({'ad'[j]}) {COND_TITLE[cond]}: IN in its band")
        for side in ("r", "l"):
            label = next(lab for lab, _, _, _ in p["lines"] if lab.startswith(f"IAFC: $IN_{side}$"))
            t, v = line(p, label)
            np.testing.assert_array_equal(t, runs[("IAFC", cond)]["time"][1:])
            np.testing.assert_array_equal(v, runs[("IAFC", cond)][f"controller.IN_{side}"][1:])
        _, v = line(p, r"AFC: $IN_r = IN_l$ (fixed)")
        assert np.all(v == 0.24)


def test_fig10_draws_torques_disturbance_and_estimate(runs):
    for j, cond in enumerate(COND_TITLE):
        for k, (side, name) in enumerate((("r", "right"), ("l", "left"))):
            p = panel("fig10_torques.png", f"({'abcdefgh'[4 * j + k]}) {COND_TITLE[cond]}: {name} wheel")
            i, a = runs[("IAFC", cond)], runs[("AFC", cond)]
            np.testing.assert_array_equal(line(p, r"IAFC: motor torque $\tau$")[1], i[f"controller.tau_{side}"][1:])
            np.testing.assert_array_equal(line(p, r"AFC: motor torque $\tau$")[1], a[f"controller.tau_{side}"][1:])
            np.testing.assert_array_equal(line(p, r"disturbance torque $\tau_d$")[1], i[f"disturbance.tau_d_{side}"][1:])
            np.testing.assert_array_equal(line(p, r"IAFC's estimate $\tau_d^*$")[1], i[f"controller.tau_dstar_{side}"][1:])
    # With the disturbance the drawn motor torque cancels the drawn disturbance: on the steady
    # circle only the small Coriolis torque (about 6 mN m) is left.
    p = panel("fig10_torques.png", "(e) with disturbance: right wheel")
    t, tau = line(p, r"IAFC: motor torque $\tau$")
    _, td = line(p, r"disturbance torque $\tau_d$")
    assert np.ptp(td[t > 2.0]) > 5.0 and abs(np.mean((tau - td)[t > 2.0])) < 0.02


def test_fig11_map_is_the_latency_table(md):
    _, rows = table_after(md, "Where IN matters")
    (p,) = [p for ps in SAVED["fig11_in_latency.png"]["data"].values() for p in ps if p["images"]]
    grid = p["images"][0]
    # rows of the map: AFC 0.06 ... 0.24, then IAFC; columns: the latencies
    want = np.array([[cell(r[c]) for r in rows] for c in (2, 3, 4, 5, 1)])
    assert grid.shape == want.shape
    np.testing.assert_array_equal(np.isnan(grid), ~np.isfinite(want))
    ok = np.isfinite(want)
    np.testing.assert_allclose(grid[ok], want[ok], rtol=0, atol=5e-4 + 1e-9)


def test_beyond_figure_bars_are_the_table(md):
    header, rows = table_after(md, "Beyond the paper")
    (p,) = [p for ps in SAVED["beyond_paper.png"]["data"].values() for p in ps if p["bars"]]
    bars = dict(p["bars"])
    for i, name in enumerate(h[:-4] for h in header[1:]):
        values = [cell(r[i + 1]) for r in rows]
        finite = [v for v in values if math.isfinite(v)]
        assert len(bars[name]) == len(rows)
        np.testing.assert_allclose([b for b, v in zip(bars[name], values) if math.isfinite(v)], finite,
                                   rtol=0, atol=5e-4 + 1e-9)
