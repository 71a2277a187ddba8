"""The FMI versions and interface types the project runs, in one table, and what an FMU is.

:data:`KINDS` lists every (FMI version, interface type) pair the project supports: FMI 2.0 and
3.0, co-simulation and Model Exchange. :func:`identify` tells which of them a
modelDescription.xml root is (co-simulation first when an FMU has both, unless the caller asks
for an interface), or raises :class:`UnsupportedFmu`, a one-line
:class:`~wmr_cosim.errors.UserError` naming the file and saying what is supported;
:func:`kind_of` does the same for an fmpy ``ModelDescription``. :func:`refused_feature` names
what of FMI 3.0 the master does not run (clocks, Scheduled Execution only); arrays are
flattened to one variable per element (:func:`.variables.flatten_arrays`).

Each kind says which fmpy class drives it and which adapter of the master runs it
(:attr:`Kind.adapter`: ``"fmi2-cs"``, the master's fast FMI 2.0 transfer calls, or
``"generic"``, the adapters over fmpy's own methods in :mod:`wmr_cosim.master.adapters`).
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
    #: Which adapter of the master runs it (module docstring).
    adapter: str = "generic"

    @property
    def platform(self) -> str:
        """fmpy's attribute naming this platform's binaries folder in FMUs of this version."""
        return "platform_tuple" if self.fmi3 else "platform"

    @property
    def model_exchange(self) -> bool:
        return self.interface == "ModelExchange"

    @property
    def fmi3(self) -> bool:
        return self.fmi_version == "3.0"

    @property
    def label(self) -> str:
        return f"FMI {self.fmi_version} {self.interface_label}"

    def slave_class(self):
        module, _, name = self.slave.partition(":")
        return getattr(importlib.import_module(module), name)


#: Every kind the project supports, the preferred first.
KINDS: tuple[Kind, ...] = (
    Kind(fmi_version="2.0", interface="CoSimulation", interface_label="co-simulation",
         description_attribute="coSimulation", slave="fmpy.fmi2:FMU2Slave", adapter="fmi2-cs"),
    Kind(fmi_version="3.0", interface="CoSimulation", interface_label="co-simulation",
         description_attribute="coSimulation", slave="fmpy.fmi3:FMU3Slave"),
    Kind(fmi_version="2.0", interface="ModelExchange", interface_label="Model Exchange",
         description_attribute="modelExchange", slave="fmpy.fmi2:FMU2Model"),
    Kind(fmi_version="3.0", interface="ModelExchange", interface_label="Model Exchange",
         description_attribute="modelExchange", slave="fmpy.fmi3:FMU3Model"),
)

#: The interface types a system file may ask for (``interface = "..."``).
INTERFACES = ("CoSimulation", "ModelExchange")

#: What messages say the project runs: "FMI 2.0 or 3.0, co-simulation or Model Exchange".
SUPPORTED = (" or ".join(dict.fromkeys(f"FMI {k.fmi_version}" for k in KINDS)).replace(" or FMI ", " or ")
             + ", " + " or ".join(dict.fromkeys(k.interface_label for k in KINDS)))

#: The interface elements an FMI modelDescription may have (named when none is supported).
#: "CoSimulation" is left out of the list a message shows: it is what is missing then.
OTHER_INTERFACES = ("ModelExchange", "CoSimulation", "ScheduledExecution")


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

    def __init__(self, fmu, version: str | None, interfaces: list[str], where: str = "",
                 wanted: str | None = None):
        self.fmu, self.version, self.interfaces = str(fmu), version, list(interfaces)
        self.wanted = wanted
        self.problem = "interface" if _of_version(version) else "version"
        text = self.advice(self.fmu)
        super().__init__(f"{where}: {text}" if where else text)

    def advice(self, name: str) -> str:
        """The message for a file the user gave (a system file's ``fmu``): says what to do."""
        if self.problem == "version":
            return (f"{name} is an FMI {self.version} FMU; this master runs {SUPPORTED} FMUs only; "
                    f"export it as {SUPPORTED}")
        if self.interfaces == ["ScheduledExecution"]:
            return (f"{name} has only the Scheduled Execution interface, which is not supported; "
                    f"export it as an {SUPPORTED} FMU")
        if self.wanted is not None:
            return (f"{name} has no {self.wanted} interface (it has "
                    f"{' and '.join(self.interfaces) or 'none'}); remove interface = "
                    f"\"{self.wanted}\" or export the FMU with it")
        return (f"{name} supports {' and '.join(self.interfaces) or 'no FMI kind'} but not "
                f"{_wanted(self.version)}; export it as an {SUPPORTED} FMU")

    def brief(self, name: str) -> str:
        """The message for a file inside another one (an FMU in an SSP archive)."""
        if self.problem == "version":
            return f"{name} is an FMI {self.version} FMU; wmr-cosim runs {SUPPORTED} FMUs"
        return (f"{name} has no {_wanted(self.version)} interface "
                f"({' and '.join(self.interfaces) or 'none'}); wmr-cosim runs {SUPPORTED} FMUs")


class UnsupportedFeature(UserError):
    """An FMU of a supported kind that uses a feature the master does not run (clocks, arrays)."""


def _of_version(version: str | None) -> list[Kind]:
    return [k for k in KINDS if k.fmi_version == version]


def _wanted(version: str | None) -> str:
    return " or ".join(dict.fromkeys(k.interface_label for k in _of_version(version)))


def identify(root: ElementTree.Element, fmu, where: str = "", interface: str | None = None) -> Kind:
    """The kind of the FMU whose modelDescription.xml root is ``root``; ``fmu`` names the file
    in the message of the :class:`UnsupportedFmu` raised for any other (``where`` before it).
    ``interface`` (one of :data:`INTERFACES`) asks for that interface type; by default
    co-simulation when the FMU has it, else Model Exchange."""
    version = root.get("fmiVersion")
    present = [i for i in OTHER_INTERFACES if root.find(i) is not None]
    for kind in _of_version(version):
        if interface in (None, kind.interface) and root.find(kind.interface) is not None:
            return kind
    if interface is not None and _of_version(version):
        raise UnsupportedFmu(fmu, version, present, where, wanted=interface)
    raise UnsupportedFmu(fmu, version, present, where)


def kind_of(md, fmu="the FMU", interface: str | None = None) -> Kind:
    """:func:`identify` for an fmpy ``ModelDescription``."""
    present = [i for i in OTHER_INTERFACES
               if getattr(md, i[0].lower() + i[1:], None) is not None]
    for kind in _of_version(md.fmiVersion):
        if interface in (None, kind.interface) and getattr(md, kind.description_attribute, None) is not None:
            return kind
    if interface is not None and _of_version(md.fmiVersion):
        raise UnsupportedFmu(fmu, md.fmiVersion, present, wanted=interface)
    raise UnsupportedFmu(fmu, md.fmiVersion, present)


def refused_feature(root: ElementTree.Element) -> str | None:
    """What of this FMU the master does not run, in words for a one-line message, or None:
    clocks (FMI 3.0 ``Clock`` variables or clocked variables; an FMU whose only interface is
    Scheduled Execution is refused by :func:`identify` already). FMI 3.0 arrays are run,
    flattened (:func:`.variables.flatten_arrays`)."""
    variables = root.find("ModelVariables")
    if variables is None:
        return None
    for v in variables:
        if v.tag == "Clock" or v.get("clocks"):
            return (f"it has clocks (variable '{v.get('name')}'); FMI 3.0 clocks and Scheduled "
                    f"Execution are not supported")
    return None
