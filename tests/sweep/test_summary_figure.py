"""The sweep's summary figure: a heat map per controller over two swept parameters, the
metric and the parameters with their units (from the table's columns and the FMUs' model
descriptions), log axes where values span decades, PNG at 200 dpi with a PDF beside it.

The figure is drawn from made-up rows of the study's runs (nothing is simulated)."""
from __future__ import annotations

import pytest

from wmr_cosim.sweep import load_study, summary_figure

GRID = """
    [study]
    output = "{out}/grid.csv"

    [systems]
    IAFC = "{systems}/iafc_circle.toml"
    AFC = "{systems}/afc_circle.toml"
    "F&L" = "{systems}/fl_circle.toml"

    [parameters.constant]
    set = ["disturbance.constant_r", "disturbance.constant_l"]
    linspace = [0.0, 12.0, 7]

    [parameters.frequency]
    set = "disturbance.harmonic_frequency"
    values = [0.1, 0.25, 0.5, 1.0, 2.0, 5.0]
"""


def fake_rows(study, value):
    return [{"run_id": r["run_id"], "system": r["system"], "sample": r["sample"], **r["params"],
             "status": "ok", "avg_pct": value(r["system"], r["params"]), "max_position_error": 1e-3}
            for r in study.runs]


@pytest.fixture
def saved(monkeypatch):
    """What each saved figure showed: its axes' labels and scales, texts, legends."""
    from matplotlib.figure import Figure

    record = {}
    original = Figure.savefig

    def recording(fig, fname, *args, **kwargs):
        out = original(fig, fname, *args, **kwargs)
        record[str(fname)] = {
            "axes": [(ax.get_xlabel(), ax.get_ylabel(), ax.get_xscale(), ax.get_yscale(),
                      ax.get_title(loc="left"), [t.get_text() for t in ax.texts]) for ax in fig.axes],
            "axes_legends": sum(ax.get_legend() is not None for ax in fig.axes),
        }
        return out

    monkeypatch.setattr(Figure, "savefig", recording)
    return record


def test_two_parameters_give_a_heat_map_per_controller_with_units(write_study, tmp_path, saved):
    from PIL import Image

    study = load_study(write_study(GRID))
    rows = fake_rows(study, lambda s, p: {"IAFC": 0.033, "AFC": 0.033, "F&L": 0.5}[s]
                     * (1 + p["constant"] / 6) * (1 + 0.01 * p["frequency"]))
    failed = next(r for r in rows if r["system"] == "AFC")
    failed["status"] = "error"                           # a failed run: a cell marked "–"
    path = summary_figure(study, rows, tmp_path / "map.png")
    assert path == tmp_path / "map.png" and (tmp_path / "map.pdf").read_bytes()[:5] == b"%PDF-"
    with Image.open(path) as im:
        assert min(im.info["dpi"]) >= 199.5
    axes = saved[str(tmp_path / "map.png")]["axes"]
    maps = [a for a in axes if a[4]]                     # the panels (colour bars have no title)
    assert [a[4] for a in maps] == ["(a) IAFC", "(b) AFC", "(c) F&L"]
    for xlabel, ylabel, xscale, yscale, title, texts in maps:
        assert xlabel == "frequency (disturbance.harmonic_frequency) [rad/s]" and xscale == "log"
        assert ylabel == "constant (disturbance.constant_r, constant_l) [N·m]" and yscale == "linear"
        assert len(texts) == 7 * 6                       # every cell carries its value
        assert texts.count("–") == (1 if "AFC" in title and "IAFC" not in title else 0)
    assert "0.033" in maps[0][5] and "0.5" in maps[2][5]
    bars = [a for a in axes if not a[4]]
    assert len(bars) == 3 and all(a[1] == "average deviation (Table 1) [%]" for a in bars)
    assert all("avg_pct" not in "".join(map(str, a)) for a in axes)


def test_one_parameter_gives_lines_with_log_axes_where_values_span_decades(write_study, tmp_path, saved):
    study = load_study(write_study(GRID.replace("linspace = [0.0, 12.0, 7]", "values = [6.0]")))
    rows = fake_rows(study, lambda s, p: {"IAFC": 0.033, "AFC": 0.033, "F&L": 3.0}[s] * p["frequency"])
    summary_figure(study, rows, tmp_path / "lines.png")
    rec = saved[str(tmp_path / "lines.png")]
    (xlabel, ylabel, xscale, yscale, _, _), = rec["axes"]
    assert (xscale, yscale) == ("log", "log")
    assert xlabel.endswith("[rad/s]") and ylabel == "average deviation (Table 1) [%]"
    assert rec["axes_legends"] == 0                      # the legend is the figure's, outside the data


def test_random_study_gives_box_plots_with_the_metric_unit(write_study, tmp_path, saved):
    study = load_study(write_study("""
        [study]
        output = "{out}/mc.csv"
        samples = 4
        metrics = ["max_position_error"]

        [systems]
        IAFC = "{systems}/iafc_circle.toml"

        [parameters.noise]
        set = "plant.noise_accel_std"
        distribution = "uniform"
        low = 0.0
        high = 1.0
    """))
    rows = fake_rows(study, lambda s, p: 0.0)
    for i, r in enumerate(rows):
        r["max_position_error"] = 10.0 ** -i
    summary_figure(study, rows, tmp_path / "box.png")
    (_, ylabel, _, yscale, _, _), = saved[str(tmp_path / "box.png")]["axes"]
    assert ylabel == "largest position error [m]" and yscale == "log"
