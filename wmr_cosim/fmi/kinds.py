"""The FMI versions and interface types the project runs, in one table, and what an FMU is.

:data:`KINDS` lists every (FMI version, interface type) pair the project supports; today one,
FMI 2.0 co-simulation. :func:`identify` tells which of them a modelDescription.xml root is, or
raises :class:`UnsupportedFmu`, a one-line :class:`~wmr_cosim.errors.UserError` naming the file
and saying what is supported; :func:`kind_of` does the same for an fmpy ``ModelDescription``.

Supporting another kind (FMI 3.0 co-simulation, FMI 2.0 Model Exchange) starts with an entry
in :data:`KINDS`: the reader, the messages and the slave class follow from it. What it does not
give is the master's transfer calls, which are the FMI 2.0 C API (``fmi2GetReal``, ...; see
:mod:`wmr_cosim.master.instance`), and, for Model Exchange, an integrator.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from xml.etree import ElementTree

from wmr_cosim.errors import UserError


@dataclass(frozen=True)
class Kind:
    """One FMI version and interface type the project runs."""

    #: The modelDescription's ``fmiVersion``.
    fmi_version: str
    #: The modelDescription element of the interface type.
    interface: str
    #: How messages name the interface type.
    interface_label: str
    #: fmpy's ``ModelDescription`` attribute holding that element.
    description_attribute: str
    #: fmpy's class that drives an FMU of this kind, as ``module:class``.
    slave: str

    @property
    def label(self) -> str:
        return f"FMI {self.fmi_version} {self.interface_label}"

    def slave_class(self):
        module, _, name = self.slave.partition(":")
        return getattr(importlib.import_module(module), name)


#: Every kind the project supports, the preferred first.
KINDS: tuple[Kind, ...] = (
    Kind(fmi_version="2.0", interface="CoSimulation", interface_label="co-simulation",
         description_attribute="coSimulation", slave="fmpy.fmi2:FMU2Slave"),
)

#: What messages say the project runs, e.g. "FMI 2.0 co-simulation".
SUPPORTED = " or ".join(k.label for k in KINDS)

#: The interface elements an FMI modelDescription may have (named when none is supported).
#: "CoSimulation" is left out of the list a message shows: it is what is missing then.
OTHER_INTERFACES = ("ModelExchange",)


class UnsupportedFmu(UserError):
    """An FMU of an FMI version or an interface type that is not in :data:`KINDS`.

    Attributes
    ----------
    fmu : str
        The file, as the message names it.
    version : str or None
        Its ``fmiVersion``.
    interfaces : list of str
        The interface elements it has (of :data:`OTHER_INTERFACES`).
    problem : str
        ``"version"`` (no supported kind has this FMI version) or ``"interface"``.
    """

    def __init__(self, fmu, version: str | None, interfaces: list[str], where: str = ""):
        self.fmu, self.version, self.interfaces = str(fmu), version, list(interfaces)
        self.problem = "interface" if _of_version(version) else "version"
        text = self.advice(self.fmu)
        super().__init__(f"{where}: {text}" if where else text)

    def advice(self, name: str) -> str:
        """The message for a file the user gave (a system file's ``fmu``): says what to do."""
        if self.problem == "version":
            return (f"{name} is an FMI {self.version} FMU; this master runs {SUPPORTED} FMUs only; "
                    f"export it as {SUPPORTED}")
        return (f"{name} supports {' and '.join(self.interfaces) or 'no FMI kind'} but not "
                f"{_wanted(self.version)}; export it as an {SUPPORTED} FMU")

    def brief(self, name: str) -> str:
        """The message for a file inside another one (an FMU in an SSP archive)."""
        if self.problem == "version":
            return f"{name} is an FMI {self.version} FMU; wmr-cosim runs {SUPPORTED} FMUs"
        return (f"{name} has no {_wanted(self.version)} interface (Model Exchange only); wmr-cosim "
                f"runs {SUPPORTED} FMUs")


def _of_version(version: str | None) -> list[Kind]:
    return [k for k in KINDS if k.fmi_version == version]


def _wanted(version: str | None) -> str:
    return " or ".join(k.interface_label for k in _of_version(version))


def identify(root: ElementTree.Element, fmu, where: str = "") -> Kind:
    """The kind of the FMU whose modelDescription.xml root is ``root``; ``fmu`` names the file
    in the message of the :class:`UnsupportedFmu` raised for any other (``where`` before it)."""
    version = root.get("fmiVersion")
    for kind in _of_version(version):
        if root.find(kind.interface) is not None:
            return kind
    raise UnsupportedFmu(fmu, version, [i for i in OTHER_INTERFACES if root.find(i) is not None],
                         where)


def kind_of(md, fmu="the FMU") -> Kind:
    """:func:`identify` for an fmpy ``ModelDescription``."""
    for kind in _of_version(md.fmiVersion):
        if getattr(md, kind.description_attribute, None) is not None:
            return kind
    present = [i for i in OTHER_INTERFACES
               if getattr(md, i[0].lower() + i[1:], None) is not None]
    raise UnsupportedFmu(fmu, md.fmiVersion, present)
