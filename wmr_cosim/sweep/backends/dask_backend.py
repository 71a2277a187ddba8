"""The Dask backend: runs on a ``LocalCluster`` of worker processes, or on an existing
scheduler (``--scheduler tcp://HOST:PORT``).

Each worker keeps one :class:`wmr_cosim.master.engine.Session` across its runs
(:func:`wmr_cosim.sweep.execute_run`).  What a worker gets (nothing by hand but this
client's wheel, ``pip install wmr_cosim-<version>-py3-none-any.whl``: no package index has
wmr-cosim, and the message for a worker without it names the wheel file or the ``pip wheel``
command, :func:`wmr_cosim.sweep.worker.install_advice`; see docs/sweeps.md, "Running on a cluster"): the study's
system files as text and its FMUs as bytes, read once on the client and keyed by their
SHA-256; a worker plugin (:func:`wmr_cosim.sweep.worker._files_plugin`, also run on workers
that join later) writes them under the worker's ``local_directory``
(``wmr-cosim-files/<sha256>/<file name>``), and a run names its files by hash only, so no
client path is used on a worker (:func:`wmr_cosim.master.system.load_system_text`).  The
task function and the checks are pickled by value (:data:`wmr_cosim.sweep.worker._WORKER_SOURCE`):
the scheduler needs only dask and distributed, and a worker that lacks wmr_cosim (or one of
its modules) or runs another wmr-cosim version fails the study at once with a one-line
:class:`wmr_cosim.master.errors.UserError` naming it, instead of dying on the task and
leaving the client waiting.  Every worker is checked before the first run
(:func:`check_workers`); a worker that joins later is checked by its first task.

A worker that dies takes only its running tasks with it; Dask reruns them elsewhere and
the table gets each run once.  A run whose workers keep dying (Dask's
``distributed.scheduler.allowed-failures``, default 3, then ``KilledWorker``) is an error
row.  With no worker on the scheduler for :data:`NO_WORKERS_TIMEOUT` seconds the study
stops with a message (what finished is in the table; rerun to resume).  Scheduler and
workers must run this client's Python minor version (checked: the task code is bytecode).

``dask`` and ``distributed`` are imported inside the functions: importing wmr_cosim.sweep
(the CLI, a serial study) does not load them.
"""
from __future__ import annotations

import os
import sys
import time
import uuid

from wmr_cosim.master.errors import UserError
from wmr_cosim.sweep.model import Study
from wmr_cosim.sweep.worker import (WORKER_MODULES, _files_plugin, _worker_functions, error_row,
                                    worker_problem)

from .base import Finished, Options

#: Seconds to wait for the first worker of a ``--scheduler`` cluster, and for the checks.
WORKER_WAIT_TIMEOUT = 30.0
#: Seconds a study waits with no worker on the scheduler before it stops.
NO_WORKERS_TIMEOUT = 60.0


class DaskBackend:
    """Runs as Dask tasks, one per run, keyed ``wmr-run-<run id>``."""

    def __init__(self, study: Study, options: Options) -> None:
        self.study, self.workers, self.scheduler = study, options.workers, options.scheduler

    def run(self, todo: list[dict], finished: Finished) -> None:
        from wmr_cosim import __version__

        client, cluster = self._connect()
        plugin = None
        futures: list = []
        try:
            if self.scheduler is not None:
                self._wait_for_a_worker(client)
            check_workers(client)
            plugin = f"wmr-cosim-files-{uuid.uuid4().hex[:12]}"
            self._ship_files(client, plugin, todo)
            _, task = _worker_functions()
            futures = client.map(task, todo, key=[f"wmr-run-{r['run_id']}" for r in todo],
                                 pure=False, version=__version__, modules=list(WORKER_MODULES))
            _collect(client, futures, todo, finished)
        finally:
            for f in futures:
                if not f.done():
                    f.cancel()
            if plugin is not None:
                try:
                    client.unregister_worker_plugin(plugin)
                except Exception:  # the scheduler may be gone; it forgets the plugin with it
                    pass
            client.close()
            if cluster is not None:
                cluster.close()

    def _connect(self):
        """(client, the LocalCluster started for it, or None on an existing scheduler)."""
        from distributed import Client, LocalCluster

        if self.scheduler is None:
            n = self.workers if self.workers else (os.cpu_count() or 1)
            # The scheduler serves HTTP (health, metrics) even without a dashboard, by default
            # on port 8787: loopback and a port the OS chooses, so a second study or another
            # cluster holding 8787 is no "Port 8787 is already in use" warning.
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address="127.0.0.1:0",
                                   scheduler_kwargs={"dashboard": False}, silence_logs=40)
            return Client(cluster), cluster
        try:
            return Client(self.scheduler, timeout=10), None
        except (OSError, TimeoutError) as e:
            raise UserError(f"--scheduler {self.scheduler}: cannot connect ({e}); check the "
                            f"address (tcp://HOST:PORT) and that the scheduler runs") from None

    def _wait_for_a_worker(self, client) -> None:
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_TIMEOUT)
        except TimeoutError:
            raise UserError(f"--scheduler {self.scheduler}: no Dask worker connected within "
                            f"{WORKER_WAIT_TIMEOUT:g} s; start one with `dask worker "
                            f"{self.scheduler}` (docs/sweeps.md: Running on a cluster)") from None

    def _ship_files(self, client, plugin: str, todo: list[dict]) -> None:
        """Register the plugin that writes the files of ``todo`` on every worker."""
        files = {sha: self.study.files[sha] for run in todo for sha in run["files"]}
        try:
            client.register_plugin(_files_plugin(files), name=plugin)
        except Exception as e:
            raise UserError(f"cannot ship the study's {len(files)} files to the Dask workers "
                            f"({type(e).__name__}: {e})") from e


