"""Results files (CSV round trip, units, partial lines, .mat) and the wmr-cosim CLI."""
from __future__ import annotations

import numpy as np
import pytest

from wmr_cosim.master import load_system, read_results, read_units
from wmr_cosim.cli import main
from wmr_cosim.master.results import CsvRecorder, parse_header, column_header


def test_csv_round_trip_is_exact_with_units(mass_spring, tmp_path):
    s = load_system(mass_spring(stop=1.0, step=0.001))
    out = tmp_path / "r.csv"
    r = s.run(out=out)
    back = read_results(out)
    assert back.dtype.names == ("time", "mass.x", "mass.v", "spring.F")
    for n in back.dtype.names:
        assert np.array_equal(back[n], r[n]), n   # repr-formatted floats read back bit-exactly
    assert read_units(out) == {"time": "s", "mass.x": "m", "mass.v": "m/s", "spring.F": "N"}
    assert out.read_text().splitlines()[0] == "time [s],mass.x [m],mass.v [m/s],spring.F [N]"


@pytest.mark.parametrize("background", [False, True])
def test_recorder_inline_and_background_write_the_same(tmp_path, background):
    data = np.random.default_rng(1).normal(size=(1000, 3)) * 1e3
    rec = CsvRecorder(tmp_path / "x.csv", ["time", "a.x", "a.n"], ["s", "m", None], 1000,
                      background=background)
    assert rec.background is background
    for i in range(1000):
        rec.data[i] = data[i]
        rec.rows = i + 1
        if i % 97 == 0:
            rec.flush()
    rec.close()
    rec.commit()
    back = read_results(tmp_path / "x.csv")
    assert np.array_equal(np.column_stack([back[n] for n in back.dtype.names]), data)


def test_partial_last_line_is_skipped(tmp_path):
    p = tmp_path / "cut.csv"
    p.write_text("time [s],a.x [m]\n0.0,1.0\n0.1,2.0\n0.2,3")
    r = read_results(p)
    assert len(r) == 2 and r["a.x"][-1] == 2.0
    p.write_text("time [s],a.x [m]\n")
    assert len(read_results(p)) == 0


def test_header_cells():
    assert column_header("a[1]", "m") == "a[1] [m]"
    assert parse_header("a[1] [m]") == ("a[1]", "m")
    assert parse_header("a[1]") == ("a[1]", None)
    assert parse_header("gain.n") == ("gain.n", None)


def test_mat_file(mass_spring, tmp_path):
    from scipy.io import loadmat

    s = load_system(mass_spring(stop=0.1, step=0.01))
    r = s.run(out=tmp_path / "r.csv", mat=True)
    m = loadmat(tmp_path / "r.mat")
    np.testing.assert_array_equal(m["data"][:, 1], r["mass.x"])
    np.testing.assert_array_equal(m["mass"]["x"][0, 0].ravel(), r["mass.x"])
    assert [str(u[0]) for u in m["units"].ravel()] == ["s", "m", "m/s", "N"]


# -- CLI ----------------------------------------------------------------------------------


def test_cli_run_and_validate(mass_spring, tmp_path, capsys):
    p = mass_spring(stop=0.5, step=0.01)
    assert main(["validate", str(p)]) == 0
    assert "OK, 2 instances, 2 connections, 50 steps" in capsys.readouterr().out
    out = tmp_path / "cli.csv"
    assert main(["run", str(p), "--out", str(out), "--set", "mass.m=4", "--stop-time", "0.2"]) == 0
    err = capsys.readouterr().err
    assert "20 steps of 0.01 s" in err and "master overhead" in err
    r = read_results(out)
    assert len(r) == 21
    assert r["mass.x"][1] == pytest.approx(0.5 - 0.5 * 8.0 * 0.5 / 4.0 * 0.01**2, abs=1e-15)
    assert main(["run", str(p), "--out", str(out), "--quiet"]) == 0
    assert capsys.readouterr().err == ""  # no progress bar (not a terminal), no summary


