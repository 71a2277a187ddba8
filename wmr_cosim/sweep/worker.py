"""What runs one run on a worker (or in this process): :func:`execute_run`, the
:class:`WorkerState` a process keeps across its runs, and the code shipped to Dask workers
pickled by value (:data:`_WORKER_SOURCE`: the probe, the task and the files plugin) with
:func:`worker_problem`, the one line on what a probe's answer says is wrong.

Each process keeps one :class:`wmr_cosim.master.engine.Session`: it loads each FMU once and
resets and re-initialises its instances for the next run instead of unpacking and
instantiating them again (``reuse=False`` instantiates per run, as ``wmr-cosim run`` does).
"""
from __future__ import annotations

import math
import os
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from wmr_cosim.master.errors import SystemWarning, UserError

from .expand import with_fmus
from .metrics import METRIC_COLUMNS, compute_metrics

if TYPE_CHECKING:
    from wmr_cosim.master.session import Session

#: Folder under a Dask worker's ``local_directory`` holding the shipped files
SHIPPED_DIR = "wmr-cosim-files"
#: What :func:`execute_run` imports on a worker; each is tried by the probe
#: (:func:`wmr_cosim.sweep.backends.dask_backend.check_workers`).
WORKER_MODULES = ("wmr_cosim", "wmr_cosim.sweep", "wmr_cosim.master.engine",
                  "wmr_cosim.master.system", "wmr_cosim.components.metrics", "fmpy", "pythonfmu")


@dataclass
class WorkerState:
    """What a process keeps across the runs it executes."""

    #: The FMUs loaded once, reset and re-initialised for each run
    session: Session
    #: ``locate(sha256, file name)``: the path of a shipped file here (on a Dask worker: where
    #: the files plugin wrote it; in process: the client's file)
    locate: Callable[[str, str], Path]
    #: The systems loaded so far, by the hashes of their files
    systems: dict = field(default_factory=dict)
    #: Runs executed
    runs: int = 0


#: This process's state (a Dask worker's), made by its first run and kept for its lifetime
_STATE: WorkerState | None = None
_STATE_LOCK = threading.Lock()


def _worker_state() -> WorkerState:
    global _STATE
    if _STATE is None:
        from wmr_cosim.master.session import Session

        _STATE = WorkerState(session=Session(), locate=_shipped_file)
        if _in_dask_worker():
            import atexit

            atexit.register(_exit_without_finalization)
    return _STATE


def _shipped_file(sha: str, name: str) -> Path:
    """Where the files plugin put a shipped file on this Dask worker."""
    from distributed import get_worker

    path = Path(get_worker().local_directory) / SHIPPED_DIR / sha / name
    if not path.is_file():
        raise RuntimeError(f"{name} (sha256 {sha[:12]}) was not shipped to this worker "
                           f"({path} is missing)")
    return path


def _in_dask_worker() -> bool:
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return False
    return True


def _exit_without_finalization() -> None:
    """A Dask worker process that ran pythonfmu FMUs aborts in interpreter finalization
    ("free(): corrupted unsorted chunks"; the FMUs ran on the worker's executor thread).
    Its work is done when atexit runs: remove the extracted FMUs and leave at once."""
    from wmr_cosim.master.instance import remove_extracted as _remove_extracted

    _remove_extracted()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def execute_run(run: dict, reuse: bool = True, state: WorkerState | dict | None = None) -> dict:
    """Simulate one run of a study and return its table row (what a Dask task runs).

    The run names its system file and FMUs by content hash (``run["files"]``);
    ``state.locate(sha, name)`` gives each one's path (on a Dask worker: the files the
    plugin shipped; serially: the client's files).  With ``reuse`` the
    :class:`wmr_cosim.master.engine.Session` and loaded systems of ``state`` (default: this
    worker process's, kept for its lifetime) are reused; without, every instance is made
    and freed as in ``wmr-cosim run``.  A dict with the fields of :class:`WorkerState` (the
    form before it) is taken too.
    """
    with _STATE_LOCK:
        if state is None:
            state = _worker_state()
        elif isinstance(state, dict):
            state = WorkerState(**state)
        # A file that is not there is the cluster's problem, not the run's: raised, no row.
        files = {sha: state.locate(sha, name) for sha, name in run["files"].items()}
        t0 = time.perf_counter()
        row = {"run_id": run["run_id"], "system": run["system"], "sample": run["sample"],
               **run["params"]}
        try:
            system = _system_of(run, files, state, reuse)
            res = system.run(stop_time=run["stop"], step=run["step"], values=run["values"],
                             out=False, progress=False,
                             session=state.session if reuse else None)
            row.update(compute_metrics(res, run["metrics"], run["roles"], run["metrics_from"]))
            row["status"], row["message"] = "ok", ""
            row["setup_time"], row["loop_time"] = system.stats.setup_time, system.stats.loop_time
        except Exception as e:  # one failing run is a row, never the end of the study
            row.update({c: math.nan for m in run["metrics"] for c in METRIC_COLUMNS[m]})
            text = str(e) if isinstance(e, UserError) else f"{type(e).__name__}: {e}"
            row["status"], row["message"] = "error", " ".join(text.split())[:500]
            row["setup_time"] = row["loop_time"] = math.nan
        row["wall_time"] = time.perf_counter() - t0
        row["worker"] = f"{os.uname().nodename}:{os.getpid()}"
        state.runs += 1
        # Plain Python values only (no numpy scalars): the row may pass through a scheduler
        # that has nothing but dask installed.
        return {k: (float(v) if isinstance(v, float) else v) for k, v in row.items()}