def _collect(client, futures: list, todo: list[dict], finished: Finished) -> None:
    """Hand each finished run's row to ``finished``; stop with a :class:`UserError` on a
    worker that cannot run the study, or when the cluster has had no worker for
    :data:`NO_WORKERS_TIMEOUT` seconds."""
    from distributed import as_completed

    from wmr_cosim import __version__

    run_of = {f.key: run for f, run in zip(futures, todo)}
    pending = as_completed(futures)
    watch = _ClusterWatch(client)
    while not pending.is_empty():
        watch.check(pending)
        batch = pending.next_batch(block=False)
        if not batch:
            time.sleep(0.02)
            continue
        for fut in batch:
            run = run_of[fut.key]
            if fut.status in ("lost", "pending"):
                # Finished, but its result died with its worker before we fetched it: Dask
                # runs it again, and it comes back here once more (still one row).
                pending.add(fut)
                continue
            if fut.status == "cancelled":
                raise UserError(f"run {run['run_id']} ({run['system']}) was cancelled by the "
                                f"Dask scheduler; rerun to resume (finished runs are kept)")
            row = _row_of(fut, run)
            del run_of[fut.key]
            fut.release()
            if "__worker_problem__" in row:
                addr, info = row["__worker_problem__"]
                raise UserError(worker_problem(addr, info, __version__))
            finished(row, client)


def _row_of(fut, run: dict) -> dict:
    """The row of a finished task; an error row if its workers kept dying."""
    from distributed import KilledWorker

    try:
        return fut.result()
    except KilledWorker:
        return error_row(run, "KilledWorker: its worker died every time it ran it "
                              "(Dask's allowed-failures); a crash in an FMU?")
    except Exception as exc:
        text = " ".join(str(exc).split())[:300]
        raise UserError(f"run {run['run_id']} ({run['system']}) failed on the cluster: "
                        f"{type(exc).__name__}: {text}") from exc


class _ClusterWatch:
    """The cluster, looked at once a second while runs are pending: a worker that joined
    gets its Python checked (before its first task); a lost scheduler, or no worker for
    :data:`NO_WORKERS_TIMEOUT` seconds, stops the study."""

    def __init__(self, client) -> None:
        self.client = client
        self.last_check = time.monotonic()
        self.no_workers_since: float | None = None
        self.known = set(client.nthreads())

    def check(self, pending) -> None:
        now = time.monotonic()
        if now - self.last_check < 1.0:
            return
        self.last_check = now
        try:
            workers = set(self.client.nthreads())
            if workers - self.known:   # a worker joined: its Python, before its first task
                _check_pythons(self.client)
                self.known |= workers
        except UserError:
            raise
        except Exception as e:
            raise UserError(f"lost the Dask scheduler ({type(e).__name__}: {e}); the "
                            f"finished runs are in the table, rerun to resume") from None
        if workers:
            self.no_workers_since = None
        elif self.no_workers_since is None:
            self.no_workers_since = now
        elif now - self.no_workers_since > NO_WORKERS_TIMEOUT:
            raise UserError(f"no Dask worker on the scheduler for {NO_WORKERS_TIMEOUT:g} s "
                            f"({pending.count()} runs not done); start workers and rerun: "
                            f"the finished runs are in the table")


# ---------------------------------------------------------------------------------------
# The checks of the workers


def check_workers(client) -> dict[str, dict]:
    """Check the cluster before the first run: raise a :class:`UserError` naming the
    scheduler or the first worker whose Python minor version differs from this client's
    (the task code goes to them as bytecode), then the first worker that cannot import
    :data:`WORKER_MODULES` or runs another wmr-cosim version.  Returns the workers' probe
    answers by address."""
    from wmr_cosim import __version__

    _check_pythons(client)
    probe, _ = _worker_functions()
    try:
        answers = client.run(probe, list(WORKER_MODULES), on_error="return",
                             callback_timeout=WORKER_WAIT_TIMEOUT)
    except (OSError, TimeoutError) as e:
        raise UserError(f"the Dask workers did not answer the wmr-cosim check within "
                        f"{WORKER_WAIT_TIMEOUT:g} s ({type(e).__name__}: {e})") from None
    problems = []
    for addr, info in sorted(answers.items()):
        if isinstance(info, BaseException):
            problems.append(f"Dask worker {addr} could not run the wmr-cosim check "
                            f"({type(info).__name__}: {info})")
        else:
            msg = worker_problem(addr, info, __version__)
            if msg:
                problems.append(msg)
    if problems:
        more = f" (and {len(problems) - 1} more workers)" if len(problems) > 1 else ""
        raise UserError(" ".join(problems[0].split()) + more)
    return answers


def _check_pythons(client) -> None:
    """Raise a :class:`UserError` naming the scheduler or the first worker whose Python
    minor version is not this client's (Dask's own version report, no code sent)."""
    versions = client.get_versions(check=False)
    here = sys.version.split()[0]
    hosts = [("the Dask scheduler", versions["scheduler"])]
    hosts += [(f"Dask worker {a}", v) for a, v in sorted(versions["workers"].items())]
    for who, v in hosts:
        py = str(v.get("host", {}).get("python", "?")).split(".final")[0]
        if py.split(".")[:2] != here.split(".")[:2]:
            raise UserError(f"{who} runs Python {py} but this client runs Python {here}; use "
                            f"the same Python {'.'.join(here.split('.')[:2])} on the client, "
                            f"the scheduler and every worker (the study's task code goes to "
                            f"them as bytecode; docs/sweeps.md: Running on a cluster)")