@pytest.mark.parametrize("argv_tail, fragment", [
    (["--set", "mass.nothing=1"], "instance 'mass', variable 'nothing'"),
    (["--set", "mass.m"], "expected INSTANCE.VARIABLE=VALUE"),
    (["--set", "mass.m=heavy"], "value 'heavy' is not a valid Real"),
    (["--step", "0.07"], "is not a whole number of steps"),
    (["--realtime", "-1"], "realtime factor -1.0 must be a positive number"),
])
def test_cli_user_errors_exit_2_with_one_line(mass_spring, capsys, argv_tail, fragment):
    p = mass_spring(stop=0.3, step=0.01)
    assert main(["run", str(p)] + argv_tail) == 2
    err = capsys.readouterr().err
    assert err.startswith("wmr-cosim: error: ") and fragment in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_cli_failing_fmu_exit_2(make_system, capsys, tmp_path):
    p = make_system('[system]\nstop = 2.0\nstep = 0.1\n[instances.f]\nfmu = "{fmus}/MsTestFaulty.fmu"\n'
                    'parameters = { mode = 1, t_fail = 1.0 }\n')
    out = tmp_path / "f.csv"
    assert main(["run", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "variable 'y': output is nan at t = 1 s" in err and f"are in {tmp_path / 'f.partial.csv'}" in err
    assert len(read_results(tmp_path / "f.partial.csv")) == 10 and not out.exists()


def test_cli_debug_shows_traceback(mass_spring):
    p = mass_spring()
    with pytest.raises(Exception, match="no such variable"):
        main(["--debug", "run", str(p), "--set", "mass.nothing=1"])


def test_cli_missing_system_file(tmp_path, capsys):
    assert main(["validate", str(tmp_path / "none.toml")]) == 2
    assert "system file not found" in capsys.readouterr().err


def test_cli_warning_for_unconnected_input(make_system, capsys):
    p = make_system('[system]\nstop = 1.0\nstep = 0.1\n[instances.d]\nfmu = "{fmus}/MsTestDahlquist.fmu"\n')
    assert main(["validate", str(p)]) == 0
    assert "warning: " in capsys.readouterr().err


def _closed_loop_csv(path, n=2001):
    """A closed-loop result like the paper's: the controller outputs are 0 at t = 0 (the FMU's
    initial output), IN varies inside 0.234-0.247, the motor torque follows the disturbance."""
    t = np.linspace(0, 20, n)
    first = (t > 0).astype(float)
    dist = 9 + 3 * np.sin(0.5 * t)
    cols = {
        "time": (t, "s"), "trajectory.x_r": (np.cos(0.5 * t), "m"), "trajectory.y_r": (np.sin(0.5 * t), "m"),
        "trajectory.phi_r": (0.5 * t + np.pi / 2, "rad"), "plant.x": ((1 - 5e-4) * np.cos(0.5 * t), "m"),
        "plant.y": ((1 - 5e-4) * np.sin(0.5 * t), "m"), "plant.phi": (0.5 * t + np.pi / 2 - 2e-3, "rad"),
        "controller.tau_r": (first * (dist + 0.05 * np.exp(-t)), "N.m"),
        "controller.tau_l": (first * (dist - 0.04), "N.m"),
        "controller.tau_dstar_r": (first * dist, "N.m"), "controller.tau_dstar_l": (first * dist, "N.m"),
        "disturbance.tau_d_r": (dist, "N.m"), "disturbance.tau_d_l": (dist, "N.m"),
        "controller.IN_r": (first * (0.24 + 0.007 * np.exp(-t)), "kg.m2"),
        "controller.IN_l": (first * (0.24 - 0.006 * np.exp(-t)), "kg.m2"),
    }
    rec = CsvRecorder(path, list(cols), [u for _, u in cols.values()], n)
    rec.data[:] = np.column_stack([v for v, _ in cols.values()])
    rec.rows = n
    rec.close()
    rec.commit()


def test_cli_plot_writes_png_and_pdf(tmp_path, capsys):
    from PIL import Image

    csv = tmp_path / "loop.csv"
    _closed_loop_csv(csv)
    assert main(["plot", str(csv), "--out", str(tmp_path / "fig")]) == 0
    files = sorted(p.name for p in (tmp_path / "fig").iterdir())
    assert files == sorted(f"loop_{n}.{e}" for n in ("trajectory", "errors", "torques", "inertia")
                           for e in ("png", "pdf"))
    assert all((tmp_path / "fig" / f).stat().st_size > 1000 for f in files)
    for f in files:
        if f.endswith(".png"):
            with Image.open(tmp_path / "fig" / f) as im:
                assert min(im.info["dpi"]) >= 199.5, f


def test_plot_reads_like_a_figure_of_a_paper(tmp_path, monkeypatch):
    # Controller outputs from the first step on (no line from the initial 0), IN on an axis that
    # shows its real variation with the fuzzy band marked, legends in words outside the data,
    # millimetres for millimetre errors, the torque not hidden under the disturbance.
    from matplotlib.figure import Figure

    saved = {}
    original = Figure.savefig

    def recording(fig, fname, *args, **kwargs):
        out = original(fig, fname, *args, **kwargs)
        renderer = fig.canvas.get_renderer()
        legend = fig.legends[0]
        saved[fname.stem] = dict(
            axes=fig.axes, legend=[t.get_text() for t in legend.get_texts()],
            axes_legends=sum(ax.get_legend() is not None for ax in fig.axes),
            covered=[ax for ax in fig.axes
                     if legend.get_window_extent(renderer).overlaps(ax.get_window_extent(renderer))])
        return out

    monkeypatch.setattr(Figure, "savefig", recording)
    csv = tmp_path / "loop.csv"
    _closed_loop_csv(csv)
    assert main(["plot", str(csv), "--out", str(tmp_path)]) == 0
    for name, rec in saved.items():
        assert rec["axes_legends"] == 0 and rec["covered"] == [], name
        for text in rec["legend"]:
            assert " " in text and not text.startswith(("controller.", "plant.", "disturbance.")), (name, text)
    inertia = saved["loop_inertia"]["axes"]
    band, magnified = inertia
    assert band.get_ylim()[0] < 0.12 and band.get_ylim()[1] > 0.36          # the whole band
    assert 0.23 < magnified.get_ylim()[0] < 0.234 and 0.247 < magnified.get_ylim()[1] < 0.25
    assert any(p.get_label().startswith("fuzzy IN band") for p in band.patches)
    for ax in inertia + saved["loop_torques"]["axes"]:
        for line in ax.get_lines():
            x = line.get_xdata()
            if len(x) > 2:
                assert x[0] > 0, (ax.get_title(loc="left"), line.get_label())   # not from t = 0
    torque_lines = {line.get_label(): line for line in saved["loop_torques"]["axes"][0].get_lines()}
    motor = next(v for k, v in torque_lines.items() if k.startswith("motor torque"))
    dist = next(v for k, v in torque_lines.items() if k.startswith("disturbance torque"))
    assert motor.get_linewidth() > dist.get_linewidth() and motor.get_linestyle() != dist.get_linestyle()
    assert dist.get_zorder() > motor.get_zorder()             # dots on top of the wide motor line
    assert [ax.get_ylabel() for ax in saved["loop_errors"]["axes"]] == ["$e_x$ [mm]", "$e_y$ [mm]",
                                                                      r"$e_\phi$ [mrad]"]
    traj = saved["loop_trajectory"]["axes"]
    assert traj[0].child_axes and traj[1].get_yscale() == "log"   # magnified end, |e| on a log axis


@pytest.mark.parametrize("case", ["one row", "path only", "diverged", "constant"])
def test_plot_odd_but_valid_results(tmp_path, case):
    # No warning (they are errors here), a figure for what the columns allow.
    from wmr_cosim.figures.plot import plot_results

    t = np.linspace(0, 1, 11)
    cols = {
        "one row": {"time": [0.0], "plant.x": [1.0], "plant.y": [0.0], "controller.tau_r": [0.0],
                    "controller.IN_r": [0.0]},
        "path only": {"time": t, "plant.x": t, "plant.y": 0 * t},
        "diverged": {"time": t, "plant.x": np.where(t > 0.5, np.nan, t), "plant.y": t, "trajectory.x_r": t,
                     "trajectory.y_r": t, "controller.IN_r": np.where(t > 0.5, np.nan, 0.2),
                     "controller.tau_r": np.where(t > 0.5, np.inf, 1.0)},
        "constant": {"time": t, "plant.x": t, "plant.y": t, "trajectory.x_r": t, "trajectory.y_r": t,
                     "plant.phi": t, "trajectory.phi_r": t, "controller.tau_r": 0 * t, "disturbance.tau_d_r": 0 * t},
    }[case]
    n = len(cols["time"])
    rec = CsvRecorder(tmp_path / "r.csv", list(cols), [None] * len(cols), n)
    rec.data[:] = np.column_stack([np.asarray(v, dtype=float) for v in cols.values()])
    rec.rows = n
    rec.close()
    rec.commit()
    files = plot_results(tmp_path / "r.csv")
    assert files and all(f.stat().st_size > 1000 for f in files)


def test_cli_plot_without_known_columns(mass_spring, tmp_path, capsys):
    out = tmp_path / "ms.csv"
    load_system(mass_spring(stop=0.1)).run(out=out)
    assert main(["plot", str(out)]) == 2
    assert "nothing to plot" in capsys.readouterr().err


def test_cli_export_and_import_ssp(mass_spring, tmp_path, capsys):
    pytest.importorskip("wmr_cosim.master.ssp")
    p = mass_spring(stop=0.2, step=0.01)
    ssp = tmp_path / "ms.ssp"
    assert main(["export-ssp", str(p), str(ssp)]) == 0
    toml = tmp_path / "imported" / "ms.toml"
    assert main(["import-ssp", str(ssp), str(toml)]) == 0
    a = load_system(p).run(out=tmp_path / "a.csv")
    b = load_system(toml).run(out=tmp_path / "b.csv")
    for n in a.dtype.names:
        assert np.array_equal(a[n], b[n])


def test_large_runs_keep_their_rows_in_an_unlinked_memory_map(mass_spring, tmp_path, monkeypatch):
    # Above ROWS_IN_MEMORY_MAX the rows live in a memory-mapped scratch file (a long HIL
    # run must not grow the process by its results); nothing else changes.
    import wmr_cosim.master.results as results

    s = load_system(mass_spring(stop=1.0, step=0.001))
    small = s.run(out=tmp_path / "small.csv")
    monkeypatch.setattr(results, "ROWS_IN_MEMORY_MAX", 0)
    store = results.row_store(10, 3, tmp_path)
    assert type(store) is np.ndarray and isinstance(store.base, np.memmap) and not store.any()
    (tmp_path / "big").mkdir()
    big = s.run(out=tmp_path / "big" / "big.csv")
    also = s.run(out=False)   # the in-memory recorder of runs without a file, too
    for n in small.dtype.names:
        assert np.array_equal(big[n], small[n]) and np.array_equal(also[n], small[n]), n
    assert (tmp_path / "big" / "big.csv").read_text() == (tmp_path / "small.csv").read_text()
    assert [p.name for p in (tmp_path / "big").iterdir()] == ["big.csv"], "scratch file left behind"


def test_results_share_the_recorded_rows():
    from wmr_cosim.master.results import structured_view

    data = np.arange(12.0).reshape(4, 3)
    view = structured_view(data[:3], ["time", "a", "b"])
    assert np.shares_memory(view, data) and view["a"].tolist() == [1.0, 4.0, 7.0]
    copy = structured_view(data[:, :2], ["time", "a"])   # not contiguous: a copy
    assert not np.shares_memory(copy, data) and copy["a"].tolist() == [1.0, 4.0, 7.0, 10.0]


def test_no_disk_space_for_the_rows_is_a_user_error_before_the_run(tmp_path, monkeypatch):
    import errno
    import os

    import wmr_cosim.master.results as results
    from wmr_cosim.master import UserError

    def full(fd, offset, length):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(results, "ROWS_IN_MEMORY_MAX", 0)
    monkeypatch.setattr(os, "posix_fallocate", full, raising=False)
    with pytest.raises(UserError, match=r"not enough disk space for the run's \d+ MiB of rows.*free space"):
        results.row_store(1000, 41, tmp_path)
    assert list(tmp_path.iterdir()) == []
