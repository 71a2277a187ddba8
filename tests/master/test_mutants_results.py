"""The results files (master/results.py) on their own, without a run (issue 30, mutation testing):
the row store (in memory, or a reserved and unlinked scratch file above the limit, a full disk
a message), the header cells, the ``.partial.csv`` and its commit, the rows flushed block by
block (every row, or every n-th across flushes) in-process and through the writer process
alike, the reader's handling of a cut last line and of files without rows, and the .mat copy.
Values are compared bit for bit after reading back, not as text."""
from __future__ import annotations

import errno
import os

import numpy as np
import pytest

from wmr_cosim.master import results as res
from wmr_cosim.master.errors import UserError

NAMES = ["time", "a.x", "b.n"]
UNITS = ["s", "m", None]


@pytest.fixture(autouse=True)
def _no_writer_left_running(monkeypatch):
    """A writer process a failed test left running is ended at its teardown (else its
    ResourceWarning, an error under pytest, would escape the session)."""
    started = []
    popen = res.subprocess.Popen

    def tracked(*args, **kw):
        started.append(popen(*args, **kw))
        return started[-1]
    monkeypatch.setattr(res.subprocess, "Popen", tracked)
    yield
    for child in started:
        if child.poll() is None:
            child.kill()
        child.wait()
        if child.stdin:
            child.stdin.close()


def _rows(n: int) -> np.ndarray:
    t = np.arange(n) * 0.1
    return np.column_stack([t, np.sin(t) / 3.0, np.arange(n) % 4])


def test_a_small_row_store_is_zeroed_memory():
    a = res.row_store(3, 2)
    assert type(a) is np.ndarray and a.shape == (3, 2) and a.dtype == np.float64 and not a.any()


def test_a_large_row_store_is_a_reserved_scratch_file_without_a_name(tmp_path, monkeypatch):
    monkeypatch.setattr(res, "ROWS_IN_MEMORY_MAX", 8 * 10)
    reserved = []
    original = os.posix_fallocate
    monkeypatch.setattr(os, "posix_fallocate", lambda fd, off, n: (reserved.append((off, n)), original(fd, off, n)))
    a = res.row_store(4, 3, tmp_path)
    assert a.shape == (4, 3) and a.dtype == np.float64 and not a.any() and type(a) is np.ndarray
    assert reserved == [(0, 4 * 3 * 8)]
    assert list(tmp_path.iterdir()) == []   # unlinked at once
    a[:] = 7.0
    assert a.sum() == 84.0
    b = res.row_store(10, 1, tmp_path)   # exactly the limit: memory
    assert reserved == [(0, 96)] and b.shape == (10, 1)


def test_a_full_disk_is_a_message_before_the_first_step(tmp_path, monkeypatch):
    monkeypatch.setattr(res, "ROWS_IN_MEMORY_MAX", 0)

    def full(fd, off, n):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "posix_fallocate", full)
    with pytest.raises(UserError, match=rf"^{tmp_path}: not enough disk space for the run's 2 MiB of rows "
                                        r"\(its CSV needs about three times that\); free space there, "
                                        r"shorten the run or record fewer variables$"):
        res.row_store(2 ** 15, 8, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_a_file_system_without_reservation_keeps_a_sparse_mapping(tmp_path, monkeypatch):
    monkeypatch.setattr(res, "ROWS_IN_MEMORY_MAX", 0)

    def unsupported(fd, off, n):
        raise OSError(errno.EOPNOTSUPP, "Operation not supported")

    monkeypatch.setattr(os, "posix_fallocate", unsupported)
    a = res.row_store(5, 2, tmp_path)
    assert a.shape == (5, 2) and not a.any() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name, unit, cell", [("plant.x", "m", "plant.x [m]"), ("gain.n", None, "gain.n"),
                                              ("g.y", "", "g.y")])
def test_header_cells(name, unit, cell):
    assert res.column_header(name, unit) == cell
    assert res.parse_header(cell) == (name, unit or None)


