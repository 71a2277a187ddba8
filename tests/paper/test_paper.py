"""`wmr-cosim paper`: the report folder, Table 1 against committed reference values, the paper's claims."""
from __future__ import annotations

import csv
from pathlib import Path

import pytest

from wmr_cosim.master.cli import main

ROOT = Path(__file__).resolve().parents[2]


def read_table(path: Path) -> dict:
    with path.open() as f:
        return {(r["controller"], r["condition"]): {k: float(r[k]) for k in ("x_pct", "y_pct", "phi_pct", "avg_pct")}
                for r in csv.DictReader(f)}


SAVED_LABELS: dict[str, list[tuple[str, str]]] = {}


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    """The quick report, with the axis labels of every figure recorded as it is saved."""
    from matplotlib.figure import Figure

    out = tmp_path_factory.mktemp("paper")
    original = Figure.savefig

    def recording_savefig(fig, fname, *args, **kwargs):
        SAVED_LABELS[Path(fname).name] = [(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes]
        return original(fig, fname, *args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Figure, "savefig", recording_savefig)
        assert main(["paper", "--quick", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_report_folder_has_every_file(quick_report):
    for name in ("table1.csv", "report.md", "report.html", "fig5_trajectory.png", "fig6_x_error.png",
                 "fig7_y_error.png", "fig8_heading_error.png", "beyond_paper.png"):
        assert (quick_report / name).stat().st_size > 0, name
    runs = sorted(p.name for p in (quick_report / "runs").glob("*.csv"))
    assert len(runs) == 6
    for png in quick_report.glob("fig*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert png.stat().st_size > 20_000  # a real plot, not an empty canvas
    # every axis of every report figure is labelled with its SI unit
    assert {"fig5_trajectory.png", "fig6_x_error.png", "fig7_y_error.png", "fig8_heading_error.png",
            "beyond_paper.png"} <= SAVED_LABELS.keys()
    units = ("[m]", "[rad]", "[s]", "[%]")
    for name, labels in SAVED_LABELS.items():
        for xlabel, ylabel in labels:
            assert ylabel.endswith(units), (name, ylabel)
            assert xlabel == "" or xlabel.endswith(units), (name, xlabel)
    assert "![fig5_trajectory.png](fig5_trajectory.png)" in (quick_report / "report.md").read_text()
    page = (quick_report / "report.html").read_text()
    assert '<img alt="fig5_trajectory.png" src="fig5_trajectory.png">' in page
    assert page.count("<table>") >= 3 and "<th>controller</th>" in page


@pytest.mark.slow
def test_table1_reproduces_committed_reference(quick_report):
    got = read_table(quick_report / "table1.csv")
    want = read_table(ROOT / "tests" / "data" / "table1_quick_reference.csv")
    assert got.keys() == want.keys()
    for key in want:
        for col, v in want[key].items():
            assert got[key][col] == pytest.approx(v, rel=0.01), (key, col)


@pytest.mark.slow
def test_paper_claims_that_hold(quick_report):
    t = read_table(quick_report / "table1.csv")
    assert t[("F&L", "with")]["avg_pct"] >= 10 * t[("F&L", "without")]["avg_pct"]
    for c in ("AFC", "IAFC"):
        a, b = t[(c, "without")]["avg_pct"], t[(c, "with")]["avg_pct"]
        assert b <= 2 * a or b < 0.1


def test_full_reference_table_is_consistent_with_the_claims():
    # The committed 20 s Table 1 (make paper) shows the same claims.
    t = read_table(ROOT / "tests" / "data" / "table1_reference.csv")
    assert t[("F&L", "with")]["avg_pct"] >= 10 * t[("F&L", "without")]["avg_pct"]
    assert t[("AFC", "with")]["avg_pct"] <= 2 * t[("AFC", "without")]["avg_pct"]


@pytest.mark.slow
def test_full_table1_reproduces_committed_reference(tmp_path):
    from wmr_cosim.fmus.build import build_all
    from wmr_cosim.paper import run_table1, write_table1

    build_all(tmp_path / "fmus")
    metrics, _, _ = run_table1(tmp_path, 20.0, tmp_path / "fmus")
    got = read_table(write_table1(tmp_path, metrics))
    want = read_table(ROOT / "tests" / "data" / "table1_reference.csv")
    for key in want:
        for col, v in want[key].items():
            assert got[key][col] == pytest.approx(v, rel=0.01), (key, col)
