"""Fixtures for the study tests: the FMUs built into a tmp folder, system files that use
them, and a writer of study files."""
from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FMUS = ["Trajectory", "WmrPlant", "Disturbance", "IafcController", "AfcController", "FlController"]
SYSTEMS = ["iafc_circle", "afc_circle", "fl_circle"]


@pytest.fixture(scope="session")
def sweep_dirs(tmp_path_factory) -> tuple[Path, Path]:
    """(FMU folder, folder of the shipped circle systems pointing at those FMUs)."""
    from wmr_cosim.fmus.build import build_all

    base = tmp_path_factory.mktemp("sweep_env")
    fmus = base / "fmus"
    build_all(fmus, names=FMUS)
    systems = base / "systems"
    systems.mkdir()
    for name in SYSTEMS:
        text = (ROOT / "systems" / f"{name}.toml").read_text()
        text = text.replace("../build/fmus/", fmus.as_posix() + "/")
        (systems / f"{name}.toml").write_text(text)
    return fmus, systems


@pytest.fixture
def write_study(tmp_path, sweep_dirs):
    """Write a study file into tmp_path; ``{systems}`` and ``{fmus}`` are replaced by the
    folders of ``sweep_dirs``, ``{out}`` by tmp_path."""
    fmus, systems = sweep_dirs

    def write(text: str, name: str = "study.toml") -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text).replace("{systems}", systems.as_posix())
                        .replace("{fmus}", fmus.as_posix()).replace("{out}", tmp_path.as_posix()))
        return path

    return write


#: 2 controllers x 5 constant amplitudes x 2 frequencies = 20 runs of 1 s.
STUDY_20 = """
    [study]
    stop = 1.0
    metrics_from = 0.5
    output = "{out}/%s"

    [systems]
    IAFC = "{systems}/iafc_circle.toml"
    "F&L" = "{systems}/fl_circle.toml"

    [parameters.constant]
    set = ["disturbance.constant_r", "disturbance.constant_l"]
    linspace = [0.0, 12.0, 5]

    [parameters.frequency]
    set = "disturbance.harmonic_frequency"
    values = [0.5, 2.0]
"""


#: A LocalCluster's scheduler serves HTTP (health, metrics) even without a dashboard, by default
#: on port 8787 of its host: when that port is taken (another cluster, another test run) distributed
#: warns "Port 8787 is already in use", an error under pytest's warnings filter (issue 30: seen
#: failing test_a_scheduler_without_workers_fails_with_a_message). Loopback, a port the OS chooses.
LOOPBACK_HTTP = {"dashboard_address": "127.0.0.1:0", "scheduler_kwargs": {"dashboard": False}}


def study_text(text: str, out: Path, systems: Path, fmus: Path | None = None) -> str:
    text = textwrap.dedent(text).replace("{systems}", systems.as_posix()).replace("{out}", out.as_posix())
    return text.replace("{fmus}", fmus.as_posix()) if fmus is not None else text


def _have_pyarrow() -> bool:
    from wmr_cosim.sweep import _have_pyarrow as have

    return have()


#: Tests that read or write Parquet tables (the `parquet` extra; CI installs it).
needs_pyarrow = pytest.mark.skipif(not _have_pyarrow(),
                                   reason="needs pyarrow for Parquet study tables: pip install 'wmr-cosim[parquet]'")


@pytest.fixture(scope="session")
def serial_reference(tmp_path_factory, sweep_dirs):
    """STUDY_20 executed serially in this process, fresh instances per run: {run_id: row}.

    Run ids hash contents, not paths: a copy of the same FMUs and system files elsewhere (on
    a worker, or in another test's folder) gives the same ids."""
    from wmr_cosim.sweep import run_study

    fmus, systems = sweep_dirs
    tmp = tmp_path_factory.mktemp("sweep_serial")
    path = tmp / "study.toml"
    path.write_text(study_text(STUDY_20 % "serial.parquet", tmp, systems))
    res = run_study(path, workers=0, reuse=False, figure=False)
    assert res.executed == 20 and res.failed == 0
    return {r["run_id"]: r for r in res.rows}


def same_rows(rows, reference):
    """Every run of the reference exactly once, with equal metrics."""
    from wmr_cosim.sweep import METRIC_COLUMNS

    ids = [r["run_id"] for r in rows]
    assert len(ids) == len(set(ids)), "a run is in the table twice"
    assert set(ids) == set(reference)
    for r in rows:
        ref = reference[r["run_id"]]
        assert r["status"] == "ok", r["message"]
        for c in [c for cols in METRIC_COLUMNS.values() for c in cols] + ["system", "constant", "frequency"]:
            assert r[c] == ref[c], (r["run_id"], c, r[c], ref[c])


@pytest.fixture(scope="session")
def cluster_venvs(tmp_path_factory):
    """The wheel built from this checkout; a venv with only it (and its dependencies), and
    one with only dask, distributed and numpy. Made once per test session (~25 s)."""
    from .cluster import make_venvs

    return make_venvs(tmp_path_factory.mktemp("cluster_venvs"))


@pytest.fixture
def dask_cluster(tmp_path):
    """A :class:`tests.sweep.cluster.Cluster` under tmp_path; every process it started is
    ended when the test ends, passed or not."""
    from .cluster import Cluster

    cluster = Cluster(tmp_path / "cluster")
    try:
        yield cluster
    finally:
        cluster.close()