@pytest.mark.parametrize("cell, parsed", [("a [b] [c]", ("a [b]", "c")), ("x []", ("x", "")),
                                          ("x[m]", ("x[m]", None)), ("x [m] ", ("x [m] ", None))])
def test_header_cells_that_are_not_plain(cell, parsed):
    assert res.parse_header(cell) == parsed


def test_the_partial_path():
    assert res.partial_path("results/x.csv") == res.Path("results/x.partial.csv")
    assert res.partial_path("r/x") == res.Path("r/x.partial")
    assert res.PARTIAL == ".partial"


@pytest.mark.parametrize("background", [False, True])
@pytest.mark.parametrize("every", [1, 2, 3])
def test_rows_flushed_block_by_block_read_back_bit_for_bit(tmp_path, background, every):
    final = tmp_path / "out" / "deeper" / "r.csv"   # folders made
    rec = res.CsvRecorder(final, NAMES, UNITS, 12, background=background)
    assert rec.background is background and rec.path == tmp_path / "out" / "deeper" / "r.partial.csv"
    assert rec.final_path == final and rec.rows == 0
    if not background:   # the header is on disk at once
        assert rec.path.read_bytes() == b"time [s],a.x [m],b.n\n"
    rec.every = every
    data = _rows(12)
    for end in (1, 5, 6, 11, 12):   # the engine fills rows, then flushes
        rec.data[rec.rows:end] = data[rec.rows:end]
        rec.rows = end
        rec.flush()
        if not background:
            assert len(res.read_results(rec.path)) == len(range(0, end, every))
    rec.flush()   # nothing new: nothing written twice
    rec.close()
    rec.close()   # closing twice is harmless
    got = res.read_results(rec.path)
    assert got.dtype.names == tuple(NAMES)
    want = data[::every]
    for i, n in enumerate(NAMES):
        assert got[n].tolist() == want[:, i].tolist()
    assert res.read_units(rec.path) == {"time": "s", "a.x": "m", "b.n": None}
    # the results in memory keep every row
    s = rec.structured()
    assert len(s) == 12 and np.shares_memory(s, rec.data) and s["a.x"].tolist() == data[:, 1].tolist()
    assert not final.exists()
    final.write_text("older results\n")
    assert rec.commit() == final and rec.path == final
    assert not res.partial_path(final).exists() and res.read_results(final)["time"].tolist() == want[:, 0].tolist()


def test_the_writer_is_chosen_by_the_runs_size(tmp_path, monkeypatch):
    monkeypatch.setattr(res, "BACKGROUND_MIN_VALUES", 30)
    small = res.CsvRecorder(tmp_path / "s.csv", NAMES, UNITS, 9)   # 27 values
    large = res.CsvRecorder(tmp_path / "l.csv", NAMES, UNITS, 10)  # 30 values
    try:
        assert (small.background, large.background) == (False, True)
    finally:
        small.close()
        large.close()


def test_no_writer_process_means_formatting_in_process(tmp_path, monkeypatch):
    def refuse(*a, **k):
        raise OSError(errno.EAGAIN, "no more processes")

    monkeypatch.setattr(res.subprocess, "Popen", refuse)
    rec = res.CsvRecorder(tmp_path / "r.csv", NAMES, UNITS, 4, background=True)
    assert rec.background is False
    rec.data[:4] = _rows(4)
    rec.rows = 4
    rec.close()
    assert res.read_results(rec.path)["a.x"].tolist() == _rows(4)[:, 1].tolist()


def test_a_failed_writer_process_is_an_error(tmp_path):
    rec = res.CsvRecorder(tmp_path / "r.csv", NAMES, UNITS, 4, background=True)
    rec._child.stdin.close()
    rec._child.kill()
    with pytest.raises(OSError, match=rf"^{rec.path}: the CSV writer process failed \(exit status -9\)$"):
        rec.close()


