"""``--help``: every option and argument has a description and every command examples (argparse
epilogs); ``plot`` overlays several CSVs (one legend entry per file) and draws ``--variables``."""
from __future__ import annotations

import argparse

import numpy as np
import pytest

from wmr_cosim.cli import main
from wmr_cosim.cli.app import _parser
from wmr_cosim.master.results import CsvRecorder


def _parsers():
    p = _parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return [("wmr-cosim", p), *sub.choices.items()]


def test_every_option_has_a_description_and_every_command_examples():
    for name, p in _parsers():
        for a in p._actions:
            if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            assert a.help and a.help != argparse.SUPPRESS, (name, a.option_strings or a.dest)
        assert p.epilog and p.epilog.startswith("example"), name
        assert "wmr-cosim " in p.format_help().split("example", 1)[1], name


def test_run_help_shows_its_examples_as_written(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    assert "  wmr-cosim run systems/iafc_circle.toml --stop-time 5 --output-interval 0.01 " in out


def _csv(path, amplitude):
    t = np.arange(101) * 0.01
    cols = {"time": (t, "s"), "plant.x": (amplitude * np.cos(t), "m"), "controller.tau_r": (amplitude * t, "N.m")}
    rec = CsvRecorder(path, list(cols), [u for _, u in cols.values()], len(t))
    rec.data[:] = np.column_stack([v for v, _ in cols.values()])
    rec.rows = len(t)
    rec.close()
    rec.commit()
    return path


def test_plot_overlays_several_csvs_one_legend_entry_per_file(tmp_path, capsys, monkeypatch):
    import matplotlib.pyplot as plt

    a, b = _csv(tmp_path / "a.csv", 1.0), _csv(tmp_path / "b.csv", 2.0)
    legends = []
    real_save = __import__("wmr_cosim.figures.plot", fromlist=["save"]).save

    def spy(fig, stem, *args, **kwargs):
        legends.append([[t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend() else None
                        for ax in fig.axes])
        legends.append([ax.get_ylabel() for ax in fig.axes])
        return real_save(fig, stem, *args, **kwargs)

    monkeypatch.setattr("wmr_cosim.figures.plot.save", spy)
    assert main(["plot", str(a), str(b), "--out", str(tmp_path / "fig")]) == 0
    files = capsys.readouterr().out.split()
    assert files == [str(tmp_path / "fig" / "a_overlay.png"), str(tmp_path / "fig" / "a_overlay.pdf")]
    assert legends[0][0] == ["a.csv", "b.csv"] and legends[1] == ["plant.x [m]", "controller.tau_r [N·m]"]
    assert main(["plot", str(a), "--variables", "controller.tau_r"]) == 0
    assert legends[3] == ["controller.tau_r [N·m]"]
    plt.close("all")


@pytest.mark.parametrize("argv, message", [
    (["--variables", "plant.x"], r"b\.csv: --variables: no column 'plant\.x'; did you mean 'plant\.y'\?"),
    (["--variables", ","], r"--variables ',': give column names"),
])
def test_plot_variables_errors_are_one_line(tmp_path, capsys, argv, message):
    import re

    a, b = _csv(tmp_path / "a.csv", 1.0), _csv(tmp_path / "b.csv", 2.0)
    (tmp_path / "b.csv").write_text(b.read_text().replace("plant.x [m]", "plant.y [m]"))
    status = main(["plot", str(a), str(b), *argv])   # b lacks plant.x
    err = capsys.readouterr().err.strip()
    assert status == 2 and "\n" not in err and re.search(message, err), err