def _system_of(run: dict, files: dict[str, Path], state: WorkerState, reuse: bool):
    """The system of ``run``, from its shipped files (loaded once per process with ``reuse``)."""
    from wmr_cosim.master.system import load_system_text

    key = (run["system_sha"], tuple(sorted(run["instance_fmus"].items())),
           tuple(sorted(run["fmus"].items())))
    system = state.systems.get(key) if reuse else None
    if system is None:
        text = files[run["system_sha"]].read_text(encoding="utf-8")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SystemWarning)
            system = load_system_text(
                text, run["system_file"],
                {n: files[sha] for n, sha in run["instance_fmus"].items()})
        system = with_fmus(system, {n: files[sha] for n, sha in run["fmus"].items()})
        if reuse:
            state.systems[key] = system
    return system


def error_row(run: dict, message: str) -> dict:
    """The row of a run that returned none (its workers kept dying): status "error"."""
    row = {"run_id": run["run_id"], "system": run["system"], "sample": run["sample"],
           **run["params"], "status": "error", "message": message, "worker": ""}
    row.update({c: math.nan for m in run["metrics"] for c in METRIC_COLUMNS[m]})
    row.update(wall_time=math.nan, setup_time=math.nan, loop_time=math.nan)
    return row


# ---------------------------------------------------------------------------------------
# What is shipped to Dask workers: compiled from text, so pickled by value

#: The code a worker runs outside wmr_cosim: the probe, the task that calls
#: :func:`execute_run`, and the worker plugin that writes the shipped files.  It is compiled
#: from this text into a namespace of its own (:func:`_worker_code`), so cloudpickle pickles
#: it *by value* and with no path of this machine in it: the scheduler and a worker unpickle
#: it without importing wmr_cosim, and the import happens inside, where a failure becomes an
#: answer.  (A pickled reference to ``wmr_cosim.sweep.execute_run`` that a worker
#: cannot import breaks the worker's connection instead: the worker dies, the scheduler
#: waits for another one, and the client waits forever.)
_WORKER_SOURCE = """
from distributed.diagnostics.plugin import WorkerPlugin


def probe(modules):
    import importlib, os, socket, sys

    info = {"host": socket.gethostname(), "pid": os.getpid(), "python": sys.version.split()[0],
            "version": None, "module": None, "missing": None, "error": None}
    for m in modules:
        try:
            importlib.import_module(m)
        except Exception as e:   # ImportError, or a module that fails as it imports
            info.update(module=m, missing=getattr(e, "name", None) or m,
                        error=f"{type(e).__name__}: {e}")
            break
    else:
        info["version"] = getattr(sys.modules["wmr_cosim"], "__version__", None)
    return info


def task(run, version, modules):
    info = probe(modules)
    if info["missing"] or info["version"] != version:
        from distributed import get_worker

        return {"__worker_problem__": (get_worker().address, info)}
    from wmr_cosim.sweep import execute_run

    return execute_run(run)


class WmrCosimFiles(WorkerPlugin):
    # Writes {sha256: (name, bytes)} to <local_directory>/<folder>/<sha256>/<name>.
    def __init__(self, files, folder):
        self.files, self.folder = files, folder

    def setup(self, worker):
        import os
        from pathlib import Path

        root = Path(worker.local_directory) / self.folder
        for sha, (name, data) in (self.files or {}).items():
            target = root / sha / name
            if target.is_file() and target.stat().st_size == len(data):
                continue   # content-addressed: there already (an earlier study)
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_name(f".{name}.{os.getpid()}.tmp")
            tmp.write_bytes(data)
            os.replace(tmp, target)
        self.files = None   # on disk now; the scheduler keeps the bytes for later workers
"""


