"""`wmr-cosim paper`: the report folder and its figures, Table 1 against committed reference values, the
paper's claims."""
from __future__ import annotations

import csv
from pathlib import Path

import pytest

from .conftest import SAVED

ROOT = Path(__file__).resolve().parents[2]


def read_table(path: Path) -> dict:
    with path.open() as f:
        return {(r["controller"], r["condition"]): {k: float(r[k]) for k in ("x_pct", "y_pct", "phi_pct", "avg_pct")}
                for r in csv.DictReader(f)}


FIGURES = ("fig5_trajectory", "fig6_x_error", "fig7_y_error", "fig8_heading_error", "fig9_inertia",
           "fig10_torques", "fig11_in_latency", "beyond_paper")
#: Units an axis may be labelled with (SI, with prefixes where the values are small)
UNITS = ("[m]", "[mm]", "[µm]", "[rad]", "[mrad]", "[µrad]", "[s]", "[ms]", "[%]", "[N·m]", "[mN·m]",
         "[kg·m²]")


@pytest.fixture(scope="module")
def report(quick_report):
    return quick_report[0]


@pytest.mark.slow
def test_report_folder_has_every_file(report):
    from PIL import Image

    for name in ("table1.csv", "timings.csv", "report.md", "report.html"):
        assert (report / name).stat().st_size > 0, name
    runs = sorted(p.name for p in (report / "runs").glob("*.csv"))
    assert len(runs) == 6
    for stem in FIGURES:
        png, pdf = report / f"{stem}.png", report / f"{stem}.pdf"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 50_000, stem
        with Image.open(png) as im:
            dpi = im.info["dpi"]
            assert min(dpi) >= 199.5, (stem, dpi)   # 200 dpi, stored as pixels per metre
            w, h = SAVED[f"{stem}.png"]["size_inches"]
            assert im.size == (round(w * 200), round(h * 200)), (stem, im.size)
        assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 10_000, stem
        if stem != "fig11_in_latency":   # curves and bars stay vectors (the heat map is an image)
            assert b"/Subtype /Image" not in pdf.read_bytes(), stem


@pytest.mark.slow
def test_every_axis_has_a_human_label_with_its_unit(report):
    assert {f"{s}.png" for s in FIGURES} <= SAVED.keys()
    for name, rec in SAVED.items():
        for xlabel, ylabel in rec["labels"]:
            assert ylabel.endswith(UNITS), (name, ylabel)
            assert xlabel == "" or xlabel.endswith(UNITS), (name, xlabel)
            for raw in ("controller.", "plant.", "_pct", "kg m^2", "N m"):
                assert raw not in xlabel + ylabel, (name, xlabel, ylabel)


@pytest.mark.slow
def test_legends_sit_outside_the_data(report):
    for name, rec in SAVED.items():
        assert rec["axes_legends"] == 0, name                  # no legend inside a panel
        if not name.startswith("fig11"):
            assert rec["figure_legends"] == 1, name
        assert rec["covered_by_legend"] == [], (name, rec["covered_by_legend"])


@pytest.mark.slow
def test_iafc_and_afc_are_drawn_so_that_both_show(report):
    # AFC: a wide band with hollow squares; IAFC: thin dashes with dots, on top of it.
    for stem in ("fig5_trajectory", "fig6_x_error", "fig7_y_error", "fig8_heading_error"):
        lines = SAVED[f"{stem}.png"]["lines"]
        (ls_i, lw_i, m_i, c_i), (ls_a, lw_a, m_a, c_a) = lines["IAFC"], lines["AFC"]
        assert ls_i != ls_a and lw_a >= 2 * lw_i and m_i != m_a and c_i != c_a, stem
    for stem in ("fig6_x_error", "fig7_y_error", "fig8_heading_error"):
        assert "IAFC − AFC" in SAVED[f"{stem}.png"]["lines"], stem          # a difference panel
        assert any("magnified" in t for t in SAVED[f"{stem}.png"]["titles"]), stem
    assert SAVED["fig5_trajectory.png"]["insets"] >= 2                      # magnified views
    assert ("linear", "log") in SAVED["fig5_trajectory.png"]["scales"]    # |e| on a log scale
    assert any("[mm]" in y for _, y in SAVED["fig6_x_error.png"]["labels"])
    assert any("[µm]" in y for _, y in SAVED["fig6_x_error.png"]["labels"])


