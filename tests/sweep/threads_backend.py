"""A third execution backend, as a new one is added: this file and one registry entry
(``BACKENDS["threads"] = ThreadPoolBackend``, which tests/sweep/test_backends.py makes).

The runs go to a thread pool in this process, finishing in any order; they share one
session (execute_run takes them one at a time).
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor, as_completed

from wmr_cosim.sweep import Options, Study, WorkerState, execute_run


class ThreadPoolBackend:
    def __init__(self, study: Study, options: Options) -> None:
        self.study, self.reuse = study, options.reuse
        self.threads = options.workers or 2

    def run(self, todo: list[dict], finished) -> None:
        from wmr_cosim.master.session import Session

        paths = self.study.file_paths
        with Session() as session, ThreadPoolExecutor(self.threads) as pool:
            state = WorkerState(session=session, locate=lambda sha, name: paths[sha])
            futures = [pool.submit(execute_run, run, self.reuse, state) for run in todo]
            for f in as_completed(futures):
                finished(f.result(), None)