def _worker_code() -> dict:
    """The namespace of :data:`_WORKER_SOURCE` (compiled anew: nothing of it is importable)."""
    ns: dict = {"__name__": "wmr_cosim_worker_code"}
    exec(compile(_WORKER_SOURCE, "<wmr-cosim worker code>", "exec"), ns)
    return ns


def _worker_functions():
    """(probe, task) of :data:`_WORKER_SOURCE`: ``probe(modules)`` imports each module and
    answers host, pid, Python, the wmr-cosim version or the first module that failed;
    ``task(run, version, modules)`` probes, then returns :func:`execute_run`'s row, or
    ``{"__worker_problem__": (worker address, probe answer)}``."""
    ns = _worker_code()
    return ns["probe"], ns["task"]


def _files_plugin(files: dict[str, tuple[str, bytes]]):
    """A worker plugin writing ``{sha256: (name, bytes)}`` to
    ``<local_directory>/wmr-cosim-files/<sha256>/<name>`` on every worker, now and on each
    one that joins later (a restarted one too).  Pickled by value (see
    :data:`_WORKER_SOURCE`): it unpickles on a worker without wmr_cosim, which then fails
    its check, not its start."""
    return _worker_code()["WmrCosimFiles"](files, SHIPPED_DIR)


def worker_problem(address: str, info: dict, version: str) -> str | None:
    """One line on what is wrong with a worker, from its probe ``info``; None if nothing."""
    where = (f"Dask worker {address} (host {info.get('host')}, pid {info.get('pid')}, "
             f"Python {info.get('python')})")
    if info.get("missing"):
        return (f"{where} cannot import {info['module']} ({info['error']}); install this client's "
                f"wmr-cosim {version} in the worker's environment: {install_advice(version)} "
                f"(docs/sweeps.md: Running on a cluster)")
    if info.get("version") != version:
        return (f"{where} runs wmr-cosim {info.get('version')} but this client runs "
                f"wmr-cosim {version}; install the client's on every worker: {install_advice(version)}")
    return None


def wheel_name(version: str) -> str:
    """The file name of wmr-cosim's wheel (pure Python: one wheel for every platform)."""
    return f"wmr_cosim-{version}-py3-none-any.whl"


def install_advice(version: str, direct_url: str | None = None) -> str:
    """How to put this client's wmr-cosim on a worker, in words that work: no package index has
    wmr-cosim, so from the wheel this client was installed from (its ``direct_url.json``, PEP
    610), else one built from the checkout it was installed from (``pip wheel``). ``direct_url``:
    that file's text (default: read from this installation)."""
    import json
    from urllib.parse import unquote, urlparse

    if direct_url is None:
        from importlib.metadata import distributions

        # the first record there is (a checkout's wmr_cosim.egg-info on sys.path has none)
        direct_url = next((text for d in distributions(name="wmr-cosim")
                           if (text := d.read_text("direct_url.json"))), None)
    wheel = wheel_name(version)
    try:
        url = json.loads(direct_url or "{}").get("url", "")
    except ValueError:
        url = ""
    where = unquote(urlparse(url).path) if url.startswith("file://") else ""
    if where.endswith(".whl"):
        return f"copy {where} to the worker and run `pip install {Path(where).name}` there"
    if where:
        return (f"build the wheel with `pip wheel --no-deps {where} -w dist`, copy "
                f"dist/{wheel} to the worker and run `pip install {wheel}` there")
    return f"copy the wheel this client was installed from ({wheel}) to the worker and run `pip install {wheel}` there"