@pytest.mark.slow
def test_report_has_captions_headers_units_and_no_timings_in_the_text(report):
    md = (report / "report.md").read_text(encoding="utf-8")
    page = (report / "report.html").read_text(encoding="utf-8")
    for stem in FIGURES:
        assert f"({stem}.png)" in md and f'src="{stem}.png"' in page, stem
        assert f'href="{stem}.pdf"' in page, stem
    assert page.count("<figure>") == len(FIGURES) and page.count("<figcaption>") == len(FIGURES)
    # Table 1, ablation, latency, beyond; then the convergence section's tables and the readings'
    sections = md.split("\n## ")
    tables = sum(1 for sec in sections for line in sec.splitlines() if line.startswith("|---"))
    assert page.count("<thead>") == tables >= 6 and "<th>controller</th>" in page
    assert "Convergence in the step, and the co-simulation timing" in page
    assert "Which reading of the paper gives its magnitudes?" in page
    assert '<th style="text-align: right;">average [%]</th>' in page
    for text in (md, page):
        assert "kg·m²" in text and "kg m^2" not in text and "rad/s^2" not in text
        assert "Time of each part" not in text and "run IAFC with" not in text
    assert 'class="footnote"' in page and "timings.csv" in page
    timings = (report / "timings.csv").read_text().splitlines()
    assert timings[0] == "part,seconds" and any(line.startswith("total,") for line in timings)
    # where the run CSVs are, and how big
    assert "`runs/`: the 6 Table 1 runs" in md and " MB of CSV" in md
    # the RAC and DOB rows of the README come from the report's "beyond the paper" table
    assert "| no disturbance |" in md and "| paper disturbance |" in md


@pytest.mark.slow
def test_progress_names_the_part_and_counts_the_runs(quick_report):
    _, err = quick_report
    for part in ("building the FMUs", "Table 1: IAFC with disturbance", "ablation", "IN against sensor latency",
                 "beyond the paper", "figure: Fig. 5", "report"):
        assert part in err, part
    assert "runs and figures" in err
    assert "run CSVs" in err and " MB) are in " in err


def test_progress_is_silent_when_off(capsys):
    from wmr_cosim.paper.reproduction import _Progress

    bar = _Progress(3, enabled=False)
    bar.part("x")
    bar.step()
    bar.close()
    assert capsys.readouterr().err == ""


#: table1.csv holds 6 significant digits (write_table1), so a recomputation agrees to half a unit
#: of the 6th digit; the runs themselves are deterministic.
TABLE_REL = 1e-5


def _assert_table(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for key in want:
        for col, v in want[key].items():
            assert got[key][col] == pytest.approx(v, rel=TABLE_REL, abs=1e-12), (key, col)


@pytest.mark.slow
def test_table1_reproduces_committed_reference(report):
    _assert_table(read_table(report / "table1.csv"), read_table(ROOT / "tests" / "data" / "table1_quick_reference.csv"))


@pytest.mark.slow
def test_paper_claims_that_hold(report):
    # The quick report (8 s): F&L 2.34 % with against 1.6e-6 % without; AFC and IAFC x 1.04.
    t = read_table(report / "table1.csv")
    assert t[("F&L", "with")]["avg_pct"] >= 1e5 * t[("F&L", "without")]["avg_pct"]
    for c in ("AFC", "IAFC"):
        a, b = t[(c, "without")]["avg_pct"], t[(c, "with")]["avg_pct"]
        assert 1.0 <= b / a <= 1.06, (c, b / a)


@pytest.mark.slow
def test_full_table1_reproduces_committed_reference(tmp_path):
    from wmr_cosim.fmus.build import build_all
    from wmr_cosim.paper import run_table1, write_table1

    build_all(tmp_path / "fmus")
    metrics, _, _ = run_table1(tmp_path, 20.0, tmp_path / "fmus")
    _assert_table(read_table(write_table1(tmp_path, metrics)), read_table(ROOT / "tests" / "data" / "table1_reference.csv"))


def test_shared_style_units_and_prefixes():
    from wmr_cosim.figures.style import CONTROLLERS, pretty_unit, scaled

    assert [pretty_unit(u) for u in ("N.m", "kg.m2", "rad/s2", "m/s", "1", None)] == \
        ["N·m", "kg·m²", "rad/s²", "m/s", "", ""]
    assert scaled([5e-4, -2e-4], "m") == (1e3, "mm") and scaled([3e-6], "m") == (1e6, "µm")
    assert scaled([0.03], "rad") == (1e3, "mrad") and scaled([12.0], "N.m") == (1.0, "N·m")
    iafc, afc = CONTROLLERS["IAFC"], CONTROLLERS["AFC"]
    assert iafc["zorder"] > afc["zorder"] and afc["lw"] > 2 * iafc["lw"] and iafc["ls"] != afc["ls"]
