"""The in-process backend: every run in this process, one after another (``workers=0``)."""
from __future__ import annotations

from wmr_cosim.sweep.model import Study
from wmr_cosim.sweep.worker import WorkerState, execute_run

from .base import Finished, Options


class SerialBackend:
    """Runs in this process, reusing one session's FMU instances (unless ``reuse`` is off),
    reading the study's files where they are on the client."""

    def __init__(self, study: Study, options: Options) -> None:
        self.study, self.reuse = study, options.reuse

    def run(self, todo: list[dict], finished: Finished) -> None:
        # A session of this call only, freed before returning (FMU instances left alive
        # until interpreter exit can abort it).
        from wmr_cosim.master.session import Session

        paths = self.study.file_paths
        with Session() as session:
            state = WorkerState(session=session, locate=lambda sha, name: paths[sha])
            for run in todo:
                finished(execute_run(run, reuse=self.reuse, state=state), None)
