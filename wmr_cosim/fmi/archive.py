"""The .fmu zip archive: its modelDescription.xml, its members, its integrity, its binaries.

Every problem is an :class:`FmuError`, a one-line :class:`~wmr_cosim.errors.UserError` whose
message is phrased for a file the user gave (``where: <fmu> is not an FMU ...; what to do``);
``problem`` and ``detail`` let a caller that names the file otherwise (the SSP import, for an FMU
inside an archive) phrase it its own way.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

from wmr_cosim.errors import UserError

DESCRIPTION = "modelDescription.xml"

#: The values of :attr:`FmuError.problem`.
PROBLEMS = ("missing", "not-zip", "damaged", "no-description", "unreadable", "malformed",
            "no-binary", "invalid")


class FmuError(UserError):
    """An FMU file that cannot be read or used here.

    Attributes
    ----------
    problem : str
        One of :data:`PROBLEMS`.
    fmu : pathlib.Path
    detail : str
        The text of the exception behind it ("" if none).
    cause : Exception or None
        That exception.
    """

    def __init__(self, message: str, *, problem: str, fmu: Path, cause: Exception | None = None):
        super().__init__(message)
        self.problem, self.fmu, self.cause = problem, fmu, cause
        self.detail = "" if cause is None else str(cause)


@dataclass(frozen=True)
class Contents:
    """What a read takes out of the archive, in one opening."""

    description: bytes
    names: tuple[str, ...]


def read_contents(fmu: Path, where: str, *, test_crc: bool) -> Contents:
    """modelDescription.xml and the member names of ``fmu``; ``test_crc``: check every member's
    CRC too (a damaged archive then fails here, not mid-run)."""
    try:
        with zipfile.ZipFile(fmu) as z:
            xml = z.read(DESCRIPTION)
            damaged = z.testzip() if test_crc else None
            names = tuple(z.namelist())
    except zipfile.BadZipFile as e:
        what = "damaged" if "CRC" in str(e) else "not a zip archive"
        raise FmuError(f"{where}: {fmu} is not an FMU ({what}); point fmu to a .fmu file "
                       f"or rebuild it", problem="not-zip", fmu=fmu, cause=e) from None
    except KeyError as e:
        raise FmuError(f"{where}: {fmu} is not an FMU (no modelDescription.xml inside); "
                       f"point fmu to a .fmu file", problem="no-description", fmu=fmu, cause=e) from None
    except OSError as e:
        raise FmuError(f"{where}: cannot read {fmu} ({e}); check the file", problem="unreadable",
                       fmu=fmu, cause=e) from None
    if damaged is not None:
        raise FmuError(f"{where}: {fmu} is a damaged FMU archive (bad CRC of {damaged}); "
                       f"rebuild or download it again", problem="damaged", fmu=fmu)
    return Contents(xml, names)


def check_platform_binary(fmu: Path, names, model_identifier: str | None, where: str,
                          platform_name: str = "platform") -> None:
    """An :class:`FmuError` unless the members ``names`` of ``fmu`` hold the binary of this
    platform (``binaries/<platform>/<modelIdentifier><ext>``); the message lists the platforms
    it has. ``platform_name``: fmpy's name of this platform in the FMU's FMI version
    (:attr:`.kinds.Kind.platform`: ``platform``, e.g. linux64, or ``platform_tuple``, x86_64-linux)."""
    import fmpy
    from fmpy import sharedLibraryExtension

    platform = getattr(fmpy, platform_name)

    binary = f"binaries/{platform}/{model_identifier}{sharedLibraryExtension}"
    if binary in names:
        return
    have = sorted({n.split("/")[1] for n in names
                   if n.startswith("binaries/") and n.count("/") >= 2 and not n.endswith("/")})
    sources = any(n.startswith("sources/") and not n.endswith("/") for n in names)
    has = (f"it has binaries for {', '.join(have)}" if have else "it has no binaries") + (
        " and source code (compile it for this platform, e.g. `fmpy compile`)" if sources else "")
    raise FmuError(f"{where}: {fmu} has no binary for this platform ({binary} is missing); "
                   f"{has}; use an FMU built for {platform}", problem="no-binary", fmu=fmu)