def test_a_folder_in_the_way_is_found_before_the_run(tmp_path):
    (tmp_path / "r.csv").mkdir()
    with pytest.raises(IsADirectoryError) as info:
        res.CsvRecorder(tmp_path / "r.csv", NAMES, UNITS, 4)
    assert info.value.errno == errno.EISDIR and info.value.filename == str(tmp_path / "r.csv")
    assert str(info.value) == f"[Errno {errno.EISDIR}] {os.strerror(errno.EISDIR)}: '{tmp_path / 'r.csv'}'"
    assert not res.partial_path(tmp_path / "r.csv").exists()


def test_the_reader_skips_a_cut_last_line_and_reads_files_without_rows(tmp_path):
    p = tmp_path / "r.csv"
    p.write_bytes(b"time [s],a.x\n0.0,1.5\n0.1,2.5\n0.2,3")
    r = res.read_results(p)
    assert r.dtype.names == ("time", "a.x") and r["a.x"].tolist() == [1.5, 2.5]
    p.write_bytes(b"time [s],a.x\n0.0,1.5\n")
    assert res.read_results(p)["time"].tolist() == [0.0]
    for body in (b"time [s],a.x\n", b"time [s],a.x", b"time [s],a.x\n  \n", b"time [s],a.x\n0.0,1"):
        p.write_bytes(body)
        r = res.read_results(p)
        assert len(r) == 0 and r.dtype.names == ("time", "a.x")
    p.write_text("")
    with pytest.raises(ValueError, match=rf"^{p}: empty results file \(no header row\)$"):
        res.read_results(p)


def test_structured_views_share_memory_and_copies_do_not():
    data = _rows(5)
    s = res.structured_view(data, NAMES)
    assert np.shares_memory(s, data) and s["b.n"].tolist() == data[:, 2].tolist()
    cols = data[:, :2]    # not C-contiguous: copied, values the same
    t = res.structured_view(cols, NAMES[:2])
    assert not np.shares_memory(t, data) and t["a.x"].tolist() == data[:, 1].tolist()
    ints = np.arange(6).reshape(3, 2)   # not float64: copied into float fields
    u = res.structured_view(ints, ["p", "q"])
    assert u["q"].tolist() == [1.0, 3.0, 5.0] and u.dtype["q"] == np.float64


def test_the_mat_copy(tmp_path):
    from scipy.io import loadmat

    data = np.column_stack([_rows(4), np.full(4, 2.0)])
    r = res.structured_view(np.ascontiguousarray(data), ["time", "a.x", "b.n", "data.q"])
    out = res.write_mat(tmp_path / "r.mat", r, {"time": "s", "a.x": "m"})
    assert out == tmp_path / "r.mat"
    m = loadmat(out, simplify_cells=True)
    assert m["data"].tolist() == data.tolist()
    assert list(m["names"]) == ["time", "a.x", "b.n", "data.q"]
    # (scipy reads an empty text back as an empty array)
    assert [u if isinstance(u, str) else np.asarray(u).size * "?" for u in m["units"]] == ["s", "m", "", ""]
    assert m["time"].tolist() == data[:, 0].tolist()
    assert m["a"]["x"].tolist() == data[:, 1].tolist() and m["b"]["n"].tolist() == data[:, 2].tolist()
    assert isinstance(m["data"], np.ndarray)   # the instance named "data" is not a struct over it
    empty = res.write_mat(tmp_path / "e.mat", r[:0], {})
    assert loadmat(empty)["data"].shape == (0, 4)


def test_the_memory_recorder():
    rec = res.MemoryRecorder(NAMES, 4)
    assert rec.path is None and rec.background is False and rec.rows == 0 and rec.data.shape == (4, 3)
    rec.data[:2] = _rows(2)
    rec.rows = 2
    rec.flush()
    rec.close()
    s = rec.structured()
    assert len(s) == 2 and s["a.x"].tolist() == _rows(2)[:, 1].tolist()


