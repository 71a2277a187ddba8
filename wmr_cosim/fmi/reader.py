"""Read a .fmu once: its archive, its kind (through :mod:`.kinds`), its binary, its descriptions.

Two entry points, for the two reasons to read an FMU:

- :func:`read_fmu`, for an FMU about to run here (a system file's instance, a freshly built
  FMU): the file must exist, every member's CRC must be right, the kind must be one the
  project runs (:data:`.kinds.KINDS`), the binary for this platform must be there, and fmpy
  must parse the model description. Each failure is a one-line
  :class:`~wmr_cosim.errors.UserError` (:class:`.archive.FmuError`, :class:`.kinds.UnsupportedFmu`)
  that starts with the caller's ``where``.
- :func:`describe_fmu`, for an FMU whose interface is wanted (SSP export and import, the drivers
  of other hosts): the archive and its XML only; the kind is identified but not required
  (:attr:`Fmu.unsupported`; :meth:`Fmu.require_kind` raises it), nothing is checked against this
  platform, and fmpy is not needed.

Either way the result is an :class:`Fmu`, which also gives the facts the SSP code needs
(:attr:`Fmu.interface`: variables with units and declared types, base units, enumerations).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any
from xml.etree import ElementTree

from .archive import Contents, FmuError, check_platform_binary, read_contents
from .kinds import Kind, UnsupportedFeature, UnsupportedFmu, identify, refused_feature
from .variables import Interface, flatten_arrays, interface


class Fmu:
    """One FMU file as read by :func:`read_fmu` or :func:`describe_fmu`.

    Attributes
    ----------
    path : pathlib.Path
    root : xml.etree.ElementTree.Element
        The root of its modelDescription.xml.
    names : tuple of str
        The archive's members.
    kind : Kind or None
        Its kind, or None if the project does not run it (then :attr:`unsupported` says why).
    unsupported : UnsupportedFmu or None
    """

    def __init__(self, path: Path, root: ElementTree.Element, contents: Contents, kind: Kind | None,
                 unsupported: UnsupportedFmu | None):
        self.path, self.root, self.names = path, root, contents.names
        self.kind, self.unsupported = kind, unsupported
        self._model_description: Any = None
        self._interface: Interface | None = None
        #: FMI 3.0 array variables flattened into elements by :func:`read_fmu`, by name.
        self.arrays: list[str] = []

    @property
    def fmi_version(self) -> str | None:
        return self.root.get("fmiVersion")

    @property
    def model_name(self) -> str | None:
        return self.root.get("modelName")

    @property
    def description(self) -> str:
        return self.root.get("description") or ""

    @property
    def interface(self) -> Interface:
        """Variables, unit definitions and enumeration types (:func:`.variables.interface`)."""
        if self._interface is None:
            self._interface = interface(self.root)
        return self._interface

    @property
    def model_description(self):
        """fmpy's ``ModelDescription`` (parsed by :func:`read_fmu`; on first use otherwise)."""
        if self._model_description is None:
            self._model_description = _fmpy_description(self.path, str(self.path))
        return self._model_description

    def require_kind(self) -> Kind:
        """The kind, or the :class:`UnsupportedFmu` that says why there is none."""
        if self.unsupported is not None:
            raise self.unsupported
        return self.kind


def read_fmu(fmu: Path, where: str, interface: str | None = None) -> Fmu:
    """Check that ``fmu`` is an FMU the project can run here and read it (module docstring);
    ``interface`` asks for one interface type (:func:`.kinds.identify`).

    A missing path fails as "not found"; a folder fails as a file that cannot be read; a
    feature the master does not run (:func:`.kinds.refused_feature`) fails naming it."""
    fmu = Path(fmu)
    if not fmu.exists():
        raise FmuError(f"{where}: FMU file {fmu} not found; build it (wmr-cosim build) "
                       f"or fix the fmu path, which is relative to the system file",
                       problem="missing", fmu=fmu)
    contents = read_contents(fmu, where, test_crc=True)
    root = _parse(fmu, contents, where)
    kind = identify(root, fmu, where, interface)
    refused = refused_feature(root)
    if refused is not None:
        raise UnsupportedFeature(f"{where}: {fmu} cannot run here: {refused}")
    check_platform_binary(fmu, contents.names,
                          root.find(kind.interface).get("modelIdentifier"), where, kind.platform)
    result = Fmu(fmu, root, contents, kind, None)
    result._model_description = _fmpy_description(fmu, where)
    if kind.fmi3:   # arrays become one variable per element, named A[i,j]
        result.arrays = flatten_arrays(result._model_description)
    return result


def describe_fmu(fmu: Path) -> Fmu:
    """Read the interface of ``fmu`` (module docstring); its :attr:`Fmu.interface` is read at once.

    Messages start with the path. Anything but a file (a folder too) is "not found"; an
    OSError opening the archive (permission denied, ...) is raised as it is, for the caller's
    handling of OS errors."""
    fmu = Path(fmu)
    if not fmu.is_file():
        raise FmuError(f"{fmu}: FMU file not found; build the FMUs first or fix the path",
                       problem="missing", fmu=fmu)
    try:
        contents = read_contents(fmu, str(fmu), test_crc=False)
        root = _parse(fmu, contents, str(fmu))
    except FmuError as e:
        if e.problem == "unreadable":
            raise e.cause from None
        what = (f"malformed modelDescription.xml ({e.detail})" if e.problem == "malformed" else
                f"not an FMU (no modelDescription.xml in a zip): {e.detail}")
        raise FmuError(f"{fmu}: {what}", problem=e.problem, fmu=fmu, cause=e.cause) from e.cause
    try:
        kind, unsupported = identify(root, fmu), None
    except UnsupportedFmu as e:
        kind, unsupported = None, e
    result = Fmu(fmu, root, contents, kind, unsupported)
    result.interface  # noqa: B018 -- read now: a broken interface fails where it always did
    return result


def _parse(fmu: Path, contents: Contents, where: str) -> ElementTree.Element:
    try:
        return ElementTree.fromstring(contents.description)
    except ElementTree.ParseError as e:
        raise FmuError(f"{where}: {fmu} has a malformed modelDescription.xml ({e}); "
                       f"rebuild the FMU", problem="malformed", fmu=fmu, cause=e) from None


def _fmpy_description(fmu: Path, where: str):
    import fmpy  # deferred: importing fmpy costs time and is only needed here

    try:
        return fmpy.read_model_description(str(fmu), validate=False)
    except Exception as e:  # fmpy raises plain Exceptions on malformed descriptions
        msg = " ".join(str(e).split())
        raise FmuError(f"{where}: {fmu} has an invalid modelDescription.xml ({msg}); "
                       f"check it with `fmpy validate {fmu}`", problem="invalid", fmu=fmu,
                       cause=e) from None
