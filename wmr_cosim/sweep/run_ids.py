"""Run ids and the shipped files: what identifies a run (contents, never paths), and the
system files and FMUs a study sends to its workers, read once and keyed by SHA-256.

A run id hashes the system label, the system file's content without its ``fmu`` paths and
``output``, the content of every FMU the run uses, the values, times and sample: moving the
files or editing a comment keeps it (a moved study resumes), changing an FMU or a parameter
does not (a rebuilt FMU with other bytes reruns).
"""
from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path

from wmr_cosim.master.errors import UserError

from .model import Study


def run_id(run: dict) -> str:
    """16 hex digits over what defines the run: contents, never paths (so a study moved to
    another folder or machine resumes; a rebuilt FMU with other bytes reruns)."""
    ident = {k: run[k] for k in ("system", "system_digest", "instance_fmus", "fmus", "values",
                                 "stop", "step", "metrics_from", "sample")}
    text = json.dumps(ident, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def ship(study: Study, path: Path, shas: dict[Path, str]) -> str:
    """Read ``path`` once into ``study.files`` (keyed by its SHA-256, which is returned)."""
    path = Path(path).resolve()
    sha = shas.get(path)
    if sha is None:
        try:
            data = path.read_bytes()
        except OSError as e:
            raise UserError(f"{study.path}: cannot read {path} ({e.strerror or e})") from None
        sha = shas[path] = hashlib.sha256(data).hexdigest()
        study.files.setdefault(sha, (path.name, data))
        study.file_paths.setdefault(sha, path)
    return sha


def system_digest(text: bytes) -> str:
    """SHA-256 of a system file's content as parsed, without its ``fmu`` entries (their
    contents are hashed instead) and ``output`` (a run of a study writes no CSV)."""
    doc = tomllib.loads(text.decode("utf-8"))
    doc.get("system", {}).pop("output", None)
    for spec in doc.get("instances", {}).values():
        if isinstance(spec, dict):
            spec.pop("fmu", None)
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()