# -- third session (issue 30): what the first run of results.py would not see ---------------

def _recording_mkstemp(monkeypatch, made):
    import tempfile

    original = tempfile.mkstemp

    def mkstemp(**kw):
        fd, name = original(**kw)
        made.append(name)
        return fd, name
    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)


def test_the_scratch_file_is_a_hidden_file_in_the_given_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(res, "ROWS_IN_MEMORY_MAX", 0)
    made: list = []
    _recording_mkstemp(monkeypatch, made)
    res.row_store(3, 2, tmp_path)
    (name,) = made
    p = res.Path(name)
    assert p.parent == tmp_path and p.name.startswith(".wmr-cosim-rows-") and p.suffix == ".f64"
    assert not p.exists()


def test_a_scratch_file_that_cannot_be_unlinked_is_removed_at_exit(tmp_path, monkeypatch):
    import atexit

    monkeypatch.setattr(res, "ROWS_IN_MEMORY_MAX", 0)
    at_exit, made = [], []
    _recording_mkstemp(monkeypatch, made)
    monkeypatch.setattr(atexit, "register", at_exit.append)
    unlink = os.unlink

    def refuse(path):   # as Windows refuses a mapped file
        raise PermissionError(errno.EACCES, "in use", path)
    monkeypatch.setattr(os, "unlink", refuse)
    a = res.row_store(3, 2, tmp_path)
    monkeypatch.setattr(os, "unlink", unlink)
    assert a.shape == (3, 2) and len(at_exit) == 1 and res.Path(made[0]).exists()
    del a
    at_exit[0]()
    assert not res.Path(made[0]).exists()
    assert not at_exit[0]()   # already gone: nothing to do, no error


def test_a_long_run_into_a_new_folder_keeps_its_rows_beside_its_csv(tmp_path, monkeypatch):
    # rows above ROWS_IN_MEMORY_MAX go to a scratch file in the CSV's folder, which the
    # recorder makes first (the default output folder results/ often does not exist yet)
    monkeypatch.setattr(res, "ROWS_IN_MEMORY_MAX", 0)
    made: list = []
    _recording_mkstemp(monkeypatch, made)
    rec = res.CsvRecorder(tmp_path / "new" / "r.csv", NAMES, UNITS, 4, background=False)
    assert [res.Path(m).parent for m in made] == [tmp_path / "new"] and rec.data.shape == (4, 3)
    rec.data[:] = _rows(4)
    rec.rows = 4
    rec.close()
    assert res.read_results(rec.path)["a.x"].tolist() == _rows(4)[:, 1].tolist()


def test_a_long_run_on_a_full_disk_names_the_csvs_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(res, "ROWS_IN_MEMORY_MAX", 0)

    def full(fd, off, n):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(os, "posix_fallocate", full)
    with pytest.raises(UserError, match=rf"^{tmp_path / 'out'}: not enough disk space for the run's 3 MiB"):
        res.CsvRecorder(tmp_path / "out" / "r.csv", NAMES, UNITS, 2 ** 17)


@pytest.mark.skipif(not hasattr(__import__("fcntl"), "F_GETPIPE_SZ"), reason="Linux only")
def test_the_writers_pipe_holds_a_whole_chunk(tmp_path):
    import fcntl

    rec = res.CsvRecorder(tmp_path / "r.csv", NAMES, UNITS, 4, background=True)
    try:
        assert fcntl.fcntl(rec._child.stdin.fileno(), fcntl.F_GETPIPE_SZ) == 1 << 20
    finally:
        rec.close()


