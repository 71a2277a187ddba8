"""The files of an SSP archive: an .ssp zip or an unpacked folder, and where they are extracted.

Sources (``source=`` of components, parameter sets and mappings) are relative URIs,
percent-decoded (``my%20model.fmu``) and resolved against the SSD that holds them. Absolute
URIs and paths, fragments and queries, and paths that leave the archive are refused.
"""
from __future__ import annotations

import posixpath
import shutil
import zipfile
from pathlib import Path
from urllib.parse import unquote, urlsplit

from .common import SSD_NAME, SspError


class Archive:
    """The files of an .ssp zip or of an unpacked folder, and where they are extracted to."""

    def __init__(self, ssp_path: Path, out_dir: Path):
        self.path, self.out_dir = ssp_path, out_dir
        self.zf = None
        if ssp_path.is_dir():
            if not (ssp_path / SSD_NAME).is_file():
                raise SspError(f"{ssp_path}: no {SSD_NAME} in this folder")
            return
        if not ssp_path.is_file():
            raise SspError(f"{ssp_path}: SSP file not found")
        try:
            self.zf = zipfile.ZipFile(ssp_path)
        except zipfile.BadZipFile as exc:
            raise SspError(f"{ssp_path}: not an SSP archive (not a zip)") from exc
        if SSD_NAME not in self.zf.namelist():
            self.zf.close()
            raise SspError(f"{ssp_path}: no {SSD_NAME} at the root of the archive")

    def close(self) -> None:
        if self.zf is not None:
            self.zf.close()

    def member(self, uri: str, base: str, err) -> str:
        """The archive member a relative URI names, seen from the file ``base``."""
        uri = uri.strip().replace("\\", "/")
        parts = urlsplit(uri)
        if parts.scheme or parts.netloc:
            raise err(f"source {uri!r} is an absolute URI; only relative sources inside the "
                      "archive are supported")
        if parts.fragment or parts.query:
            raise err(f"source {uri!r} has a fragment or query (a reference into another "
                      "document); only plain relative file sources are supported")
        path = unquote(parts.path)
        if not path:
            raise err("source is empty")
        if path.startswith("/"):
            raise err(f"source {uri!r} is an absolute path; only relative sources are supported")
        name = posixpath.normpath(posixpath.join(posixpath.dirname(base), path))
        if name == ".." or name.startswith("../"):
            raise err(f"source {uri!r} points outside the archive")
        return name

    def read(self, name: str, err) -> bytes:
        if self.zf is None:
            f = self.path / name
            if not f.is_file():
                raise err(f"{name!r} is not in the archive")
            return f.read_bytes()
        try:
            return self.zf.read(name)
        except KeyError:
            raise err(f"{name!r} is not in the archive") from None

    def extract(self, name: str, err) -> Path:
        dst = self.out_dir / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        if self.zf is None:
            src = self.path / name
            if not src.is_file():
                raise err(f"{name!r} is not in the archive")
            if src.resolve() != dst.resolve():
                shutil.copyfile(src, dst)
            return dst
        dst.write_bytes(self.read(name, err))
        return dst