def test_the_writer_process_ignores_the_users_python_environment(tmp_path, monkeypatch):
    # A PYTHONPATH (here another project's sitecustomize) must not change how the rows are
    # written: the writer runs isolated (-I).
    env = tmp_path / "env"
    env.mkdir()
    marker = tmp_path / "sitecustomize-ran"
    (env / "sitecustomize.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    monkeypatch.setenv("PYTHONPATH", str(env))
    rec = res.CsvRecorder(tmp_path / "r.csv", NAMES, UNITS, 4, background=True)
    rec.data[:4] = _rows(4)
    rec.rows = 4
    rec.close()
    assert not marker.exists() and res.read_results(rec.path)["a.x"].tolist() == _rows(4)[:, 1].tolist()


def test_the_reader_reads_every_character_of_the_first_row_as_float64(tmp_path):
    p = tmp_path / "r.csv"
    p.write_bytes(b"time [s],a.x [m]\n12.5,-3.25\n13.5,4.0\n")
    r = res.read_results(p)
    assert r.dtype == np.dtype([("time", "f8"), ("a.x", "f8")])
    assert r["time"].tolist() == [12.5, 13.5] and r["a.x"].tolist() == [-3.25, 4.0]
    p.write_bytes(b"time [s],a.x [m]\n")
    assert res.read_results(p).dtype == np.dtype([("time", "f8"), ("a.x", "f8")])


def test_the_mat_copy_keeps_reserved_and_long_names(tmp_path):
    from scipy.io import loadmat

    long_var = "a_variable_name_longer_than_matlabs_31_characters"
    names = ["time", "names.q", "units.r", "data.s", f"p.{long_var}", "z.w"]
    data = np.ascontiguousarray(np.column_stack([np.arange(3.0) + k for k in range(len(names))]))
    r = res.structured_view(data, names)
    m = loadmat(res.write_mat(tmp_path / "r.mat", r, {"z.w": "N"}), simplify_cells=True)
    assert list(m["names"]) == names and m["data"].tolist() == data.tolist()
    assert m["units"][-1] == "N"
    assert m["p"][long_var].tolist() == data[:, 4].tolist() and m["z"]["w"].tolist() == data[:, 5].tolist()


def test_names_with_commas_and_quotes_read_back(tmp_path):
    # FMI's array elements are named like "x[1,2]": the CSV quotes such a cell
    names = ["time", "p.x[1,2]", 'q."quoted"']
    rec = res.CsvRecorder(tmp_path / "r.csv", names, ["s", "m", None], 2, background=False)
    rec.data[:2] = [[0.0, 1.0, 2.0], [0.5, 1.5, 2.5]]
    rec.rows = 2
    rec.close()
    assert rec.path.read_bytes().splitlines()[0] == b'time [s],"p.x[1,2] [m]","q.""quoted"""'
    assert res.read_units(rec.path) == {"time": "s", "p.x[1,2]": "m", 'q."quoted"': None}
    r = res.read_results(rec.path)
    assert r.dtype.names == tuple(names) and r["p.x[1,2]"].tolist() == [1.0, 1.5]


def test_a_header_cell_with_a_carriage_return_inside_quotes_keeps_it(tmp_path):
    # a CSV written by another tool (RFC 4180 allows a line break inside a quoted cell)
    p = tmp_path / "r.csv"
    p.write_bytes(b'time [s],"odd\rname [m]"\n0.0,1.5\n')
    assert res.read_units(p) == {"time": "s", "odd\rname": "m"}
    assert res.read_results(p)["odd\rname"].tolist() == [1.5]


@pytest.mark.skipif(not hasattr(__import__("fcntl"), "F_GETPIPE_SZ"), reason="Linux only")
def test_without_fcntls_name_for_it_the_pipe_is_widened_by_linuxs_number(tmp_path, monkeypatch):
    import fcntl

    # F_SETPIPE_SZ is 1031 on Linux; a Python whose fcntl does not name it gets that number
    monkeypatch.delattr(fcntl, "F_SETPIPE_SZ")
    rec = res.CsvRecorder(tmp_path / "r.csv", NAMES, UNITS, 4, background=True)
    try:
        assert fcntl.fcntl(rec._child.stdin.fileno(), fcntl.F_GETPIPE_SZ) == 1 << 20
    finally:
        rec.close()
